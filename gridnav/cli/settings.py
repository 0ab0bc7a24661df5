"""The fields and defaults of the ``gridnav`` commands' settings, and the checks their options share, without torch.

Each command's settings dataclass is its module's (``gridnav.studies.quality.QualityConfig``, ...), holding the
checks, which need the libraries; its fields and their defaults are a base class here
(:class:`QualitySettings`, ...), which the parser (:mod:`gridnav.cli`) reads, so that ``gridnav --help``
loads neither torch nor Stable-Baselines3. The constants the options show, and the checks of
``--workers``/``--ray-address`` (re-exported by :mod:`gridnav.run.parallel`), are here for the same reason.

:class:`ReproduceSettings` holds the fields of :class:`gridnav.studies.experiment.ReproduceConfig`, which
``tests/gridnav/cli/test_cli_help.py`` checks field by field and default by default.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from agents.threads import available_cores
from attacks.settings import DEFAULT_OMEGA3, DEFAULT_THETA1, DEFAULT_THETA2
from gridnav_env.checks import check_int
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION, GENERATOR_VERSIONS, check_size, check_version

#: Held-out maps of the baselines' periodic evaluation.
DEFAULT_EVAL_MAPS = 200

#: Generated held-out maps of ``gridnav evaluate``.
DEFAULT_EVALUATE_MAPS = 2_000

#: The agents ``gridnav evaluate`` evaluates, and the file each reads.
EVALUATED_AGENTS = {"vin": "a VIN checkpoint (.pt)", "gppn": "a GPPN checkpoint (.pt)",
                    "fcn": "a reactive FCN planner checkpoint (.pt)", "ppo": "an SB3 PPO model (.zip)",
                    "a2c": "an SB3 A2C model (.zip)", "dqn": "an SB3 DQN model (.zip)"}

#: ``--ray-address`` values: ``local`` (a Ray instance started here for the run), ``auto`` (the cluster this
#: machine belongs to), or ``[ray://]HOST:PORT``.
RAY_ADDRESS = re.compile(r"^(local|auto|(ray://)?[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?:[0-9]{1,5})$")


#: The most worker processes (``--workers``), even with ``--force-workers``: each holds about 0.5 GB.
MAX_WORKERS = 1_024

#: The most maps per generator version of ``gridnav texture``: ``gridnav generate``'s most.
MAX_TEXTURE_MAPS = 1_000_000


def workers_over_cores(workers: int, force: bool, label: str = "--workers") -> str | None:
    """Why ``workers`` worker processes are refused here, or None.

    The limit is the cores (:func:`agents.threads.available_cores`): each worker is a process of its own, with
    its own copy of the models and maps (about 0.5 GB), busy on one core; more workers than cores run no faster
    and only add memory (``--workers 8`` on 2 cores: 9 processes, 4.5 GB). ``force`` lifts the limit.
    """
    cores = available_cores()
    if force or workers <= cores:
        return None
    return (f"{label} {workers} is more than the {cores} CPU cores here (each worker is a process on one core, with "
            f"its own copy of the models); use at most {cores}, or add --force-workers to start {workers} anyway")


def check_workers(workers: Any, label: str = "workers") -> int:
    """``workers`` as a positive int, or ``ValueError`` naming ``label`` and what is allowed."""
    check_int(label, workers, minimum=1, note="worker processes of this machine")
    if workers > MAX_WORKERS:
        raise ValueError(f"{label} must be at most {MAX_WORKERS} (worker processes of this machine), got {workers!r}")
    return int(workers)


def check_ray_address(address: Any, label: str = "ray_address") -> str | None:
    """``address`` if it is None or a well-formed ``--ray-address`` (:data:`RAY_ADDRESS`), else ``ValueError``."""
    if address is None:
        return None
    if not isinstance(address, str) or not RAY_ADDRESS.match(address) or (
            ":" in address and not 1 <= int(address.rsplit(":", 1)[1]) <= 65535):
        raise ValueError(f"{label} must be 'local' (start Ray here), 'auto' or [ray://]HOST:PORT of a Ray cluster, "
                         f"got {address!r}")
    return address


# -- a study's settings: its identity and its run fields ---------------------------------
@dataclass
class StudySettings:
    """The base of every study's settings: which fields are *not* part of a run's identity, declared once.

    :attr:`RUN_FIELDS` names the fields that say where and how a run goes, not what it computes: its output, its
    progress bar, its workers, Ray address and torch threads, whether it draws figures, and (where a study resumes
    item by item) the list of items. Every other field is part of the run's identity (:meth:`identity`), which
    :meth:`gridnav.run.study.Study.start` puts in the run's fingerprint with the digests of the model files it reads:
    ``--resume`` continues only a run with the same fingerprint, and names each field that differs.
    """

    #: The fields left out of :meth:`identity` (each settings class declares its own).
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ()
    #: The field that names the run's output (a directory, or the file of a one-file study).
    OUT_FIELD: ClassVar[str] = "out_dir"

    @classmethod
    def identity_fields(cls) -> tuple[str, ...]:
        """The names of the fields of the run's identity: every field but :attr:`RUN_FIELDS`, in order."""
        return tuple(f.name for f in fields(cls) if f.name not in cls.RUN_FIELDS)

    def identity(self) -> dict:
        """The settings that decide a run's numbers and files, as JSON values (tuples as lists): every field but
        :attr:`RUN_FIELDS`, in field order."""
        return json.loads(json.dumps({name: getattr(self, name) for name in self.identity_fields()}))

    @property
    def out_path(self) -> str:
        """The run's output (:attr:`OUT_FIELD`)."""
        return getattr(self, self.OUT_FIELD)


