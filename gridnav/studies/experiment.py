"""The paper's experiment (Algorithm 1, Table 1), reproduced on the shipped VIN.

20,000 seeded maps; the first 10,000 trained the VIN; of the other 10,000 the
ones the VIN solves are kept and the first 5,000 of them are the test set (the
rest are validation maps for ``gridnav sweep``). For n = 1, 2, 3 obstacles the
paper's method and the random baseline attack every test map once; an attack
succeeds when the VIN's path becomes at least 3 steps longer (``steps``) or
costlier (``cost``), or the VIN no longer reaches the goal (both; reported
apart).

Each (method, n) is one unit of work; finished units are saved atomically, so
an interrupted run resumes where it stopped and ends with the same results as
an uninterrupted one.

The work runs as shard tasks (:mod:`gridnav.run.parallel`): a unit whose outcome on
a map depends on that map alone is split into shards of ``shard_maps`` test
maps; a unit whose cells come from one random stream drawn in map order (the
Table 1 rows, the query-matched baselines) is one task over all the maps, so
its draws are those of a run without shards. Tasks run in this process
(``workers=1``), in ``workers`` processes, or on a Ray cluster
(``ray_address``); the driver merges them in map order, so ``results.json``,
``table1.csv`` and ``outcomes.npz`` are the same bytes whichever way they ran
(the ``seconds`` of the added rows aside). Finished shards of an unfinished
unit are kept in ``OUT/shards/`` until the unit is saved, so ``--resume``
(with any ``workers``) skips them.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from agents import registry
from agents.models import ModelRef, load_model
from agents.policy import VINPolicy
from attacks.evaluation import CleanRuns, choose_all, clean_runs, rollout_outcomes, summarize
from attacks.statistics import paired_test
from attacks.strategies import STRATEGIES, STRATEGY_LABELS, AttackParams, strategy_stream
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset
from gridnav_env.sizes import check_version

from ..cli.settings import REPRODUCE_SHARD_MAPS, ReproduceSettings, check_ray_address, check_workers
from ..run.parallel import check_shard_maps, npz_bytes, read_npz, shard_bounds
from ..run.study import PROGRESS_FILE, ShardRunner, Stage, Study, StudyRun, check_saved, write_outputs
from .beyond import (
    ADVERSARY_METHOD,
    BEYOND_SETTINGS,
    CURVE_TRIES,
    ORACLE2_KEY,
    STREAM_UNITS,
    adversary_key,
    adversary_summary,
    beyond_keys,
    format_adversary_table,
    format_beyond_table,
    format_oracle2_table,
    oracle2_rate_line,
    pair_attack_summary,
    run_adversary,
    run_beyond_attack,
    run_oracle2,
)
from .figures import FIGURE_FILES, draw_figures
from .protocol import PAPER_TABLE1_SIZE, MapProtocol

#: The paper's Table 1: success rate (%) per number of obstacles, on 28x28 maps (:data:`PAPER_TABLE1_SIZE`).
PAPER_TABLE1 = {
    "paper": {1: 34.54, 2: 37.06, 3: 66.48},
    "random-turning": {1: 4.34, 2: 8.46, 3: 11.24},
}

def paper_table1(size: int) -> dict[str, dict[int, float]]:
    """The paper's Table 1 to set beside a run on ``size x size`` maps: :data:`PAPER_TABLE1` at 28x28, the only
    size the paper reports; empty at any other size (no paper number applies there)."""
    return PAPER_TABLE1 if size == PAPER_TABLE1_SIZE else {}


#: Every file a run writes in its ``out_dir``: a fresh run removes those of an earlier run first, so
#: the directory never holds a mixed set.
OUTPUT_FILES = (PROGRESS_FILE, "outcomes.npz", "results.json", "table1.csv", *FIGURE_FILES)

#: The study for the run skeleton (:mod:`gridnav.run.study`); its ``shard_maps``: test maps per shard of a unit that is
#: split (the grain of scheduling and of ``--resume``). Its finished shards are kept in ``OUT/shards/``.
STUDY = Study("reproduce", OUTPUT_FILES, shard_maps=REPRODUCE_SHARD_MAPS, sealed=True)

#: Test maps per shard of the two-obstacle oracle: about a minute of work each at 28x28.
ORACLE2_SHARD_MAPS = 4

#: ``--attacks``: the Table 1 rows alone, with the added rows of :mod:`gridnav.studies.beyond`, and either with the
#: two-obstacle oracle.
ATTACK_SETS = ("table1", "all", "table1,oracle2", "all,oracle2", "table1,adversary", "all,adversary",
               "table1,oracle2,adversary", "all,oracle2,adversary")

@dataclass
class ReproduceConfig(ReproduceSettings):
    """Settings of ``gridnav reproduce`` (defaults: the paper's experiment)."""

    def validate(self) -> None:
        for name in ("map_set_size", "train_maps", "test_maps", "top_k"):
            value = getattr(self, name)
            check_int(name, value, minimum=1, numpy=False)
        if self.train_maps >= self.map_set_size:
            raise ValueError(f"train_maps ({self.train_maps}) must be below map_set_size ({self.map_set_size})")
        held_out = self.map_set_size - self.train_maps
        if self.test_maps > held_out:
            raise ValueError(f"test_maps must be at most {held_out} (the held-out maps, of which the VIN's "
                             f"solved ones are the test set), got {self.test_maps}")
        for name in ("seed", "map_seed"):
            value = getattr(self, name)
            check_int(name, value, minimum=0, numpy=False)
        check_version(self.generator_version, "generator_version")
        if (not self.n_values or any(not isinstance(n, int) or n < 1 for n in self.n_values)
                or len(set(self.n_values)) != len(self.n_values)):
            raise ValueError(f"n_values must be distinct positive ints, got {self.n_values!r}")
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(f"methods must be distinct strategies, at least one (among {sorted(STRATEGIES)}), got "
                             f"{list(self.methods)!r}")
        for m in self.methods:
            if m not in STRATEGIES:
                raise ValueError(f"methods must be among {sorted(STRATEGIES)}, got {m!r}")
        AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)
        for kind, setting in RUN_MODELS.items():  # "" names no file, not the shipped one
            shown = RUN_MODEL_NAMES[kind]
            value = None if setting is None else getattr(self, setting)
            if value is not None and (not isinstance(value, (str, Path)) or not str(value)):
                raise ValueError(f"{setting} must be a non-empty file path, or None for the shipped {shown}; "
                                 f"got {value!r}")
            if value is not None:  # a file given is refused now if it cannot be one, even where no attack reads it
                model_ref(self, kind).check()
        if self.attacks not in ATTACK_SETS:
            raise ValueError(f"attacks must be one of {list(ATTACK_SETS)}, got {self.attacks!r}")
        for name in ("oracle2_maps", "adversary_maps"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be a positive int or None (every test map), got {value!r}")
        if self.adversary_rows and self.size not in registry.shipped_sizes("adversary") and self.adversary is None:
            raise ValueError(f"no adversary ships for {self.size}x{self.size} maps (sizes "
                             f"{registry.shipped_sizes('adversary')}); train one (gridnav train adversary) and "
                             "pass --adversary PATH")
        check_workers(self.workers)
        check_shard_maps(self.shard_maps)
        check_ray_address(self.ray_address)

    @property
    def added_rows(self) -> bool:
        """Whether the rows of :mod:`gridnav.studies.beyond` are run (``attacks`` "all" or "all,oracle2")."""
        return self.attacks.split(",")[0] == "all"

    @property
    def oracle2(self) -> bool:
        """Whether the two-obstacle oracle is run."""
        return "oracle2" in self.attacks.split(",")

    @property
    def adversary_rows(self) -> bool:
        """Whether the learned adversary's rows are run (``--attacks ...,adversary``)."""
        return "adversary" in self.attacks.split(",")

    def oracle2_sample(self) -> int:
        """The test maps of the two-obstacle oracle: the first this many."""
        return self.test_maps if self.oracle2_maps is None else min(self.oracle2_maps, self.test_maps)

    def adversary_sample(self) -> int:
        """The test maps of the adversary's rows: the first this many."""
        return self.test_maps if self.adversary_maps is None else min(self.adversary_maps, self.test_maps)

    def params(self) -> AttackParams:
        return AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)

    def protocol(self) -> MapProtocol:
        """The maps of this run."""
        return MapProtocol(
            size=self.size, total=self.map_set_size, seed=self.map_seed, train=self.train_maps, test=self.test_maps,
            version=self.generator_version,
        )

    def results_config(self) -> dict:
        """The settings as ``results.json`` records them: the run's identity
        (:meth:`~gridnav.cli.settings.StudySettings.identity`) without ``shard_maps`` and the settings of attacks the
        run does not make, with the search settings of the added rows."""
        d = self.identity()
        d.pop("shard_maps")
        if not self.oracle2:
            d.pop("oracle2_maps")
        if not self.adversary_rows:
            d.pop("adversary")
            d.pop("adversary_maps")
        if self.attacks == "table1":
            d.pop("attacks")
        if not self.added_rows:
            d.pop("detector")
        if self.attacks != "table1":
            d["search"] = dict(BEYOND_SETTINGS)
        return d


