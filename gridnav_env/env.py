"""``GridNavEnv``: the VIN authors' grid world as a Gymnasium environment."""

from __future__ import annotations

import copy
import json
from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .checks import check_int, is_int
from .datasets import MapDataset
from .generation import DEFAULT_GENERATOR_VERSION, sample_problem, settings_for
from .grid import NUM_ACTIONS, GridMap, move_one
from .planning import default_budgets, distances_to_goal, steps_of_cost
from .rendering import default_cell_size, render_ansi, render_rgb
from .sizes import GENERATOR_VERSIONS, SUPPORTED_SIZES


def _json_value(value: Any) -> Any:
    """A JSON-friendly stand-in for a value json cannot write (numpy scalars and arrays, sets, other objects)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (set, frozenset)):
        return sorted(value, key=repr)
    return repr(value)


class JSONRecord(dict):
    """A dict (an attack's ``info["attack"]`` record) whose ``str()`` and ``repr()`` are its JSON text.

    SB3's ``Monitor(info_keywords=("attack",))`` writes a value into its CSV with ``str()``: a plain dict would be
    a Python repr (quotes, tuples, ``True``) that ``json.loads`` cannot read; this one's cell is JSON. It is a
    dict in every other way (equal to a plain dict of the same items, merged by ``SyncVectorEnv`` as one).
    """

    def __repr__(self) -> str:
        return json.dumps(self, default=_json_value)

    __str__ = __repr__


def check_options(options: object, allowed: str = "'map', 'map_index' and 'attack'") -> None:
    """Refuse ``reset(options=...)`` that is neither None nor a dict (Gymnasium's convention): ``TypeError``."""
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"options must be None or a dict (keys {allowed}), got {type(options).__name__} "
                        f"{repr(options)[:80]}")


def registered_id(size: int, version: int) -> str:
    """The Gymnasium id of ``size`` and generator ``version``: ``GridNav-{size}x{size}-v{version}``."""
    return f"GridNav-{size}x{size}-v{version}"


def check_registered_kwargs(env_id: str, size: int, version: int, kwargs: dict[str, Any]) -> None:
    """Refuse a ``size=`` or ``generator_version=`` passed to ``gym.make(env_id, ...)`` (or ``make_vec``) that
    contradicts the id: ``GridNav-8x8-v0`` with ``size=16`` would otherwise be a 16x16 env under the 8x8 id.
    A value equal to the id's is accepted."""
    for name, fixed in (("size", size), ("generator_version", version)):
        if name in kwargs and not (is_int(kwargs[name]) and int(kwargs[name]) == fixed):
            other = {"size": size, "generator_version": version, name: kwargs[name]}
            hint = (f"; use {registered_id(other['size'], other['generator_version'])!r}"
                    if is_int(other["size"]) and is_int(other["generator_version"]) else "")
            raise ValueError(f"{env_id!r} fixes {name}={fixed}, got {name}={kwargs[name]!r}{hint} (the id names the "
                             "map size and generator version)")


class _RegisteredCreator:
    """The entry point of one registered id (``gridnav_env.env:GridNav_8x8_v1`` ...): builds ``factory`` after
    refusing a ``size``/``generator_version`` that contradicts the id (:func:`check_registered_kwargs`)."""

    def __init__(self, factory: Any, size: int, version: int) -> None:
        self.factory, self.size, self.version = factory, size, version
        self.env_id = registered_id(size, version)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        check_registered_kwargs(self.env_id, self.size, self.version, kwargs)
        kwargs.setdefault("size", self.size)
        kwargs.setdefault("generator_version", self.version)
        return self.factory(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<entry point of {self.env_id}: {self.factory.__name__}>"


def registered_creators(factory: Any, namespace: dict[str, Any]) -> None:
    """Define in ``namespace`` (a module's globals) the entry point of every registered id, named
    ``GridNav_{size}x{size}_v{version}``."""
    for size in SUPPORTED_SIZES:
        for version in GENERATOR_VERSIONS:
            namespace[f"GridNav_{size}x{size}_v{version}"] = _RegisteredCreator(factory, size, version)


class GridNavEnv(gym.Env[np.ndarray, np.int64]):
    """Navigate a grid map to its goal, moving in eight directions.

    ## Description
    The grid world of Value Iteration Networks (Tamar et al., 2016): a square
    map of free cells and obstacles (the one-cell border is always obstacle),
    a start and a goal. Maps come from the authors' random generator of
    circles and rectangles, from a :class:`~gridnav_env.datasets.MapDataset`,
    or from ``reset(options={"map": grid_map})``. The observation is the map
    itself, so a policy must plan on every new map.

    ## Action Space
    ``Discrete(8)``: 0 N, 1 S, 2 E, 3 W, 4 NE, 5 NW, 6 SE, 7 SW, moving by
    (row, col) deltas (-1, 0), (1, 0), (0, 1), (0, -1), (-1, 1), (-1, -1),
    (1, 1), (1, -1). If the target cell is an obstacle the agent stays where
    it is (a blocked move); only the target is checked, so a diagonal move
    between two obstacles is allowed.

    ## Observation Space
    ``Box(0, 1, (3, size, size), uint8)``: channel 0 is 1 on obstacles,
    channel 1 is 1 at the goal, channel 2 is 1 at the agent.

    ## Starting State
    The map's start cell: a free cell, not the goal, that can reach the goal.

    ## Rewards
    ``goal_reward`` (default +1) on reaching the goal; ``-step_penalty``
    (default 0.01) on every other step; a further ``-blocked_penalty``
    (default 0.01) when the move is blocked. With ``shaping_scale > 0`` a
    potential-based term ``shaping_scale * (d(s) - shaping_gamma * d(s'))`` is
    added, ``d`` being the Dijkstra distance to the goal; it leaves the
    optimal policies unchanged (Ng et al., 1999).

    ## Episode End
    Terminated when the agent reaches the goal. Truncated after the step
    budget: ``max_steps`` if given (it replaces the per-map budget, so it can
    lengthen episodes as well as shorten them), otherwise 2 x the number of
    states of the map's optimal trajectory (the VIN authors' evaluation
    budget). ``gym.make(id, max_episode_steps=N)`` adds Gymnasium's
    ``TimeLimit``, which can only shorten episodes: Gymnasium applies it
    outside the env and tells the env nothing, so the per-map budget still
    ends an episode first where it is shorter. The vector env treats
    ``max_episode_steps`` the same way (a cap), in every mode.

    ## Information
    ``reset`` and ``step`` return ``info`` with ``optimal_path_length`` (moves
    of the shortest path from the start), ``optimal_path_cost`` (its cost,
    sqrt(2) per diagonal), ``distance_to_goal`` (from the agent's cell),
    ``max_steps`` (this episode's budget), ``map_index`` (index in the dataset,
    or -1), ``blocked`` (step only) and ``is_success`` (agent at the goal).
    In an attacked episode (``reset(options={"attack": ...})``, which
    :class:`attacks.ObstacleAttackWrapper` uses) every ``info`` also holds
    ``attack``, the attack's record, so every wrapper above the env (SB3's
    ``Monitor`` included) sees it.

    ## Arguments
    ``gym.make("GridNav-28x28-v1", maps=None, max_steps=None, ...)``:

    * ``size``: 8, 16 or 28 (fixed by the registered id).
    * ``maps``: a ``MapDataset`` to draw maps from uniformly; ``None`` draws
      fresh maps from the generator with ``self.np_random``.
    * ``max_steps``: a fixed step budget, or ``None`` for the per-map one.
    * ``goal_reward``, ``step_penalty``, ``blocked_penalty``,
      ``shaping_scale``, ``shaping_gamma``: the reward, as above.
    * ``render_mode``: ``"human"`` (a matplotlib window, drawn on every
      ``reset`` and ``step``), ``"rgb_array"`` (a numpy frame, ``cell_size``
      pixels per cell) or ``"ansi"`` (text). Every mode draws the obstacles
      added since the map was set (:attr:`added_obstacles`) apart from the
      map's own: in :data:`~gridnav_env.rendering.ADDED` (purple) in frames,
      as ``X`` in text.
    * ``cell_size``: pixels per cell of the frames; by default about 448 pixels
      a side (56 at 8x8, 28 at 16x16, 16 at 28x28).

    ``reset(options=...)`` accepts ``{"map": GridMap}`` or
    ``{"map_index": int}`` (with ``maps``), and ``{"attack": f}``: ``f(grid_map)``
    returns ``(attacked_map, record)`` with the same start and goal; the episode
    is played on ``attacked_map`` (its budget is that of the attacked map, or of
    the clean one where the attack cut the goal off) and ``record`` is
    ``info["attack"]``.

    ## Version History

    * v1: the generator refitted to the texture of the authors' test sets
      (rectangles of ``h x w`` cells and circles of radius ``r + 1/4`` at
      28x28; a start among all free cells, the problem drawn again when it
      cannot reach the goal); ``generator_version=1``.
    * v0: initial version; ``generator_version=0``.
    """

    metadata = {"render_modes": ["human", "rgb_array", "ansi"], "render_fps": 8}

    def __init__(
        self,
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
        generator_version: int = DEFAULT_GENERATOR_VERSION,
    ) -> None:
        self.settings = settings_for(size, generator_version)
        self.generator_version = self.settings.version
        self.size = int(size)
        if maps is not None:
            if not isinstance(maps, MapDataset):
                raise TypeError(f"maps must be a MapDataset or None, got {type(maps).__name__}")
            if len(maps) == 0:
                raise ValueError("maps must hold at least one map")
            if maps.size != self.size:
                raise ValueError(f"maps are {maps.size}x{maps.size} but size={self.size}")
        check_int("max_steps", max_steps, minimum=1, allow_none=True)
        for name, value in (("goal_reward", goal_reward), ("step_penalty", step_penalty),
                            ("blocked_penalty", blocked_penalty), ("shaping_scale", shaping_scale)):
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if shaping_scale < 0:
            raise ValueError(f"shaping_scale must be >= 0, got {shaping_scale!r}")
        if not 0.0 <= shaping_gamma <= 1.0:
            raise ValueError(f"shaping_gamma must lie in [0, 1], got {shaping_gamma!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        check_int("cell_size", cell_size, minimum=1, allow_none=True, note="pixels per cell")
        self.maps = maps
        self.max_steps = None if max_steps is None else int(max_steps)
        self.goal_reward = float(goal_reward)
        self.step_penalty = float(step_penalty)
        self.blocked_penalty = float(blocked_penalty)
        self.shaping_scale = float(shaping_scale)
        self.shaping_gamma = float(shaping_gamma)
        self.render_mode = render_mode
        self.cell_size = default_cell_size(self.size) if cell_size is None else int(cell_size)
        self._viewer = None  # a gridnav_env.plotting.MapViewer once render_mode="human" first draws
        self._attack_record: dict[str, Any] | None = None
        self._added = np.zeros((self.size, self.size), dtype=bool)  # obstacles added since the map was set

        self.observation_space = spaces.Box(0, 1, (3, self.size, self.size), np.uint8)
        self.action_space = spaces.Discrete(NUM_ACTIONS)

        self.grid_map: GridMap | None = None
        self.map_index = -1
        self.agent = (0, 0)
        self.steps = 0
        self._obs = np.zeros((3, self.size, self.size), dtype=np.uint8)
        self._dist = np.zeros((self.size, self.size))
        self._budget = 0
        self._optimal_steps = 0

    # -- episode --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        check_options(options)
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"map", "map_index", "attack"}
        if unknown:
            raise ValueError(f"options accepts 'map', 'map_index' and 'attack', got unknown keys {sorted(unknown)}")
        attack = options.get("attack")
        if attack is not None and not callable(attack):
            raise TypeError(f"options['attack'] must be a callable (GridMap -> (GridMap, dict)), got {attack!r}")
        if "map" in options and "map_index" in options:
            raise ValueError("options may hold 'map' or 'map_index', not both")
        if "map" in options:
            grid_map = options["map"]
            if not isinstance(grid_map, GridMap):
                raise TypeError(f"options['map'] must be a GridMap, got {type(grid_map).__name__}")
            if grid_map.shape != (self.size, self.size):
                raise ValueError(
                    f"options['map'] is {grid_map.shape[0]}x{grid_map.shape[1]} "
                    f"but this env is {self.size}x{self.size}"
                )
            if not grid_map.is_solvable():
                raise ValueError(f"options['map']: goal {grid_map.goal} cannot be reached from start {grid_map.start}")
            index = -1
        elif self.maps is not None:
            if "map_index" in options:
                index = options["map_index"]
                if not is_int(index) or not 0 <= index < len(self.maps):
                    raise ValueError(f"options['map_index'] must be an int in [0, {len(self.maps)}), got {index!r}")
                index = int(index)
            else:
                index = int(self.np_random.integers(len(self.maps)))
            grid_map = self.maps[index]
        else:
            if "map_index" in options:
                raise ValueError("options['map_index'] needs an env built with maps=MapDataset")
            obstacles, start, goal = sample_problem(self.np_random, self.settings)
            grid_map = GridMap(obstacles, start, goal)
            index = -1
        self._attack_record = None
        self._added = np.zeros((self.size, self.size), dtype=bool)
        if attack is None:
            self._set_map(grid_map)
        else:
            self._set_attacked_map(grid_map, *self._apply_attack(attack, grid_map))
        self.map_index = index
        self.agent = grid_map.start
        self.steps = 0
        self._obs[2].fill(0)
        self._obs[2][self.agent] = 1
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), self.episode_info()

    def _apply_attack(self, attack, grid_map: GridMap) -> tuple[GridMap, dict[str, Any]]:
        attacked = attack(grid_map)
        if not (isinstance(attacked, tuple) and len(attacked) == 2 and isinstance(attacked[0], GridMap)
                and isinstance(attacked[1], dict)):
            raise TypeError(f"options['attack'] must return (GridMap, dict), got {type(attacked).__name__}")
        new_map, record = attacked
        if (new_map.shape, new_map.start, new_map.goal) != (grid_map.shape, grid_map.start, grid_map.goal):
            raise ValueError("options['attack'] must keep the map's size, start and goal")
        return new_map, record

    def _set_attacked_map(self, clean: GridMap, attacked: GridMap, record: dict[str, Any]) -> None:
        self._set_map(attacked)
        self._added = attacked.obstacles & ~clean.obstacles
        if self._optimal_steps < 0 and self.step_limit is None:
            # The attack cut the goal off: the clean map's budget, as the batched attack evaluation uses.
            self._budget = int(
                default_budgets(steps_of_cost(distances_to_goal(clean.obstacles, clean.goal)[clean.start]))
            )
        self._attack_record = record if isinstance(record, JSONRecord) else JSONRecord(record)

    @property
    def added_obstacles(self) -> np.ndarray:
        """Bool ``(H, W)``: the obstacles added since ``reset`` set the map, by its ``"attack"`` option
        (:class:`attacks.ObstacleAttackWrapper`) or by :meth:`add_obstacles`; a copy. ``reset`` clears it."""
        return self._added.copy()

    @property
    def step_limit(self) -> int | None:
        """The fixed episode budget ``max_steps``; None for the per-map budget."""
        return self.max_steps

    def _set_map(self, grid_map: GridMap) -> None:
        self.grid_map = grid_map
        self._obs[0] = grid_map.obstacles
        self._obs[1].fill(0)
        self._obs[1][grid_map.goal] = 1
        self._dist = distances_to_goal(grid_map.obstacles, grid_map.goal)
        self._optimal_cost = float(self._dist[grid_map.start])
        self._optimal_steps = int(steps_of_cost(self._optimal_cost))  # -1 once add_obstacles cut the goal off
        if self._optimal_steps >= 0:
            self._budget = self.step_limit or int(default_budgets(self._optimal_steps))
        self._blocked = self._obs[0].astype(bool)

    def step(self, action):
        if self.grid_map is None:
            raise RuntimeError("call reset() before step()")
        # A plain int in range is what Discrete.contains accepts first; it alone costs about 2 us a step.
        if not (type(action) is int and 0 <= action < NUM_ACTIONS) and (
            isinstance(action, (bool, np.bool_)) or not self.action_space.contains(action)
        ):
            raise ValueError(f"action must be an int in 0..{NUM_ACTIONS - 1}, got {action!r}")
        r, c = self.agent
        self.agent, blocked = move_one(self._blocked, self.agent, int(action))
        if not blocked:
            self._obs[2, r, c] = 0
            self._obs[2][self.agent] = 1
        self.steps += 1
        terminated = self.agent == self.grid_map.goal
        reward = self.goal_reward if terminated else -self.step_penalty
        if blocked:
            reward -= self.blocked_penalty
        if self.shaping_scale and np.isfinite(self._dist[r, c]):  # no potential where the goal is cut off
            d_old = self._dist[r, c]
            d_new = 0.0 if terminated else self._dist[self.agent]
            reward += self.shaping_scale * (d_old - self.shaping_gamma * d_new)
        truncated = not terminated and self.steps >= self._budget
        info = self.episode_info()
        info["blocked"] = bool(blocked)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), float(reward), terminated, truncated, info

    def episode_info(self) -> dict[str, Any]:
        """The ``info`` entries that describe the current episode (see the class docstring)."""
        return {
            "optimal_path_length": self._optimal_steps,
            "optimal_path_cost": self._optimal_cost,
            "distance_to_goal": float(self._dist[self.agent]),
            "max_steps": self._budget,
            "map_index": self.map_index,
            "is_success": self.agent == self.grid_map.goal,
            # A copy each time: users keep what they are given (Gymnasium's checker asks for it too).
            **({} if self._attack_record is None else {"attack": copy.deepcopy(self._attack_record)}),
        }

    # -- attacks --------------------------------------------------------------
    def add_obstacles(self, cells: Iterable[Sequence[int]]) -> np.ndarray:
        """Turn ``cells`` into obstacles and return the new observation.

        The cells that were free join :attr:`added_obstacles` (``render``
        draws them apart). The step budget becomes that of the new map (unless
        ``max_steps`` is fixed, or the goal is cut off, when it stays). Nothing
        changes if any cell is refused.

        Raises:
            ValueError: a cell is outside the grid, or is the start, the goal
                or the agent's current cell.
        """
        if self.grid_map is None:
            raise RuntimeError("call reset() before add_obstacles()")
        cells = [tuple(c) for c in cells]
        for i, cell in enumerate(cells):
            if len(cell) != 2:
                raise ValueError(f"cells[{i}] must be a (row, col) pair, got {cell!r}")
            if cell == tuple(self.agent):
                raise ValueError(f"cells[{i}] {cell} is the agent's cell; it must stay free")
        new_map = self.grid_map.with_obstacles(cells)
        added = new_map.obstacles & ~self.grid_map.obstacles
        self._set_map(new_map)
        self._added |= added
        return self._obs.copy()

    # -- rendering ------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() was called with render_mode=None; pass render_mode='human', 'rgb_array' or 'ansi'"
            )
            return None
        if self.grid_map is None:
            raise RuntimeError("call reset() before render()")
        added = self._added if self._added.any() else None
        if self.render_mode == "ansi":
            return render_ansi(self.grid_map, self.agent, added)
        frame = render_rgb(self.grid_map, self.agent, self.cell_size, added)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            from .plotting import MapViewer  # deferred: matplotlib loads only for a human window

            self._viewer = MapViewer(self.metadata["render_fps"], title=f"GridNav {self.size}x{self.size}")
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        super().close()


registered_creators(GridNavEnv, globals())
