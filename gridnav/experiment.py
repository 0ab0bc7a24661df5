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
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from agents.policy import VINPolicy
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import CleanRuns, choose_all, clean_runs, rollout_outcomes, summarize
from attacks.scoring import DEFAULT_OMEGA3, DEFAULT_THETA1, DEFAULT_THETA2
from attacks.statistics import paired_test
from attacks.strategies import STRATEGIES, STRATEGY_LABELS, AttackParams, strategy_stream
from gridnav_env.datasets import MapDataset
from gridnav_env.storage import (
    atomic_path,
    check_output_dir,
    check_output_file,
    output_lock,
    write_json_atomic,
    write_text_atomic,
)

from .beyond import BEYOND_SETTINGS, CURVE_TRIES, beyond_keys, format_beyond_table, run_beyond_attack
from .figures import FIGURE_FILES, draw_figures
from .protocol import MapProtocol

#: The paper's Table 1: success rate (%) per number of obstacles.
PAPER_TABLE1 = {
    "paper": {1: 34.54, 2: 37.06, 3: 66.48},
    "random-turning": {1: 4.34, 2: 8.46, 3: 11.24},
}

RESULTS_VERSION = 1

#: Every file a run writes in its ``out_dir``: a fresh run removes those of an earlier run first, so
#: the directory never holds a mixed set.
OUTPUT_FILES = ("progress.json", "outcomes.npz", "results.json", "table1.csv", *FIGURE_FILES)

_PROTOCOL = MapProtocol()


@dataclass
class ReproduceConfig:
    """Settings of ``gridnav reproduce`` (defaults: the paper's experiment)."""

    size: int = _PROTOCOL.size
    map_set_size: int = _PROTOCOL.total
    map_seed: int = _PROTOCOL.seed
    train_maps: int = _PROTOCOL.train
    test_maps: int = _PROTOCOL.test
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
    #: "table1" (the paper's rows) or "all" (also the rows of attacks.search and attacks.gradient).
    attacks: str = "table1"
    out_dir: str = "results"
    figures: bool = True
    progress: bool = True
    extra: dict = field(default_factory=dict)

    def validate(self) -> None:
        for name in ("map_set_size", "train_maps", "test_maps", "top_k"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.train_maps >= self.map_set_size:
            raise ValueError(f"train_maps ({self.train_maps}) must be below map_set_size ({self.map_set_size})")
        held_out = self.map_set_size - self.train_maps
        if self.test_maps > held_out:
            raise ValueError(f"test_maps must be at most {held_out} (the held-out maps, of which the VIN's "
                             f"solved ones are the test set), got {self.test_maps}")
        for name in ("seed", "map_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a non-negative int, got {value!r}")
        if not self.n_values or any(not isinstance(n, int) or n < 1 for n in self.n_values):
            raise ValueError(f"n_values must be positive ints, got {self.n_values!r}")
        for m in self.methods:
            if m not in STRATEGIES:
                raise ValueError(f"methods must be among {sorted(STRATEGIES)}, got {m!r}")
        AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)
        if self.attacks not in ("table1", "all"):
            raise ValueError(f"attacks must be 'table1' or 'all', got {self.attacks!r}")

    def params(self) -> AttackParams:
        return AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)

    def protocol(self) -> MapProtocol:
        """The maps of this run."""
        return MapProtocol(
            size=self.size, total=self.map_set_size, seed=self.map_seed, train=self.train_maps, test=self.test_maps
        )

    def identity(self) -> dict:
        """The settings that determine the numbers (a resumed run must match them)."""
        d = asdict(self)
        for k in ("out_dir", "figures", "progress", "extra"):
            d.pop(k)
        d["n_values"] = list(self.n_values)
        d["methods"] = list(self.methods)
        if self.attacks == "table1":
            d.pop("attacks")
            d.pop("detector")
        else:
            d["search"] = dict(BEYOND_SETTINGS)
        return d


def checkpoint_path(config: ReproduceConfig) -> Path:
    """The VIN file a run reads: ``config.checkpoint``, or the shipped one of ``config.size``."""
    if config.checkpoint:
        return Path(config.checkpoint)
    return Path(str(resources.files("agents") / "checkpoints" / f"vin_{config.size}x{config.size}.pt"))


def checkpoint_digest(config: ReproduceConfig) -> str:
    """SHA-256 of the VIN file's bytes: a resumed run must attack the same network.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: it is a directory.
    """
    path = checkpoint_path(config)
    if path.is_dir():
        raise ValueError(f"checkpoint {str(path)!r} is a directory, not a VIN checkpoint file")
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_identity(config: ReproduceConfig) -> dict:
    """What ``progress.json`` records of a run: the settings (:meth:`ReproduceConfig.identity`) and the VIN file."""
    identity = {"config": config.identity(), "checkpoint_sha256": checkpoint_digest(config)}
    if config.attacks == "all":
        identity["detector_sha256"] = detector_digest(config)
    return identity