#: The model files of a run by kind, and the setting that names each (None: always the shipped one).
RUN_MODELS = {"vin": "checkpoint", "detector": "detector", "pair-detector": None, "adversary": "adversary"}

#: How a message names each of them.
RUN_MODEL_NAMES = {"vin": "VIN", "detector": "detector", "pair-detector": "pair detector", "adversary": "adversary"}


def model_ref(config: ReproduceConfig, kind: str) -> ModelRef:
    """The ``kind`` model file of a run (:data:`RUN_MODELS`): the file its setting names, or the shipped one."""
    setting = RUN_MODELS[kind]
    return ModelRef(kind, config.size, path=getattr(config, setting) if setting else None)


def run_models(config: ReproduceConfig) -> dict[str, ModelRef]:
    """Every model file a run reads, by the name of its fingerprint's digest (a resumed run must attack the same
    network with the same detectors): ``checkpoint``, ``detector`` (the added rows), ``pair_detector`` (the
    two-obstacle oracle, at sizes with a shipped pair detector)."""
    models = {"checkpoint": model_ref(config, "vin")}
    if config.added_rows:
        models["detector"] = model_ref(config, "detector")
    if config.oracle2 and config.size in registry.shipped_sizes("pair-detector"):
        models["pair_detector"] = model_ref(config, "pair-detector")
    if config.adversary_rows:
        models["adversary"] = model_ref(config, "adversary")
    return models


