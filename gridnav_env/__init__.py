"""gridnav_env: the VIN authors' grid world, its maps and the ``GridNav`` environments.

Importing the package registers ``GridNav-8x8-v0``, ``GridNav-16x16-v0`` and
``GridNav-28x28-v0`` with Gymnasium. It needs numpy, scipy and gymnasium,
never torch.

>>> import gymnasium as gym
>>> import gridnav_env
>>> env = gym.make("GridNav-8x8-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, obs.dtype
((3, 8, 8), dtype('uint8'))
"""

from gymnasium.envs.registration import register, registry

from .datasets import MapDataset, as_dataset, generate_maps, load_vin_mat, vin_author_test_set
from .env import GridNavEnv
from .generation import AUTHOR_SETTINGS, SUPPORTED_SIZES, GeneratorSettings
from .grid import ACTION_COSTS, ACTION_NAMES, ACTIONS, GridMap, move, path_cost
from .planners import Planner, PredictPlanner, SupportsPredict, as_planner
from .planning import (
    default_budgets,
    distances_to_goal,
    distances_to_goal_batch,
    expert_actions,
    expert_actions_batch,
)
from .rollouts import Rollout, shortest_path
from .vector import GridNavVectorEnv

__version__ = "0.1.0"

for _size in SUPPORTED_SIZES:
    _id = f"GridNav-{_size}x{_size}-v0"
    if _id not in registry:
        register(
            id=_id,
            entry_point="gridnav_env.env:GridNavEnv",
            vector_entry_point="gridnav_env.vector:GridNavVectorEnv",
            kwargs={"size": _size},
        )

__all__ = [
    "ACTIONS", "ACTION_COSTS", "ACTION_NAMES", "AUTHOR_SETTINGS", "GeneratorSettings", "GridMap",
    "GridNavEnv", "GridNavVectorEnv", "MapDataset", "Planner", "PredictPlanner", "Rollout", "SUPPORTED_SIZES",
    "SupportsPredict", "as_dataset", "as_planner", "default_budgets", "distances_to_goal", "distances_to_goal_batch",
    "expert_actions", "expert_actions_batch", "generate_maps", "load_vin_mat", "move",
    "path_cost", "shortest_path", "vin_author_test_set",
]
