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
    """Settings of the authors' generator for one map size."""

    size: int
    max_obstacles: int
    max_obstacle_size: int
    inclusive_rectangles: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


#: The authors' settings: (max obstacles, max obstacle size) per map size.
AUTHOR_SETTINGS: dict[int, GeneratorSettings] = {
    8: GeneratorSettings(8, 30, 0),
    16: GeneratorSettings(16, 40, 1),
    28: GeneratorSettings(28, 50, 2, inclusive_rectangles=True),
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


def settings_for(size: int) -> GeneratorSettings:
    """The authors' generator settings for ``size``; ``ValueError`` for other sizes."""
    return AUTHOR_SETTINGS[check_size(size)]


__all__ = ["AUTHOR_SETTINGS", "SUPPORTED_SIZES", "GeneratorSettings", "check_size", "settings_for"]