#: The code's settings in a run's fingerprint beside its own: the added rows' search settings, and the maps per
#: shard of the two-obstacle oracle (which decide the shard files a resumed run can use).
RUN_CONSTANTS = {"search": dict(BEYOND_SETTINGS), "oracle2_shard_maps": ORACLE2_SHARD_MAPS}


def run_identity(config: ReproduceConfig) -> dict:
    """The fingerprint ``progress.json`` records of a run (:meth:`gridnav.run.study.Study.fingerprint`): the settings'
    identity, the digest of every model file it reads (:func:`run_models`) and :data:`RUN_CONSTANTS`."""
    return STUDY.fingerprint(config, run_models(config), RUN_CONSTANTS)


def split_maps(policy: VINPolicy, config: ReproduceConfig) -> tuple[CleanRuns, MapDataset, dict]:
    """The test set's clean runs, the validation maps, and counts of the filtering."""
    held_out = config.protocol().held_out_maps(progress=config.progress)
    clean = clean_runs(policy, held_out)
    solved = np.flatnonzero(clean.reached)
    if len(solved) < config.test_maps:
        raise ValueError(
            f"test_maps={config.test_maps} but the VIN solves only {len(solved)} of {len(held_out)} held-out maps"
        )
    test_idx, val_idx = solved[: config.test_maps], solved[config.test_maps :]
    test = clean.subset(test_idx)
    counts = {
        "held_out_maps": int(len(held_out)),
        "solved_by_vin": int(len(solved)),
        "clean_success": float(clean.reached.mean()),
        "test_maps": int(len(test_idx)),
        "validation_maps": int(len(val_idx)),
    }
    return test, held_out[val_idx], counts


