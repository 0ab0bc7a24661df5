"""The attack as an environment: place obstacles one at a time against a victim, rewarded when it is fooled.

``ObstacleAttackEnv`` turns the question every attack in :mod:`attacks`
answers ("which cells fool this planner on this map?") into a Gymnasium
environment that any RL library can train an adversary on:

* **An episode** is one map. On reset the env draws a map (from the grid
  world's generator, seeded by ``reset(seed=...)``, or from a
  :class:`~gridnav_env.datasets.MapDataset`), plays the victim on it clean
  and keeps the map only when the victim solves it (attacks are scored on
  solved maps, as in Table 1; an unsolved map is drawn again). Each step
  adds one obstacle; after ``n_obstacles`` steps (1 to 3) the victim plays
  the attacked map and the episode terminates.
* **The observation** is ``Box(0, 1, (5, H, W), uint8)``: the map's own
  obstacles, the obstacles placed so far, the goal, the start, and the
  victim's clean path.
* **An action** is one cell, ``Discrete(H * W)``, index ``row * W + col``
  (a :class:`CellSpace`, whose ``sample()`` draws a legal cell).
  Valid cells are the attack's candidate set (free, not on the victim's
  clean path, not the start or the goal: :func:`attacks.scoring.candidate_masks`,
  the set every strategy draws from) less the cells already placed.
  :meth:`ObstacleAttackEnv.action_masks` gives them in the convention of
  sb3-contrib's ``MaskablePPO``; a masked cell taken anyway raises
  ``ValueError`` naming the cell (it is never a silent no-op). Because the
  clean path stays free, no placement can cut the start from the goal.
* **The reward** is 0 until the last step, then 1 when the victim is fooled
  under ``criterion`` (``"steps"``: it misses the goal or needs at least 3
  more moves; ``"cost"``: it misses the goal or its path costs more; the
  criteria of :mod:`attacks.evaluation`), else 0. ``shaping`` adds a
  documented shaped term at the end: ``shaping * extra / clean_steps``, the
  victim's extra moves relative to its clean path (``extra`` is the step
  budget's surplus when it misses the goal), so a near miss earns something.
  With ``shaping=0`` (the default) the return is exactly the fooled rate.

``info`` at the end holds the placed ``cells`` (``[row, col]`` lists, as the wrapper's records), ``fooled_steps``,
``fooled_cost``, ``steps_before``, ``steps_after``, ``reached_after`` and
``is_success`` (fooled under ``criterion``); every info holds ``map_index``
(dataset maps) and ``placed``.

>>> import gymnasium as gym
>>> import attacks  # registers GridNavAttack-*-v0
>>> env = gym.make("GridNavAttack-8x8-v0", n_obstacles=1)
>>> obs, info = env.reset(seed=0)
>>> obs.shape, env.action_space
((5, 8, 8), Discrete(64))
>>> mask = env.unwrapped.action_masks()
>>> obs, reward, terminated, truncated, info = env.step(int(mask.argmax()))
>>> terminated, reward in (0.0, 1.0), sorted(k for k in info if k.startswith("fooled"))
(True, True, ['fooled_cost', 'fooled_steps'])
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset
from gridnav_env.env import GridNavEnv
from gridnav_env.generation import DEFAULT_GENERATOR_VERSION
from gridnav_env.planning import default_budgets
from gridnav_env.rendering import default_cell_size, render_ansi, render_rgb

from .adversary import attack_observations
from .evaluation import CRITERIA, CleanRuns, clean_runs, rollout_outcomes
from .settings import ADVERSARY_CHANNELS, MAX_ADVERSARY_OBSTACLES
from .wrapper import Victim, resolve_victim

#: The observation's channels, in order.
CHANNELS = ADVERSARY_CHANNELS

#: Most obstacles an episode places.
MAX_OBSTACLES = MAX_ADVERSARY_OBSTACLES

#: Maps drawn in a row before a reset gives up because the victim solves none of them.
MAX_DRAWS = 1000


class CellSpace(spaces.Discrete):
    """``Discrete(H * W)`` whose :meth:`sample` draws among the cells the env allows now.

    ``sample()`` without a mask uses the env's current :meth:`ObstacleAttackEnv.action_masks`, so a
    random agent (and Gymnasium's and SB3's env checkers) takes only legal cells; ``sample(mask=...)``
    and every other method are ``Discrete``'s.
    """

    def __init__(self, n: int, masks, seed: int | None = None) -> None:
        super().__init__(n, seed=seed)
        self._masks = masks

    def sample(self, mask: np.ndarray | None = None, probability: np.ndarray | None = None) -> np.int64:
        if mask is None and probability is None:
            allowed = self._masks()
            if allowed.any():
                mask = allowed.astype(np.int8)
        return super().sample(mask=mask, probability=probability)

    def __deepcopy__(self, memo):  # a copy keeps asking the same env
        copy = CellSpace(int(self.n), self._masks)
        copy.np_random.bit_generator.state = self.np_random.bit_generator.state
        return copy

    def __eq__(self, other: object) -> bool:
        return isinstance(other, spaces.Discrete) and int(self.n) == int(other.n) and self.start == other.start

    __hash__ = None


class ObstacleAttackEnv(gym.Env):
    """Place ``n_obstacles`` cells one at a time; the reward says whether the victim is fooled (see the module).

    Args:
        size: map side, 8, 16 or 28.
        victim: what the wrapper takes as a victim: ``"vin"``, ``"gppn"``, ``"fcn"``, ``"ppo"``, ``"dqn"``,
            ``"KIND:PATH"``, a planner or any object with SB3's ``predict`` (held by reference).
        n_obstacles: obstacles an episode places, 1 to 3.
        criterion: ``"steps"`` or ``"cost"``: what counts as fooled.
        shaping: weight of the shaped term (the victim's extra moves over its clean path, relative); >= 0.
        maps: a dataset to draw maps from (uniformly, seeded); None: the generator.
        generator_version: the generator's version when ``maps`` is None.
        render_mode: ``"rgb_array"`` or ``"ansi"``: the map with the placed obstacles (purple in frames).
        registered_size: set by the registered ids (``GridNavAttack-8x8-v0`` ...), so that ``gym.make`` with a
            ``size=`` that contradicts the id is refused.
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 2}

    def __init__(
        self,
        size: int = 28,
        victim: Victim = "vin",
        n_obstacles: int = MAX_OBSTACLES,
        criterion: str = "steps",
        shaping: float = 0.0,
        maps: MapDataset | None = None,
        generator_version: int = DEFAULT_GENERATOR_VERSION,
        render_mode: str | None = None,
        registered_size: int | None = None,
    ) -> None:
        if registered_size is not None and size != registered_size:
            raise ValueError(f"'GridNavAttack-{registered_size}x{registered_size}-v0' fixes size={registered_size}, "
                             f"got size={size!r}; use 'GridNavAttack-{size}x{size}-v0'")
        check_int("n_obstacles", n_obstacles, minimum=1, maximum=MAX_OBSTACLES)
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {', '.join(map(repr, CRITERIA))}, got {criterion!r}")
        if not (isinstance(shaping, (int, float)) and np.isfinite(shaping) and shaping >= 0):
            raise ValueError(f"shaping must be a finite number >= 0, got {shaping!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self._maps_env = GridNavEnv(size=size, maps=maps, generator_version=generator_version)
        self.size = self._maps_env.size
        self.victim = resolve_victim(victim, self.size)
        if self.victim is None:
            raise ValueError("victim must be a planner or a model: the shortest path cannot be fooled "
                             "(an added obstacle off its path leaves it optimal)")
        self.n_obstacles, self.criterion, self.shaping = int(n_obstacles), criterion, float(shaping)
        self.render_mode = render_mode
        h = w = self.size
        self.observation_space = spaces.Box(0, 1, (len(CHANNELS), h, w), np.uint8)
        self.action_space = CellSpace(h * w, self.action_masks)
        self._clean: CleanRuns | None = None
        self._mask = np.zeros((h, w), dtype=bool)
        self._placed: list[tuple[int, int]] = []
        self._obs = np.zeros(self.observation_space.shape, dtype=np.uint8)
        self._done = True

    # -- the episode ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        options = dict(options or {})
        unknown = set(options) - {"map", "map_index"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: 'map', 'map_index'")
        first_seed = None if seed is None else int(self.np_random.integers(2**31))
        for draw in range(MAX_DRAWS):
            _, base_info = self._maps_env.reset(seed=first_seed if draw == 0 else None, options=options or None)
            clean = clean_runs(self.victim, MapDataset.from_maps([self._maps_env.grid_map]))
            if clean.reached[0]:
                break
            if options:
                raise ValueError("the victim does not solve the map given in options; attacks are scored on "
                                 "maps the victim solves clean")
        else:
            raise RuntimeError(f"the victim solved none of {MAX_DRAWS} maps drawn in a row")
        self._clean = clean
        first, allowed = attack_observations(clean.maps, clean.paths)  # the adversary's own input, one map
        self._obs, self._mask = first[0].astype(np.uint8), allowed[0].reshape(self.size, self.size)
        self._placed = []
        self._done = False
        info = {"placed": [], "steps_before": int(clean.steps[0])}
        if "map_index" in base_info:
            info["map_index"] = base_info["map_index"]
        return self._obs.copy(), info

    def action_masks(self) -> np.ndarray:
        """bool ``(H * W,)``: the cells the next step may place (sb3-contrib ``MaskablePPO``'s convention)."""
        return self._mask.ravel().copy()

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(action, (int, np.integer)) and not (isinstance(action, np.ndarray) and action.ndim == 0):
            raise TypeError(f"action must be an integer cell index in 0..{self.action_space.n - 1}, "
                            f"got {type(action).__name__}")
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action must be a cell index in 0..{self.action_space.n - 1}, got {a}")
        cell = divmod(a, self.size)
        if not self._mask[cell]:
            raise ValueError(f"action {a} is cell {cell}, which is masked: not free, on the victim's clean path, "
                             "the start or the goal, or already placed; take a cell of action_masks()")
        self._mask[cell] = False
        self._placed.append((int(cell[0]), int(cell[1])))
        self._obs[1][cell] = 1
        info: dict[str, Any] = {"placed": [list(c) for c in self._placed]}
        if len(self._placed) < self.n_obstacles:
            return self._obs.copy(), 0.0, False, False, info
        self._done = True
        outcome = rollout_outcomes(self.victim, self._clean, np.array([self._placed], dtype=np.int64))
        before, after = int(self._clean.steps[0]), int(outcome["steps_after"][0])
        reached = bool(outcome["reached_after"][0])
        fooled = {c: bool(outcome[f"success_{c}"][0]) for c in CRITERIA}
        reward = float(fooled[self.criterion])
        if self.shaping:
            budget = int(default_budgets(outcome["optimal_steps_after"])[0])
            extra = (after if reached else budget) - before
            reward += self.shaping * max(extra, 0) / max(before, 1)
        info.update(cells=[list(c) for c in self._placed], fooled_steps=fooled["steps"], fooled_cost=fooled["cost"],
                    steps_before=before, steps_after=after, reached_after=reached, is_success=fooled[self.criterion])
        return self._obs.copy(), reward, True, False, info

    # -- resumable state ----------------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything the next steps and resets depend on: the random generators, the map and the placements.

        JSON values and numpy arrays only; :meth:`set_state` of an env built with the same arguments continues
        exactly where this one is (a training's ``--resume``).
        """
        clean = self._clean
        return {
            "np_random": self.np_random.bit_generator.state,
            "maps_np_random": self._maps_env.np_random.bit_generator.state,
            "placed": [list(c) for c in self._placed],
            "done": self._done,
            "mask": self._mask.copy(),
            "obs": self._obs.copy(),
            "clean": None if clean is None else {
                "obstacles": clean.maps.obstacles.copy(), "starts": clean.maps.starts.copy(),
                "goals": clean.maps.goals.copy(), "path": clean.paths[0].copy(), "steps": clean.steps.copy(),
                "cost": clean.cost.copy(), "reached": clean.reached.copy(),
                "optimal_steps": clean.optimal_steps.copy(), "optimal_path": clean.optimal_path.copy(),
            },
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`get_state`'s record (of an env built with the same arguments)."""
        self.np_random.bit_generator.state = state["np_random"]
        self._maps_env.np_random.bit_generator.state = state["maps_np_random"]
        self._placed = [(int(r), int(c)) for r, c in state["placed"]]
        self._done = bool(state["done"])
        self._mask = np.asarray(state["mask"], dtype=bool).copy()
        self._obs = np.asarray(state["obs"], dtype=np.uint8).copy()
        c = state["clean"]
        self._clean = None if c is None else CleanRuns(
            MapDataset(np.asarray(c["obstacles"], bool), np.asarray(c["starts"], np.int64),
                       np.asarray(c["goals"], np.int64)),
            [np.asarray(c["path"], np.int64)], np.asarray(c["steps"]), np.asarray(c["cost"]),
            np.asarray(c["reached"], bool), np.asarray(c["optimal_steps"]), np.asarray(c["optimal_path"], bool),
        )

    # -- rendering ---------------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None or self._clean is None:
            return None
        grid_map = self._clean.maps[0]
        added = np.zeros((self.size, self.size), dtype=bool)
        for cell in self._placed:
            added[cell] = True
        attacked = grid_map.with_obstacles(self._placed) if self._placed else grid_map
        if self.render_mode == "ansi":
            return render_ansi(attacked, grid_map.start, added)
        return render_rgb(attacked, grid_map.start, default_cell_size(self.size), added)

    def close(self) -> None:
        self._maps_env.close()


__all__ = ["CHANNELS", "CellSpace", "MAX_OBSTACLES", "ObstacleAttackEnv"]
