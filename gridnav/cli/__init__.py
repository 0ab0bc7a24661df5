"""gridnav.cli: the ``gridnav`` command (also ``python -m gridnav``).

* :mod:`gridnav.cli.parser`: the parser, :func:`~gridnav.cli.parser.build_parser`, and
  :func:`~gridnav.cli.parser.main`, the console script (``gridnav = "gridnav.cli:main"``).
* :mod:`gridnav.cli.arguments`: argument types shared by the command lines.
* :mod:`gridnav.cli.commands`: what each subcommand runs (imported once the arguments are parsed).
* :mod:`gridnav.cli.settings`: the commands' settings fields and defaults, and which of them are not part of a
  run's identity (:class:`~gridnav.cli.settings.StudySettings`), without torch (for ``--help``).

``main`` and ``build_parser`` are imported when first used (:mod:`gridnav_env.exports`), so that a study reading
:mod:`gridnav.cli.settings` does not load the parser.
"""

from gridnav_env.exports import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {"main": ".parser", "build_parser": ".parser"})

__all__ = ["build_parser", "main"]