def unit_key(method: str, n: int) -> str:
    return f"{method}/n={n}"


def run_unit(
    policy: VINPolicy, clean: CleanRuns, method: str, n: int, config: ReproduceConfig
) -> tuple[dict, dict[str, np.ndarray]]:
    """Attack every test map once with ``method`` and ``n`` obstacles."""
    method_id = strategy_stream(method)
    rng = np.random.default_rng([config.seed, method_id, n])
    cells = choose_all(clean, method, n, rng, config.params())
    outcomes = rollout_outcomes(policy, clean, cells)
    outcomes["cells"] = cells
    return summarize(clean, outcomes, queries=1.0), outcomes


def _save_outcomes(run: StudyRun, path: Path, outcomes: dict[str, dict[str, np.ndarray]]) -> None:
    """``outcomes.npz``: every array as ``"<unit>:<field>"``, in the order given, the same bytes every time (its
    digest recorded in ``progress.json``: :meth:`gridnav.run.study.StudyRun.write_file`)."""
    run.write_file(path, npz_bytes({f"{key}:{name}": value for key, per in outcomes.items()
                                    for name, value in per.items()}))


def _load_outcomes(run: StudyRun, path: Path) -> dict[str, dict[str, np.ndarray]]:
    """The per-map arrays of ``outcomes.npz`` by unit, checked against the digest ``progress.json`` recorded."""
    out: dict[str, dict[str, np.ndarray]] = {}
    data = run.read_file(path)
    if data is None:
        return out
    for name, value in read_npz(path, "--resume:", data).items():
        if ":" not in name:
            raise ValueError(f"--resume: {str(path)!r} is damaged (array {name!r} names no unit); "
                             "remove it or drop --resume")
        key, field_ = name.rsplit(":", 1)
        out.setdefault(key, {})[field_] = value
    return out


# -- shard tasks ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Plan:
    """A piece of the run's work: units computed together on the first ``maps`` test maps, ``shard_maps`` a task.

    ``name`` names its shard directory; ``shard_maps == maps`` for the units drawn from one random stream in map
    order (one task). The learned rows form one plan: one detector pass serves them all.
    """

    name: str
    keys: tuple[str, ...]
    maps: int
    shard_maps: int

    def shards(self) -> list[tuple[int, int]]:
        return shard_bounds(self.maps, self.shard_maps)


def _stage_name(key: str) -> str:
    return key.replace("/", "_")


def unit_keys(config: ReproduceConfig) -> list[str]:
    """Every unit of a run, in the order of ``results.json``."""
    keys = [unit_key(m, n) for m in config.methods for n in config.n_values]
    if config.added_rows:
        keys += beyond_keys(config.n_values)
    if config.oracle2:
        keys.append(ORACLE2_KEY)
    if config.adversary_rows:
        keys += [adversary_key(n) for n in config.n_values]
    return keys


def unit_plans(config: ReproduceConfig) -> list[Plan]:
    """The run's work as :class:`Plan` objects, in the order of :func:`unit_keys`."""
    test = config.test_maps
    plans = [Plan(_stage_name(unit_key(m, n)), (unit_key(m, n),), test, test)
             for m in config.methods for n in config.n_values]
    if config.added_rows:
        keys = beyond_keys(config.n_values)
        learned = tuple(k for k in keys if k.startswith("learned"))
        for key in keys:
            method = key.split("/n=")[0]
            if key in learned:
                if key == learned[0]:
                    plans.append(Plan("learned", learned, test, config.shard_maps))
                continue
            plans.append(Plan(_stage_name(key), (key,), test, test if method in STREAM_UNITS else config.shard_maps))
    if config.oracle2:
        plans.append(Plan(_stage_name(ORACLE2_KEY), (ORACLE2_KEY,), config.oracle2_sample(), ORACLE2_SHARD_MAPS))
    if config.adversary_rows:  # its sampled placements are one random stream in map order: one task a unit
        sample = config.adversary_sample()
        plans += [Plan(_stage_name(adversary_key(n)), (adversary_key(n),), sample, sample) for n in config.n_values]
    return plans


