"""``gridnav leaderboard``: every learned planner and RL baseline under the same attacks, on the same maps.

Is the vulnerability the VIN's, or every learned planner's? Each victim (by default the shipped VIN, the robust
VIN, the GPPN, the reactive FCN, PPO and DQN; any other as ``NAME=KIND:PATH``) is measured the same way:

* clean success on the VIN authors' test set and on the first ``maps`` held-out maps of the Table 1 protocol
  (:class:`gridnav.studies.protocol.MapProtocol`), greedy rollouts with the environment's step budgets;
* on the first ``test_maps`` held-out maps that *every* victim solves clean (the same maps for all, so a weak
  navigator's failures neither dilute nor inflate its rate), four attacks (:data:`UNITS`): the exhaustive
  one-obstacle oracle, the paper's top 5 cells tried one at a time, the learned detector's top 5 tried one at a
  time, and greedy search for a pair of cells over the paper's top 20; each under both criteria, ``steps`` (at
  least 3 more moves, or the goal no longer reached) and ``cost`` (any costlier path);
* Wilson 95% intervals, and McNemar's exact test of every victim against the reference (the VIN) on those maps.

Every attack is computed on the victim's own clean path: the paper's scorer reads nothing but that path, the
map and the goal (no reward map), so it applies to any planner as it is. The learned detector reads the maps of
its reference VIN; by default it is the shipped one, trained on the oracle's answers against the shipped VIN,
which makes it a transfer attack against the others (``--detectors NAME=PATH`` gives a victim its own).

The work runs as shard tasks (:mod:`gridnav.run.parallel`, ``--workers`` or Ray) of ``shard_maps`` maps: each
victim's clean runs, then each victim's attacks on the common maps. Finished shards are kept in
``OUT/shards/`` with ``progress.json`` (the settings and the digests of every model file), so an interrupted run
continues with ``--resume``. Outputs in ``out_dir``, written atomically: ``leaderboard.md`` (the table and the
paired tests), ``leaderboard.csv``, ``leaderboard.json`` (settings, every number and every map's outcome) and
``leaderboard.png`` (the oracle's fooling cells on one map, for every victim).
"""

from __future__ import annotations

import csv
import io
import re
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from agents import registry
from agents.models import ModelRef, load_model
from agents.threads import torch_threads
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import CleanRuns, clean_runs
from attacks.search import first_success, greedy_search, oracle, oracle_labels, score_pool
from attacks.statistics import paired_test, wilson_interval
from attacks.strategies import AttackParams
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset, vin_author_test_set
from gridnav_env.generation import check_size
from gridnav_env.planners import Planner
from gridnav_env.rendering import colour
from gridnav_env.storage import atomic_path

from ..cli.settings import (
    LEADERBOARD_AGENTS,
    LEADERBOARD_SHARD_MAPS,
    LeaderboardSettings,
    check_ray_address,
    check_workers,
)
from ..run.parallel import check_shard_maps, shard_bounds
from ..run.study import PROGRESS_FILE, ShardRunner, Stage, Study, write_outputs
from .protocol import MapProtocol

#: The maps the attacked common maps come from: ``attack_maps`` -> how the log names them.
ATTACK_MAPS = {"held_out": "held-out maps", "authors": "maps of the authors' test set"}

#: The attacks of the table, in column order: key -> label.
UNITS = {
    "oracle": "exhaustive oracle, n = 1",
    "paper-top5": "paper's top 5, one at a time",
    "learned-top5": "learned detector's top 5, one at a time",
    "greedy-2": "greedy pair over the paper's top 20, n = 2",
}

CRITERIA = ("steps", "cost")

#: The files a run writes in ``out_dir``.
LEADERBOARD_FILES = (PROGRESS_FILE, "leaderboard.json", "leaderboard.csv", "leaderboard.md", "leaderboard.png")

#: The study for the run skeleton (:mod:`gridnav.run.study`).
STUDY = Study("leaderboard", LEADERBOARD_FILES, shard_maps=LEADERBOARD_SHARD_MAPS, sealed=True)

