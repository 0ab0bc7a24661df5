"""How well a VIN plans: action accuracy, rollout success and trajectory difference."""

from __future__ import annotations

import numpy as np

from gridnav_env.datasets import MapDataset
from gridnav_env.grid import ACTIONS, COST_TOLERANCE, path_cost, path_costs
from gridnav_env.planning import action_values_batch, default_budgets, distances_to_goal_batch, expert_actions_batch
from gridnav_env.rollouts import optimal_rollouts, rollout_action_maps

from .policy import VINPolicy


def evaluate_vin(policy: VINPolicy, maps: MapDataset) -> dict[str, float]:
    """Evaluate ``policy`` as the VIN authors do, on ``maps``.

    The states are those of each map's optimal trajectory (the stored one for
    the authors' test sets, the expert's otherwise), start excluded from
    nothing and goal excluded. Rollouts start at the trajectory's first state
    with a budget of 2 x its number of states.

    Returns:
        ``accuracy``: fraction of trajectory states where the VIN's action is
        the dataset's label (the paper's 1 - prediction loss);
        ``optimal_action_rate``: fraction where it is any cheapest action;
        ``success``: fraction of rollouts that reach the goal;
        ``trajectory_difference``: mean path-cost excess over the optimal
        trajectory, over the successful rollouts;
        ``maps``: number of maps.
    """
    obstacles, starts, goals = maps.obstacles, maps.starts, maps.goals
    n = len(maps)
    if maps.trajectories is not None:
        states = [t[:-1] for t in maps.trajectories]
        moves = [np.diff(t, axis=0) for t in maps.trajectories]
        lookup = {tuple(a): i for i, a in enumerate(ACTIONS.tolist())}
        labels = np.concatenate([[lookup[tuple(m)] for m in mv] for mv in moves]).astype(np.int64)
        map_of = np.concatenate([np.full(len(s), i) for i, s in enumerate(states)])
        cells = np.concatenate(states)
        opt_steps = np.array([len(t) - 1 for t in maps.trajectories])
        opt_cost = np.array([path_cost(t) for t in maps.trajectories])
    else:
        traj, steps, _ = optimal_rollouts(obstacles, starts, goals)
        valid = np.arange(traj.shape[1] - 1)[None, :] < steps[:, None]
        map_of = np.nonzero(valid)[0]
        cells = traj[:, :-1][valid]
        expert = expert_actions_batch(obstacles, goals)
        labels = expert[map_of, cells[:, 0], cells[:, 1]]
        opt_steps = steps
        opt_cost = path_costs(traj, steps)
    action_maps = policy.action_maps(obstacles, goals)
    predicted = action_maps[map_of, cells[:, 0], cells[:, 1]]
    dist = distances_to_goal_batch(obstacles, goals)
    q = action_values_batch(obstacles, dist)
    q_pred = q[map_of, predicted, cells[:, 0], cells[:, 1]]
    optimal = q_pred <= dist[map_of, cells[:, 0], cells[:, 1]] + COST_TOLERANCE
    traj, steps, reached = rollout_action_maps(obstacles, starts, goals, action_maps, default_budgets(opt_steps))
    cost = path_costs(traj, steps)
    diff = (cost - opt_cost)[reached]
    return {
        "maps": int(n),
        "accuracy": float((predicted == labels).mean()),
        "optimal_action_rate": float(optimal.mean()),
        "success": float(reached.mean()),
        "trajectory_difference": float(diff.mean()) if len(diff) else float("nan"),
    }