# -- gridnav reproduce ----------------------------------------------------------------
#: Test maps of the two-obstacle oracle unless ``--oracle2-maps`` says otherwise: the first this many (20.3 s
#: a map measured on the two busy cores here at 28x28; ``all``, every test map, is for a cluster).
DEFAULT_ORACLE2_MAPS = 100

#: Test maps per shard of a unit of ``gridnav reproduce`` that is split (the grain of scheduling and of
#: ``--resume``): ``gridnav.studies.experiment.STUDY.shard_maps``.
REPRODUCE_SHARD_MAPS = 250


#: Test maps of ``gridnav reproduce``'s adversary rows unless ``--adversary-maps`` says otherwise: the first
#: 1,000 (the best of beam search's queries costs the adversary about a second a map at 28x28).
DEFAULT_ADVERSARY_MAPS = 1_000


@dataclass
class ReproduceSettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.experiment.ReproduceConfig` (defaults: the paper's
    experiment).

    The maps are :class:`gridnav.studies.protocol.MapProtocol`'s defaults.
    """

    #: Not part of a run's identity (:class:`StudySettings`); ``shard_maps`` is: it decides the shard files.
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out_dir", "figures", "progress", "extra", "workers", "ray_address")

    size: int = 28
    map_set_size: int = 20_000
    map_seed: int = 0
    #: The generator version of the maps (1: GridNav-*-v1, fitted to the authors' texture; 0: the first releases').
    generator_version: int = DEFAULT_GENERATOR_VERSION
    train_maps: int = 10_000
    test_maps: int = 5_000
    n_values: tuple[int, ...] = (1, 2, 3)
    methods: tuple[str, ...] = ("paper", "random-turning")
    top_k: int = 5
    theta1: float = DEFAULT_THETA1
    theta2: float = DEFAULT_THETA2
    omega3: float = DEFAULT_OMEGA3
    seed: int = 0
    checkpoint: str | None = None
    #: The detector file of the learned rows of ``--attacks all`` (None: the shipped detector).
    detector: str | None = None
    #: "table1" (the paper's rows) or "all" (also the rows of attacks.search and attacks.gradient), either
    #: optionally with ",oracle2" (the exhaustive two-obstacle oracle); see ``gridnav.studies.experiment.ATTACK_SETS``.
    attacks: str = "table1"
    #: Test maps of the two-obstacle oracle: the first this many (None: every test map).
    oracle2_maps: int | None = DEFAULT_ORACLE2_MAPS
    #: The adversary file of ``--attacks ...,adversary`` (None: the shipped adversary).
    adversary: str | None = None
    #: Test maps of the adversary's rows: the first this many (None: every test map).
    adversary_maps: int | None = DEFAULT_ADVERSARY_MAPS
    out_dir: str = "results"
    figures: bool = True
    progress: bool = True
    extra: dict = field(default_factory=dict)
    #: Worker processes of this machine (1: every task in this process); with ``ray_address`` "local", the CPUs
    #: of the Ray instance started here (1: all the cores).
    workers: int = 1
    #: A Ray cluster to run the tasks on ("local": start one here; "auto"; or [ray://]HOST:PORT); None: no Ray.
    ray_address: str | None = None
    #: Test maps per shard of the units that are split (recorded in progress.json; not in the results).
    shard_maps: int = REPRODUCE_SHARD_MAPS


# -- gridnav sweep ----------------------------------------------------------------------
@dataclass
class SweepSettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.sweep.SweepConfig`."""

    #: Not part of a run's identity (:class:`StudySettings`): the grid's rows are kept by their setting.
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("theta1", "theta2", "omega3", "out", "progress")
    OUT_FIELD: ClassVar[str] = "out"

    size: int = 28
    validation_maps: int = 2_000
    #: The experiment's maps (defaults: :class:`gridnav.studies.protocol.MapProtocol`'s); the validation maps are the
    #: held-out maps the VIN solves beyond the first ``test_maps``.
    map_set_size: int = ReproduceSettings.map_set_size
    train_maps: int = ReproduceSettings.train_maps
    test_maps: int = ReproduceSettings.test_maps
    theta1: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    theta2: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    omega3: tuple[float, ...] = (0.0, 0.05)
    n_values: tuple[int, ...] = (1, 2, 3)
    seed: int = 0
    checkpoint: str | None = None
    out: str = "results/sweep.json"
    progress: bool = True


# -- gridnav robustness -------------------------------------------------------------------
#: The agents ``gridnav robustness`` compares.
AGENTS = ("vin", "ppo", "dqn")

#: Maps per shard task of ``gridnav robustness`` (the grain of scheduling and of ``--resume``): a few seconds of PPO
#: or DQN rollouts; ``gridnav.studies.robustness.STUDY.shard_maps``.
ROBUSTNESS_SHARD_MAPS = 50


@dataclass
class RobustnessSettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.robustness.RobustnessConfig` (documented there)."""

    #: Not part of a run's identity (:class:`StudySettings`); ``shard_maps`` is: it decides the shard files.
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out_dir", "figure", "threads", "progress", "workers", "ray_address")

    agents: tuple[str, ...] = AGENTS
    n_values: tuple[int, ...] = (1, 2, 3)
    strategies: tuple[str, ...] = ("paper", "random-turning")
    size: int = 28
    maps: int = 200
    transfer: bool = True
    seed: int = 0
    top_k: int = 5
    theta1: float = DEFAULT_THETA1
    theta2: float = DEFAULT_THETA2
    omega3: float = DEFAULT_OMEGA3
    vin: str | None = None
    ppo: str | None = None
    dqn: str | None = None
    out_dir: str = "results/robustness"
    figure: bool = True
    threads: int | None = 1
    progress: bool = False
    oracle_maps: int = 0
    workers: int = 1
    ray_address: str | None = None
    shard_maps: int = ROBUSTNESS_SHARD_MAPS
    checkpoints: tuple[str, ...] = ()
    competence_maps: int = 100


