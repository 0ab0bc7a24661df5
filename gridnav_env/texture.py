"""The texture of a set of maps, and two-sample tests of one set against another.

A generator that matches the authors' obstacle density can still draw other
shapes; these statistics say whether two sets of maps look alike:

* the size histogram of the interior obstacle components (8-connected, the
  border left out), in bins of 1, 2, ..., 7 and 8 or more cells, as shares of
  all components;
* lone cells: interior obstacle cells with no obstacle among their four
  interior neighbours, as a share of the obstacle cells, and the share of maps
  that hold one;
* per map: the interior density, the expert's path length in moves and the
  detour ratio (the optimal path's cost over the octile distance from start to
  goal, 1 on an open map).

:func:`compare_textures` tests two sets: chi-square on the component
histogram's counts and on the maps holding a lone cell, Kolmogorov-Smirnov on
each per-map value. Needs numpy and scipy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, stats

from .datasets import MapDataset
from .grid import EIGHT_CONNECTED
from .planning import distances_to_goal_batch, steps_of_cost

#: The component-size bins: 1, 2, ..., 7 cells and 8 or more (the last bin).
COMPONENT_BINS: tuple[str, ...] = ("1", "2", "3", "4", "5", "6", "7", "8+")

#: The per-map values that :func:`compare_textures` tests with Kolmogorov-Smirnov.
PER_MAP_VALUES: tuple[str, ...] = ("density", "path_length", "detour_ratio")


@dataclass(frozen=True)
class Texture:
    """The texture statistics of a set of maps (:func:`map_texture`)."""

    #: Interior obstacle components per size bin (:data:`COMPONENT_BINS`), int ``(8,)``.
    component_counts: np.ndarray
    #: Lone obstacle cells and obstacle cells, over all maps.
    lone_cells: int
    obstacle_cells: int
    #: Per map: whether it holds a lone cell (bool), its interior density, the expert's moves and the detour ratio.
    has_lone: np.ndarray
    density: np.ndarray
    path_length: np.ndarray
    detour_ratio: np.ndarray

    @property
    def maps(self) -> int:
        return int(len(self.density))

    @property
    def component_shares(self) -> np.ndarray:
        return self.component_counts / max(int(self.component_counts.sum()), 1)

    @property
    def lone_cell_share(self) -> float:
        return self.lone_cells / max(self.obstacle_cells, 1)

    @property
    def maps_with_lone_share(self) -> float:
        return float(self.has_lone.mean())

    def summary(self) -> dict:
        """Every statistic as plain numbers (shares in [0, 1], per-map values as means)."""
        return {
            "maps": self.maps,
            "components": dict(zip(COMPONENT_BINS, map(float, self.component_shares))),
            "lone_cell_share": float(self.lone_cell_share),
            "maps_with_lone_share": self.maps_with_lone_share,
            **{f"mean_{name}": float(getattr(self, name).mean()) for name in PER_MAP_VALUES},
        }


def component_size_counts(obstacles: np.ndarray) -> np.ndarray:
    """Interior obstacle components (8-connected) of ``(N, H, W)`` maps per size bin, summed: int ``(8,)``."""
    # One labelling of the whole stack: the structure joins cells within a map, never across maps.
    structure = np.zeros((3, 3, 3), dtype=bool)
    structure[1] = EIGHT_CONNECTED
    labels, n = ndimage.label(np.asarray(obstacles, dtype=bool)[:, 1:-1, 1:-1], structure=structure)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    return np.bincount(np.minimum(sizes, len(COMPONENT_BINS)) - 1, minlength=len(COMPONENT_BINS)).astype(np.int64)


def lone_cell_mask(obstacles: np.ndarray) -> np.ndarray:
    """Interior obstacle cells with no obstacle among their four interior neighbours: bool ``(N, H-2, W-2)``."""
    inner = np.asarray(obstacles, dtype=bool)[:, 1:-1, 1:-1]
    padded = np.pad(inner, ((0, 0), (1, 1), (1, 1)))
    neighbours = padded[:, :-2, 1:-1] | padded[:, 2:, 1:-1] | padded[:, 1:-1, :-2] | padded[:, 1:-1, 2:]
    return inner & ~neighbours


def octile_distance(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The cost of the open-map path from each start to its goal: ``max + (sqrt(2) - 1) min`` of the offsets."""
    d = np.abs(np.asarray(starts, dtype=np.int64) - np.asarray(goals, dtype=np.int64))
    return d.max(axis=1) + (np.sqrt(2.0) - 1.0) * d.min(axis=1)


def map_texture(maps: MapDataset) -> Texture:
    """The texture statistics of ``maps`` (every map's start must reach its goal)."""
    obstacles = np.asarray(maps.obstacles, dtype=bool)
    lone = lone_cell_mask(obstacles)
    inner = obstacles[:, 1:-1, 1:-1]
    dist = distances_to_goal_batch(obstacles, maps.goals)
    cost = dist[np.arange(len(maps)), maps.starts[:, 0], maps.starts[:, 1]]
    if not np.isfinite(cost).all():
        raise ValueError("every map's start must reach its goal")
    return Texture(
        component_counts=component_size_counts(obstacles),
        lone_cells=int(lone.sum()),
        obstacle_cells=int(inner.sum()),
        has_lone=lone.any(axis=(1, 2)),
        density=inner.mean(axis=(1, 2)),
        path_length=steps_of_cost(cost).astype(np.float64),
        detour_ratio=cost / octile_distance(maps.starts, maps.goals),
    )


def compare_textures(a: Texture, b: Texture) -> dict[str, float]:
    """Two-sample p-values of ``a`` against ``b``: one per test, keyed by what it tests.

    ``components``: chi-square on the 2 x 8 table of component counts (bins
    empty in both sets are left out); ``maps_with_lone``: chi-square on the
    2 x 2 table of maps with and without a lone cell; ``density``,
    ``path_length``, ``detour_ratio``: two-sample Kolmogorov-Smirnov (path
    lengths are whole numbers, so its p-value is conservative there).
    """
    table = np.stack([a.component_counts, b.component_counts])
    table = table[:, table.sum(axis=0) > 0]
    lone = np.array([[a.has_lone.sum(), (~a.has_lone).sum()], [b.has_lone.sum(), (~b.has_lone).sum()]])
    out = {
        "components": float(stats.chi2_contingency(table).pvalue),
        "maps_with_lone": float(stats.chi2_contingency(lone).pvalue) if (lone.sum(axis=0) > 0).all() else 1.0,
    }
    for name in PER_MAP_VALUES:
        out[name] = float(stats.ks_2samp(getattr(a, name), getattr(b, name)).pvalue)
    return out


__all__ = [
    "COMPONENT_BINS", "PER_MAP_VALUES", "Texture", "compare_textures", "component_size_counts", "lone_cell_mask",
    "map_texture", "octile_distance",
]
