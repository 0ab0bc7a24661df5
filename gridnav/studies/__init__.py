"""gridnav.studies: the studies of the application, one module each with its own tables and figures.

* :mod:`gridnav.studies.protocol`: which maps train, validate and test (:class:`~gridnav.studies.protocol.MapProtocol`).
* :mod:`gridnav.studies.experiment`: the paper's Table 1 (``gridnav reproduce``), with
  :mod:`gridnav.studies.beyond` (its ``--attacks all`` and ``oracle2`` rows) and :mod:`gridnav.studies.figures`
  (its figures, and the learning curves of ``gridnav train``).
* :mod:`gridnav.studies.sweep`: choosing the scorer's settings (``gridnav sweep``).
* :mod:`gridnav.studies.robustness`: VIN vs PPO vs DQN under attack (``gridnav robustness``).
* :mod:`gridnav.studies.leaderboard`: every shipped planner ranked under attack (``gridnav leaderboard``).
* :mod:`gridnav.studies.controls`: the leaderboard's controls (``gridnav controls``).
* :mod:`gridnav.studies.quality`: attacks against planners of several clean success levels (``gridnav quality``).
* :mod:`gridnav.studies.defence`: the adversarially trained VIN against the standard one (``gridnav defence``).
* :mod:`gridnav.studies.texture`: the generated maps' texture beside the authors' (``gridnav texture``).
* :mod:`gridnav.studies.training`: ``gridnav train`` and ``gridnav evaluate`` on the protocol's maps.

The studies run through :mod:`gridnav.run` and read their settings' fields from :mod:`gridnav.cli.settings`; they
import no command line (:mod:`gridnav.cli`) and no explorer (:mod:`gridnav.explore`).
"""
