"""gridnav: the application layer, the ``gridnav`` command and every experiment.

Above the three libraries (``gridnav_env`` <- ``agents`` <- ``attacks``) and
importing from all of them; nothing below imports from here.

* :mod:`gridnav.cli`: the ``gridnav`` command (also ``python -m gridnav``): its parser, and
  :mod:`gridnav.commands`, what each subcommand runs.
* :mod:`gridnav.protocol`: which maps train, validate and test (:class:`MapProtocol`).
* :mod:`gridnav.training`: ``gridnav train`` and ``gridnav evaluate`` on the protocol's maps.
* :mod:`gridnav.experiment`: the paper's Table 1 (``gridnav reproduce``), with
  :mod:`gridnav.beyond` (its ``--attacks all`` rows) and :mod:`gridnav.figures`.
* :mod:`gridnav.sweep`: choosing the scorer's settings (``gridnav sweep``).
* :mod:`gridnav.robustness`: VIN vs PPO vs DQN under attack (``gridnav robustness``).
* :mod:`gridnav.arguments`: argument types shared by the command lines.
* :mod:`gridnav.settings`: the commands' settings fields and defaults, without torch (for ``--help``).

``MapProtocol`` is imported when first used (:mod:`gridnav_env.exports`), so that the parser's modules
load without scipy or numba.
"""

from gridnav_env.exports import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {"MapProtocol": ".protocol"})

__all__ = ["MapProtocol"]