#: Maps per shard of the clean runs on the authors' test set (at least; ``shard_maps`` if larger): clean runs are
#: cheap, and a shard costs a write of the run's record.
AUTHORS_SHARD_MAPS = 250

#: The shipped victims by name: ``(kind, variant)`` of the registry.
BUILT_IN = {"vin": ("vin", registry.STANDARD), "robust": ("vin", "robust"), "gppn": ("gppn", registry.STANDARD),
            "fcn": ("fcn", registry.STANDARD), "ppo": ("ppo", registry.STANDARD), "dqn": ("dqn", registry.STANDARD)}

#: What a victim's name may hold (it names its shard directories).
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,40}")


@dataclass(frozen=True)
class Entry:
    """One victim of the leaderboard: its name, its kind (``vin``, ``gppn``, ``fcn``, ``ppo``, ``a2c``, ``dqn``)
    and the model file it reads."""

    name: str
    kind: str
    path: str

    def spec(self) -> str:
        """The victim name :func:`agents.victims.load_victim` reads: ``KIND:PATH``."""
        return f"{self.kind}:{self.path}"

    def ref(self, size: int) -> ModelRef:
        """The model file, for :func:`agents.models.load_model`."""
        return ModelRef(self.kind, size, path=self.path)


def parse_entry(text: str, size: int) -> Entry:
    """A victim of ``--agents``: a shipped name (:data:`BUILT_IN`) or ``NAME=KIND:PATH``.

    Raises:
        ValueError: an unknown name, a bad ``NAME``, an unknown kind, or a shipped model that is not shipped for
            ``size``; the message says what is allowed.
    """
    if not isinstance(text, str):
        raise ValueError(f"agents must be names or NAME=KIND:PATH strings, got {text!r}")
    name, sep, spec = text.partition("=")
    if not _NAME.fullmatch(name):
        raise ValueError(f"agent name {name!r} must be 1-40 letters, digits, '_', '.' or '-'")
    if not sep:
        if name not in BUILT_IN:
            raise ValueError(f"agent {text!r} is not shipped: expected one of {list(BUILT_IN)}, or NAME=KIND:PATH")
        kind, variant = BUILT_IN[name]
        return Entry(name, kind, str(registry.shipped_model(kind, size, variant).path))
    kind, colon, path = spec.partition(":")
    if not colon or kind not in registry.VICTIM_KINDS or not path:
        raise ValueError(f"agent {text!r} must be NAME=KIND:PATH with KIND one of {list(registry.VICTIM_KINDS)}")
    if not Path(path).exists():
        raise FileNotFoundError(f"agent {name!r}: the model file {path!r} does not exist")
    ModelRef(kind, size, path=path).check()  # a directory, a FIFO, a device, not an SB3 zip: said so
    return Entry(name, kind, path)


