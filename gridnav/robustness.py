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
from tqdm.auto import tqdm

from agents.baselines import load_baseline, load_baseline_file, torch_threads
from agents.policy import VINPolicy
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import CleanRuns, clean_runs, rollout_outcomes, summarize
from attacks.scoring import DEFAULT_OMEGA3, DEFAULT_THETA1, DEFAULT_THETA2
from attacks.search import DEFAULT_TRIES, first_success, oracle
from attacks.statistics import paired_test, wilson_interval
from attacks.strategies import STRATEGIES, STRATEGY_LABELS, AttackParams, choose_cells, strategy_stream
from gridnav_env.generation import check_size
from gridnav_env.planners import Planner, PredictPlanner
from gridnav_env.storage import atomic_path, write_json_atomic, write_text_atomic

from .protocol import MapProtocol

AGENTS = ("vin", "ppo", "dqn")

ATTACKER_LABELS = {"own": "own path (white-box)", "vin": "VIN's path (transfer)"}


RESULTS_VERSION = 1


@dataclass
class RobustnessConfig:
    """Settings of ``gridnav robustness``.

    Attributes:
        agents: among ``"vin"``, ``"ppo"``, ``"dqn"``.
        n_values: numbers of added obstacles.
        strategies: strategies of :data:`attacks.strategies.STRATEGIES`.
        size: map side.
        maps: held-out maps of the experiment's protocol (:class:`gridnav.protocol.MapProtocol`), at most 10,000.
        transfer: also attack PPO and DQN with cells chosen on the VIN's path.
        seed: seeds the strategies' random choices.
        top_k, theta1, theta2, omega3: the scorer's settings (Table 1's defaults).
        vin, ppo, dqn: model files; ``None`` loads the shipped ones.
        out_dir: output directory.
        figure: draw ``robustness.png``.
        progress: a progress bar over the rows.
        oracle_maps: run the exhaustive one-obstacle oracle against every agent on the first this many
            maps that all agents solve clean (0: off): the vulnerability that exists, whatever the strategy.
        threads: torch threads during the study (``None``: unchanged); one is
            far faster for the small batches here on a busy 2-core machine.
    """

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

    def validate(self) -> None:
        if not self.agents or len(set(self.agents)) != len(self.agents) or any(a not in AGENTS for a in self.agents):
            raise ValueError(f"agents must be distinct names among {list(AGENTS)}, got {list(self.agents)!r}")
        if not self.n_values or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in self.n_values):
            raise ValueError(f"n_values must be positive ints, got {self.n_values!r}")
        if not self.strategies or any(s not in STRATEGIES for s in self.strategies):
            raise ValueError(f"strategies must be among {sorted(STRATEGIES)}, got {list(self.strategies)!r}")
        check_size(self.size)
        held_out = self.protocol().held_out_count
        if isinstance(self.maps, bool) or not isinstance(self.maps, int) or not 1 <= self.maps <= held_out:
            raise ValueError(f"maps must be an int in [1, {held_out}] (the held-out half), got {self.maps!r}")
        if isinstance(self.oracle_maps, bool) or not isinstance(self.oracle_maps, int) or self.oracle_maps < 0:
            raise ValueError(f"oracle_maps must be a non-negative int (0: no oracle), got {self.oracle_maps!r}")
        self.params()

    def protocol(self) -> MapProtocol:
        return MapProtocol(size=self.size)

    def params(self) -> AttackParams:
        return AttackParams(top_k=self.top_k, theta1=self.theta1, theta2=self.theta2, omega3=self.omega3)

    def attackers(self, agent: str) -> list[str]:
        """The attacker paths used against ``agent``."""
        return ["own"] + (["vin"] if self.transfer and agent != "vin" else [])


def load_agent(name: str, size: int, path: str | None = None) -> Planner:
    """The planner called ``name``: a ``VINPolicy``, or an SB3 model as a ``PredictPlanner``.

    Raises:
        FileNotFoundError: no such file, or nothing shipped; the message names the file and the option.
    """
    if name == "vin":
        try:
            return VINPolicy.load(path, size=size) if path else VINPolicy.pretrained(size)
        except FileNotFoundError as exc:
            raise FileNotFoundError(f"{exc} (pass a VIN checkpoint with --vin PATH)") from None
    if name in ("ppo", "dqn"):
        try:
            model = load_baseline_file(name, path, size=size) if path else load_baseline(name, size)
        except FileNotFoundError as exc:
            raise FileNotFoundError(f"{exc} (pass a model with --{name} PATH)") from None
        return PredictPlanner(model)
    raise ValueError(f"agent must be one of {list(AGENTS)}, got {name!r}")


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
    attacked = clean.subset(idx)
    per_map = rollout_outcomes(policy, attacked, cells[idx])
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
    return row, per_map


def _strategy_id(strategy: str) -> int:
    return strategy_stream(strategy)