def _loaded(kind: str, config: ReproduceConfig, digest: str) -> object:
    """The run's VIN (``kind`` "vin"), detector or pair detector through the door (:func:`agents.models.load_model`:
    once per process), checked against ``digest``.

    Raises:
        ValueError: the file here is not the one the run started with (a node of a cluster with another copy).
    """
    return load_model(model_ref(config, kind), digest)


def run_shard(config: ReproduceConfig, identity: dict, plan: Plan, clean: CleanRuns) -> dict[str, np.ndarray]:
    """One shard task (run by any executor): the per-map arrays of ``plan``'s units on the test maps of ``clean``.

    Returns ``"<unit>:<field>"`` arrays, and ``"<unit>:__seconds__"``, the unit's seconds on this shard (the
    detector pass of the learned rows counted in the first of them).
    """
    policy = _loaded("vin", config, identity["checkpoint_sha256"])
    out: dict[str, np.ndarray] = {}
    ranked = None
    for key in plan.keys:
        started = time.perf_counter()
        method, n = key.split("/n=")
        if key == ORACLE2_KEY:
            digest = identity.get("pair_detector_sha256")
            pair_detector = None if digest is None else _loaded("pair-detector", config, digest)
            per_map = run_oracle2(policy, clean, config.params(), pair_detector)
        elif method == ADVERSARY_METHOD:
            adversary = _loaded("adversary", config, identity["adversary_sha256"])
            per_map = run_adversary(policy, clean, adversary, int(n), seed=config.seed, params=config.params())
        elif method in config.methods and key in {unit_key(method, m) for m in config.n_values}:
            _, per_map = run_unit(policy, clean, method, int(n), config)
        else:
            if method.startswith("learned") and ranked is None:
                detector = _loaded("detector", config, identity["detector_sha256"])
                ranked = detector.rank(clean.maps, clean.paths, CURVE_TRIES)
            per_map = run_beyond_attack(policy, clean, method, int(n), seed=config.seed, params=config.params(),
                                        ranked=ranked)
        out.update({f"{key}:{name}": value for name, value in per_map.items()})
        out[f"{key}:__seconds__"] = np.float64(time.perf_counter() - started)
    return out


def _merge(plan: Plan, shards: list[dict[str, np.ndarray]], where: str) -> tuple[dict, dict]:
    """The per-map arrays of ``plan``'s units over its shards (in map order), and each unit's seconds."""
    outcomes, seconds = {}, {}
    for key in plan.keys:
        fields = [name.rsplit(":", 1)[1] for name in shards[0] if name.rsplit(":", 1)[0] == key]
        if "__seconds__" not in fields or len(fields) < 2:
            raise ValueError(f"--resume: a shard of {where} is damaged (no arrays of {key}); remove it or drop "
                             "--resume")
        fields.remove("__seconds__")
        try:
            outcomes[key] = {f: np.concatenate([s[f"{key}:{f}"] for s in shards]) for f in fields}
        except (KeyError, ValueError) as exc:
            raise ValueError(f"--resume: the shards of {where} do not fit together ({exc}); remove them or drop "
                             "--resume") from None
        seconds[key] = float(sum(float(s[f"{key}:__seconds__"]) for s in shards))
    return outcomes, seconds


def _check_shard(arrays: dict[str, np.ndarray], plan: Plan, lo: int, hi: int, where: str) -> dict[str, np.ndarray]:
    """``arrays`` if every unit of ``plan`` has per-map arrays of the shard's length; else ``ValueError``."""
    for name, value in arrays.items():
        if not name.endswith(":__seconds__") and (value.ndim == 0 or len(value) != hi - lo):
            raise ValueError(f"--resume: {where} is damaged ({name} has {value.shape} for maps {lo}..{hi}); "
                             "remove it or drop --resume")
    return arrays