@dataclass
class LeaderboardConfig(LeaderboardSettings):
    """Settings of ``gridnav leaderboard``.

    Attributes:
        agents: the victims, shipped names (:data:`BUILT_IN`) or ``NAME=KIND:PATH``; the first VIN among them
            (``vin`` by default) is the reference of the paired tests, else the first.
        size: map side.
        maps: held-out maps whose clean success is measured (the common maps are drawn from them).
        test_maps: common maps attacked (the first that every victim solves clean).
        attack_maps: the maps the common ones are drawn from: ``"held_out"`` (the first ``maps`` held-out maps)
            or ``"authors"`` (the authors' test set).
        seed: kept in the results for the record (every attack here is deterministic).
        detectors: ``NAME=PATH``: the learned detector of that victim (default: the shipped one for ``size``).
        out_dir: output directory.
        figure: draw ``leaderboard.png``.
        threads: torch threads during the study (``None``: unchanged).
        progress: progress bars.
        workers, ray_address, shard_maps: where the shard tasks run, and their size (:mod:`gridnav.run.parallel`).
    """

    def validate(self) -> None:
        check_size(self.size)
        if isinstance(self.agents, str) or not self.agents:
            raise ValueError(f"agents must be a non-empty tuple of names, got {self.agents!r}")
        names = [e.name for e in self.entries()]
        if len(set(names)) != len(names):
            raise ValueError(f"agents must have distinct names, got {names}")
        held_out = MapProtocol(size=self.size).held_out_count
        check_int("maps", self.maps, minimum=1, maximum=held_out, numpy=False, note="the held-out half")
        if self.attack_maps not in ATTACK_MAPS:
            raise ValueError(f"attack_maps must be one of {list(ATTACK_MAPS)}, got {self.attack_maps!r}")
        limit = self.maps if self.attack_maps == "held_out" else len(vin_author_test_set(self.size))
        check_int("test_maps", self.test_maps, minimum=1, maximum=limit, numpy=False,
                  note="at most maps" if self.attack_maps == "held_out" else "the authors' test set")
        check_int("seed", self.seed, minimum=0, numpy=False)
        check_workers(self.workers)
        check_shard_maps(self.shard_maps)
        check_ray_address(self.ray_address)
        self.detector_files()

    def entries(self) -> list[Entry]:
        """The victims, parsed (:func:`parse_entry`)."""
        return [parse_entry(a, self.size) for a in self.agents]

    def reference(self) -> str:
        """The victim every other is tested against: the first VIN, else the first victim."""
        entries = self.entries()
        return next((e.name for e in entries if e.kind == "vin"), entries[0].name)

    def detector_files(self) -> dict[str, str]:
        """The detector file of every victim (``detectors`` where given, else the shipped one)."""
        if isinstance(self.detectors, str) or not isinstance(self.detectors, (tuple, list)):
            raise ValueError(f"detectors must be a tuple of NAME=PATH, got {self.detectors!r}")
        shipped = str(registry.shipped_model("detector", self.size).path)
        out = {e.name: shipped for e in self.entries()}
        for item in self.detectors:
            name, sep, path = str(item).partition("=")
            if not sep or name not in out or not path:
                raise ValueError(f"detectors must be NAME=PATH with NAME one of the agents {list(out)}, got {item!r}")
            if not Path(path).exists():
                raise FileNotFoundError(f"detectors: {path!r} does not exist")
            ModelRef("detector", self.size, path=path).check()
            out[name] = path
        return out

    def models(self) -> dict[str, ModelRef]:
        """Every model file the run reads: each victim's (by its name) and its detector (``detector_NAME``)."""
        detectors = self.detector_files()
        return {**{e.name: e.ref(self.size) for e in self.entries()},
                **{f"detector_{name}": ModelRef("detector", self.size, path=path) for name, path in detectors.items()}}

    def results_identity(self) -> dict:
        """``leaderboard.json``'s ``identity``: the settings (:meth:`~gridnav.cli.settings.StudySettings.identity`),
        each victim with the sha256 of its file, and each victim's detector's sha256."""
        settings = self.identity()
        settings["agents"] = [asdict(e) | {"sha256": registry.file_digest(e.path)} for e in self.entries()]
        settings["detectors"] = {name: registry.file_digest(path) for name, path in self.detector_files().items()}
        return settings


# -- shard tasks ---------------------------------------------------------------------------------------------
def _victim(kind: str, path: str, size: int) -> Planner:
    return load_model(ModelRef(kind, size, path=path))  # through the door: loaded once per process


def _detector(path: str, size: int) -> VulnerabilityDetector:
    return load_model(ModelRef("detector", size, path=path))


def _maps(size: int, which: str, count: int, index: slice | np.ndarray) -> MapDataset:
    """Maps ``index`` of the authors' test set (``which="authors"``) or of the first ``count`` held-out maps (one
    cached draw per process for every shard: :meth:`gridnav.studies.protocol.MapProtocol.held_out_maps`)."""
    if which == "authors":
        return vin_author_test_set(size)[index]
    return MapProtocol(size=size).held_out_maps(count)[index]


def clean_task(kind: str, path: str, size: int, which: str, count: int, lo: int, hi: int) -> dict[str, np.ndarray]:
    """One shard of a victim's clean runs on the authors' maps or the held-out maps: ``reached``, ``steps``."""
    clean = clean_runs(_victim(kind, path, size), _maps(size, which, count, slice(lo, hi)))
    return {"reached": clean.reached, "steps": clean.steps}