def detector_digest(config: ReproduceConfig) -> str:
    """SHA-256 of the detector file's bytes (``config.detector`` or the shipped one)."""
    if config.detector:
        path = Path(config.detector)
        if not path.is_file():
            raise FileNotFoundError(f"detector {str(path)!r} does not exist or is not a file")
        return hashlib.sha256(path.read_bytes()).hexdigest()
    ref = resources.files("attacks").joinpath("checkpoints", f"detector_{config.size}x{config.size}.pt")
    if not ref.is_file():
        raise FileNotFoundError(f"no shipped detector for size {config.size}; pass detector=PATH (--detector)")
    return hashlib.sha256(ref.read_bytes()).hexdigest()


def identity_differences(saved: dict, current: dict) -> list[str]:
    """``name (saved X, now Y)`` for each setting (``config`` entries flattened) that differs."""
    def flat(d: dict) -> dict:
        config = d.get("config") if isinstance(d.get("config"), dict) else {}
        return {**{k: v for k, v in d.items() if k != "config"}, **config}

    a, b = flat(saved), flat(current)
    return [f"{k} (saved {a.get(k, 'missing')!r}, now {b.get(k, 'missing')!r})"
            for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def read_json_file(path: Path, what: str) -> dict:
    """A JSON object from ``path``; ``ValueError`` names the file when it is damaged."""
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{what} {str(path)!r} is damaged ({exc}); remove it or drop --resume") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{what} {str(path)!r} is damaged (not a JSON object); remove it or drop --resume")
    return obj


def load_policy(config: ReproduceConfig) -> VINPolicy:
    """The VIN of ``config.checkpoint``, or the shipped one."""
    if config.checkpoint:
        return VINPolicy.load(config.checkpoint, size=config.size)
    return VINPolicy.pretrained(config.size)


def load_detector(config: ReproduceConfig) -> VulnerabilityDetector:
    """The detector of ``config.detector``, or the shipped one for ``config.size``."""
    if config.detector:
        return VulnerabilityDetector.load(config.detector)
    return VulnerabilityDetector.pretrained(config.size)


def detector_ranking(config: ReproduceConfig, clean: CleanRuns) -> tuple[np.ndarray, np.ndarray]:
    """The detector's best :data:`gridnav.beyond.CURVE_TRIES` cells of every test map (every learned row's)."""
    return load_detector(config).rank(clean.maps, clean.paths, CURVE_TRIES)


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


def run_beyond_unit(
    policy: VINPolicy, clean: CleanRuns, key: str, config: ReproduceConfig, outcomes: dict[str, dict[str, np.ndarray]],
    ranked: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[dict, dict[str, np.ndarray]]:
    """One added row of ``--attacks all`` (``key`` from :func:`gridnav.beyond.beyond_keys`), timed.

    Its summary adds ``seconds``, and ``vs_paper``: McNemar's exact test
    against the paper's method with the same ``n`` on the same maps, per
    criterion (None when that unit was not run). ``ranked`` is the detector's ranking of ``clean``
    (:func:`detector_ranking`) for the learned rows, computed here when not given.
    """
    method, n = key.split("/n=")
    started = time.perf_counter()
    if method.startswith("learned") and ranked is None:
        ranked = detector_ranking(config, clean)
    per_map = run_beyond_attack(policy, clean, method, int(n), seed=config.seed, params=config.params(),
                                ranked=ranked)
    summary = summarize(clean, per_map, queries=float(per_map["queries"].mean()))
    summary["seconds"] = time.perf_counter() - started
    if "queries_cost" in per_map:
        summary["queries_per_map_cost"] = float(per_map["queries_cost"].mean())
    paper = outcomes.get(unit_key("paper", int(n)))
    summary["vs_paper"] = None if paper is None else {
        "unit": unit_key("paper", int(n)),
        **{c: paired_test(paper[f"success_{c}"], per_map[f"success_{c}"]) for c in ("steps", "cost")},
    }
    return summary, per_map


def _save_outcomes(path: Path, outcomes: dict[str, dict[str, np.ndarray]]) -> None:
    arrays = {f"{key}:{name}": value for key, per in outcomes.items() for name, value in per.items()}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def _load_outcomes(path: Path) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, np.ndarray]] = {}
    if not path.is_file():
        return out
    try:
        with np.load(path, allow_pickle=False) as data:
            for name in data.files:
                key, field_ = name.rsplit(":", 1)
                out.setdefault(key, {})[field_] = data[name]
    except Exception as exc:  # a truncated zip, random bytes, a name without ":"
        raise ValueError(f"--resume: {str(path)!r} is damaged ({type(exc).__name__}: {exc}); "
                         "remove it or drop --resume") from None
    return out


def check_outputs(out_dir: str | Path) -> Path:
    """Check ``out_dir`` and the files a run writes there before any work (see :mod:`gridnav_env.storage`)."""
    out = check_output_dir(out_dir, "--out")
    for name in OUTPUT_FILES:
        check_output_file(out / name, "--out")
    return Path(out_dir)


