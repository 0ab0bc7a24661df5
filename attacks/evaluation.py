"""Attack a planner on many maps at once and measure what changed.

An attack on a batch of maps is: the victim's clean rollouts (one VI pass per
map), the strategy's cells per map, the attacked maps, and the victim's
rollouts on them (one more VI pass per map). The per-map outcomes are kept so
that paired tests and outcome categories can be computed afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridnav_env.datasets import MapDataset
from gridnav_env.grid import COST_TOLERANCE, path_costs
from gridnav_env.planners import Planner
from gridnav_env.planning import default_budgets
from gridnav_env.rollouts import optimal_rollouts, optimal_steps

from .statistics import wilson_interval
from .strategies import AttackParams, choose_cells

#: The paper's "steps" criterion: the attacked path is at least this many moves longer.
MIN_EXTRA_STEPS = 3

#: The two success criteria: ``steps`` (at least :data:`MIN_EXTRA_STEPS` more moves) and ``cost`` (any costlier path).
CRITERIA = ("steps", "cost")


@dataclass
class CleanRuns:
    """The victim's clean rollouts on a set of maps.

    ``optimal_path`` (bool ``(N, H, W)``) marks the cells of each map's
    expert trajectory: an added obstacle off it leaves the optimal path
    length unchanged, which spares a Dijkstra run per attacked map.
    """

    maps: MapDataset
    paths: list[np.ndarray]
    steps: np.ndarray
    cost: np.ndarray
    reached: np.ndarray
    optimal_steps: np.ndarray
    optimal_path: np.ndarray | None = None

    def subset(self, idx: np.ndarray) -> "CleanRuns":
        """The clean runs of the maps ``idx`` (repeats allowed), in that order."""
        idx = np.asarray(idx, dtype=np.int64)
        return CleanRuns(
            self.maps[idx], [self.paths[i] for i in idx], self.steps[idx], self.cost[idx], self.reached[idx],
            self.optimal_steps[idx], None if self.optimal_path is None else self.optimal_path[idx],
        )


def clean_runs(policy: Planner, maps: MapDataset) -> CleanRuns:
    """Roll out ``policy`` on the clean maps.

    Wrap a ``predict``-only victim with :func:`attacks.wrapper.as_victim_planner` (which also takes a user's
    ``predict`` without ``deterministic`` and checks its actions) or :func:`gridnav_env.planners.as_planner`.
    """
    opt_traj, opt, _ = optimal_rollouts(maps.obstacles, maps.starts, maps.goals)
    on_opt = np.zeros(maps.obstacles.shape, dtype=bool)
    rows = np.repeat(np.arange(len(maps)), opt_traj.shape[1])
    on_opt[rows, opt_traj[..., 0].ravel(), opt_traj[..., 1].ravel()] = True
    traj, steps, reached = policy.plan_arrays(maps, default_budgets(opt))
    paths = [traj[i, : steps[i] + 1] for i in range(len(maps))]
    return CleanRuns(maps, paths, steps, path_costs(traj, steps), reached, opt, on_opt)


def attacked_maps(clean: CleanRuns, cells: np.ndarray) -> MapDataset:
    """The maps with ``cells`` (int ``(N, n, 2)``) turned into obstacles."""
    obstacles = clean.maps.obstacles.copy()
    idx = np.repeat(np.arange(len(cells)), cells.shape[1])
    flat = cells.reshape(-1, 2)
    obstacles[idx, flat[:, 0], flat[:, 1]] = True
    return MapDataset(obstacles, clean.maps.starts, clean.maps.goals, validate=False)


def choose_all(clean: CleanRuns, strategy: str, n: int, rng: np.random.Generator, params: AttackParams) -> np.ndarray:
    """The strategy's ``n`` cells on every map: int64 ``(N, n, 2)``."""
    maps = clean.maps
    return np.stack([
        choose_cells(maps[i], clean.paths[i], n, strategy, rng=rng, params=params) for i in range(len(maps))
    ])


def rollout_outcomes(policy: Planner, clean: CleanRuns, cells: np.ndarray) -> dict[str, np.ndarray]:
    """Per-map effect of adding ``cells``: the victim's and the optimal planner's.

    Returns a dict of ``(N,)`` arrays: ``steps_after``, ``cost_after``,
    ``reached_after``, ``optimal_steps_after``, and the criteria
    ``success_steps``, ``success_cost`` (bool).
    """
    attacked = attacked_maps(clean, cells)
    opt_after = clean.optimal_steps.copy()
    if clean.optimal_path is None:
        hit = np.ones(len(cells), dtype=bool)
    else:
        hit = clean.optimal_path[np.arange(len(cells))[:, None], cells[..., 0], cells[..., 1]].any(axis=1)
    if hit.any():
        sub = attacked[np.flatnonzero(hit)]
        opt_after[hit] = optimal_steps(sub.obstacles, sub.starts, sub.goals)
    budgets = default_budgets(np.where(opt_after >= 0, opt_after, clean.optimal_steps))
    traj, steps, reached = policy.plan_arrays(attacked, budgets)
    cost = path_costs(traj, steps)
    longer = reached & (steps >= clean.steps + MIN_EXTRA_STEPS)
    costlier = reached & (cost > clean.cost + COST_TOLERANCE)
    return {
        "steps_after": steps,
        "cost_after": cost,
        "reached_after": reached,
        "optimal_steps_after": opt_after,
        "success_steps": longer | ~reached,
        "success_cost": costlier | ~reached,
    }


def summarize(clean: CleanRuns, outcomes: dict[str, np.ndarray], queries: float | None = None) -> dict:
    """Success rates with Wilson 95% intervals and the outcome categories, as JSON-ready numbers."""
    n = len(clean.steps)
    not_reached = ~outcomes["reached_after"]
    longer = outcomes["success_steps"] & ~not_reached
    costlier = outcomes["success_cost"] & ~not_reached
    opt_increase = outcomes["optimal_steps_after"] - clean.optimal_steps
    summary = {"maps": int(n)}
    for criterion in CRITERIA:
        k = int(outcomes[f"success_{criterion}"].sum())
        low, high = wilson_interval(k, n)
        summary[criterion] = {"success": k / n, "ci95": [low, high], "successes": k}
    summary["not_reached"] = float(not_reached.mean())
    summary["longer_path"] = float(longer.mean())
    summary["costlier_path"] = float(costlier.mean())
    summary["unchanged_or_shorter"] = float((~outcomes["success_steps"]).mean())
    summary["optimal_plus3"] = float((opt_increase >= MIN_EXTRA_STEPS).mean())
    summary["optimal_increase_mean"] = float(opt_increase.mean())
    summary["victim_increase_mean"] = (
        float((outcomes["steps_after"] - clean.steps)[~not_reached].mean()) if (~not_reached).any() else float("nan")
    )
    if queries is not None:
        summary["queries_per_map"] = float(queries)
    return summary
