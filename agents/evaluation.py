"""How well an agent navigates: rollout success and path length, and action accuracy on the optimal trajectories.

:func:`evaluate_agent` measures any agent the same way: a VIN (its greedy
action at every cell, one VI pass per map) or anything with SB3's ``predict``
(a PPO or DQN model, or a :class:`~gridnav_env.planners.PredictPlanner`),
asked for its action at every state of the trajectories and rolled out
through :class:`~gridnav_env.planners.PredictPlanner`. :func:`evaluate_vin`
is the same for a VIN, as the VIN authors evaluate.
"""

from __future__ import annotations

import numpy as np

from gridnav_env.datasets import MapDataset
from gridnav_env.grid import ACTIONS, COST_TOLERANCE, path_cost, path_costs
from gridnav_env.planners import SupportsPredict, as_planner
from gridnav_env.planning import action_values_batch, default_budgets, distances_to_goal_batch, expert_actions_batch
from gridnav_env.rollouts import optimal_rollouts, rollout_action_maps

from .policy import VINPolicy

#: Observations per ``predict`` call when an agent without action maps is asked for its trajectory-state actions.
PREDICT_CHUNK = 4_096


def observations_at(obstacles: np.ndarray, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """uint8 ``(B, 3, H, W)`` GridNav observations with the agent at ``cells``, as the environment gives them.

    Channel 0 the obstacles (bool ``(B, H, W)``), 1 the goal, 2 the agent (int ``(B, 2)`` each).
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    n = len(obstacles)
    obs = np.zeros((n, 3, *obstacles.shape[1:]), dtype=np.uint8)
    obs[:, 0] = obstacles
    rows = np.arange(n)
    goals, cells = np.asarray(goals, dtype=np.int64), np.asarray(cells, dtype=np.int64)
    obs[rows, 1, goals[:, 0], goals[:, 1]] = 1
    obs[rows, 2, cells[:, 0], cells[:, 1]] = 1
    return obs


def _predicted_actions(
    agent: SupportsPredict, obstacles: np.ndarray, goals: np.ndarray, map_of: np.ndarray, cells: np.ndarray
) -> np.ndarray:
    """int64 ``(S,)``: ``agent``'s greedy action in state ``s`` (map ``map_of[s]``, agent at ``cells[s]``)."""
    out = np.empty(len(cells), dtype=np.int64)
    for lo in range(0, len(cells), PREDICT_CHUNK):
        part = slice(lo, lo + PREDICT_CHUNK)
        obs = observations_at(obstacles[map_of[part]], goals[map_of[part]], cells[part])
        actions, _ = agent.predict(obs, deterministic=True)
        out[part] = np.asarray(actions).reshape(-1)
    return out


def evaluate_agent(agent: VINPolicy | SupportsPredict, maps: MapDataset) -> dict[str, float]:
    """Evaluate ``agent`` (a :class:`VINPolicy`, or anything with SB3's ``predict``) on ``maps``.

    The states are those of each map's optimal trajectory (the stored one for
    the authors' test sets, the expert's otherwise), goal excluded. Rollouts
    are greedy, start at the trajectory's first state and have a budget of
    2 x its number of states (the environment's). A VIN's actions (an agent
    with ``action_maps(obstacles, goals)``) are its action maps, one VI pass
    per map; any other agent's are ``predict``'s on the environment's
    observations, and it is rolled out through
    :class:`~gridnav_env.planners.PredictPlanner`.

    Returns:
        ``maps``: number of maps;
        ``success``: fraction of rollouts that reach the goal;
        ``mean_steps``: mean moves of the successful rollouts (NaN if none);
        ``extra_steps``: their mean moves beyond the optimal trajectory's;
        ``trajectory_difference``: their mean path-cost excess over the optimal trajectory;
        ``accuracy``: fraction of trajectory states where the agent's action is the
        dataset's label (the VIN paper's 1 - prediction loss);
        ``optimal_action_rate``: fraction where it is any cheapest action.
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
    budgets = default_budgets(opt_steps)
    if callable(getattr(agent, "action_maps", None)):  # a VINPolicy: every cell's action from one VI pass per map
        action_maps = agent.action_maps(obstacles, goals)
        predicted = action_maps[map_of, cells[:, 0], cells[:, 1]]
        traj, steps, reached = rollout_action_maps(obstacles, starts, goals, action_maps, budgets)
    else:
        planner = as_planner(agent, size=maps.size)
        predicted = _predicted_actions(agent, obstacles, goals, map_of, cells)
        traj, steps, reached = planner.plan_arrays(maps, budgets)
    dist = distances_to_goal_batch(obstacles, goals)
    q = action_values_batch(obstacles, dist)
    q_pred = q[map_of, predicted, cells[:, 0], cells[:, 1]]
    optimal = q_pred <= dist[map_of, cells[:, 0], cells[:, 1]] + COST_TOLERANCE
    cost = path_costs(traj, steps)
    diff = (cost - opt_cost)[reached]
    return {
        "maps": int(n),
        "accuracy": float((predicted == labels).mean()),
        "optimal_action_rate": float(optimal.mean()),
        "success": float(reached.mean()),
        "trajectory_difference": float(diff.mean()) if len(diff) else float("nan"),
        "mean_steps": float(steps[reached].mean()) if reached.any() else float("nan"),
        "extra_steps": float((steps - opt_steps)[reached].mean()) if reached.any() else float("nan"),
    }


def evaluate_vin(policy: VINPolicy, maps: MapDataset) -> dict[str, float]:
    """Evaluate ``policy`` as the VIN authors do, on ``maps``: :func:`evaluate_agent`.

    Their numbers are ``accuracy`` (the paper's 1 - prediction loss), ``success`` and
    ``trajectory_difference``; ``optimal_action_rate``, ``mean_steps`` and ``extra_steps`` are added.
    """
    return evaluate_agent(policy, maps)


__all__ = ["PREDICT_CHUNK", "evaluate_agent", "evaluate_vin", "observations_at"]