def _check_resumed_unit(config: ReproduceConfig, clean: CleanRuns, key: str, done: dict, outcomes: dict) -> None:
    """A resumed unit's saved summary holds every entry a fresh one has, and its outcomes make one (``KeyError``,
    ``TypeError``, ``ValueError`` otherwise: :func:`gridnav.run.study.check_saved` names the file)."""
    per_map = outcomes[key]
    sampled = key == ORACLE2_KEY or key.startswith(ADVERSARY_METHOD + "/")
    if not sampled and any(v.ndim == 0 or len(v) != len(clean.steps) for v in per_map.values()):
        raise ValueError(f"unit {key}'s arrays do not have {len(clean.steps)} maps")
    fresh = unit_summary(config, clean, key, per_map, 0.0)
    if not isinstance(done[key], dict):
        raise TypeError(f"unit {key} in progress.json is not a JSON object")
    missing = sorted(set(fresh) - set(done[key]))
    if missing:
        raise KeyError(f"{key}: {', '.join(missing)} (progress.json)")


def unit_summary(
    config: ReproduceConfig, clean: CleanRuns, key: str, per_map: dict[str, np.ndarray], seconds: float
) -> dict:
    """The summary of one unit (saved in progress.json) from its per-map arrays over the test maps.

    The added rows' ``vs_paper`` is not part of it: :func:`assemble_units` adds it once every unit is done.
    """
    method, _ = key.split("/n=")
    if method == ADVERSARY_METHOD:
        return {**adversary_summary(per_map, clean), "seconds": seconds}
    if key == ORACLE2_KEY:
        sample = clean.subset(np.arange(len(per_map["queries"])))
        summary = summarize(sample, per_map, queries=float(per_map["queries"].mean()))
        summary["seconds"] = seconds
        beam = {k[len("beam_"):]: v for k, v in per_map.items() if k.startswith("beam_")}
        summary["beam"] = summarize(sample, beam, queries=float(beam["queries"].mean()))
        summary["vs_beam"] = {c: paired_test(beam[f"success_{c}"], per_map[f"success_{c}"]) for c in ("steps", "cost")}
        learned = {k[len("learned2_"):]: v for k, v in per_map.items() if k.startswith("learned2_")}
        if learned:
            summary["learned2"] = pair_attack_summary(per_map, learned, beam)
        return summary
    if key in {unit_key(m, n) for m in config.methods for n in config.n_values}:
        return summarize(clean, per_map, queries=1.0)
    summary = summarize(clean, per_map, queries=float(per_map["queries"].mean()))
    summary["seconds"] = seconds
    if "queries_cost" in per_map:
        summary["queries_per_map_cost"] = float(per_map["queries_cost"].mean())
    return summary


def assemble_units(config: ReproduceConfig, done: dict[str, dict], outcomes: dict[str, dict[str, np.ndarray]]) -> dict:
    """``results.json``'s units, in :func:`unit_keys` order; each added row with McNemar's test against the paper's
    method with the same ``n`` on the same maps, per criterion (None when that unit was not run)."""
    units = {}
    table1 = {unit_key(m, n) for m in config.methods for n in config.n_values}
    for key in unit_keys(config):
        summary = done[key]
        if key.startswith(ADVERSARY_METHOD + "/"):
            n = int(key.split("/n=")[1])
            paper = outcomes.get(unit_key("paper", n))
            if paper is not None:  # the greedy adversary against the paper's method, one query each, same maps
                m = summary["maps"]
                summary = {**summary, "greedy": {**summary["greedy"], "vs_paper": {
                    "unit": unit_key("paper", n),
                    **{c: paired_test(paper[f"success_{c}"][:m], outcomes[key][f"greedy_success_{c}"])
                       for c in ("steps", "cost")}}}}
        elif key not in table1 and key != ORACLE2_KEY:
            n = int(key.split("/n=")[1])
            paper = outcomes.get(unit_key("paper", n))
            summary = {**summary, "vs_paper": None if paper is None else {
                "unit": unit_key("paper", n),
                **{c: paired_test(paper[f"success_{c}"], outcomes[key][f"success_{c}"]) for c in ("steps", "cost")},
            }}
        units[key] = summary
    return units


