"""gridnav_env: the VIN authors' grid world, its maps and the ``GridNav`` environments.

Importing the package registers ``GridNav-8x8-v1``, ``GridNav-16x16-v1`` and
``GridNav-28x28-v1`` with Gymnasium (their maps drawn by generator version 1,
fitted to the authors' test sets), and the ``-v0`` ids of the first generator. It needs numpy, scipy and gymnasium,
never torch. Its other names are imported when first used (:mod:`gridnav_env.exports`).

>>> import gymnasium as gym
>>> import gridnav_env
>>> env = gym.make("GridNav-8x8-v1")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, obs.dtype
((3, 8, 8), dtype('uint8'))
"""

from gymnasium.envs.registration import register, registry

from .exports import lazy_exports
from .sizes import AUTHOR_SETTINGS, GENERATOR_VERSIONS, SUPPORTED_SIZES, GeneratorSettings

#: Where each public name lives; its module is imported when the name is first read (:mod:`gridnav_env.exports`),
#: so that ``import gridnav_env.storage`` or ``gridnav_env.sizes`` loads neither scipy nor numba.
_SOURCES = {
    **dict.fromkeys(["MapDataset", "as_dataset", "generate_maps", "load_vin_mat", "vin_author_test_set"], ".datasets"),
    "GridNavEnv": ".env",
    **dict.fromkeys(["ACTION_COSTS", "ACTION_NAMES", "ACTIONS", "GridMap", "move", "path_cost"], ".grid"),
    **dict.fromkeys(["Planner", "PredictPlanner", "SupportsPredict", "as_planner"], ".planners"),
    **dict.fromkeys(["default_budgets", "distances_to_goal", "distances_to_goal_batch", "expert_actions",
                     "expert_actions_batch"], ".planning"),
    **dict.fromkeys(["Rollout", "shortest_path"], ".rollouts"),
    "GridNavVectorEnv": ".vector",
}
__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)

__version__ = "0.1.0"

# One id per size and generator version (Gymnasium's rule: a changed map distribution is a new version).
for _size in SUPPORTED_SIZES:
    for _version in GENERATOR_VERSIONS:
        _id = f"GridNav-{_size}x{_size}-v{_version}"
        if _id not in registry:
            register(
                id=_id,
                # Each id's own creator (gridnav_env.env.GridNav_8x8_v1, ...) refuses a size= or
                # generator_version= that contradicts the id, then builds GridNavEnv / GridNavVectorEnv.
                entry_point=f"gridnav_env.env:GridNav_{_size}x{_size}_v{_version}",
                vector_entry_point=f"gridnav_env.vector:GridNav_{_size}x{_size}_v{_version}",
                kwargs={"size": _size, "generator_version": _version},
            )

__all__ = [
    "ACTIONS", "ACTION_COSTS", "ACTION_NAMES", "AUTHOR_SETTINGS", "GeneratorSettings", "GridMap",
    "GridNavEnv", "GridNavVectorEnv", "MapDataset", "Planner", "PredictPlanner", "Rollout", "SUPPORTED_SIZES",
    "SupportsPredict", "as_dataset", "as_planner", "default_budgets", "distances_to_goal", "distances_to_goal_batch",
    "expert_actions", "expert_actions_batch", "generate_maps", "load_vin_mat", "move",
    "path_cost", "shortest_path", "vin_author_test_set",
]