def reproduce(config: ReproduceConfig, resume: bool = False, log: Callable[[str], None] = print) -> dict:
    """Run the experiment; writes ``results.json``, ``table1.csv``, ``outcomes.npz`` and figures to ``out_dir``.

    Settings and output paths are checked first. The run holds a lock on
    ``out_dir`` (a second run into it is refused while this one runs). A fresh
    run removes an earlier run's files (:data:`OUTPUT_FILES`) and writes
    ``progress.json`` (the settings and the VIN file's digest) before any
    attack; ``resume=True`` continues only a run with the same settings and
    VIN file, and names what differs otherwise.
    """
    config.validate()
    out_dir = check_outputs(config.out_dir)
    identity = run_identity(config)
    with output_lock(out_dir, is_dir=True):
        return _reproduce(config, out_dir, identity, resume, log)


def _reproduce(
    config: ReproduceConfig, out_dir: Path, identity: dict, resume: bool, log: Callable[[str], None]
) -> dict:
    progress_path = out_dir / "progress.json"
    outcomes_path = out_dir / "outcomes.npz"
    started = time.perf_counter()

    done: dict[str, dict] = {}
    outcomes: dict[str, dict[str, np.ndarray]] = {}
    if resume and progress_path.is_file():
        saved = read_json_file(progress_path, "--resume:")
        differences = identity_differences({k: v for k, v in saved.items() if k != "units"}, identity)
        if differences:
            raise ValueError(
                f"--resume: {progress_path} was written with other settings: {'; '.join(differences)}; "
                "use the same arguments or another --out directory"
            )
        done = saved.get("units")
        if not isinstance(done, dict):
            raise ValueError(f"--resume: {str(progress_path)!r} is damaged (no units); remove it or drop --resume")
        outcomes = _load_outcomes(outcomes_path)
    else:
        # Nothing to continue: start clean, so that no file of an earlier run stays beside this run's.
        for name in OUTPUT_FILES:
            if (out_dir / name).exists():
                (out_dir / name).unlink()
        write_json_atomic(progress_path, {**identity, "units": {}})
    done = {k: v for k, v in done.items() if k in outcomes}

    policy = load_policy(config)
    clean, val_maps, counts = split_maps(policy, config)
    log(f"{counts['solved_by_vin']} of {counts['held_out_maps']} held-out maps solved by the VIN "
        f"({100 * counts['clean_success']:.2f}%); testing on {counts['test_maps']}")

    units = [(m, n) for m in config.methods for n in config.n_values]
    for method, n in tqdm(units, desc="attacks", unit="unit", disable=not config.progress):
        key = unit_key(method, n)
        if key in done:
            continue
        summary, per_map = run_unit(policy, clean, method, n, config)
        done[key] = summary
        outcomes[key] = per_map
        _save_outcomes(outcomes_path, outcomes)
        write_json_atomic(progress_path, {**identity, "units": done})
    extra_keys = beyond_keys(config.n_values) if config.attacks == "all" else []
    ranked = None
    for key in extra_keys:
        if key not in done:
            if key.startswith("learned") and ranked is None:  # one detector pass for all the learned rows
                ranked = detector_ranking(config, clean)
            done[key], outcomes[key] = run_beyond_unit(policy, clean, key, config, outcomes, ranked)
            _save_outcomes(outcomes_path, outcomes)
            write_json_atomic(progress_path, {**identity, "units": done})

    results = {
        "results_version": RESULTS_VERSION,
        "config": config.identity(),
        "checkpoint": {k: policy.metadata.get(k) for k in ("size", "k", "package_version")},
        "maps": counts,
        "clean": {
            "mean_steps": float(clean.steps.mean()),
            "mean_optimal_steps": float(clean.optimal_steps.mean()),
        },
        "units": {**{unit_key(m, n): done[unit_key(m, n)] for m, n in units}, **{k: done[k] for k in extra_keys}},
        "paper_table1": {m: {str(n): v for n, v in t.items()} for m, t in PAPER_TABLE1.items()},
    }
    write_json_atomic(out_dir / "results.json", results)
    write_text_atomic(out_dir / "table1.csv", table_csv(results))
    log(format_table(results))
    if config.figures:
        draw_figures(policy, clean, results, config.params(), out_dir, outcomes, heatmaps=config.attacks == "all")
    elapsed = time.perf_counter() - started
    log(f"wrote {out_dir / 'results.json'}, {out_dir / 'table1.csv'} and figures in {elapsed:.1f} s")
    return results


def _rows(results: dict):
    methods = results["config"]["methods"]
    for m in methods:
        for n in results["config"]["n_values"]:
            u = results["units"][unit_key(m, n)]
            paper = PAPER_TABLE1.get(m, {}).get(n)
            yield m, n, u, paper


def table_csv(results: dict) -> str:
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
    """Markdown table of the results beside the paper's Table 1."""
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
            f"{'' if paper is None else f'{paper:.2f}%'} |"
        )
    extra = format_beyond_table(results)
    return "\n".join(lines + ([""] + extra if extra else []))