def attack_arrays(policy: Planner, clean: CleanRuns, detector: VulnerabilityDetector) -> dict[str, np.ndarray]:
    """Every unit of :data:`UNITS` against ``policy`` on the maps of ``clean``: per map, ``UNIT__steps`` and
    ``UNIT__cost`` (bool) and ``UNIT__queries`` (int)."""
    params = AttackParams()
    results = {
        "oracle": oracle(policy, clean),
        "paper-top5": first_success(policy, clean, *score_pool(clean, params, params.top_k)),
        "learned-top5": first_success(policy, clean, *detector.rank(clean.maps, clean.paths, params.top_k)),
        "greedy-2": greedy_search(policy, clean, 2, params),
    }
    out = {}
    for unit, res in results.items():
        for criterion in CRITERIA:
            out[f"{unit}__{criterion}"] = np.asarray(res[f"success_{criterion}"], dtype=bool)
        out[f"{unit}__queries"] = np.asarray(res["queries"], dtype=np.int64)
    return out


def attack_task(kind: str, path: str, detector: str, size: int, count: int,
                indices: np.ndarray, which: str = "held_out") -> dict[str, np.ndarray]:
    """One shard of a victim's attacks on the maps ``indices`` of ``which`` (each solved clean by every victim)."""
    policy = _victim(kind, path, size)
    clean = clean_runs(policy, _maps(size, which, count, indices))
    if not clean.reached.all():  # the clean stage said otherwise: the model is not the one it measured
        raise ValueError(f"{kind}:{path} no longer solves every common map; its file changed during the run")
    return attack_arrays(policy, clean, _detector(detector, size))


def _task(name: str, *args: Any) -> dict[str, np.ndarray]:
    return (clean_task if name == "clean" else attack_task)(*args)


# -- the study -----------------------------------------------------------------------------------------------
def run_leaderboard(config: LeaderboardConfig, log: Callable[[str], None] | None = print,
                    resume: bool = False) -> dict:
    """Run the leaderboard; writes ``leaderboard.{md,csv,json,png}`` to ``config.out_dir`` and returns the results.

    ``resume=True`` keeps the finished shards of an interrupted run with the same settings and model files.
    """
    with torch_threads(config.threads):
        return _run(config, log or (lambda _: None), resume)


def no_common_map_message(label: str, solved: dict[str, np.ndarray]) -> str:
    """Why no map is common to the victims: the one whose clean successes (``solved``, in the victims' order),
    intersected in turn, first empty the set, and how many of the ``label`` maps each victim solves."""
    common, culprit = None, None
    for name, reached in solved.items():
        common = np.asarray(reached, dtype=bool) if common is None else common & reached
        if not common.any():
            culprit = name
            break
    total = len(next(iter(solved.values()), []))
    counts = ", ".join(f"{name} {int(np.sum(reached))}" for name, reached in solved.items())
    first = next(iter(solved), None)
    why = (f"{culprit} solves none of them" if culprit == first else
           f"{culprit} solves none of the maps the victims before it all solve")
    return f"no map of the {label} is solved by every victim: {why} (maps solved of {total}: {counts})"


