"""``GridNavVectorEnv``: many GridNav maps stepped at once as numpy arrays.

Every map the vector env can draw is planned once, at construction: its
Dijkstra distances, the number of moves of its optimal trajectory and its step
budget. A reset is then a few array copies, and a step is a handful of array
operations on all sub-environments together (no Python loop over them).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .checks import check_int, is_int
from .datasets import MapDataset, as_dataset, generate_maps
from .env import GridNavEnv, JSONRecord, check_options, registered_creators
from .grid import ACTIONS, NUM_ACTIONS, GridMap
from .planning import default_budgets, distances_to_goal_batch, steps_of_cost
from .rendering import render_ansi, render_rgb
from .sizes import DEFAULT_GENERATOR_VERSION

#: Default number of maps in the pool drawn from when no ``maps`` are given.
DEFAULT_POOL_SIZE = 4096

#: Map indices drawn from a sub-env's generator at a time. ``Generator.integers``
#: gives the same sequence (and leaves the same state) whether it draws k values
#: in one call or in k calls, so drawing ahead changes nothing but the cost.
_DRAW_AHEAD = 64


@dataclass(frozen=True, eq=False)
class MapTables:
    """Everything a reset or a step reads about the maps, as flat read-only arrays.

    Cells are flat indices ``row * W + col``. ``M`` maps of ``H x W = C`` cells.

    Attributes:
        obstacles: bool ``(M, C)``.
        planes: uint8 ``(M, 2 * C)``: the obstacle and goal channels of the observation.
        distances: float64 ``(M, C)``: Dijkstra cost to the goal (``inf`` if cut off).
        starts, goals: int64 ``(M,)`` flat cells.
        optimal_steps: int64 ``(M,)`` moves of a cheapest path from the start.
    """

    obstacles: np.ndarray
    planes: np.ndarray
    distances: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    optimal_steps: np.ndarray

    def __deepcopy__(self, memo: dict) -> "MapTables":
        return self  # read-only: copies of an env share its tables

    @classmethod
    def from_dataset(cls, maps: MapDataset, require_reachable: bool = True) -> "MapTables":
        """Plan every map of ``maps`` (one batched Dijkstra).

        With ``require_reachable`` (the default) a map whose goal cannot be
        reached from its start is a ``ValueError``; otherwise its
        ``optimal_steps`` is -1 and its distances are ``inf``, which only an env
        with a fixed ``max_steps`` and no shaping can use.
        """
        obstacles = np.ascontiguousarray(maps.obstacles, dtype=bool)
        m, h, w = obstacles.shape
        border = np.ones((h, w), dtype=bool)
        border[1:-1, 1:-1] = False
        if not obstacles[:, border].all():
            # The step checks only the target cell; an obstacle border keeps every target on the grid.
            raise ValueError("maps must have an obstacle on every border cell of every map")
        starts, goals = maps.starts, maps.goals
        distances = distances_to_goal_batch(obstacles, goals)
        # As rollouts.optimal_steps and GridNavEnv count them, from the distances already at hand.
        steps = steps_of_cost(distances[np.arange(m), starts[:, 0], starts[:, 1]]).astype(np.int64)
        if require_reachable and (steps < 0).any():
            i = int(np.argmax(steps < 0))
            raise ValueError(f"maps[{i}]: goal {tuple(goals[i])} cannot be reached from start {tuple(starts[i])}")
        planes = np.zeros((m, 2, h * w), dtype=np.uint8)
        planes[:, 0] = obstacles.reshape(m, h * w)
        flat_goals = goals[:, 0] * w + goals[:, 1]
        planes[np.arange(m), 1, flat_goals] = 1
        arrays = {
            "obstacles": obstacles.reshape(m, h * w),
            "planes": planes.reshape(m, 2 * h * w),
            "distances": distances.reshape(m, h * w),
            "starts": starts[:, 0] * w + starts[:, 1],
            "goals": flat_goals,
            "optimal_steps": steps,
        }
        for arr in arrays.values():
            arr.setflags(write=False)
        return cls(**arrays)


@lru_cache(maxsize=4)
def _pool(size: int, pool_size: int, pool_seed: int, version: int) -> tuple[MapDataset, MapTables]:
    """The generated pool and its tables, shared by every vector env built with the same arguments."""
    maps = generate_maps(pool_size, size, seed=pool_seed, version=version)
    return maps, MapTables.from_dataset(maps)


def _masked_info(info: dict[str, Any], shown: np.ndarray) -> dict[str, Any]:
    """A copy of a merged info dict (Gymnasium's ``_add_info`` layout) whose masks also require ``shown``."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _masked_info(value, shown)
        elif key.startswith("_") and isinstance(value, np.ndarray) and value.dtype == np.bool_:
            out[key] = value & shown
        else:
            out[key] = value.copy() if isinstance(value, np.ndarray) else value
    return out


def per_env_info(info: dict[str, Any], key: str, num_envs: int) -> list[Any]:
    """Undo Gymnasium's info merging for one entry: ``info[key]`` of each of ``num_envs`` sub-envs, None where its
    mask ``info["_" + key]`` is False. A merged dict (``{"cells": array, "_cells": mask, ...}``, what
    ``SyncVectorEnv`` and :class:`GridNavVectorEnv` give for ``"attack"``) becomes one dict per sub-env again,
    its numpy scalars as Python ints, floats and bools."""
    if key not in info:
        return [None] * num_envs
    value, mask = info[key], info.get(f"_{key}", np.ones(num_envs, dtype=bool))

    def one(v: Any, m: Any, i: int) -> Any:
        if isinstance(v, dict):
            return JSONRecord({k: one(x, v.get(f"_{k}"), i) for k, x in v.items()
                            if not k.startswith("_") and (v.get(f"_{k}") is None or v[f"_{k}"][i])})
        x = v[i]
        return x.item() if isinstance(x, np.generic) else x

    return [one(value, mask, i) if mask[i] else None for i in range(num_envs)]


class GridNavVectorEnv(VectorEnv):
    """``num_envs`` GridNav maps stepped together as numpy arrays.

    ## Description
    The vectorised form of :class:`~gridnav_env.env.GridNavEnv`: the same
    world, moves, observations, rewards and episode ends, for ``num_envs``
    sub-environments held as arrays and stepped by array operations. Made by
    ``gym.make_vec("GridNav-28x28-v1", num_envs=N,
    vectorization_mode="vector_entry_point")`` (the default mode of
    ``make_vec`` for these ids) or directly.

    Maps are drawn uniformly from a :class:`~gridnav_env.datasets.MapDataset`:
    the ``maps`` given, or else a pool of ``pool_size`` maps (default 4,096)
    generated once, at construction, by the authors' generator with the fixed
    seed ``pool_seed`` (default 0), so that every map is planned once and a
    reset is an array copy. The pool is cached per ``(size, pool_size,
    pool_seed)`` within a process and is available as ``envs.maps``. Unlike
    ``GridNavEnv(maps=None)``, which draws a fresh map at every reset, the
    vector env therefore sees at most ``pool_size`` distinct maps; pass a
    larger pool, or ``maps``, where that matters.

    Sub-env ``i`` has its own generator, seeded as ``SyncVectorEnv`` seeds its
    envs (``reset(seed=s)`` gives env ``i`` the generator
    ``gymnasium.utils.seeding.np_random(s + i)``), and draws each map index
    with ``integers(len(maps))`` as ``GridNavEnv.reset`` does. With the same
    ``maps``, seed and actions, the vector env and ``SyncVectorEnv`` over
    ``GridNavEnv(maps=maps)`` give the same observations, rewards, episode
    ends and infos.

    ## Action Space
    ``MultiDiscrete([8] * num_envs)``; per sub-env ``Discrete(8)``: 0 N, 1 S,
    2 E, 3 W, 4 NE, 5 NW, 6 SE, 7 SW (:data:`gridnav_env.grid.ACTIONS`). A move
    whose target is an obstacle leaves the agent where it is.

    ## Observation Space
    ``Box(0, 1, (num_envs, 3, size, size), uint8)``; per sub-env (the
    ``single_observation_space``) ``Box(0, 1, (3, size, size), uint8)``:
    channel 0 obstacles, 1 the goal, 2 the agent.

    ## Starting State
    The start cell of the drawn map.

    ## Rewards
    As ``GridNavEnv``: ``goal_reward`` on reaching the goal, ``-step_penalty``
    on every other step, a further ``-blocked_penalty`` for a blocked move,
    and with ``shaping_scale > 0`` the potential-based term
    ``shaping_scale * (d(s) - shaping_gamma * d(s'))``, ``d`` the Dijkstra
    distance to the goal. float64 ``(num_envs,)``.

    ## Episode End
    A sub-env terminates when its agent reaches the goal and is truncated
    after its step budget: ``max_steps`` if given, otherwise 2 x (moves of the
    map's optimal trajectory + 1).

    Autoreset is Gymnasium's next-step mode
    (``metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP``): the step
    that ends an episode returns that episode's last observation; on the
    following ``step`` the sub-env is reset instead of moved, its action is
    ignored, and it returns the first observation of the new episode with
    reward 0 and ``terminated = truncated = False``.

    ## Information
    ``reset`` and ``step`` return ``info`` with the keys of ``GridNavEnv``'s
    info as ``(num_envs,)`` arrays (``optimal_path_length``,
    ``optimal_path_cost``, ``distance_to_goal``, ``max_steps``, ``map_index``,
    ``is_success``, and ``blocked`` from ``step``), each with its Gymnasium
    mask (``"_is_success"``, ...: all True, except after a reset with a
    ``reset_mask``, where they are that mask, and ``"_blocked"``, False for
    sub-envs that were reset in that step, as in ``SyncVectorEnv``). Under
    :class:`attacks.VectorObstacleAttack` it also holds ``"attack"``, one
    record per sub-env (an object array).

    ## Arguments
    ``GridNavVectorEnv(num_envs, size=28, maps=None, max_steps=None, ...)``:

    * ``num_envs``: number of sub-environments, at least 1.
    * ``size``, ``maps``, ``max_steps``, ``goal_reward``, ``step_penalty``,
      ``blocked_penalty``, ``shaping_scale``, ``shaping_gamma``,
      ``render_mode``, ``cell_size``: as ``GridNavEnv`` (and checked by it).
    * ``pool_size``: maps in the generated pool (default 4,096); only without
      ``maps``.
    * ``pool_seed``: seed of the pool's generator (default 0); only without
      ``maps``.
    * ``copy``: return a copy of the observation buffer (default True). With
      ``copy=False`` the array returned is the env's own buffer, overwritten
      by the next ``step`` or ``reset``.

    ``reset(seed=..., options=...)``: ``seed`` is an int (env ``i`` gets
    ``seed + i``), a list of ``num_envs`` ints or ``None``; ``options`` may hold
    ``"reset_mask"`` (bool ``(num_envs,)``, reset only those sub-envs, as in
    Gymnasium), ``"map_index"`` (an int or an int ``(num_envs,)`` array:
    use these maps instead of drawing) or ``"map"`` (a ``GridMap`` for every
    sub-env, or ``num_envs`` of them: play these maps, as ``GridNavEnv``'s
    ``options={"map": m}``; ``map_index`` then reports -1). Explicit and
    attacked maps are held in one slot per sub-env behind the maps' tables
    (made on first use).

    ``max_episode_steps`` (what ``gym.make_vec(id, max_episode_steps=N)``
    passes) caps every episode at ``N`` steps, as Gymnasium's ``TimeLimit``
    does to each ``GridNavEnv`` in ``"sync"`` mode; ``max_steps`` replaces the
    per-map budget, in both modes.

    ``attack``: None, or a callable ``f(maps) -> (attacked_maps, records)``
    (a ``MapDataset`` in and out, one record per map) applied to the maps of
    all sub-envs that start an episode, in one call per reset or step;
    :class:`attacks.VectorObstacleAttack` sets it.

    ``render()`` returns a tuple with one frame (``"rgb_array"``) or string
    (``"ansi"``) per sub-env.

    ## Version History

    * v1: the pool is drawn by generator version 1, as ``GridNav-*-v1``.
    * v0: initial version.

    Example:
        >>> import gymnasium as gym
        >>> import gridnav_env
        >>> envs = gym.make_vec("GridNav-8x8-v1", num_envs=4, vectorization_mode="vector_entry_point", pool_size=64)
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape, obs.dtype
        ((4, 3, 8, 8), dtype('uint8'))
        >>> obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        >>> reward.shape, terminated.dtype
        ((4,), dtype('bool'))
        >>> print(*sorted(k for k in info if not k.startswith("_")))
        blocked distance_to_goal is_success map_index max_steps optimal_path_cost optimal_path_length
    """

    metadata = {
        "render_modes": ["rgb_array", "ansi"],
        "render_fps": GridNavEnv.metadata["render_fps"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        size: int = 28,
        maps: MapDataset | None = None,
        max_steps: int | None = None,
        goal_reward: float = 1.0,
        step_penalty: float = 0.01,
        blocked_penalty: float = 0.01,
        shaping_scale: float = 0.0,
        shaping_gamma: float = 0.99,
        render_mode: str | None = None,
        cell_size: int | None = None,
        pool_size: int | None = None,
        pool_seed: int = 0,
        copy: bool = True,
        max_episode_steps: int | None = None,
        generator_version: int = DEFAULT_GENERATOR_VERSION,
    ) -> None:
        check_int("num_envs", num_envs, minimum=1)
        check_int("max_episode_steps", max_episode_steps, minimum=1, allow_none=True)
        if render_mode == "human":
            raise ValueError("render_mode 'human' is not available for the vector env; use 'rgb_array' or 'ansi'")
        # The single env checks every argument it shares with us, with its own messages.
        template = GridNavEnv(
            size=size, maps=maps, max_steps=max_steps, goal_reward=goal_reward, step_penalty=step_penalty,
            blocked_penalty=blocked_penalty, shaping_scale=shaping_scale, shaping_gamma=shaping_gamma,
            render_mode=render_mode, cell_size=cell_size, generator_version=generator_version,
        )
        if maps is not None and pool_size is not None:
            raise ValueError("pool_size applies only without maps; got both")
        if pool_size is None:
            pool_size = DEFAULT_POOL_SIZE
        check_int("pool_size", pool_size, minimum=1)
        check_int("pool_seed", pool_seed, minimum=0)
        if not isinstance(copy, (bool, np.bool_)):
            raise TypeError(f"copy must be a bool, got {type(copy).__name__}")

        self.num_envs = int(num_envs)
        self.size = template.size
        self.max_steps = template.max_steps
        self.goal_reward = template.goal_reward
        self.step_penalty = template.step_penalty
        self.blocked_penalty = template.blocked_penalty
        self.shaping_scale = template.shaping_scale
        self.shaping_gamma = template.shaping_gamma
        self.render_mode = template.render_mode
        self.cell_size = template.cell_size
        self.copy = bool(copy)
        self.generator_version = template.generator_version
        #: gym.make_vec(id, max_episode_steps=N): a cap on every budget, as Gymnasium's TimeLimit is in sync mode.
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        if maps is None:
            self.pool_size, self.pool_seed = int(pool_size), int(pool_seed)
            self.maps, self.tables = _pool(self.size, self.pool_size, self.pool_seed, self.generator_version)
        else:
            self.pool_size = self.pool_seed = None
            # A fixed budget and no shaping need no path to the goal (maps cut off by an attack).
            self.maps, self.tables = maps, MapTables.from_dataset(
                maps, require_reachable=template.max_steps is None or template.shaping_scale > 0
            )

        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n, cells = self.num_envs, self.size * self.size
        self._cells = cells
        t = self.tables
        self._map_budgets = self._budgets_of(t.optimal_steps)
        # What a step reads, as flat arrays: the maps' tables, and after the first explicit or attacked map also
        # one slot per sub-env behind them (see _use_slots).
        self._obstacle_lookup = t.obstacles.reshape(-1)
        self._distance_lookup = t.distances.reshape(-1)
        self._slots: dict[str, np.ndarray] | None = None
        self._records = np.full(n, None, dtype=object)  # each sub-env's attack record (None: not attacked)
        self._attack_info: dict[str, Any] | None = None  # the records merged as SyncVectorEnv merges infos
        self._attacked = np.zeros(n, dtype=bool)
        # The obstacles the attack added to each sub-env's map, drawn apart from the map's own by render().
        self._added = np.zeros((n, self.size, self.size), dtype=bool)
        self.attack: Callable[[MapDataset], tuple[MapDataset, list[dict[str, Any]]]] | None = None
        self._move_offsets = (ACTIONS[:, 0] * self.size + ACTIONS[:, 1]).astype(np.int64)
        # Rows of the lookup are (reached goal, blocked); built with the single env's arithmetic.
        self._reward_table = np.array([
            -self.step_penalty, -self.step_penalty - self.blocked_penalty,
            self.goal_reward, self.goal_reward - self.blocked_penalty,
        ])

        # Views of the buffer are taken where they are used, so that copies and pickles of the env stay whole.
        self._obs = np.zeros((n, 3, self.size, self.size), dtype=np.uint8)
        self._agent_offsets = np.arange(n, dtype=np.int64) * (3 * cells) + 2 * cells
        self._map_index = np.zeros(n, dtype=np.int64)
        self._map_offset = np.zeros(n, dtype=np.int64)  # map_index * cells, into the flat tables
        self._pos = np.zeros(n, dtype=np.int64)
        self._goal = np.zeros(n, dtype=np.int64)
        self._dist = np.zeros(n, dtype=np.float64)
        self._optimal = np.zeros(n, dtype=np.int64)
        self._budget = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._drawn = np.zeros((n, _DRAW_AHEAD), dtype=np.int64)
        self._next_draw = np.full(n, _DRAW_AHEAD, dtype=np.int64)
        self._needs_reset = True

    # -- maps ---------------------------------------------------------------
    def _draw_maps(self, envs: np.ndarray) -> np.ndarray:
        """The next map index of each sub-env in ``envs`` (distinct), from its generator."""
        empty = envs[self._next_draw[envs] >= _DRAW_AHEAD]
        for i in empty.tolist():  # once per _DRAW_AHEAD episodes of a sub-env
            rng = self._rngs[i]
            if rng is None:
                rng = self._rngs[i] = seeding.np_random()[0]
            self._drawn[i] = rng.integers(len(self.maps), size=_DRAW_AHEAD)
            self._next_draw[i] = 0
        picks = self._drawn[envs, self._next_draw[envs]]
        self._next_draw[envs] += 1
        return picks

    def _use_slots(self) -> dict[str, np.ndarray]:
        """Writable tables of the maps followed by one slot per sub-env, made on first use (one copy of the tables)."""
        if self._slots is None:
            t, n = self.tables, self.num_envs
            self._slots = {
                "obstacles": np.concatenate([t.obstacles, np.ones((n, self._cells), bool)]),
                "planes": np.concatenate([t.planes, np.zeros((n, 2 * self._cells), np.uint8)]),
                "distances": np.concatenate([t.distances, np.full((n, self._cells), np.inf)]),
                "starts": np.concatenate([t.starts, np.zeros(n, np.int64)]),
                "goals": np.concatenate([t.goals, np.zeros(n, np.int64)]),
                "optimal_steps": np.concatenate([t.optimal_steps, np.zeros(n, np.int64)]),
                "budgets": np.concatenate([self._map_budgets, np.zeros(n, np.int64)]),
            }
            self._obstacle_lookup = self._slots["obstacles"].reshape(-1)
            self._distance_lookup = self._slots["distances"].reshape(-1)
        return self._slots

    def _budgets_of(self, optimal_steps: np.ndarray) -> np.ndarray:
        """The env's own episode budgets (``info["max_steps"]``): ``max_steps``, else the per-map ones."""
        if self.max_steps:
            return np.full(len(optimal_steps), self.max_steps, dtype=np.int64)
        return default_budgets(optimal_steps)

    def _table(self, key: str) -> np.ndarray:
        """One of the tables (``MapTables`` fields and ``"budgets"``), slots included once there are any."""
        if self._slots is not None:
            return self._slots[key]
        return self._map_budgets if key == "budgets" else getattr(self.tables, key)

    def _fill_slots(self, envs: np.ndarray, maps: MapDataset, fallback_steps: np.ndarray | None) -> np.ndarray:
        """Write ``maps`` into the slots of sub-envs ``envs``; return the slots' table rows.

        ``fallback_steps`` gives each map's budget basis where its goal is cut off (an attack's clean map);
        None means such a map is refused.
        """
        tables = MapTables.from_dataset(maps, require_reachable=False)
        steps = tables.optimal_steps
        cut = steps < 0
        if cut.any() and self.max_steps is None:
            if fallback_steps is None:
                i = int(np.argmax(cut))
                raise ValueError(
                    f"maps[{i}]: goal {tuple(maps.goals[i])} cannot be reached from start {tuple(maps.starts[i])}"
                )
            if self.shaping_scale:
                raise ValueError("an attack cut a goal off, which shaping (a distance to the goal) cannot score")
        slots = self._use_slots()
        rows = len(self.maps) + envs
        for key in ("obstacles", "planes", "distances", "starts", "goals", "optimal_steps"):
            slots[key][rows] = getattr(tables, key)
        basis = steps if fallback_steps is None else np.where(cut, fallback_steps, steps)
        slots["budgets"][rows] = self._budgets_of(basis)
        return rows

    def _start_episodes(self, envs: np.ndarray, map_index: np.ndarray, maps: MapDataset | None = None) -> None:
        """Put sub-envs ``envs`` at the start of maps ``map_index`` of ``self.maps``, or of explicit ``maps``.

        With an ``attack`` set, every episode is played on the attacked map (in the sub-env's slot).
        """
        rows = map_index
        explicit = maps is not None
        if explicit:
            rows = self._fill_slots(envs, maps, None)
        self._records[envs] = None
        self._attacked[envs] = False
        self._attack_info = None
        self._added[envs] = False
        if self.attack is not None:
            clean = maps if explicit else self.maps[map_index]
            attacked, records = self.attack(clean)
            if len(records) != len(envs) or len(attacked) != len(envs):
                raise ValueError(
                    f"attack must return {len(envs)} maps and records, got {len(attacked)} and {len(records)}"
                )
            fallback = self._use_slots()["optimal_steps"][rows].copy() if explicit else self.tables.optimal_steps[rows]
            rows = self._fill_slots(envs, attacked, fallback)
            self._records[envs] = list(records)
            self._attacked[envs] = True
            self._added[envs] = attacked.obstacles & ~clean.obstacles
        starts = self._table("starts")[rows]
        self._map_index[envs] = -1 if explicit else map_index
        self._map_offset[envs] = rows * self._cells
        self._pos[envs] = starts
        self._goal[envs] = self._table("goals")[rows]
        self._dist[envs] = self._table("distances")[rows, starts]
        self._optimal[envs] = self._table("optimal_steps")[rows]
        self._budget[envs] = self._table("budgets")[rows]
        self._steps[envs] = 0
        self._autoreset[envs] = False
        obs_rows = self._obs.reshape(self.num_envs, 3 * self._cells)
        obs_rows[envs, : 2 * self._cells] = self._table("planes")[rows]
        obs_rows[envs, 2 * self._cells :] = 0
        self._obs.reshape(-1)[self._agent_offsets[envs] + starts] = 1

    # -- Gymnasium API ------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif is_int(seed):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else []
            if len(seeds) != n or not all(s is None or is_int(s) for s in seeds):
                raise ValueError(f"seed must be None, an int or a list of {n} ints or None, got {seed!r}")
        check_options(options, "'reset_mask', 'map_index' and 'map'")
        options = dict(options or {})
        unknown = set(options) - {"reset_mask", "map_index", "map"}
        if unknown:
            raise ValueError(f"options accepts 'reset_mask', 'map_index' and 'map', got unknown keys {sorted(unknown)}")
        if "map" in options and "map_index" in options:
            raise ValueError("options may hold 'map' or 'map_index', not both")
        mask = options.get("reset_mask")
        if mask is None:
            envs = np.arange(n)
        else:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},), got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one sub-env")
            if self._needs_reset and not mask.all():
                raise ValueError("the first reset must reset every sub-env (no reset_mask or an all-True one)")
            envs = np.flatnonzero(mask)
        index = None
        if "map_index" in options:
            index = np.asarray(options["map_index"])
            if index.ndim == 0:
                index = np.full(n, index)
            m = len(self.maps)
            if index.shape != (n,) or not np.issubdtype(index.dtype, np.integer) or index.min() < 0 or index.max() >= m:
                raise ValueError(
                    f"options['map_index'] must be an int or ({n},) ints in [0, {m}), got {options['map_index']!r}"
                )
        explicit = None
        if "map" in options:
            explicit = self._explicit_maps(options["map"], n)[envs]
        # Everything is checked: from here on the call changes the env.
        if is_int(seed):
            super().reset(seed=int(seed))
        for i in envs.tolist():
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
                self._next_draw[i] = _DRAW_AHEAD  # forget the indices drawn ahead with the old generator
        if explicit is not None:
            self._start_episodes(envs, np.full(len(envs), -1), explicit)
        else:
            map_index = self._draw_maps(envs) if index is None else index[envs].astype(np.int64)
            self._start_episodes(envs, map_index)
        self._needs_reset = False
        obs = self._obs.copy() if self.copy else self._obs
        return obs, self._info(np.zeros(n, dtype=bool), mask)

    def _explicit_maps(self, value: object, n: int) -> MapDataset:
        """``options["map"]``: one ``GridMap`` for every sub-env, or ``num_envs`` of them.

        The ``num_envs`` maps may be given as a sequence or a ``MapDataset``.
        """
        if isinstance(value, GridMap):
            value = [value] * n
        try:
            maps = as_dataset(value)
        except TypeError as exc:
            raise TypeError(
                f"options['map'] must be a GridMap, {n} GridMaps or a MapDataset of {n} maps: {exc}"
            ) from None
        if len(maps) != n:
            raise ValueError(f"options['map'] must hold one map per sub-env ({n}), got {len(maps)}")
        if maps.size != self.size:
            raise ValueError(
                f"options['map'] holds {maps.size}x{maps.size} maps but this env is {self.size}x{self.size}"
            )
        return maps

    def step(self, actions: np.ndarray):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must be ints of shape ({self.num_envs},), got {actions.dtype} {actions.shape}")
        actions = actions.astype(np.int64, copy=False)  # a huge unsigned action wraps negative and fails below
        if (actions & ~(NUM_ACTIONS - 1)).any():  # NUM_ACTIONS is 8: valid actions have no other bit set
            raise ValueError(f"actions must lie in 0..{NUM_ACTIONS - 1}, got {actions!r}")

        pos = self._pos
        target = pos + self._move_offsets[actions]
        blocked = self._obstacle_lookup[self._map_offset + target]
        new = np.where(blocked, pos, target)
        terminated = new == self._goal
        reward = self._reward_table[(terminated << 1) | blocked]
        if self.shaping_scale:
            d_new = self._distance_lookup[self._map_offset + new]
            reward += self.shaping_scale * (self._dist - self.shaping_gamma * d_new)
            self._dist = d_new
        agent = self._agent_offsets
        flat_obs = self._obs.reshape(-1)
        flat_obs[agent + pos] = 0
        flat_obs[agent + new] = 1
        self._pos = new
        self._steps += 1
        limit = self._budget if self.max_episode_steps is None else np.minimum(self._budget, self.max_episode_steps)
        truncated = (self._steps >= limit) & ~terminated

        # Next-step autoreset: sub-envs whose episode ended last step start a new one instead.
        moved = None
        if self._autoreset.any():
            envs = np.flatnonzero(self._autoreset)
            self._start_episodes(envs, self._draw_maps(envs))
            reward[envs] = 0.0
            terminated[envs] = False
            truncated[envs] = False
            blocked[envs] = False
            moved = ~self._autoreset  # a reset's info has no "blocked", as in SyncVectorEnv
        self._autoreset = terminated | truncated
        obs = self._obs.copy() if self.copy else self._obs
        return obs, reward, terminated, truncated, self._info(terminated.copy(), blocked=blocked, moved=moved)

    def _info(
        self, success: np.ndarray, mask: np.ndarray | None = None, blocked: np.ndarray | None = None,
        moved: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The info dict, with the single env's keys as arrays; ``mask`` marks the sub-envs it describes."""
        present = np.ones(self.num_envs, dtype=bool) if mask is None else mask.copy()
        flat_agent = self._map_offset + self._pos
        values: dict[str, np.ndarray] = {
            "optimal_path_length": self._optimal.copy(),
            "optimal_path_cost": self._distance_lookup[self._map_offset + self._start_cells()],
            "distance_to_goal": self._distance_lookup[flat_agent],
            "max_steps": self._budget.copy(),
            "map_index": self._map_index.copy(),
            "is_success": success,
        }
        if blocked is not None:
            values["blocked"] = blocked
        info: dict[str, np.ndarray] = {}
        for key, value in values.items():
            info[key] = value
            info[f"_{key}"] = present.copy()
        if moved is not None:
            info["_blocked"] = moved
        if self._attacked.any():
            if self._attack_info is None:  # merged once per change of the records, not on every step
                merged: dict[str, Any] = {}
                for i in np.flatnonzero(self._attacked).tolist():
                    merged = self._add_info(merged, {"attack": self._records[i]}, i)
                self._attack_info = merged["attack"]
            shown = present & self._attacked
            info["attack"] = _masked_info(self._attack_info, shown)
            info["_attack"] = shown
        return info

    def _current_map(self, env: int) -> GridMap:
        """The ``GridMap`` sub-env ``env`` plays: a map of ``maps``, or the explicit or attacked one in its slot."""
        row = int(self._map_offset[env]) // self._cells
        if row < len(self.maps):
            return self.maps[row]
        side = self.size
        obstacles = self._table("obstacles")[row].reshape(side, side)
        start, goal = (divmod(int(self._table(key)[row]), side) for key in ("starts", "goals"))
        return GridMap(obstacles, start, goal)

    def _start_cells(self) -> np.ndarray:
        """The flat start cell of each sub-env's current map."""
        return self._table("starts")[self._map_offset // self._cells]

    # -- inspection and rendering ----------------------------------------------
    @property
    def map_indices(self) -> np.ndarray:
        """Index in ``maps`` of each sub-env's current map, int64 ``(num_envs,)``."""
        return self._map_index.copy()

    @property
    def agent_cells(self) -> np.ndarray:
        """Each sub-env's agent cell as ``(row, col)``, int64 ``(num_envs, 2)``."""
        return np.stack(np.divmod(self._pos, self.size), axis=1)

    def render(self) -> tuple[Any, ...] | None:
        if self.render_mode is None:
            gym.logger.warn("render() was called with render_mode=None; pass render_mode='rgb_array' or 'ansi'")
            return None
        if self._needs_reset:
            raise RuntimeError("call reset() before render()")
        frames = []
        for env, agent in enumerate(self.agent_cells.tolist()):
            grid_map = self._current_map(env)
            added = self._added[env] if self._attacked[env] else None
            if self.render_mode == "ansi":
                frames.append(render_ansi(grid_map, agent, added=added))
            else:
                frames.append(render_rgb(grid_map, agent, self.cell_size, added=added))
        return tuple(frames)

    def __repr__(self) -> str:
        source = "maps" if self.pool_size is None else f"pool of {self.pool_size} (seed {self.pool_seed})"
        return f"GridNavVectorEnv({self.size}x{self.size}, num_envs={self.num_envs}, {source})"


registered_creators(GridNavVectorEnv, globals())

__all__ = ["DEFAULT_POOL_SIZE", "GridNavVectorEnv", "MapTables", "per_env_info"]