def run_robustness(config: RobustnessConfig, log: Callable[[str], None] | None = print) -> dict:
    """Run the study; writes ``robustness.{md,csv,json,png}`` to ``config.out_dir`` and returns the results."""
    config.validate()
    with torch_threads(config.threads):
        return _run(config, log)


def _run(config: RobustnessConfig, log: Callable[[str], None] | None) -> dict:
    started = time.perf_counter()
    need_vin = "vin" in config.agents or (config.transfer and any(a != "vin" for a in config.agents))
    names = [a for a in AGENTS if a in config.agents or (a == "vin" and need_vin)]
    policies = {name: load_agent(name, config.size, getattr(config, name)) for name in names}
    protocol = config.protocol()
    maps = protocol.held_out_maps(config.maps)
    cleans = {name: clean_runs(policy, maps) for name, policy in policies.items()}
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

    rows, outcomes = [], []
    units = [(agent, attacker, strategy, n) for agent in config.agents for attacker in config.attackers(agent)
             for strategy in config.strategies for n in config.n_values]
    for agent, attacker, strategy, n in tqdm(units, desc="robustness", unit="row", disable=not config.progress):
        path_of = agent if attacker == "own" else "vin"
        t0 = time.perf_counter()
        cells, ok = cells_for(path_of, strategy, n)
        row, per_map = attack_row(policies[agent], cleans[agent], cells, ok)
        row.update(agent=agent, attacker=attacker, strategy=strategy, n=int(n), seconds=time.perf_counter() - t0)
        rows.append(row)
        outcomes.append((ok, per_map))
        if log is not None:
            log(_row_line(row))
    results = {
        "results_version": RESULTS_VERSION,
        "config": {**{k: v for k, v in asdict(config).items() if k != "progress"}, "agents": list(config.agents),
                   "n_values": list(config.n_values),
                   "strategies": list(config.strategies)},
        "maps": protocol.describe_held_out(config.maps),
        "clean": {name: {"success": float(c.reached.mean()), "maps": int(len(c.steps))} for name, c in cleans.items()},
        "rows": rows,
        "common": common_maps_view(list(config.agents), cleans, rows, outcomes),
        "oracle": oracle_view(list(config.agents), policies, cleans, config.oracle_maps, log),
        "seconds": time.perf_counter() - started,
    }
    out_dir = Path(config.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "robustness.json", _json_ready(results))
    write_text_atomic(out_dir / "robustness.csv", table_csv(results))
    write_text_atomic(out_dir / "robustness.md", "\n\n".join(
        part for part in (format_table(results), format_common_table(results), format_oracle_table(results)) if part
    ) + "\n")
    if config.figure:
        draw_chart(results, out_dir / "robustness.png")
    if log is not None:
        log(format_table(results))
        log(format_common_table(results))
        log(f"wrote robustness.md, .csv, .json{', .png' if config.figure else ''} to {out_dir} "
            f"in {results['seconds']:.1f} s")
    return results


def oracle_view(
    agents: list[str], policies: dict[str, Planner], cleans: dict[str, CleanRuns], maps: int,
    log: Callable[[str], None] | None = None,
) -> dict | None:
    """The exhaustive one-obstacle oracle against each agent on the first ``maps`` maps all of them solve clean.

    Every candidate cell of a map (free, off that agent's own clean path, not start or goal) is tried alone
    (:func:`attacks.search.oracle`); a map counts as fooled when any cell fools the agent. Returns None when
    ``maps`` is 0, else per agent the success under both criteria with Wilson intervals and the queries per
    map, and McNemar's exact test between every two agents on the same maps. Each agent's ``learned``
    entry is the shipped learned detector's top 5 tried one at a time on the same maps (a transfer attack
    against PPO and DQN: the detector was trained against the VIN).
    """
    if maps <= 0:
        return None
    detector = VulnerabilityDetector.pretrained(next(iter(cleans.values())).maps.size)
    solved_all = np.logical_and.reduce([cleans[a].reached for a in agents])
    idx = np.flatnonzero(solved_all)[:maps]
    per_agent, fooled = {}, {}
    for agent in agents:
        t0 = time.perf_counter()
        clean = cleans[agent].subset(idx)
        result = oracle(policies[agent], clean)
        summary = summarize(clean, result, queries=float(result["queries"].mean()))
        summary["seconds"] = time.perf_counter() - t0
        per_agent[agent] = summary
        fooled[agent] = result
        # The learned detector (trained against the shipped VIN) on the same maps: its top cells against
        # this agent's own clean path, tried one at a time.
        found = first_success(policies[agent], clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES))
        summary["learned"] = summarize(clean, found, queries=float(found["queries"].mean()))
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


def format_table(results: dict) -> str:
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


def table_csv(results: dict) -> str:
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
    "AGENTS", "RobustnessConfig", "attack_rate", "attack_row", "choose_on_paths", "common_maps_view", "common_rate",
    "draw_chart", "format_common_table", "format_table",
    "load_agent", "run_robustness", "table_csv",
]