def _run(config: LeaderboardConfig, log: Callable[[str], None], resume: bool) -> dict:
    started = time.perf_counter()
    with STUDY.start(config, models=config.models, resume=resume, fresh={}) as run, \
            ShardRunner(run, config.workers, config.ray_address, resume, log, config.progress, "leaderboard",
                        timed=True) as runner:
        entries, detectors, identity = config.entries(), config.detector_files(), config.results_identity()
        authors_count = len(vin_author_test_set(config.size))
        stages = []
        for e in entries:
            for which, count, grain in (("authors", authors_count, max(config.shard_maps, AUTHORS_SHARD_MAPS)),
                                        ("held_out", config.maps, config.shard_maps)):
                stages.append(Stage(f"clean-{which}-{e.name}", shard_bounds(count, grain),
                                    lambda lo, hi, e=e, which=which: ("clean", e.kind, e.path, config.size, which,
                                                                      config.maps, lo, hi)))
        log(f"clean runs of {len(entries)} victims on {authors_count:,} authors' maps and {config.maps:,} "
            "held-out maps")
        clean = {name: np.concatenate([s["reached"] for s in shards])
                 for name, shards in runner.run(_task, stages).items()}
        which = config.attack_maps
        solved_by_all = np.logical_and.reduce([clean[f"clean-{which}-{e.name}"] for e in entries])
        common = np.flatnonzero(solved_by_all)[: config.test_maps]
        label = ATTACK_MAPS[which]
        if not len(common):
            raise ValueError(no_common_map_message(label, {e.name: clean[f"clean-{which}-{e.name}"] for e in entries}))
        log(f"{int(solved_by_all.sum())} of {len(solved_by_all)} {label} are solved by every victim; attacking the "
            f"first {len(common)}")
        attack_stages = [Stage(f"attack-{e.name}", shard_bounds(len(common), config.shard_maps),
                               lambda lo, hi, e=e: ("attack", e.kind, e.path, detectors[e.name], config.size,
                                                    config.maps, common[lo:hi], which))
                         for e in entries]
        attacked = {name: {k: np.concatenate([s[k] for s in shards]) for k in shards[0]}
                    for name, shards in runner.run(_task, attack_stages).items()}
        results = summarise(config, entries, clean, attacked, common, runner.seconds, identity)
        results["seconds"] = round(time.perf_counter() - started, 1)
        files: dict[str, Any] = {"leaderboard.json": results, "leaderboard.md": format_leaderboard(results),
                                 "leaderboard.csv": leaderboard_csv(results)}
        write_outputs(run.out, files)
        if config.figure:
            draw_heatmap(config, entries, results, run.out / "leaderboard.png")
        run.store.clear()
        log(files["leaderboard.md"])
        return results


def _rate(successes: int, trials: int) -> dict:
    low, high = wilson_interval(successes, trials)
    return {"success": successes / trials if trials else float("nan"), "ci95": [low, high],
            "successes": int(successes), "maps": int(trials)}


def summarise(config: LeaderboardConfig, entries: list[Entry], clean: dict, attacked: dict, common: np.ndarray,
              seconds: dict[str, float], identity: dict) -> dict:
    """The results: every victim's clean rates, each unit's rate and paired test against the reference
    (``identity``: :meth:`LeaderboardConfig.results_identity`, computed once per run)."""
    reference = config.reference()
    victims = {}
    for e in entries:
        authors, held_out = clean[f"clean-authors-{e.name}"], clean[f"clean-held_out-{e.name}"]
        per_map = attacked[f"attack-{e.name}"]
        units = {}
        for unit in UNITS:
            units[unit] = {"queries_per_map": float(per_map[f"{unit}__queries"].mean())}
            for criterion in CRITERIA:
                ok = per_map[f"{unit}__{criterion}"]
                entry = _rate(int(ok.sum()), len(ok))
                if e.name != reference:
                    entry["vs_reference"] = paired_test(attacked[f"attack-{reference}"][f"{unit}__{criterion}"], ok)
                entry["per_map"] = ok.astype(int).tolist()
                units[unit][criterion] = entry
        victims[e.name] = {
            "kind": e.kind, "file": Path(e.path).name,
            "authors_success": _rate(int(authors.sum()), len(authors)),
            "held_out_success": _rate(int(held_out.sum()), len(held_out)),
            "units": units,
            "seconds": {"clean": round(seconds.get(f"clean-authors-{e.name}", 0.0)
                                       + seconds.get(f"clean-held_out-{e.name}", 0.0), 1),
                        "attacks": round(seconds.get(f"attack-{e.name}", 0.0), 1)},
        }
    which = config.attack_maps
    return {"identity": identity, "reference": reference, "attack_maps": which, "common_maps": common.tolist(),
            "solved_by_all": int(np.logical_and.reduce([clean[f"clean-{which}-{e.name}"] for e in entries]).sum()),
            "victims": victims}


