"""The attacks' settings and the constants they are checked against, without torch.

The scorer's defaults and its check (re-exported by :mod:`attacks.scoring`), the detector's heads and rankings
(:mod:`attacks.detector`), and :class:`DetectorTrainConfig` with its map seed and part size
(:mod:`attacks.detector_training`). The ``gridnav`` command line reads its defaults from here, so that its
``--help`` loads no torch.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from gridnav_env.checks import check_int, check_number
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION, check_size, check_version

#: Defaults chosen by ``gridnav sweep`` (README, "Choosing theta1, theta2, omega3").
DEFAULT_THETA1 = 1.0
DEFAULT_THETA2 = 0.5
DEFAULT_OMEGA3 = 0.05

#: The largest theta accepted: ``2 theta^2`` must stay finite, and no distance on a map comes near it.
MAX_THETA = 1e100


#: The widest detector (channels of its convolutions): 1,024 channels are 66 M weights; the shipped have 32.
MAX_DETECTOR_WIDTH = 1024

#: The largest learning rate of the detectors' trainers (AdamW): the shipped runs use 2e-3 and 3e-3.
MAX_LEARNING_RATE = 1.0

#: The largest AdamW weight decay: beyond 1 a step shrinks every weight by more than the learning rate.
MAX_WEIGHT_DECAY = 1.0

#: The most torch threads of a trainer.
MAX_THREADS = 1_024

#: The upper bounds of :class:`DetectorTrainConfig`'s size-like fields (the lower bound is 1), with what each sizes.
DETECTOR_MAXIMA = {
    "maps": (1_000_000, "labelled maps, 1,000 a part; gridnav generate's most"),
    "validation_maps": (1_000_000, "labelled maps"),
    "epochs": (10_000, "passes over the maps"),
    "maps_per_batch": (4_096, "maps per minibatch"),
    "threads": (MAX_THREADS, "torch threads"),
}

#: The largest channel dropout of a detector's residual blocks: the shipped detectors use 0; beyond 0.9 a block
#: keeps almost nothing of what it computes.
MAX_DETECTOR_DROPOUT = 0.9


def check_scorer_params(theta1: float, theta2: float, omega3: float) -> None:
    """Raise ``ValueError`` unless theta1, theta2 > 0 and omega3 >= 0, all finite."""
    for name, value, low in (("theta1", theta1, 0.0), ("theta2", theta2, 0.0)):
        if (not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= low
                or value > MAX_THETA):
            raise ValueError(f"{name} must be a finite number > 0 and at most {MAX_THETA:g}, got {value!r}")
    if not isinstance(omega3, (int, float, np.floating, np.integer)) or not math.isfinite(omega3) or omega3 < 0:
        raise ValueError(f"omega3 must be a finite number >= 0, got {omega3!r}")


#: The detector's output channels: one logit per cell for each success criterion.
HEADS = ("steps", "cost")

#: How cells are ordered: by one head, or by the mean of both heads' log-probabilities ("both").
RANKINGS = ("both", *HEADS)

#: The generator seed of the detector's maps: neither the experiment's maps (seed 0) nor the VIN's validation maps.
DETECTOR_SEED = 2_000_003

#: Maps per labelled part.
PART_MAPS = 1_000


@dataclass
class DetectorTrainConfig:
    """Settings of one detector training run."""

    size: int = 28
    #: Labelled maps, a multiple of :data:`PART_MAPS`; the last ``validation_maps`` of them pick the epoch.
    maps: int = 20_000
    validation_maps: int = 2_000
    seed: int = DETECTOR_SEED
    epochs: int = 30
    maps_per_batch: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-4
    width: int = 32
    #: Channel dropout in the network's residual blocks (training only).
    dropout: float = 0.0
    #: How the shipped detector orders cells (:data:`attacks.detector.RANKINGS`).
    ranking: str = "both"
    threads: int = 1
    #: The generator version of the labelled maps (the shipped detectors' were drawn by version 0).
    generator_version: int = DEFAULT_GENERATOR_VERSION
    labels: str = "detector_labels"
    out: str = "detector.pt"
    progress: bool = True
    #: Continue from the state written beside ``out`` after every epoch (``NAME.pt.state``), if it was
    #: written with the same settings against the same victim; labels always resume.
    resume: bool = False

    def validate(self) -> None:
        check_size(self.size)
        check_version(self.generator_version, "generator_version")
        for name in ("maps", "validation_maps", "epochs", "maps_per_batch", "width", "threads"):
            value = getattr(self, name)
            check_int(name, value, minimum=1, numpy=False)
        check_int("width", self.width, maximum=MAX_DETECTOR_WIDTH, numpy=False,
                  note="channels of the detector's convolutions; the shipped detectors have 32")
        for name, (maximum, what) in DETECTOR_MAXIMA.items():
            check_int(name, getattr(self, name), maximum=maximum, numpy=False, note=what)
        if self.maps % PART_MAPS:
            raise ValueError(f"maps must be a multiple of {PART_MAPS}, got {self.maps}")
        if self.validation_maps % PART_MAPS or self.validation_maps >= self.maps:
            raise ValueError(f"validation_maps must be a multiple of {PART_MAPS} below maps={self.maps}, "
                             f"got {self.validation_maps}")
        check_int("seed", self.seed, minimum=0, numpy=False)
        for name in ("lr", "weight_decay"):
            value = getattr(self, name)
            check_number(name, value, minimum=0)
        check_number("lr", self.lr, above=0, maximum=MAX_LEARNING_RATE)
        check_number("weight_decay", self.weight_decay, minimum=0, maximum=MAX_WEIGHT_DECAY)
        check_number("dropout", self.dropout, minimum=0, maximum=MAX_DETECTOR_DROPOUT)
        if self.ranking not in RANKINGS:
            raise ValueError(f"ranking must be one of {RANKINGS}, got {self.ranking!r}")


#: Cells of the single-cell detector's ranking that the pair detector draws pairs from.
DEFAULT_POOL_SIZE = 32

#: The largest pool: 128 cells are 8,128 pairs a map.
MAX_POOL_SIZE = 128

#: The largest per-cell embedding (and hidden layer) of the pair detector's head.
MAX_EMBED = 256

#: The generator seed of the pair detector's maps.
PAIR_SEED = 3_000_017

#: Maps per labelled part of the pair detector.
PAIR_PART_MAPS = 500


@dataclass
class PairDetectorTrainConfig:
    """Settings of :func:`attacks.pair_training.train_pair_detector`.

    Attributes:
        size: map side.
        parts: label parts (:data:`PAIR_PART_MAPS` maps each), the last ``validation_parts`` of them validate.
        validation_parts: parts that choose the epoch.
        pool_size: cells of the single-cell detector's ranking that pairs are drawn from.
        epochs, lr, width, embed, maps_per_batch, seed, threads: training.
        part_maps: maps per part (:data:`PAIR_PART_MAPS`; fewer in tests).
        generator_version: the generator version of the labelled maps (the shipped pair detector's: 0).
        out: the pair detector file; labels: the label parts' directory (default ``OUT.labels``).
    """

    size: int = 28
    parts: int = 5
    validation_parts: int = 1
    pool_size: int = DEFAULT_POOL_SIZE
    epochs: int = 30
    lr: float = 3e-3
    width: int = 32
    embed: int = 32
    maps_per_batch: int = 32
    seed: int = 0
    threads: int = 2
    part_maps: int = PAIR_PART_MAPS
    generator_version: int = DEFAULT_GENERATOR_VERSION
    out: str = "pair-detector_28x28.pt"
    labels: str | None = None

    def validate(self) -> None:
        check_int("parts", self.parts, minimum=2, maximum=1000)
        check_int("validation_parts", self.validation_parts, minimum=1, maximum=self.parts - 1,
                  note="at least one part must be left to train on")
        check_int("pool_size", self.pool_size, minimum=2, maximum=MAX_POOL_SIZE)
        check_int("epochs", self.epochs, minimum=1, maximum=10_000)
        check_number("lr", self.lr, above=0, maximum=MAX_LEARNING_RATE)
        check_int("width", self.width, minimum=1, maximum=MAX_DETECTOR_WIDTH)
        check_int("embed", self.embed, minimum=1, maximum=MAX_EMBED)
        check_int("maps_per_batch", self.maps_per_batch, minimum=1, maximum=100_000)
        check_int("seed", self.seed, minimum=0)
        check_int("threads", self.threads, minimum=1, maximum=MAX_THREADS)
        check_int("part_maps", self.part_maps, minimum=1, maximum=100_000)
        check_version(self.generator_version, "generator_version")

    @property
    def labels_dir(self) -> Path:
        return Path(self.labels) if self.labels is not None else Path(str(self.out) + ".labels")


#: Most obstacles the adversary's episode places (:data:`attacks.adversary_env.MAX_OBSTACLES`).
MAX_ADVERSARY_OBSTACLES = 3

#: The registry's kind of the learned adversary's files (:mod:`attacks.adversary`, :mod:`attacks.shipped`).
ADVERSARY_KIND = "adversary"

#: The channels of the attack environment's observation (:mod:`attacks.adversary_env`), in order.
ADVERSARY_CHANNELS = ("obstacles", "placed", "goal", "start", "clean_path")


#: Bounds of :class:`AdversaryConfig`'s integer settings, ``name -> (minimum, maximum)``.
ADVERSARY_INT_BOUNDS = {
    "n_obstacles": (1, MAX_ADVERSARY_OBSTACLES), "total_timesteps": (1, 10**9), "n_envs": (1, 256),
    "n_steps": (1, 10_000), "batch_size": (2, 1 << 16), "n_epochs": (1, 100), "width": (1, 512),
    "eval_every": (1, 10**6), "eval_maps": (1, 10_000), "imitation_maps": (0, 1_000_000),
    "imitation_epochs": (1, 1_000), "threads": (1, MAX_THREADS), "seed": (0, None),
}

#: Bounds of its other numbers (closed intervals).
ADVERSARY_FLOAT_BOUNDS = {"gamma": (0.0, 1.0), "gae_lambda": (0.0, 1.0), "clip_range": (0.0, 1.0),
                          "ent_coef": (0.0, 1.0), "shaping": (0.0, 100.0)}


@dataclass
class AdversaryConfig:
    """Settings of :func:`attacks.adversary_training.train_adversary` (``gridnav train adversary``).

    The defaults are those of the shipped 28x28 adversary (``attacks/checkpoints/adversary_28x28.pt``).
    """

    size: int = 28
    victim: str = "vin"
    n_obstacles: int = MAX_ADVERSARY_OBSTACLES
    criterion: str = "cost"
    shaping: float = 1.0
    total_timesteps: int = 100_000
    n_envs: int = 16
    n_steps: int = 32
    batch_size: int = 128
    n_epochs: int = 4
    learning_rate: float = 1e-4
    gamma: float = 1.0
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    width: int = 32
    eval_every: int = 10
    eval_maps: int = 500
    seed: int = 0
    threads: int = 1
    generator_version: int = DEFAULT_GENERATOR_VERSION
    #: Fresh maps of the imitation warm start (beam search's fooling sets, learned before PPO; 0: PPO from
    #: scratch), its epochs and its Adam learning rate.
    imitation_maps: int = 10_000
    imitation_epochs: int = 15
    imitation_learning_rate: float = 1e-3
    out: str = "adversary_28x28.pt"
    resume: bool = False
    #: Fields that do not change what a run computes: left out of its fingerprint (a resumed run may extend
    #: ``total_timesteps``).
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out", "resume", "threads", "total_timesteps")

    def validate(self) -> None:
        check_size(self.size)
        check_version(self.generator_version, "generator_version")
        for name, (low, high) in ADVERSARY_INT_BOUNDS.items():
            check_int(name, getattr(self, name), minimum=low, maximum=high, numpy=False)
        for name, (low, high) in ADVERSARY_FLOAT_BOUNDS.items():
            check_number(name, getattr(self, name), minimum=low, maximum=high)
        for name in ("learning_rate", "imitation_learning_rate"):
            check_number(name, getattr(self, name), above=0, maximum=MAX_LEARNING_RATE)
        if self.criterion not in HEADS:
            raise ValueError(f"criterion must be one of {', '.join(HEADS)}, got {self.criterion!r}")
        if not str(self.out).endswith(".pt"):
            raise ValueError(f"out must end in .pt (the adversary's weights), got {self.out!r}")

    def fingerprint(self) -> dict:
        """The settings that decide what the run computes (a resumed run must have the same)."""
        return {k: v for k, v in asdict(self).items() if k not in self.RUN_FIELDS}


__all__ = [
    "ADVERSARY_CHANNELS", "ADVERSARY_FLOAT_BOUNDS", "ADVERSARY_INT_BOUNDS", "ADVERSARY_KIND", "AdversaryConfig",
    "MAX_ADVERSARY_OBSTACLES",
    "DEFAULT_OMEGA3", "DEFAULT_THETA1", "DEFAULT_THETA2", "DETECTOR_SEED", "DetectorTrainConfig", "HEADS",
    "DETECTOR_MAXIMA", "MAX_DETECTOR_DROPOUT", "MAX_DETECTOR_WIDTH", "MAX_LEARNING_RATE", "MAX_THETA", "MAX_THREADS",
    "MAX_WEIGHT_DECAY",
    "DEFAULT_POOL_SIZE", "MAX_EMBED", "MAX_POOL_SIZE", "PAIR_PART_MAPS", "PAIR_SEED", "PairDetectorTrainConfig",
    "PART_MAPS", "RANKINGS", "check_scorer_params",
]
