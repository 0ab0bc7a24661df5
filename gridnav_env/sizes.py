"""The map sizes of the authors' grid worlds and their generator's settings, with numpy as the only import.

:mod:`gridnav_env.generation` draws the maps and re-exports every name here; the
command line reads the sizes from this module so that ``gridnav --help`` loads
neither scipy nor the compiled kernels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .checks import is_int


@dataclass(frozen=True)
class GeneratorSettings:
    """Settings of the authors' generator for one map size, in one reading of their shapes.

    ``version`` is the generator's version, the ``vN`` of the ``GridNav-SIZExSIZE-vN``
    environments. The fields after it say how a shape is read:

    * ``inclusive_rectangles``: a rectangle of height ``h`` and width ``w`` covers
      ``(h + 1) x (w + 1)`` cells (version 0 at 28x28), else ``h x w``.
    * ``wide_circles``: a circle of radius ``r`` covers the cells within
      Euclidean distance ``r + 1/4`` of its centre (version 1: radius 2 is the
      5x5 square less its corners, as on the authors' 28x28 maps), else within ``r``.
    * ``redraw_unreachable_start``: the start is uniform among all free cells and
      a problem whose start is the goal or cannot reach it is drawn again whole,
      as the authors' script skips it (version 1); else the start is uniform among
      the cells that reach the goal.
    * ``keep_empty_obstacles``: an obstacle that covers no cell (a 0 x 0 rectangle)
      still counts as added, so the map is kept with no other obstacle, as the
      authors' script counts it (version 1); else a map of such obstacles only
      is drawn again.
    """

    size: int
    max_obstacles: int
    max_obstacle_size: int
    inclusive_rectangles: bool = False
    version: int = 0
    wide_circles: bool = False
    redraw_unreachable_start: bool = False
    keep_empty_obstacles: bool = False

    def to_dict(self) -> dict:
        """The settings as a dict; version 0 omits the fields it added, so its maps' metadata is as before."""
        d = asdict(self)
        if self.version == 0:
            for name in ("version", "wide_circles", "redraw_unreachable_start", "keep_empty_obstacles"):
                del d[name]
        return d


#: The generator's versions: 0, the first reading (density fitted alone), and 1, fitted to the texture of the
#: authors' test sets (``gridnav texture``; docs/environment.md).
GENERATOR_VERSIONS: tuple[int, ...] = (0, 1)

#: The generator version that ``generate_maps``, the command line and every study use unless told otherwise.
DEFAULT_GENERATOR_VERSION = 1

#: The authors' settings: (max obstacles, max obstacle size) per map size, in version 0's reading.
AUTHOR_SETTINGS: dict[int, GeneratorSettings] = {
    8: GeneratorSettings(8, 30, 0),
    16: GeneratorSettings(16, 40, 1),
    28: GeneratorSettings(28, 50, 2, inclusive_rectangles=True),
}

#: Every version's settings per size: ``SETTINGS_BY_VERSION[version][size]``.
SETTINGS_BY_VERSION: dict[int, dict[int, GeneratorSettings]] = {
    0: AUTHOR_SETTINGS,
    1: {size: GeneratorSettings(size, s.max_obstacles, s.max_obstacle_size, inclusive_rectangles=False, version=1,
                                wide_circles=True, redraw_unreachable_start=True, keep_empty_obstacles=True)
        for size, s in AUTHOR_SETTINGS.items()},
}

#: The map sizes of the authors' grid worlds, and so of every environment, dataset and model here.
SUPPORTED_SIZES: tuple[int, ...] = tuple(AUTHOR_SETTINGS)


def check_size(size: object, name: str = "size") -> int:
    """``size`` as an int if it is one of :data:`SUPPORTED_SIZES`.

    Otherwise ``TypeError``/``ValueError`` naming ``name``.
    """
    if not is_int(size):
        raise TypeError(f"{name} must be an int, one of {SUPPORTED_SIZES}, got {type(size).__name__}")
    if int(size) not in AUTHOR_SETTINGS:
        raise ValueError(f"{name} must be one of {SUPPORTED_SIZES}, got {size}")
    return int(size)


def check_version(version: object, name: str = "version") -> int:
    """``version`` as an int if it is one of :data:`GENERATOR_VERSIONS`; otherwise ``TypeError``/``ValueError``."""
    if not is_int(version):
        raise TypeError(f"{name} must be an int, one of {GENERATOR_VERSIONS}, got {type(version).__name__}")
    if int(version) not in GENERATOR_VERSIONS:
        raise ValueError(f"{name} must be one of {GENERATOR_VERSIONS}, got {version}")
    return int(version)


def settings_for(size: int, version: int = DEFAULT_GENERATOR_VERSION) -> GeneratorSettings:
    """The authors' generator settings for ``size`` in generator ``version``; ``ValueError`` for other values."""
    return SETTINGS_BY_VERSION[check_version(version)][check_size(size)]


__all__ = [
    "AUTHOR_SETTINGS", "DEFAULT_GENERATOR_VERSION", "GENERATOR_VERSIONS", "SETTINGS_BY_VERSION", "SUPPORTED_SIZES",
    "GeneratorSettings", "check_size", "check_version", "settings_for",
]
