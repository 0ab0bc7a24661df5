"""gridnav: the application layer, the ``gridnav`` command and every experiment.

Above the three libraries (``gridnav_env`` <- ``agents`` <- ``attacks``) and
importing from all of them; nothing below imports from here. Its rooms, each importing only from those before it
(and the torch-free :mod:`gridnav.cli.settings`, which all read):

* :mod:`gridnav.run`: the run machinery: :mod:`gridnav.run.study` (the run skeleton) and
  :mod:`gridnav.run.parallel` (the executors of the shard tasks).
* :mod:`gridnav.studies`: the studies, one module each: :mod:`~gridnav.studies.protocol`,
  :mod:`~gridnav.studies.experiment` (``gridnav reproduce``) with :mod:`~gridnav.studies.beyond` and
  :mod:`~gridnav.studies.figures`, :mod:`~gridnav.studies.sweep`, :mod:`~gridnav.studies.robustness`,
  :mod:`~gridnav.studies.leaderboard`, :mod:`~gridnav.studies.controls`, :mod:`~gridnav.studies.quality`,
  :mod:`~gridnav.studies.defence`, :mod:`~gridnav.studies.texture` and :mod:`~gridnav.studies.training`.
* :mod:`gridnav.explore`: the explorer (``gridnav explore``): :mod:`gridnav.explore.model`,
  :mod:`gridnav.explore.server` and its static files.
* :mod:`gridnav.cli`: the ``gridnav`` command (also ``python -m gridnav``): :mod:`gridnav.cli.parser`,
  :mod:`gridnav.cli.arguments`, :mod:`gridnav.cli.commands` and :mod:`gridnav.cli.settings`.

``MapProtocol`` is imported when first used (:mod:`gridnav_env.exports`), so that the parser's modules
load without scipy or numba.
"""

from gridnav_env.exports import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {"MapProtocol": ".studies.protocol"})

__all__ = ["MapProtocol"]