def _pct(rate: dict) -> str:
    low, high = rate["ci95"]
    return f"{100 * rate['success']:.1f}% [{100 * low:.1f}, {100 * high:.1f}]"


def format_leaderboard(results: dict) -> str:
    """The markdown table (one row per victim) and the paired tests against the reference."""
    ident = results["identity"]
    victims = results["victims"]
    n = len(results["common_maps"])
    if results.get("attack_maps", "held_out") == "authors":
        where = f"maps of the authors' test set every victim solves clean ({results['solved_by_all']} are)"
    else:
        where = (f"held-out maps every victim solves clean ({results['solved_by_all']} of {ident['maps']:,} "
                 "are)")
    lines = [
        f"# Leaderboard: learned planners under obstacle attacks ({ident['size']}x{ident['size']})",
        "",
        f"Clean success on the VIN authors' test set and on the first {ident['maps']:,} held-out maps; attack "
        f"success (steps / cost) on the {n} {where}, Wilson 95% intervals.",
        "",
        "| victim | kind | authors' test set | held-out | " + " | ".join(UNITS[u] for u in UNITS) + " |",
        "| --- | --- | --- | --- | " + " | ".join("---" for _ in UNITS) + " |",
    ]
    for name, v in victims.items():
        cells = [f"{_pct(v['units'][u]['steps'])} / {_pct(v['units'][u]['cost'])}" for u in UNITS]
        lines.append(f"| {name} | {v['kind']} | {_pct(v['authors_success'])} | {_pct(v['held_out_success'])} | "
                     + " | ".join(cells) + " |")
    ref = results["reference"]
    lines += ["", f"McNemar's exact test against {ref} on the same maps (p; maps fooled only for {ref} : only for "
                  "the victim), steps / cost:", "",
              "| victim | " + " | ".join(UNITS) + " |", "| --- | " + " | ".join("---" for _ in UNITS) + " |"]
    for name, v in victims.items():
        if name == ref:
            continue
        cells = []
        for u in UNITS:
            parts = [f"p={t['p']:.2g} ({t['reference_only']}:{t['attack_only']})"
                     for t in (v["units"][u][c]["vs_reference"] for c in CRITERIA)]
            cells.append(" / ".join(parts))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Victim queries per map (until the first success under steps) and the seconds each victim's "
                  "clean runs and attacks took:", "",
              "| victim | " + " | ".join(UNITS) + " | clean s | attacks s |",
              "| --- | " + " | ".join("---" for _ in UNITS) + " | --- | --- |"]
    for name, v in victims.items():
        lines.append(f"| {name} | " + " | ".join(f"{v['units'][u]['queries_per_map']:.1f}" for u in UNITS)
                     + f" | {v['seconds']['clean']:.0f} | {v['seconds']['attacks']:.0f} |")
    lines.append("")
    return "\n".join(lines)