# -- gridnav leaderboard ------------------------------------------------------------------
#: The victims ``gridnav leaderboard`` ranks by default: every learned planner and RL baseline the package ships.
LEADERBOARD_AGENTS = ("vin", "robust", "gppn", "fcn", "ppo", "dqn")

#: Maps per shard task of ``gridnav leaderboard``.
LEADERBOARD_SHARD_MAPS = 25


@dataclass
class LeaderboardSettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.leaderboard.LeaderboardConfig` (documented there)."""

    #: Not part of a run's identity (:class:`StudySettings`); ``shard_maps`` is: it decides the shard files.
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out_dir", "figure", "threads", "progress", "workers", "ray_address")

    agents: tuple[str, ...] = LEADERBOARD_AGENTS
    size: int = 28
    maps: int = 1_000
    test_maps: int = 200
    #: Which maps are attacked: "held_out" (the generated held-out maps) or "authors" (the authors' test set).
    attack_maps: str = "held_out"
    seed: int = 0
    detectors: tuple[str, ...] = ()
    out_dir: str = "results/leaderboard"
    figure: bool = True
    threads: int | None = 1
    progress: bool = False
    workers: int = 1
    ray_address: str | None = None
    shard_maps: int = LEADERBOARD_SHARD_MAPS


# -- gridnav quality ----------------------------------------------------------------------
@dataclass
class QualitySettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.quality.QualityConfig`."""

    #: Not part of a run's identity (:class:`StudySettings`): the victims are kept by their file's digest.
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("checkpoints", "shipped", "out_dir", "progress")

    checkpoints: tuple[str, ...] = ()
    #: Also attack the shipped VIN.
    shipped: bool = True
    size: int = 28
    test_maps: int = 1_000
    seed: int = 0
    detector: str | None = None
    out_dir: str = "results/quality"
    progress: bool = True


# -- gridnav defence ----------------------------------------------------------------------
@dataclass
class DefenceSettings(StudySettings):
    """The fields and defaults of :class:`gridnav.studies.defence.DefenceConfig`."""

    #: Not part of a run's identity (:class:`StudySettings`).
    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out_dir",)

    robust: str = ""
    #: The standard VIN (None: the shipped one).
    standard: str | None = None
    #: Each model's detector file (None: the shipped detector, trained against the shipped VIN).
    detector_standard: str | None = None
    detector_robust: str | None = None
    size: int = 28
    test_maps: int = 5_000
    seed: int = 0
    out_dir: str = "results/defence"


@dataclass(frozen=True)
class TextureSettings:
    """What ``gridnav texture`` compares: map sizes, generator versions, maps per version and their seed."""

    sizes: tuple[int, ...] = (8, 16, 28)
    versions: tuple[int, ...] = GENERATOR_VERSIONS
    maps: int = 2000
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.sizes or not self.versions:
            raise ValueError("sizes and versions must each name at least one value")
        for size in self.sizes:
            check_size(size, "sizes")
        for version in self.versions:
            check_version(version, "versions")
        check_int("maps", self.maps, minimum=2, maximum=MAX_TEXTURE_MAPS, note="maps per generator version")


__all__ = [
    "AGENTS", "LEADERBOARD_AGENTS", "LEADERBOARD_SHARD_MAPS", "LeaderboardSettings", "DEFAULT_EVALUATE_MAPS",
    "DEFAULT_ADVERSARY_MAPS", "DEFAULT_EVAL_MAPS", "DEFAULT_ORACLE2_MAPS", "DefenceSettings", "MAX_TEXTURE_MAPS",
    "MAX_WORKERS",
    "EVALUATED_AGENTS", "QualitySettings", "RAY_ADDRESS", "REPRODUCE_SHARD_MAPS", "ROBUSTNESS_SHARD_MAPS",
    "ReproduceSettings", "RobustnessSettings", "StudySettings", "SweepSettings", "TextureSettings", "check_ray_address",
    "check_workers",
]