def reproduce(config: ReproduceConfig, resume: bool = False, log: Callable[[str], None] = print) -> dict:
    """Run the experiment; writes ``results.json``, ``table1.csv``, ``outcomes.npz`` and figures to ``out_dir``.

    Settings and output paths are checked first. The run holds a lock on
    ``out_dir`` (a second run into it is refused while this one runs). A fresh
    run removes an earlier run's files (:data:`OUTPUT_FILES` and its shards) and writes
    ``progress.json`` (the settings, the VIN file's digest and the sharding) before any
    attack; ``resume=True`` continues only a run with the same settings and
    VIN file, and names what differs otherwise; ``workers`` and ``ray_address`` may differ.
    The skeleton of the run (lock, fingerprint, resume, shards) is :mod:`gridnav.run.study`'s.
    """
    with STUDY.start(config, models=lambda: run_models(config), extra=RUN_CONSTANTS, resume=resume,
                     fresh={"units": {}}) as run:
        return _reproduce(config, run, log)


def _reproduce(config: ReproduceConfig, run: StudyRun, log: Callable[[str], None]) -> dict:
    out_dir, progress_path, identity = run.out, run.record, run.identity
    outcomes_path = out_dir / "outcomes.npz"
    started = time.perf_counter()

    done: dict[str, dict] = {}
    outcomes: dict[str, dict[str, np.ndarray]] = {}
    if run.resume:
        done = run.saved.get("units")
        if not isinstance(done, dict):
            raise ValueError(f"--resume: {str(progress_path)!r} is damaged (no units); remove it or drop --resume")
        outcomes = _load_outcomes(run, outcomes_path)
    done = {k: v for k, v in done.items() if k in outcomes}

    policy = _loaded("vin", config, identity["checkpoint_sha256"])
    clean, val_maps, counts = split_maps(policy, config)
    log(f"{counts['solved_by_vin']} of {counts['held_out_maps']} held-out maps solved by the VIN "
        f"({100 * counts['clean_success']:.2f}%); testing on {counts['test_maps']}")

    for key in list(done):
        check_saved(outcomes_path, lambda key=key: _check_resumed_unit(config, clean, key, done, outcomes))
    order = unit_keys(config)
    todo = {plan.name: plan for plan in unit_plans(config) if not all(k in done for k in plan.keys)}

    def task_args(plan: Plan, lo: int, hi: int) -> tuple:
        part = clean if (lo, hi) == (0, len(clean.steps)) else clean.subset(np.arange(lo, hi))
        return config, identity, plan, part

    def check(plan: Plan, arrays: dict, lo: int, hi: int, where: str) -> dict:
        return _check_shard(arrays, plan, lo, hi, where)

    def finish(stage: Stage, shards: list[dict[str, np.ndarray]]) -> None:
        plan = todo[stage.name]
        merged, seconds = _merge(plan, shards, f"{plan.name} in {run.store.root}")
        for key in plan.keys:
            outcomes[key] = merged[key]
            done[key] = unit_summary(config, clean, key, merged[key], seconds[key])
            if key == ORACLE2_KEY:
                log(oracle2_rate_line(done[key]))
        _save_outcomes(run, outcomes_path, {k: outcomes[k] for k in order if k in outcomes})
        for lo, hi in stage.bounds:
            run.forget(run.store.path(stage.name, lo, hi))
        run.write_record({"units": {k: done[k] for k in order if k in done}})
        run.store.remove_stage(plan.name)

    # A unit drawn from one random stream is one task, not kept apart: its shard is the unit itself.
    stages = [Stage(plan.name, plan.shards(), args=lambda lo, hi, plan=plan: task_args(plan, lo, hi),
                    keep=len(plan.shards()) > 1, check=lambda *a, plan=plan: check(plan, *a))
              for plan in todo.values()]
    with ShardRunner(run, config.workers, config.ray_address, resume=run.resume, log=log,
                     progress=config.progress, desc="attacks") as runner:
        runner.run(run_shard, stages, done=finish)

    results = {
        "results_version": STUDY.results_version,
        "config": config.results_config(),
        "checkpoint": {k: policy.metadata.get(k) for k in ("size", "k", "package_version")},
        "maps": counts,
        "clean": {
            "mean_steps": float(clean.steps.mean()),
            "mean_optimal_steps": float(clean.optimal_steps.mean()),
        },
        "units": assemble_units(config, done, outcomes),
        "paper_table1": {m: {str(n): v for n, v in t.items()} for m, t in paper_table1(config.size).items()},
    }
    write_outputs(out_dir, {"results.json": results, "table1.csv": table_csv(results)})
    log(format_table(results))
    if config.figures:
        draw_figures(policy, clean, results, config.params(), out_dir, outcomes, heatmaps=config.added_rows)
    elapsed = time.perf_counter() - started
    log(f"wrote {out_dir / 'results.json'}, {out_dir / 'table1.csv'} and figures in {elapsed:.1f} s")
    return results


