"""The attack experiment's maps: one named object, :class:`MapProtocol`, instead of constants in every module.

The paper's experiment draws 20,000 maps with random start and goal; the
first 10,000 train the VIN, the other 10,000 are held out, and of those the
ones the VIN solves are kept, the first 5,000 being the test set. Every
command of the application layer takes its maps from here: ``gridnav train``
(the VIN's training half and its validation maps; the baselines' evaluation
maps), ``gridnav evaluate``, ``gridnav reproduce``, ``gridnav sweep`` and
``gridnav robustness``.

>>> protocol = MapProtocol(size=8)
>>> protocol.describe_held_out(200)
'generate_maps(20000, 8, 0, version=1)[10000:10200]'
>>> len(protocol.held_out_maps(3)), protocol.held_out_maps(3).metadata["slice"]
(3, [10000, 10003])
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.generation import DEFAULT_GENERATOR_VERSION, check_size, check_version

#: The map side of the paper's Table 1: the paper reports its attack results at this size only.
PAPER_TABLE1_SIZE = 28


@lru_cache(maxsize=8)
def _generated(n: int, size: int, seed: int, version: int) -> MapDataset:
    # The first m maps of generate_maps(n, ...) are generate_maps(m, ...): one cached draw serves every prefix.
    return generate_maps(n, size, seed, version=version)


def _positive(name: str, value: object) -> int:
    check_int(name, value, minimum=1)
    return int(value)


@dataclass(frozen=True)
class MapProtocol:
    """Which generated maps train, validate and test, for one map size.

    Attributes:
        size: map side, 8, 16 or 28.
        total: maps of the seeded set, ``generate_maps(total, size, seed)``.
        seed: its seed.
        train: its first ``train`` maps train the VIN; the rest are held out.
        test: held-out maps the VIN solves that form the attack test set.
        validation: maps of the VIN training's own validation set,
            ``generate_maps(validation, size, validation_seed)``.
        validation_seed: its seed.
        version: the generator version of every map (1, fitted to the
            authors' texture; 0 gives the maps of the first releases).
    """

    size: int = 28
    total: int = 20_000
    seed: int = 0
    train: int = 10_000
    test: int = 5_000
    validation: int = 1_000
    validation_seed: int = 1_000_003
    version: int = DEFAULT_GENERATOR_VERSION

    def __post_init__(self) -> None:
        check_size(self.size)
        check_version(self.version)
        for name in ("total", "train", "test", "validation"):
            _positive(name, getattr(self, name))
        for name in ("seed", "validation_seed"):
            value = getattr(self, name)
            check_int(name, value, minimum=0)
        if self.train >= self.total:
            raise ValueError(f"train ({self.train}) must be below total ({self.total}) so that some maps are held out")

    @property
    def held_out_count(self) -> int:
        """Maps of the held-out half."""
        return self.total - self.train

    def _slice(self, lo: int, hi: int, progress: bool) -> MapDataset:
        maps = (
            generate_maps(hi, self.size, self.seed, version=self.version, progress=True) if progress
            else _generated(hi, self.size, self.seed, self.version)
        )
        part = maps[lo:hi]
        part.metadata = {**part.metadata, "slice": [lo, hi], "of": self.total}
        return part

    def train_maps(self, n: int | None = None, *, progress: bool = False) -> MapDataset:
        """The first ``n`` (default: all ``train``) maps of the training half."""
        n = self.train if n is None else _positive("n", n)
        if n > self.train:
            raise ValueError(f"n must be at most {self.train} (the training half), got {n}")
        return self._slice(0, n, progress)

    def held_out_maps(self, n: int | None = None, *, progress: bool = False) -> MapDataset:
        """The first ``n`` (default: all) maps of the held-out half.

        That is, ``generate_maps(total, size, seed, version=version)[train:train + n]``.
        """
        n = self.held_out_count if n is None else _positive("n", n)
        if n > self.held_out_count:
            raise ValueError(f"n must be at most {self.held_out_count} (the held-out half), got {n}")
        return self._slice(self.train, self.train + n, progress)

    def vin_validation_maps(self) -> MapDataset:
        """The VIN training's validation maps (a seed of their own: neither training nor held-out maps)."""
        maps = _generated(self.validation, self.size, self.validation_seed, self.version)
        return MapDataset(maps.obstacles, maps.starts, maps.goals, metadata=dict(maps.metadata), validate=False)

    def describe_held_out(self, n: int) -> str:
        """The first ``n`` held-out maps as the call that draws them."""
        lo, hi = self.train, self.train + n
        return f"generate_maps({self.total}, {self.size}, {self.seed}, version={self.version})[{lo}:{hi}]"


__all__ = ["PAPER_TABLE1_SIZE", "MapProtocol"]