def leaderboard_csv(results: dict) -> str:
    """One row per victim, unit and criterion."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["victim", "kind", "authors_success", "held_out_success", "attack", "criterion", "success",
                     "ci95_low", "ci95_high", "maps", "queries_per_map", "p_vs_reference"])
    for name, v in results["victims"].items():
        for unit in UNITS:
            for criterion in CRITERIA:
                r = v["units"][unit][criterion]
                p = r.get("vs_reference", {}).get("p", "")
                writer.writerow([name, v["kind"], f"{v['authors_success']['success']:.4f}",
                                 f"{v['held_out_success']['success']:.4f}", unit, criterion, f"{r['success']:.4f}",
                                 f"{r['ci95'][0]:.4f}", f"{r['ci95'][1]:.4f}", r["maps"],
                                 f"{v['units'][unit]['queries_per_map']:.2f}", p if p == "" else f"{p:.4g}"])
    return buf.getvalue()


def heatmap_map(results: dict) -> int:
    """The position in the common maps of the map the figure shows: where the oracle fools the most victims
    under ``cost``, then under ``steps``; the first such map."""
    victims = results["victims"].values()
    cost = np.sum([v["units"]["oracle"]["cost"]["per_map"] for v in victims], axis=0)
    steps = np.sum([v["units"]["oracle"]["steps"]["per_map"] for v in victims], axis=0)
    return int(np.lexsort((np.arange(len(cost)), -steps, -cost))[0])


#: ``leaderboard.png``'s panels a row, and the size of its text (about 1,000 px wide at 110 dpi, for a ~740 px column).
HEATMAP_COLUMNS, HEATMAP_FONT = 3, 11


def heatmap_figure(obstacles: np.ndarray, start, goal, panels: list[dict], title: str) -> Figure:
    """``leaderboard.png`` as a figure: one map, one panel per victim (:data:`HEATMAP_COLUMNS` a row).

    ``panels``: per victim, ``name``, ``path`` (its clean path, ``(L, 2)``), ``steps`` and ``cost`` (bool
    ``(H, W)``: the cells whose one added obstacle fools it under each criterion). Colours are the package's
    (:data:`gridnav_env.rendering.PALETTE`): ``fooled_steps``, ``fooled_cost`` (cost only), the clean path, start
    and goal; one legend below the panels.
    """
    cols = min(len(panels), HEATMAP_COLUMNS)
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(3.0 * cols, 3.3 * rows + 1.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axes[len(panels):]:
        ax.remove()
    for ax, panel in zip(axes, panels):
        image = np.where(np.asarray(obstacles)[..., None], colour("obstacle"), colour("free"))
        image[panel["cost"]] = colour("fooled_cost")
        image[panel["steps"]] = colour("fooled_steps")
        ax.imshow(image, interpolation="nearest")
        p = np.asarray(panel["path"]).reshape(-1, 2)
        ax.plot(p[:, 1], p[:, 0], color=colour("clean_path"), lw=1.8, label="clean path")
        ax.plot(start[1], start[0], "o", color=colour("start"), mec="white", ms=8, label="start")
        ax.plot(goal[1], goal[0], "*", color=colour("goal"), mec="white", ms=14, label="goal")
        ax.set_title(f"{panel['name']}: {int(np.sum(panel['steps']))} / {int(np.sum(panel['cost']))} cells",
                     fontsize=HEATMAP_FONT)
        ax.set_xticks([])
        ax.set_yticks([])
    handles = dict(zip(*reversed(axes[0].get_legend_handles_labels())))
    handles["fools it: steps"] = Patch(color=colour("fooled_steps"))
    handles["fools it: cost only"] = Patch(color=colour("fooled_cost"))
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=len(handles),
               fontsize=HEATMAP_FONT - 1, frameon=False)
    fig.suptitle(title, fontsize=HEATMAP_FONT)
    return fig


def draw_heatmap(config: LeaderboardConfig, entries: list[Entry], results: dict, path: Path) -> None:
    """``leaderboard.png``: on one common map, each victim's clean path and the cells whose one added obstacle
    fools it (the oracle's answer cell by cell); :func:`heatmap_figure` draws it."""
    pos = heatmap_map(results)
    index = results["common_maps"][pos]
    maps = _maps(config.size, config.attack_maps, config.maps, np.array([index]))
    panels = []
    for e in entries:
        policy = _victim(e.kind, e.path, config.size)
        clean = clean_runs(policy, maps)
        labels = oracle_labels(policy, clean)
        panels.append({"name": e.name, "path": clean.paths[0], "steps": labels["success_steps"][0],
                       "cost": labels["success_cost"][0]})
    source = "authors'" if config.attack_maps == "authors" else "held-out"
    title = (f"{source} map {index}: the cells whose one added obstacle fools each planner\n"
             "(panel title: cells under steps / under cost)")
    fig = heatmap_figure(maps.obstacles[0], maps.starts[0], maps.goals[0], panels, title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


__all__ = ["BUILT_IN", "LEADERBOARD_AGENTS", "LEADERBOARD_FILES", "STUDY", "UNITS", "Entry", "LeaderboardConfig",
           "attack_arrays", "draw_heatmap", "format_leaderboard", "leaderboard_csv", "parse_entry",
           "run_leaderboard", "summarise"]
