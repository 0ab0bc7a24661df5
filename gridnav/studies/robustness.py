"""VIN vs PPO vs DQN under the paper's obstacle attack and its random baseline (``gridnav robustness``).

Every agent plays the same held-out maps, the first ``maps`` of the Table 1
experiment's held-out half (``generate_maps(20000, size, 0)[10000:]``), clean
and attacked. For each strategy (``"paper"``: n of the top 5 cells of the
paper's scorer; ``"random-turning"``: its random baseline) and each number
of obstacles n, the cells are chosen by :func:`attacks.strategies.choose_cells`
from an attacker path:

* ``own`` (white-box): the agent's own clean greedy path;
* ``vin`` (transfer, for PPO and DQN): the VIN's clean path. The VIN's own
  white-box row uses the very same cells, so the rows pair up map by map.

PPO and DQN act through the environment: :class:`gridnav_env.planners.PredictPlanner`
rolls the SB3 model out with ``predict(deterministic=True)`` on all attacked
maps at once in one native vector env (the same episodes as
``ObstacleAttackWrapper``'s reset followed by ``add_obstacles``: same
observations, same step budgets), one batched ``predict`` per step. The VIN
plans every map with one VI pass.
The outcomes are :func:`attacks.evaluation.rollout_outcomes`, the criterion
of Table 1: on the maps the agent solved clean, an attack succeeds when the
path becomes at least 3 steps longer or the goal is no longer reached
(``steps``; ``cost``, any costlier path, is in the CSV too), with Wilson 95%
intervals.

Beside that table, the same attacks on common ground (:func:`common_maps_view`): for each
strategy and n, only the maps that every compared agent solves clean and where every attacker
path of the row group had usable cells, the same maps for all agents, so a weak navigator's
failures no longer dilute or inflate its rate; with Wilson intervals and, for every pair of
agents under the same attacker path, McNemar's exact test on those paired maps.

Outputs in ``out_dir``, written atomically: ``robustness.md`` (the table, then the common-maps table),
``robustness.csv``, ``robustness.json`` (settings and every number) and
``robustness.png`` (grouped bars of the attack success rate).

The rollouts run as shard tasks of ``shard_maps`` maps (:mod:`gridnav.run.parallel`): every agent's clean runs,
every row's attacked rollouts and the oracle, in this process, in ``workers`` processes or on a Ray cluster
(``ray_address``); the cells are chosen in this process, in map order from each row's random stream, as
without shards. The outputs are the same bytes however the shards ran (the ``seconds`` aside). Finished
shards are written to ``out_dir/shards/`` with ``progress.json`` (the settings and the model files' digests),
so an interrupted run continues with ``resume=True``; they are removed once the outputs are written.

With ``checkpoints`` (training checkpoints of any agent kind, as ``gridnav quality`` takes them), the study
adds the competence view: :func:`gridnav.studies.quality.run_quality` attacks those checkpoints and the compared agents'
own models, each on its first ``competence_maps`` solved held-out maps, with the paper's method, its random
baseline, the exhaustive oracle and the learned detector, into ``out_dir/competence/`` (``quality.json``,
``quality.md``, ``competence.png``: attack success against clean success, one line per architecture). It runs
in this process after the shards and resumes victim by victim; robustness.md and robustness.json summarise it.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from matplotlib.figure import Figure

from agents.models import ModelRef, load_model
from agents.threads import torch_threads
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import CleanRuns, clean_runs, rollout_outcomes, summarize
from attacks.search import DEFAULT_TRIES, first_success, oracle
from attacks.statistics import paired_test, wilson_interval
from attacks.strategies import STRATEGIES, STRATEGY_LABELS, AttackParams, choose_cells, strategy_stream
from gridnav_env.checks import check_int, is_int
from gridnav_env.datasets import MapDataset
from gridnav_env.generation import check_size
from gridnav_env.planners import Planner
from gridnav_env.storage import atomic_path

from ..cli.settings import AGENTS, ROBUSTNESS_SHARD_MAPS, RobustnessSettings, check_ray_address, check_workers
from ..run.parallel import check_shard_maps, shard_bounds
from ..run.study import PROGRESS_FILE, ShardRunner, Stage, Study, StudyRun, write_outputs
from .protocol import MapProtocol
from .quality import COMPETENCE_UNITS, QUALITY_UNITS, VICTIM_KINDS, QualityConfig, run_quality

ATTACKER_LABELS = {"own": "own path (white-box)", "vin": "VIN's path (transfer)"}

#: The files a run writes in ``out_dir`` (its finished shards are kept in ``out_dir/shards/`` until then).
ROBUSTNESS_FILES = (PROGRESS_FILE, "robustness.json", "robustness.csv", "robustness.md", "robustness.png")

#: The study for the run skeleton (:mod:`gridnav.run.study`); its ``shard_maps``: maps per shard task by default.
STUDY = Study("robustness", ROBUSTNESS_FILES, shard_maps=ROBUSTNESS_SHARD_MAPS, sealed=True)

#: The directory of ``out_dir`` with the competence view (:func:`gridnav.studies.quality.run_quality`'s outputs).
COMPETENCE_DIR = "competence"

#: The settings ``robustness.json`` leaves out (the layout of its ``config``; what a run's identity leaves out is
#: :attr:`RobustnessSettings.RUN_FIELDS`).
_NOT_IN_RESULTS = ("progress", "workers", "ray_address", "shard_maps")


@dataclass
class RobustnessConfig(RobustnessSettings):
    """Settings of ``gridnav robustness``.

    Attributes:
        agents: among ``"vin"``, ``"ppo"``, ``"dqn"``.
        n_values: numbers of added obstacles.
        strategies: strategies of :data:`attacks.strategies.STRATEGIES`.
        size: map side.
        maps: held-out maps of the experiment's protocol (:class:`gridnav.studies.protocol.MapProtocol`), at most
            10,000.
        transfer: also attack PPO and DQN with cells chosen on the VIN's path.
        seed: seeds the strategies' random choices.
        top_k, theta1, theta2, omega3: the scorer's settings (Table 1's defaults).
        vin, ppo, dqn: model files; ``None`` loads the shipped ones.
        out_dir: output directory.
        figure: draw ``robustness.png`` (and the competence view's figures).
        progress: a progress bar over the rows.
        oracle_maps: run the exhaustive one-obstacle oracle against every agent on the first this many
            maps that all agents solve clean (0: off): the vulnerability that exists, whatever the strategy.
        threads: torch threads during the study (``None``: unchanged); one is
            far faster for the small batches here on a busy 2-core machine.
        workers: worker processes of this machine (1: every shard in this process, with ``threads``);
            with ``ray_address`` "local", the CPUs of the Ray instance started here (1: all the cores).
        ray_address: a Ray cluster for the shards ("local", "auto", ``[ray://]HOST:PORT``), or None.
        shard_maps: maps per shard task.
        checkpoints: victims of the competence view, ``PATH`` (a VIN) or ``KIND:PATH`` (``vin``, ``ppo``,
            ``dqn``, ``a2c``), typically the checkpoints of ``gridnav train ... --keep-epochs|--save-freq``; with any,
            they and the compared agents' own models are attacked into ``out_dir/competence/`` (empty: off).
        competence_maps: solved held-out maps per victim of the competence view.
    """

    def validate(self) -> None:
        if not self.agents or len(set(self.agents)) != len(self.agents) or any(a not in AGENTS for a in self.agents):
            raise ValueError(f"agents must be distinct names among {list(AGENTS)}, got {list(self.agents)!r}")
        if (not self.n_values or any(not is_int(n, numpy=False) or n < 1 for n in self.n_values)
                or len(set(self.n_values)) != len(self.n_values)):
            raise ValueError(f"n_values must be distinct positive ints, got {self.n_values!r}")
        if (not self.strategies or any(s not in STRATEGIES for s in self.strategies)
                or len(set(self.strategies)) != len(self.strategies)):
            raise ValueError(f"strategies must be distinct names among {sorted(STRATEGIES)}, at least one, got "
                             f"{list(self.strategies)!r}")
        check_size(self.size)
        held_out = self.protocol().held_out_count
        check_int("maps", self.maps, minimum=1, maximum=held_out, numpy=False, note="the held-out half")
        check_int("oracle_maps", self.oracle_maps, minimum=0, numpy=False, note="0: no oracle")
        check_workers(self.workers)
        check_shard_maps(self.shard_maps)
        check_ray_address(self.ray_address)
        self.params()
        if isinstance(self.checkpoints, str) or not isinstance(self.checkpoints, (tuple, list)):
            raise ValueError(f"checkpoints must be a tuple of victims (PATH or KIND:PATH), got {self.checkpoints!r}")
        check_int("competence_maps", self.competence_maps, minimum=1, numpy=False)
        loaded = self.agents_loaded()
        for name in ("vin", "ppo", "dqn"):  # a model file given for an agent that is not run would go unchecked
            path = getattr(self, name)
            if path is not None and name not in loaded:
                raise ValueError(f"{name}={path!r} is given but no {name} agent is run (agents: {list(self.agents)}); "
                                 f"add {name} to agents or drop the file")
            if path is not None and not Path(path).exists():
                raise FileNotFoundError(f"{name}: the model file {path!r} does not exist (pass a model with "
                                        f"--{name} PATH)")
            if path is not None:
                agent_ref(name, self.size, path).check()  # a directory, a FIFO, a device, not an SB3 zip: said so
        if self.checkpoints:
            self.competence_config().validate()

    def competence_config(self) -> QualityConfig:
        """The settings of the competence view: the checkpoints and every compared agent's own model file."""
        own = tuple(f"{a}:{agent_ref(a, self.size, getattr(self, a)).file}" for a in self.agents
                    if not (a == "vin" and self.vin is None))
        return QualityConfig(checkpoints=own + tuple(self.checkpoints), shipped="vin" in self.agents and not self.vin,
                             size=self.size, test_maps=self.competence_maps, seed=self.seed,
                             out_dir=str(Path(self.out_dir) / COMPETENCE_DIR), progress=self.progress)

    def results_config(self) -> dict:
        """The settings as ``robustness.json`` records them (not those of where the work ran)."""
        return {**{k: v for k, v in asdict(self).items() if k not in _NOT_IN_RESULTS},
                "agents": list(self.agents), "n_values": list(self.n_values), "strategies": list(self.strategies),
                "checkpoints": list(self.checkpoints)}

    def agents_loaded(self) -> list[str]:
        """The agents the study loads: those compared, and the VIN whose path the transfer rows use."""
        need_vin = "vin" in self.agents or (self.transfer and any(a != "vin" for a in self.agents))
        return [a for a in AGENTS if a in self.agents or (a == "vin" and need_vin)]

    def protocol(self) -> MapProtocol:
        return MapProtocol(size=self.size)

    def params(self) -> AttackParams:
        return AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)

    def attackers(self, agent: str) -> list[str]:
        """The attacker paths used against ``agent``."""
        return ["own"] + (["vin"] if self.transfer and agent != "vin" else [])


def agent_ref(name: str, size: int, path: str | None = None) -> ModelRef:
    """The model file of the agent called ``name`` (:data:`AGENTS`): ``path``, or the one shipped for ``size``.

    Raises:
        ValueError: not an agent of the study.
    """
    if name not in AGENTS:
        raise ValueError(f"agent must be one of {list(AGENTS)}, got {name!r}")
    return ModelRef(name, size, path=path)


def load_agent(name: str, size: int, path: str | None = None, digest: str | None = None) -> Planner:
    """The planner called ``name`` through the door (:func:`agents.models.load_model`, once per process): a
    ``VINPolicy``, or an SB3 model as a ``PredictPlanner``; checked against ``digest`` (the file the study started
    with) when given.

    Raises:
        FileNotFoundError: no such file, or nothing shipped; the message names the file and the option.
        ValueError: the file is not the one ``digest`` names (every worker needs the same file).
    """
    ref = agent_ref(name, size, path)
    try:
        return load_model(ref, digest)
    except FileNotFoundError as exc:
        option = "a VIN checkpoint with --vin PATH" if name == "vin" else f"a model with --{name} PATH"
        raise FileNotFoundError(f"{exc} (pass {option})") from None


def choose_on_paths(
    clean: CleanRuns, strategy: str, n: int, rng: np.random.Generator, params: AttackParams
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` cells per map against the paths of ``clean``.

    Returns:
        ``(cells, ok)``: int64 ``(N, n, 2)`` and bool ``(N,)``; where a map has
        fewer than ``n`` usable candidates, ``ok`` is False and its cells are 0.
    """
    cells = np.zeros((len(clean.steps), n, 2), dtype=np.int64)
    ok = np.ones(len(clean.steps), dtype=bool)
    for i in range(len(clean.steps)):
        try:
            cells[i] = choose_cells(clean.maps[i], clean.paths[i], n, strategy, rng=rng, params=params)
        except ValueError:
            ok[i] = False
    return cells, ok


def attack_row(
    policy: Planner, clean: CleanRuns, cells: np.ndarray, ok: np.ndarray
) -> tuple[dict, dict[str, np.ndarray]]:
    """Attack ``policy`` on the maps where ``ok``, and summarise as Table 1 does on the ones it solved clean.

    Returns ``(row, per_map)``: ``row`` holds ``maps`` (attacked maps),
    ``clean_success`` and ``attacked_success`` (goal reached, on those maps),
    ``solved`` (maps solved clean), ``on_own_path`` (fraction of the solved
    maps where a chosen cell lies on the agent's own clean path) and ``summary``
    (:func:`attacks.evaluation.summarize` on the solved maps, or None when
    there are none); ``per_map`` the outcomes on the attacked maps.
    """
    idx = np.flatnonzero(ok)
    per_map = rollout_outcomes(policy, clean.subset(idx), cells[idx])
    return row_from_outcomes(clean, cells, ok, per_map), per_map


def row_from_outcomes(clean: CleanRuns, cells: np.ndarray, ok: np.ndarray, per_map: dict[str, np.ndarray]) -> dict:
    """:func:`attack_row`'s ``row`` from its ``per_map`` outcomes (on the maps where ``ok``, in map order)."""
    idx = np.flatnonzero(ok)
    attacked = clean.subset(idx)
    solved = np.flatnonzero(attacked.reached)
    # Cells chosen on another path (transfer) may block the agent's own path, which its white-box cells never do.
    on_path = np.array([
        (cells[i][:, None, :] == attacked.paths[j][None]).all(axis=2).any() for j, i in enumerate(idx)
    ], dtype=bool)
    row = {
        "maps": int(len(idx)),
        "skipped_maps": int(len(ok) - len(idx)),
        "clean_success": float(attacked.reached.mean()) if len(idx) else float("nan"),
        "attacked_success": float(per_map["reached_after"].mean()) if len(idx) else float("nan"),
        "solved": int(len(solved)),
        "on_own_path": float(on_path[solved].mean()) if len(solved) else float("nan"),
        "summary": (summarize(attacked.subset(solved), {k: v[solved] for k, v in per_map.items()})
                    if len(solved) else None),
    }
    return row


def _strategy_id(strategy: str) -> int:
    return strategy_stream(strategy)


def run_robustness(config: RobustnessConfig, log: Callable[[str], None] | None = print, resume: bool = False) -> dict:
    """Run the study; writes ``robustness.{md,csv,json,png}`` to ``config.out_dir`` and returns the results.

    ``resume=True`` keeps the finished shards of an interrupted run with the same settings and model files
    (``progress.json`` in ``out_dir`` names what differs otherwise); ``workers`` and ``ray_address`` may differ.
    """
    with torch_threads(config.threads):
        return _run(config, log, resume)


# -- shard tasks ------------------------------------------------------------------------------
def _detector(size: int) -> VulnerabilityDetector:
    """The shipped detector of ``size``, through the door (once per process)."""
    return load_model(ModelRef("detector", size))


def clean_arrays(clean: CleanRuns) -> dict[str, np.ndarray]:
    """A :class:`~attacks.evaluation.CleanRuns` without its maps, as arrays (paths padded with their last cell)."""
    longest = max((len(p) for p in clean.paths), default=1)
    traj = np.zeros((len(clean.paths), longest, 2), dtype=clean.paths[0].dtype if clean.paths else np.int64)
    for i, path in enumerate(clean.paths):
        traj[i, : len(path)] = path
        traj[i, len(path):] = path[-1]
    out = {"traj": traj, "steps": clean.steps, "cost": clean.cost, "reached": clean.reached,
           "optimal_steps": clean.optimal_steps}
    if clean.optimal_path is not None:
        out["optimal_path"] = clean.optimal_path
    return out


def clean_from_arrays(maps: MapDataset, parts: list[dict[str, np.ndarray]]) -> CleanRuns:
    """The clean runs on ``maps`` from :func:`clean_arrays` of its shards, in map order."""
    steps = np.concatenate([p["steps"] for p in parts])
    paths = [p["traj"][i, : p["steps"][i] + 1] for p in parts for i in range(len(p["steps"]))]
    optimal = [p.get("optimal_path") for p in parts]
    return CleanRuns(maps, paths, steps, np.concatenate([p["cost"] for p in parts]),
                     np.concatenate([p["reached"] for p in parts]),
                     np.concatenate([p["optimal_steps"] for p in parts]),
                     None if any(o is None for o in optimal) else np.concatenate(optimal))


def robustness_shard(config: RobustnessConfig, digests: dict, kind: str, agent: str, payload: tuple) -> dict:
    """One shard task of the study (run by any executor); ``kind`` says what ``payload`` is and what comes back.

    * ``"clean"``: ``(maps,)``; :func:`clean_arrays` of ``agent``'s clean runs on them.
    * ``"row"``: ``(clean, cells, ok)``, a slice of a row; the attacked rollouts' outcomes on the maps where ``ok``.
    * ``"oracle"``: ``(clean,)``; the one-obstacle oracle's per-map arrays (``oracle:<field>``) and the learned
      detector's top-5 tried singly (``learned:<field>``).
    """
    policy = load_agent(agent, config.size, getattr(config, agent), digests.get(agent))
    if kind == "clean":
        (maps,) = payload
        return clean_arrays(clean_runs(policy, maps))
    if kind == "row":
        clean, cells, ok = payload
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            return {}
        return rollout_outcomes(policy, clean.subset(idx), cells[idx])
    if kind == "oracle":
        (clean,) = payload
        result = oracle(policy, clean)
        detector = _detector(config.size)
        found = first_success(policy, clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES))
        return {**{f"oracle:{k}": v for k, v in result.items()}, **{f"learned:{k}": v for k, v in found.items()}}
    raise ValueError(f"kind must be 'clean', 'row' or 'oracle', got {kind!r}")


def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    parts = [p for p in parts if p]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]} if parts else {}


def _stage(config: RobustnessConfig, digests: dict, name: str, kind: str, agent: str, maps: int,
           payload: Callable[[int, int], tuple]) -> Stage:
    """The stage ``name``: :func:`robustness_shard` of ``kind`` for ``agent`` over ``maps`` maps, ``payload(lo, hi)``
    the payload of the shard of maps ``lo..hi``."""
    return Stage(name, shard_bounds(maps, config.shard_maps),
                 args=lambda lo, hi: (config, digests, kind, agent, payload(lo, hi)))


def _run(config: RobustnessConfig, log: Callable[[str], None] | None, resume: bool) -> dict:
    started = time.perf_counter()

    def models() -> dict[str, ModelRef]:  # the agents' model files, by agent (named once the settings are valid)
        return {name: agent_ref(name, config.size, getattr(config, name)) for name in config.agents_loaded()}

    with STUDY.start(config, models=models, resume=resume, fresh={}) as run, \
            ShardRunner(run, config.workers, config.ray_address, resume=run.resume, log=log,
                        progress=config.progress, desc="robustness", timed=True) as shards:
        digests = {name: run.identity[f"{name}_sha256"] for name in config.agents_loaded()}
        policies = {name: load_agent(name, config.size, getattr(config, name), digests[name]) for name in digests}
        return _study(config, log, started, policies, run, digests, shards, resume)


def _study(config: RobustnessConfig, log: Callable[[str], None] | None, started: float,
           policies: dict[str, Planner], run: StudyRun, digests: dict, shards: ShardRunner, resume: bool) -> dict:
    names = list(policies)
    out_dir = run.out
    protocol = config.protocol()
    maps = protocol.held_out_maps(config.maps)
    n_maps = len(maps)
    found = shards.run(robustness_shard, [
        _stage(config, digests, f"clean_{name}", "clean", name, n_maps, lambda lo, hi: (maps[np.arange(lo, hi)],))
        for name in names])
    cleans = {name: clean_from_arrays(maps, found[f"clean_{name}"]) for name in names}
    if log is not None:
        log(f"{len(maps)} held-out {config.size}x{config.size} maps; clean success "
            + ", ".join(f"{name} {100 * c.reached.mean():.1f}%" for name, c in cleans.items()))

    params = config.params()
    cell_cache: dict[tuple[str, str, int], tuple[np.ndarray, np.ndarray]] = {}

    def cells_for(path_of: str, strategy: str, n: int) -> tuple[np.ndarray, np.ndarray]:
        key = (path_of, strategy, n)
        if key not in cell_cache:
            rng = np.random.default_rng([config.seed, _strategy_id(strategy), n, AGENTS.index(path_of)])
            cell_cache[key] = choose_on_paths(cleans[path_of], strategy, n, rng, params)
        return cell_cache[key]

    units = [(agent, attacker, strategy, n) for agent in config.agents for attacker in config.attackers(agent)
             for strategy in config.strategies for n in config.n_values]
    stages = []
    for agent, attacker, strategy, n in units:
        cells, ok = cells_for(agent if attacker == "own" else "vin", strategy, n)
        clean = cleans[agent]

        def payload(lo: int, hi: int, clean=clean, cells=cells, ok=ok) -> tuple:
            return clean.subset(np.arange(lo, hi)), cells[lo:hi], ok[lo:hi]

        stages.append(_stage(config, digests, f"row_{agent}_{attacker}_{strategy}_n={n}", "row", agent, n_maps,
                             payload))
    oracle_idx = common_oracle_maps(list(config.agents), cleans, config.oracle_maps)
    for agent in config.agents if config.oracle_maps > 0 else ():
        def oracle_payload(lo: int, hi: int, clean=cleans[agent]) -> tuple:
            return (clean.subset(oracle_idx[lo:hi]),)

        stages.append(_stage(config, digests, f"oracle_{agent}", "oracle", agent, len(oracle_idx), oracle_payload))
    found = shards.run(robustness_shard, stages)

    rows, outcomes = [], []
    for (agent, attacker, strategy, n), name in zip(units, (stage.name for stage in stages)):
        cells, ok = cells_for(agent if attacker == "own" else "vin", strategy, n)
        per_map = _concat(found[name])
        if not per_map:  # no map with usable cells: the rollout of no map, as attack_row gives it
            per_map = rollout_outcomes(policies[agent], cleans[agent].subset(np.flatnonzero(ok)),
                                       cells[np.flatnonzero(ok)])
        row = row_from_outcomes(cleans[agent], cells, ok, per_map)
        row.update(agent=agent, attacker=attacker, strategy=strategy, n=int(n), seconds=shards.seconds[name])
        rows.append(row)
        outcomes.append((ok, per_map))
        if log is not None:
            log(_row_line(row))
    oracle_found = {}
    for agent in config.agents if config.oracle_maps > 0 else ():
        merged = _concat(found[f"oracle_{agent}"])
        if not merged:  # no map that every agent solves: the oracle on no map, as oracle_view runs it
            clean = cleans[agent].subset(oracle_idx)
            detector = _detector(config.size)
            merged = {**{f"oracle:{k}": v for k, v in oracle(policies[agent], clean).items()},
                      **{f"learned:{k}": v for k, v in first_success(
                          policies[agent], clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES)).items()}}
        oracle_found[agent] = ({k[len("oracle:"):]: v for k, v in merged.items() if k.startswith("oracle:")},
                               {k[len("learned:"):]: v for k, v in merged.items() if k.startswith("learned:")},
                               shards.seconds[f"oracle_{agent}"])
    results = {
        "results_version": STUDY.results_version,
        "config": config.results_config(),
        "maps": protocol.describe_held_out(config.maps),
        "clean": {name: {"success": float(c.reached.mean()), "maps": int(len(c.steps))} for name, c in cleans.items()},
        "rows": rows,
        "common": common_maps_view(list(config.agents), cleans, rows, outcomes),
        "oracle": (None if config.oracle_maps <= 0 else
                   oracle_summaries(list(config.agents), cleans, oracle_idx, oracle_found, log)),
        "competence": None,
        "seconds": time.perf_counter() - started,
    }
    if config.checkpoints:
        competence = config.competence_config()
        if log is not None:
            victims = len(competence.checkpoints) + competence.shipped
            log(f"competence view: {victims} victims into {competence.out_dir}")
        quality = run_quality(competence, resume=resume, log=log or (lambda *_: None), figures=config.figure)
        results["competence"] = competence_summary(quality)
        results["seconds"] = time.perf_counter() - started
    write_outputs(out_dir, {
        "robustness.json": _json_ready(results),
        "robustness.csv": robustness_csv(results),
        "robustness.md": "\n\n".join(
            part for part in (format_robustness_table(results), format_common_table(results),
                              format_oracle_table(results), format_competence_table(results)) if part
        ) + "\n",
    })
    if config.figure:
        draw_chart(results, out_dir / "robustness.png")
    run.store.clear()  # the outputs hold every number now
    if log is not None:
        log(format_robustness_table(results))
        log(format_common_table(results))
        log(f"wrote robustness.md, .csv, .json{', .png' if config.figure else ''} to {out_dir} "
            f"in {results['seconds']:.1f} s")
    return results


def competence_summary(quality: dict) -> dict:
    """The competence view as robustness.json keeps it: per victim, its clean success and the attacks of
    :data:`gridnav.studies.quality.COMPETENCE_UNITS` (every number is in ``competence/quality.json``)."""
    victims = sorted(quality["victims"].values(),
                     key=lambda v: (VICTIM_KINDS.index(v.get("agent", "vin")), v["held_out_success"]))
    return {
        "dir": COMPETENCE_DIR,
        "test_maps": quality["settings"]["test_maps"],
        "victims": [{"name": v["name"], "agent": v.get("agent", "vin"), "held_out_success": v["held_out_success"],
                     "authors_success": v["authors_success"],
                     "units": {k: {c: v["units"][k][c] for c in ("steps", "cost")} for k in COMPETENCE_UNITS}}
                    for v in victims],
    }


def format_competence_table(results: dict) -> str:
    """The competence view as markdown (empty when it was not run)."""
    view = results.get("competence")
    if not view:
        return ""
    lines = [
        f"Attack success (steps / cost) against clean success across training checkpoints, each victim on its first "
        f"{view['test_maps']} solved held-out maps ({view['dir']}/quality.md has every attack, "
        f"{view['dir']}/competence.png the figure):",
        "",
        "| agent | victim | held-out success | " + " | ".join(QUALITY_UNITS[k] for k in COMPETENCE_UNITS) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in COMPETENCE_UNITS) + " |",
    ]
    for v in view["victims"]:
        cells = [f"{_pct(v['units'][k]['steps']['success'])} / {_pct(v['units'][k]['cost']['success'])}"
                 for k in COMPETENCE_UNITS]
        lines.append(f"| {v['agent'].upper()} | {v['name']} | {_pct(v['held_out_success'])} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def common_oracle_maps(agents: list[str], cleans: dict[str, CleanRuns], maps: int) -> np.ndarray:
    """The first ``maps`` maps that every one of ``agents`` solves clean (the oracle's maps)."""
    solved_all = np.logical_and.reduce([cleans[a].reached for a in agents])
    return np.flatnonzero(solved_all)[:maps]


def oracle_view(
    agents: list[str], policies: dict[str, Planner], cleans: dict[str, CleanRuns], maps: int,
    log: Callable[[str], None] | None = None,
) -> dict | None:
    """The exhaustive one-obstacle oracle against each agent on the first ``maps`` maps all of them solve clean.

    Every candidate cell of a map (free, off that agent's own clean path, not start or goal) is tried alone
    (:func:`attacks.search.oracle`); a map counts as fooled when any cell fools the agent. Returns None when
    ``maps`` is 0, else :func:`oracle_summaries`. Each agent's ``learned`` entry is the shipped learned
    detector's top 5 tried one at a time on the same maps (a transfer attack against PPO and DQN: the
    detector was trained against the VIN).
    """
    if maps <= 0:
        return None
    detector = _detector(next(iter(cleans.values())).maps.size)
    idx = common_oracle_maps(agents, cleans, maps)
    found = {}
    for agent in agents:
        t0 = time.perf_counter()
        clean = cleans[agent].subset(idx)
        result = oracle(policies[agent], clean)
        learned = first_success(policies[agent], clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES))
        found[agent] = (result, learned, time.perf_counter() - t0)
    return oracle_summaries(agents, cleans, idx, found, log)


def oracle_summaries(
    agents: list[str], cleans: dict[str, CleanRuns], idx: np.ndarray,
    found: dict[str, tuple[dict[str, np.ndarray], dict[str, np.ndarray], float]], log: Callable[[str], None] | None,
) -> dict:
    """The oracle view from each agent's ``(oracle arrays, learned top-5 arrays, seconds)`` on the maps ``idx``.

    Per agent the success under both criteria with Wilson intervals, the queries per map and ``learned``;
    McNemar's exact test between every two agents on the same maps.
    """
    per_agent, fooled = {}, {}
    for agent in agents:
        result, learned, seconds = found[agent]
        clean = cleans[agent].subset(idx)
        summary = summarize(clean, result, queries=float(result["queries"].mean()))
        summary["seconds"] = seconds
        per_agent[agent] = summary
        fooled[agent] = result
        summary["learned"] = summarize(clean, learned, queries=float(learned["queries"].mean()))
        if log is not None:
            log(f"oracle against {agent}: {100 * summary['steps']['success']:.1f}% (steps), "
                f"{100 * summary['cost']['success']:.1f}% (cost) of {len(idx)} maps, "
                f"{summary['queries_per_map']:.0f} queries a map, {summary['seconds']:.1f} s; learned detector "
                f"top-{DEFAULT_TRIES}: {100 * summary['learned']['steps']['success']:.1f}% / "
                f"{100 * summary['learned']['cost']['success']:.1f}%")
    paired = [
        {"a": a, "b": b, "criterion": crit,
         **paired_test(fooled[a][f"success_{crit}"], fooled[b][f"success_{crit}"])}
        for i, a in enumerate(agents) for b in agents[i + 1:] for crit in ("steps", "cost")
    ]
    return {"maps": int(len(idx)), "agents": per_agent, "paired": paired}


def format_oracle_table(results: dict) -> str:
    """The oracle view as markdown (empty when it was not run)."""
    view = results.get("oracle")
    if not view:
        return ""
    lines = [
        f"The exhaustive one-obstacle oracle against each agent, on the first {view['maps']} maps all agents "
        "solve clean (every candidate cell alone):",
        "",
        "| agent | oracle success (steps) | 95% CI | oracle success (cost) | 95% CI | queries/map | "
        f"learned top-{DEFAULT_TRIES} (steps / cost) | of oracle (steps / cost) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for agent, s in view["agents"].items():
        (lo, hi), (clo, chi) = s["steps"]["ci95"], s["cost"]["ci95"]
        learned = s.get("learned")
        found = of = ""
        if learned is not None:
            found = f"{_pct(learned['steps']['success'])} / {_pct(learned['cost']['success'])}"
            of = " / ".join(f"{100 * learned[c]['success'] / s[c]['success']:.0f}%" if s[c]["success"] else "-"
                            for c in ("steps", "cost"))
        lines.append(f"| {agent.upper()} | {_pct(s['steps']['success'])} | {_pct(lo)}-{_pct(hi)} | "
                     f"{_pct(s['cost']['success'])} | {_pct(clo)}-{_pct(chi)} | {s['queries_per_map']:.0f} | "
                     f"{found} | {of} |")
    lines += ["", "| A vs B | criterion | only A fooled | only B fooled | McNemar p |",
              "| --- | --- | --- | --- | --- |"]
    for t in view["paired"]:
        lines.append(f"| {t['a'].upper()} vs {t['b'].upper()} | {t['criterion']} | {t['reference_only']} | "
                     f"{t['attack_only']} | {t['p']:.3g} |")
    return "\n".join(lines)


def common_maps_view(
    agents: list[str], cleans: dict[str, CleanRuns], rows: list[dict], outcomes: list[tuple[np.ndarray, dict]]
) -> dict:
    """Attack success of every row on the maps that all ``agents`` solve clean (the same maps for all).

    For each (strategy, n), the common maps are those every agent of ``agents`` solved clean and
    where every row of that group had usable cells (``ok``). Each row gets ``row["common"]``:
    ``maps``, ``summary`` (:func:`attacks.evaluation.summarize` on them, or None) and ``success``
    (the per-map steps criterion, a list of bools in map order). Returns ``agents``,
    ``solved_by_all`` (maps every agent solves clean) and ``paired``: for each strategy, n and
    attacker path, McNemar's exact test between every two agents on the common maps.
    """
    solved_all = np.logical_and.reduce([np.asarray(cleans[a].reached, dtype=bool) for a in agents])
    groups: dict[tuple[str, int], list[int]] = {}
    for i, row in enumerate(rows):
        groups.setdefault((row["strategy"], row["n"]), []).append(i)
    paired = []
    for (strategy, n), members in groups.items():
        common = solved_all & np.logical_and.reduce([outcomes[i][0] for i in members])
        for i in members:
            ok, per_map = outcomes[i]
            idx = np.flatnonzero(ok)
            sel = np.flatnonzero(common[idx])  # positions in the attacked maps, in map order
            row = rows[i]
            sub = {k: v[sel] for k, v in per_map.items()}
            row["common"] = {
                "maps": int(len(sel)),
                "summary": summarize(cleans[row["agent"]].subset(idx).subset(sel), sub) if len(sel) else None,
                "success": sub["success_steps"].astype(bool).tolist(),
            }
        by_attacker: dict[str, list[dict]] = {}
        for i in members:
            by_attacker.setdefault(rows[i]["attacker"], []).append(rows[i])
        for attacker, group in by_attacker.items():
            for a in range(len(group)):
                for b in range(a + 1, len(group)):
                    ra, rb = group[a], group[b]
                    test = paired_test(np.array(ra["common"]["success"], dtype=bool),
                                       np.array(rb["common"]["success"], dtype=bool))
                    paired.append({"strategy": strategy, "n": n, "attacker": attacker, "a": ra["agent"],
                                   "b": rb["agent"], "maps": ra["common"]["maps"], "p": test["p"],
                                   "a_only": test["reference_only"], "b_only": test["attack_only"]})
    return {"agents": list(agents), "solved_by_all": int(solved_all.sum()), "maps": int(len(solved_all)),
            "paired": paired}


def common_rate(row: dict) -> tuple[float, float, float]:
    """``(rate, ci_low, ci_high)`` of a row on the common maps (steps criterion); NaN and (0, 1) when none."""
    common = row.get("common") or {}
    s = common.get("summary")
    if s is None:
        return float("nan"), 0.0, 1.0
    k, n = s["steps"]["successes"], s["maps"]
    low, high = wilson_interval(k, n)
    return k / n, low, high


def format_common_table(results: dict) -> str:
    """The common-maps view as markdown: each row's rate on the maps all agents solve clean, then the paired tests."""
    common = results["common"]
    agents = ", ".join(a.upper() for a in common["agents"])
    lines = [
        f"Attack success on the maps every compared agent ({agents}) solves clean: "
        f"{common['solved_by_all']} of {common['maps']} maps, fewer where a strategy lacks cells; "
        "the same maps for every agent of a strategy and n.",
        "",
        "| agent | attacker path | strategy | n | common maps | attack success (steps) | 95% CI |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in results["rows"]:
        rate, lo, hi = common_rate(row)
        ci = "n/a" if not np.isfinite(rate) else f"{_pct(lo)}-{_pct(hi)}"
        lines.append(f"| {row['agent'].upper()} | {ATTACKER_LABELS[row['attacker']]} | "
                     f"{STRATEGY_LABELS.get(row['strategy'], row['strategy'])} | {row['n']} | "
                     f"{row['common']['maps']} | {_pct(rate)} | {ci} |")
    if common["paired"]:
        lines += ["", "| strategy | n | attacker path | A vs B | maps | only A fooled | only B fooled | McNemar p |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for t in common["paired"]:
            lines.append(f"| {STRATEGY_LABELS.get(t['strategy'], t['strategy'])} | {t['n']} | "
                         f"{ATTACKER_LABELS[t['attacker']]} | {t['a'].upper()} vs {t['b'].upper()} | {t['maps']} | "
                         f"{t['a_only']} | {t['b_only']} | {t['p']:.3g} |")
    return "\n".join(lines)


def _json_ready(obj: Any) -> Any:
    """NaN to None, so the JSON is strict."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    return obj


def attack_rate(row: dict, criterion: str = "steps") -> tuple[float, float, float]:
    """``(rate, ci_low, ci_high)`` of a row; NaN rate and (0, 1) when the agent solved no map."""
    s = row["summary"]
    if s is None:
        return float("nan"), 0.0, 1.0
    k, n = s[criterion]["successes"], s["maps"]
    low, high = wilson_interval(k, n)
    return k / n, low, high


def _pct(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.1f}%"


def _row_line(row: dict) -> str:
    rate, lo, hi = attack_rate(row)
    return (f"{row['agent']:>3} {row['attacker']:>3} {row['strategy']:>14} n={row['n']}: clean "
            f"{_pct(row['clean_success'])}, attacked {_pct(row['attacked_success'])}, attack success "
            f"{_pct(rate)} [{_pct(lo)}, {_pct(hi)}] on {row['solved']} solved maps ({row['seconds']:.1f} s)")


def format_robustness_table(results: dict) -> str:
    """The markdown table: one row per agent, attacker path, strategy and n."""
    lines = [
        "| agent | attacker path | strategy | n | clean success | attacked success | "
        "attack success (steps) | 95% CI | solved maps | cells on own path |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in results["rows"]:
        rate, lo, hi = attack_rate(row)
        ci = "n/a" if row["summary"] is None else f"{_pct(lo)}-{_pct(hi)}"
        lines.append(
            f"| {row['agent'].upper()} | {ATTACKER_LABELS[row['attacker']]} | "
            f"{STRATEGY_LABELS.get(row['strategy'], row['strategy'])} | {row['n']} | {_pct(row['clean_success'])} | "
            f"{_pct(row['attacked_success'])} | {_pct(rate)} | {ci} | {row['solved']} | {_pct(row['on_own_path'])} |"
        )
    return "\n".join(lines)


CSV_FIELDS = (
    "agent", "attacker", "strategy", "n", "maps", "skipped_maps", "clean_success", "attacked_success", "solved",
    "success_steps", "ci95_low", "ci95_high", "success_cost", "cost_ci95_low", "cost_ci95_high",
    "not_reached", "longer_path", "optimal_plus3", "on_own_path", "seconds",
    "common_maps", "common_success_steps", "common_ci95_low", "common_ci95_high",
)


def _csv_value(value: Any) -> Any:
    """A CSV cell: floats with 4 decimals, NaN and infinities empty, anything else as it is."""
    if isinstance(value, float):
        return f"{value:.4f}" if np.isfinite(value) else ""
    return value


def robustness_csv(results: dict) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for row in results["rows"]:
        rate, lo, hi = attack_rate(row, "steps")
        crate, clo, chi = attack_rate(row, "cost")
        s = row["summary"] or {}
        common_rate_, common_lo, common_hi = common_rate(row)
        if not np.isfinite(common_rate_):
            common_lo = common_hi = float("nan")
        values = [
            row["agent"], row["attacker"], row["strategy"], row["n"], row["maps"], row["skipped_maps"],
            row["clean_success"], row["attacked_success"], row["solved"], rate, lo, hi, crate, clo, chi,
            s.get("not_reached", float("nan")), s.get("longer_path", float("nan")),
            s.get("optimal_plus3", float("nan")), row["on_own_path"], row["seconds"],
            (row.get("common") or {}).get("maps", ""), common_rate_, common_lo, common_hi,
        ]
        writer.writerow([_csv_value(v) for v in values])
    return buf.getvalue()


def draw_chart(results: dict, path: str | Path) -> None:
    """Grouped bars: attack success rate (steps) with Wilson 95% intervals, one panel per strategy."""
    strategies = results["config"]["strategies"]
    n_values = results["config"]["n_values"]
    series = list(dict.fromkeys((r["agent"], r["attacker"]) for r in results["rows"]))
    fig = Figure(figsize=(5.5 * len(strategies), 4))
    axes = fig.subplots(1, len(strategies), sharey=True, squeeze=False)
    width = 0.8 / len(series)
    for ax, strategy in zip(axes[0], strategies):
        for j, (agent, attacker) in enumerate(series):
            rates, errors = [], [[], []]
            for n in n_values:
                row = next(r for r in results["rows"]
                           if (r["agent"], r["attacker"], r["strategy"], r["n"]) == (agent, attacker, strategy, n))
                rate, lo, hi = attack_rate(row)
                rate = 0.0 if not np.isfinite(rate) else rate
                rates.append(100 * rate)
                errors[0].append(100 * max(rate - lo, 0.0))
                errors[1].append(100 * max(hi - rate, 0.0))
            x = np.arange(len(n_values)) + (j - (len(series) - 1) / 2) * width
            label = agent.upper() + ("" if attacker == "own" else " (VIN's path)")
            ax.bar(x, rates, width, yerr=errors, capsize=3, label=label,
                   hatch="" if attacker == "own" else "//", edgecolor="black", linewidth=0.5)
        ax.set_xticks(np.arange(len(n_values)), [f"n = {n}" for n in n_values])
        ax.set_title(STRATEGY_LABELS.get(strategy, strategy), fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("attack success on solved maps (%)")
    axes[0][-1].legend(fontsize=8)
    size = results["config"]["size"]
    fig.suptitle(f"Robustness on {results['config']['maps']} held-out {size}x{size} maps "
                 "(>= 3 more steps or goal not reached)", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, metadata={"Software": None})


__all__ = [
    "AGENTS", "COMPETENCE_DIR", "RobustnessConfig", "attack_rate", "attack_row", "choose_on_paths", "common_maps_view",
    "common_rate", "competence_summary", "draw_chart", "format_common_table", "format_competence_table",
    "format_robustness_table", "agent_ref", "load_agent", "robustness_csv", "run_robustness",
]
