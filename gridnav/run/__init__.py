"""gridnav.run: the run machinery every study shares.

* :mod:`gridnav.run.study`: the run skeleton: :class:`~gridnav.run.study.Study` (validate, check the output,
  fingerprint, lock, resume or start fresh, in one call: :meth:`~gridnav.run.study.Study.start`), the one record
  layout, and :class:`~gridnav.run.study.ShardRunner`, which runs a study's shard tasks.
* :mod:`gridnav.run.parallel`: the executors of the shard tasks (in this process, in ``--workers`` processes, on a
  Ray cluster) and the store of finished shards (``OUT/shards/``).

It imports no study, no command line and no explorer; of the application only the torch-free settings
(:mod:`gridnav.cli.settings`).
"""