def _rows(results: dict):
    """``(method, n, unit, the paper's success in % or None)`` per Table 1 row; the paper's from
    ``results["paper_table1"]``, empty at sizes the paper does not report."""
    methods = results["config"]["methods"]
    for m in methods:
        for n in results["config"]["n_values"]:
            u = results["units"][unit_key(m, n)]
            paper = results["paper_table1"].get(m, {}).get(str(n))
            yield m, n, u, paper


def table_csv(results: dict) -> str:
    """``table1.csv``: one row per method and n; ``paper_success`` is empty where the paper gives no number (a
    method it does not report, or a map size other than 28x28)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([
        "method", "n", "maps", "success_steps", "ci95_low", "ci95_high", "not_reached", "longer_path",
        "success_cost", "optimal_plus3", "queries_per_map", "paper_success",
    ])
    for m, n, u, paper in _rows(results):
        w.writerow([
            m, n, u["maps"], f"{u['steps']['success']:.4f}", f"{u['steps']['ci95'][0]:.4f}",
            f"{u['steps']['ci95'][1]:.4f}", f"{u['not_reached']:.4f}", f"{u['longer_path']:.4f}",
            f"{u['cost']['success']:.4f}", f"{u['optimal_plus3']:.4f}", u.get("queries_per_map", ""),
            "" if paper is None else f"{paper / 100:.4f}",
        ])
    return buf.getvalue()


def format_table(results: dict) -> str:
    """Markdown table of the results beside the paper's Table 1 (its column "n/a" at sizes the paper does not
    report, with a line saying so)."""
    size = results["config"]["size"]
    reported = size == PAPER_TABLE1_SIZE
    lines = [
        "| method | n | success (steps) | 95% CI | not reached | longer path | success (cost) | optimal path +3 "
        "| paper |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, n, u, paper in _rows(results):
        lo, hi = u["steps"]["ci95"]
        lines.append(
            f"| {STRATEGY_LABELS.get(m, m)} | {n} | {100 * u['steps']['success']:.2f}% | "
            f"{100 * lo:.2f}-{100 * hi:.2f}% | {100 * u['not_reached']:.2f}% | {100 * u['longer_path']:.2f}% | "
            f"{100 * u['cost']['success']:.2f}% | {100 * u['optimal_plus3']:.2f}% | "
            f"{'n/a' if not reported else '' if paper is None else f'{paper:.2f}%'} |"
        )
    if not reported:
        lines += ["", f"paper: n/a, the paper reports Table 1 for {PAPER_TABLE1_SIZE}x{PAPER_TABLE1_SIZE} maps only "
                  f"and this run is {size}x{size}."]
    extra = format_beyond_table(results)
    pairs = format_oracle2_table(results)
    adversary = format_adversary_table(results)
    return "\n".join(lines + ([""] + extra if extra else []) + ([""] + pairs if pairs else [])
                     + ([""] + adversary if adversary else []))
