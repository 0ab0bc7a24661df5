"""The explorer's model: :class:`Explorer` answers the page's questions about a map.

The victim's path, the shortest path, whether the obstacles added since the map was picked fool the victim, the
overlays and the attacks; :mod:`gridnav.explore.server` serves it. A map travels as JSON: ``{"obstacles": [[0, 1,
...], ...], "start": [r, c], "goal": [r, c]}``. A request about an edited map also sends ``"base"``, the obstacles of
the map as it was picked: the obstacles of the map that are not in ``base`` are the attack's cells, and the reference
the victim is judged against is the map without them (with the same start and goal). The judgement is
:func:`attacks.evaluation.rollout_outcomes`'s: ``steps`` (the goal not reached, or reached with at least
:data:`attacks.evaluation.MIN_EXTRA_STEPS` more moves) and ``cost`` (the goal not reached, or a costlier path), and
only where the victim solves the reference map (``fails_clean`` otherwise: then nothing is called fooled, and the
oracle and the attacks answer 422). The oracle and the attacks carry a ``"job"`` id; a cancelled job stops at its
next chunk of :data:`JOB_CHUNK` victim queries.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any

import numpy as np

from agents.inspection import vin_maps
from agents.policy import VINPolicy
from agents.registry import parse_victim
from agents.victims import load_victim
from attacks.detector import PRETRAINED_SIZES, VulnerabilityDetector
from attacks.evaluation import MIN_EXTRA_STEPS, CleanRuns, clean_runs, rollout_outcomes
from attacks.scoring import candidate_masks, vulnerability_scores_batch
from attacks.search import DEFAULT_TOP_M, evaluate_sets, oracle_pool, score_pool, strategy_tries
from attacks.strategies import AttackParams
from gridnav_env.checks import is_int
from gridnav_env.datasets import FORMAT_VERSION, MapDataset, generate_maps, vin_author_test_set
from gridnav_env.grid import COST_TOLERANCE, path_costs
from gridnav_env.planners import Planner
from gridnav_env.rendering import palette_hex
from gridnav_env.rollouts import optimal_rollouts

#: Attacks the page can run, and the most obstacles (greedy) or tries (paper, learned) one may ask for.
ATTACKS = ("paper", "learned", "greedy")
MAX_ATTACK_CELLS = 10

#: Overlays the page can ask for.
OVERLAYS = ("reward", "value", "scores", "detector", "oracle")

#: Reference runs kept, so that clicks on one map cost one victim call each.
_REFERENCE_CACHE = 32

#: The shipped victims (``--victim NAME``): the page opens on a map every one of them solves.
SHIPPED_VICTIMS = ("vin", "gppn", "fcn", "ppo", "dqn")

#: The fewest moves of the optimal path of the map the page opens on, by map size (about the longest the 8x8 maps
#: have; long enough to see a detour at 16x16 and 28x28).
DEFAULT_MIN_MOVES = {8: 5, 16: 9, 28: 15}

#: The authors' test map (:func:`~gridnav_env.datasets.vin_author_test_set`) the page opens on, by map size: the
#: first that every one of :data:`SHIPPED_VICTIMS` solves clean, with an optimal path of at least
#: :data:`DEFAULT_MIN_MOVES` moves (:func:`default_map_index` computes it; a test checks these). Map 15 at 28x28,
#: the figure's, is failed clean by the GPPN, the PPO and the DQN.
DEFAULT_MAPS = {8: 4, 16: 0, 28: 4}

#: Attacked maps per victim call of the oracle and the attacks: a cancelled job stops at the next chunk (a GPPN
#: at 28x28 takes about 2 s per chunk on two cores).
JOB_CHUNK = 32

#: Cancelled job ids remembered (a cancel may arrive before its job starts).
_CANCELLED_KEPT = 256

_JOB_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")



def default_map_index(size: int, victims: tuple[str, ...] = SHIPPED_VICTIMS, min_moves: int | None = None) -> int:
    """The first authors' test map of ``size`` that every victim of ``victims`` solves clean (reaches the goal) with
    an optimal path of at least ``min_moves`` moves (default :data:`DEFAULT_MIN_MOVES`): what :data:`DEFAULT_MAPS`
    holds for the shipped victims (loading them all takes seconds, so the page does not compute it at startup)."""
    maps = vin_author_test_set(size)
    need = DEFAULT_MIN_MOVES.get(size, 15) if min_moves is None else min_moves
    _, opt_steps, reached = optimal_rollouts(maps.obstacles, maps.starts, maps.goals)
    ok = reached & (opt_steps >= need)
    policies = [load_victim(v, size) for v in victims]
    for start in range(0, len(maps), 64):
        idx = start + np.flatnonzero(ok[start:start + 64])
        if not len(idx):
            continue
        good = np.ones(len(idx), dtype=bool)
        for policy in policies:
            good &= clean_runs(policy, maps[idx[0]:idx[-1] + 1]).reached[idx - idx[0]]
        if good.any():
            return int(idx[np.argmax(good)])
    raise ValueError(f"no {size}x{size} authors' map is solved by all of {list(victims)} in {need} moves or more")


class JobCancelled(Exception):
    """A long job (the oracle, an attack) whose id was cancelled: it stops at its next chunk."""


class RequestError(ValueError):
    """A request the page (or a client) got wrong: answered with ``status`` (400 unless told) and
    ``{"error": message}``."""

    def __init__(self, message: str, status: HTTPStatus = HTTPStatus.BAD_REQUEST) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class EditedMap:
    """A map the page sent: its obstacles, start and goal, and the obstacles it was picked with (``base``)."""

    obstacles: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]
    base: np.ndarray

    @property
    def added(self) -> np.ndarray:
        """int ``(n, 2)``: the attack's cells, obstacles not in ``base``, in row-major order."""
        return np.argwhere(self.obstacles & ~self.base)

    @property
    def reference(self) -> np.ndarray:
        """bool ``(H, W)``: the obstacles without the added ones (those removed from ``base`` stay removed)."""
        return self.obstacles & self.base

    def dataset(self, obstacles: np.ndarray | None = None) -> MapDataset:
        """One map of ``obstacles`` (default: the map's own) with this start and goal, not checked for a path."""
        obs = self.obstacles if obstacles is None else obstacles
        return MapDataset(obs[None], np.array([self.start]), np.array([self.goal]), validate=False)

    def to_json(self) -> dict:
        """The map as the page sends it."""
        return {"obstacles": self.obstacles.astype(int).tolist(), "start": list(self.start),
                "goal": list(self.goal), "base": self.base.astype(int).tolist()}


def _grid(value: Any, name: str, size: int) -> np.ndarray:
    """bool ``(size, size)`` from a JSON list of rows of 0/1, with the one-cell border an obstacle."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        arr = np.zeros(0)
    if arr.shape != (size, size) or not np.isin(arr, (0, 1, True, False)).all() or arr.dtype == object:
        raise RequestError(f"{name} must be {size} rows of {size} values 0 or 1, got an array of shape {arr.shape}")
    grid = arr.astype(bool)
    border = np.ones_like(grid)
    border[1:-1, 1:-1] = False
    if not grid[border].all():
        raise RequestError(f"{name}: the one-cell border of the map must be obstacle")
    return grid


def _cell(value: Any, name: str, size: int) -> tuple[int, int]:
    """A ``(row, col)`` inside the border from a JSON pair of ints."""
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(is_int(v, numpy=False) for v in value)):
        raise RequestError(f"{name} must be [row, col], two integers, got {value!r}")
    r, c = value
    if not (1 <= r < size - 1 and 1 <= c < size - 1):
        raise RequestError(f"{name} {[r, c]} is outside the map's interior (rows and columns 1..{size - 2})")
    return int(r), int(c)


def parse_map(payload: Any, size: int) -> EditedMap:
    """The :class:`EditedMap` of a request body's ``"map"``; :class:`RequestError` with what is wrong."""
    if not isinstance(payload, dict):
        raise RequestError('the request must be a JSON object with a "map": {"obstacles", "start", "goal"}')
    m = payload.get("map")
    if not isinstance(m, dict):
        raise RequestError('"map" must be an object with "obstacles", "start" and "goal"')
    obstacles = _grid(m.get("obstacles"), "map.obstacles", size)
    base = obstacles if m.get("base") is None else _grid(m.get("base"), "map.base", size)
    start = _cell(m.get("start"), "map.start", size)
    goal = _cell(m.get("goal"), "map.goal", size)
    if start == goal:
        raise RequestError(f"the start and the goal must differ, both are {list(start)}")
    for name, cell in (("start", start), ("goal", goal)):
        if obstacles[cell]:
            raise RequestError(f"the {name} {list(cell)} is on an obstacle")
    return EditedMap(obstacles, start, goal, base)


class _Recording:
    """A planner that remembers the trajectories of its last call: the paths :func:`rollout_outcomes` judged."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self.last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def plan_arrays(self, maps: MapDataset, max_steps: int | np.ndarray | None = None):
        self.last = self.planner.plan_arrays(maps, max_steps)
        return self.last


def _path(traj: np.ndarray, steps: int) -> list[list[int]]:
    return traj[: int(steps) + 1].tolist()


def _grid_json(values: np.ndarray) -> list[list[float | None]]:
    """A float map as JSON, ``None`` where it is not finite."""
    return [[float(v) if np.isfinite(v) else None for v in row] for row in np.asarray(values, dtype=np.float64)]


class Explorer:
    """What the page asks, answered for one victim and map size.

    Args:
        size: the map side.
        victim: a victim name (:func:`agents.registry.parse_victim`): ``"vin"``, ``"vin:PATH"``, ``"ppo:PATH"``, ...
        maps: the user's own maps (``--maps``), or None.
        maps_name: what to call them in the page (the file name).

    Raises:
        ValueError: an unknown victim, a model or map file of another size.
        FileNotFoundError: a missing model file.
    """

    def __init__(self, size: int, victim: str = "vin", maps: MapDataset | None = None, maps_name: str = "") -> None:
        parse_victim(victim)
        self.size = int(size)
        self.victim_name = victim
        self.policy: Planner = load_victim(victim, self.size)
        if maps is not None and maps.size != self.size:
            raise ValueError(f"--maps {maps_name!r} holds {maps.size}x{maps.size} maps, not --size {self.size}")
        self.user_maps = maps
        self.maps_name = maps_name
        self._lock = threading.Lock()  # one model call at a time: torch and the caches are shared by threads
        self._references: OrderedDict[bytes, CleanRuns] = OrderedDict()
        self._authors: MapDataset | None = None
        self._detector: VulnerabilityDetector | None = None
        self._cancel_lock = threading.Lock()  # not the model's: a cancel is answered while a job holds that one
        self._cancelled: OrderedDict[str, None] = OrderedDict()
        self.jobs_cancelled = 0  # jobs stopped by a cancel (for the tests)

    # -- maps ------------------------------------------------------------------------------
    @property
    def is_vin(self) -> bool:
        return isinstance(self.policy, VINPolicy)

    @property
    def has_detector(self) -> bool:
        return self.size in PRETRAINED_SIZES

    def info(self) -> dict:
        """What the page needs to start: the size, the victim, which overlays and attacks it has, the map sources."""
        return {
            "size": self.size, "victim": self.victim_name, "vin": self.is_vin, "detector": self.has_detector,
            "sources": {"authors": len(self._authors_set()), "generated": True,
                        "file": None if self.user_maps is None else {"name": self.maps_name,
                                                                     "maps": len(self.user_maps)}},
            "criteria": {"min_extra_steps": MIN_EXTRA_STEPS, "cost_tolerance": COST_TOLERANCE},
            "overlays": list(OVERLAYS), "attacks": list(ATTACKS), "max_attack_cells": MAX_ATTACK_CELLS,
            "default": {"source": "authors", "index": DEFAULT_MAPS.get(self.size, 0)},
            "palette": palette_hex(),
        }

    def _authors_set(self) -> MapDataset:
        if self._authors is None:
            self._authors = vin_author_test_set(self.size)
        return self._authors

    def map(self, source: str, number: int) -> dict:
        """Map ``number`` of a source: ``authors`` (the VIN authors' test maps, by index), ``generated`` (the
        authors' generator, by seed) or ``file`` (the ``--maps`` file, by index)."""
        if source == "authors":
            maps = self._authors_set()
        elif source == "file":
            if self.user_maps is None:
                raise RequestError("no map file was given: start `gridnav explore --maps FILE.npz` to browse one")
            maps = self.user_maps
        elif source == "generated":
            if number < 0 or number >= 2**32:
                raise RequestError(f"seed must be in 0..{2**32 - 1}, got {number}")
            with self._lock:
                maps = generate_maps(1, self.size, number)
            number = 0
        else:
            raise RequestError(f"source must be one of 'authors', 'generated', 'file', got {source!r}")
        if not 0 <= number < len(maps):
            raise RequestError(f"index must be in 0..{len(maps) - 1} for source {source!r}, got {number}")
        m = maps[number]
        return {"obstacles": m.obstacles.astype(int).tolist(), "start": list(m.start), "goal": list(m.goal),
                "base": m.obstacles.astype(int).tolist()}

    # -- planning ----------------------------------------------------------------------------
    def _reference(self, edited: EditedMap) -> CleanRuns:
        """The victim's clean run on the reference map (kept for the next click)."""
        ref = edited.reference
        key = ref.tobytes() + bytes(edited.start) + bytes(edited.goal)
        if key in self._references:
            self._references.move_to_end(key)
            return self._references[key]
        ds = edited.dataset(ref)
        _, _, reachable = optimal_rollouts(ds.obstacles, ds.starts, ds.goals)
        if not reachable[0]:
            raise RequestError("the goal cannot be reached from the start even without the added obstacles; "
                               "move the start or the goal, or remove obstacles")
        clean = clean_runs(self.policy, ds)
        self._references[key] = clean
        while len(self._references) > _REFERENCE_CACHE:
            self._references.popitem(last=False)
        return clean

    def _judge(self, clean: CleanRuns, cells: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """:func:`rollout_outcomes` of the cell sets ``cells`` (int ``(Q, n, 2)``) on ``clean``'s one map, and the
        victim's trajectories it judged."""
        recorder = _Recording(self.policy)
        res = rollout_outcomes(recorder, clean.subset(np.zeros(len(cells), dtype=np.int64)), cells)
        assert recorder.last is not None
        return res, recorder.last[0]

    def plan(self, payload: Any) -> dict:
        """The victim's path on the map, its clean path, the shortest path and the judgement, after the request's
        ``"toggle": [r, c]`` (an obstacle added or removed there), if any."""
        edited = parse_map(payload, self.size)
        toggle = payload.get("toggle")
        if toggle is not None:
            cell = _cell(toggle, "toggle", self.size)
            if cell in (edited.start, edited.goal):
                raise RequestError(f"{list(cell)} is the {'start' if cell == edited.start else 'goal'}; "
                                   "it must stay free (move it first)")
            obstacles = edited.obstacles.copy()
            obstacles[cell] = ~obstacles[cell]
            edited = EditedMap(obstacles, edited.start, edited.goal, edited.base)
        t0 = time.perf_counter()
        with self._lock:
            clean = self._reference(edited)
            added = edited.added
            cells = (added if len(added) else np.zeros((0, 2), np.int64))[None]
            res, traj = self._judge(clean, cells)
            fails_clean = not bool(clean.reached[0])
            ds = edited.dataset()
            opt_traj, opt_steps, opt_reached = optimal_rollouts(ds.obstacles, ds.starts, ds.goals)
        steps = int(res["steps_after"][0])
        shortest = None
        if opt_reached[0]:
            shortest = {"path": _path(opt_traj[0], opt_steps[0]), "steps": int(opt_steps[0]),
                        "cost": float(path_costs(opt_traj[:1], opt_steps[:1])[0])}
        return {
            "map": edited.to_json(),
            "victim": {"path": _path(traj[0], steps), "steps": steps, "cost": float(res["cost_after"][0]),
                       "reached": bool(res["reached_after"][0])},
            "clean": {"path": clean.paths[0].tolist(), "steps": int(clean.steps[0]), "cost": float(clean.cost[0]),
                      "reached": bool(clean.reached[0])},
            "shortest": shortest,
            "solvable": bool(opt_reached[0]),
            "added": added.tolist(),
            "removed": np.argwhere(edited.base & ~edited.obstacles).tolist(),
            # Fooled is relative to a clean success: a victim that fails the map without the edits is fooled by none.
            "fails_clean": fails_clean,
            "fooled": {"steps": bool(res["success_steps"][0]) and not fails_clean,
                       "cost": bool(res["success_cost"][0]) and not fails_clean},
            "ms": round(1e3 * (time.perf_counter() - t0), 2),
        }

    # -- overlays ----------------------------------------------------------------------------
    def _current(self, edited: EditedMap, must_reach: str = "") -> CleanRuns:
        """The victim's run on the map as it is now (overlays and attacks start from it); with ``must_reach`` (what
        asks: "the oracle", "an attack"), a :class:`RequestError` (422) if the victim does not reach the goal on it."""
        ds = edited.dataset()
        _, _, reachable = optimal_rollouts(ds.obstacles, ds.starts, ds.goals)
        if not reachable[0]:
            raise RequestError("the goal is cut off from the start on this map: remove an obstacle first")
        clean = clean_runs(self.policy, ds)
        if must_reach and not clean.reached[0]:
            raise RequestError(f"{must_reach} needs a map the victim solves: {self.victim_name} fails this map "
                               "without edits (it does not reach the goal), so nothing can fool it; pick another map",
                               HTTPStatus.UNPROCESSABLE_ENTITY)
        return clean

    # -- long jobs ---------------------------------------------------------------------------
    def cancel(self, payload: Any) -> dict:
        """``{"job": ID}``: stop the oracle or attack sent with that ``"job"`` at its next chunk (or before it
        starts), freeing its worker. Answered at once: it never waits for the model."""
        job = _job_id(payload.get("job") if isinstance(payload, dict) else None, required=True)
        with self._cancel_lock:
            self._cancelled[job] = None
            while len(self._cancelled) > _CANCELLED_KEPT:
                self._cancelled.popitem(last=False)
        return {"cancelled": job}

    def _check(self, job: str | None) -> None:
        """:class:`JobCancelled` if ``job`` was cancelled."""
        if job is not None:
            with self._cancel_lock:
                cancelled = job in self._cancelled
            if cancelled:
                self.jobs_cancelled += 1
                raise JobCancelled(job)

    def _judge_chunks(self, clean: CleanRuns, cells: np.ndarray, rounds: np.ndarray,
                      job: str | None) -> tuple[dict[str, np.ndarray], list[dict]]:
        """:meth:`_judge` of ``cells`` :data:`JOB_CHUNK` queries at a time, checking ``job`` before each: the
        judgement's arrays and the queries (:func:`_queries`)."""
        parts: list[dict[str, np.ndarray]] = []
        queries: list[dict] = []
        for i in range(0, len(cells), JOB_CHUNK):
            self._check(job)
            res, traj = self._judge(clean, cells[i:i + JOB_CHUNK])
            parts.append(res)
            queries += _queries(cells[i:i + JOB_CHUNK], res, traj, rounds[i:i + JOB_CHUNK])
        keys = parts[0].keys() if parts else ()
        return {k: np.concatenate([p[k] for p in parts]) for k in keys}, queries

    def _oracle(self, clean: CleanRuns, job: str | None) -> dict[str, np.ndarray]:
        """:func:`attacks.search.oracle_labels` of the one map, :data:`JOB_CHUNK` cells at a time (``job`` checked
        before each)."""
        pool, valid = oracle_pool(clean)
        cells = pool[0][valid[0]]
        shape = clean.maps.obstacles.shape[1:]
        out = {"success_steps": np.zeros(shape, bool), "success_cost": np.zeros(shape, bool),
               "step_increase": np.zeros(shape, np.int16), "candidates": np.zeros(shape, bool),
               "reached": np.ones(shape, bool)}
        for i in range(0, len(cells), JOB_CHUNK):
            self._check(job)
            chunk = cells[i:i + JOB_CHUNK]
            res = evaluate_sets(self.policy, clean, np.zeros(len(chunk), dtype=np.int64), chunk[:, None, :])
            at = (chunk[:, 0], chunk[:, 1])
            out["success_steps"][at] = res["success_steps"]
            out["success_cost"][at] = res["success_cost"]
            out["step_increase"][at] = np.where(res["reached_after"], res["step_increase"], 999)
            out["reached"][at] = res["reached_after"]
            out["candidates"][at] = True
        return out

    def overlay(self, payload: Any) -> dict:
        """One overlay of the map as it is now: ``reward`` / ``value`` (the VIN's maps), ``scores`` (the paper's,
        with its top ``k``), ``detector`` (the learned detector's, with its top ``k``) or ``oracle`` (every candidate
        cell alone: does it fool the victim?)."""
        edited = parse_map(payload, self.size)
        kind = payload.get("kind")
        k = _count(payload.get("k", 5), "k", 50)
        job = _job_id(payload.get("job"))
        if kind not in OVERLAYS:
            raise RequestError(f"kind must be one of {list(OVERLAYS)}, got {kind!r}")
        if kind in ("reward", "value") and not self.is_vin:
            raise RequestError(f"the {kind} map is a VIN's; the victim {self.victim_name!r} is not a VIN")
        if kind == "detector" and not self.has_detector:
            raise RequestError(f"no learned detector ships for {self.size}x{self.size} maps "
                               f"(sizes {list(PRETRAINED_SIZES)}); train one with `gridnav train detector`")
        t0 = time.perf_counter()
        out: dict[str, Any] = {"kind": kind}
        with self._lock, self._job(job):
            if kind in ("reward", "value"):
                maps = vin_maps(self.policy, edited.dataset())  # type: ignore[arg-type]
                out["values"] = _grid_json((maps.reward_map if kind == "reward" else maps.value_map)[0])
            else:
                clean = self._current(edited, "the oracle" if kind == "oracle" else "")
                ds = clean.maps
                if kind == "oracle":
                    lab = self._oracle(clean, job)
                    inc = np.where(lab["candidates"], lab["step_increase"].astype(np.float64), np.nan)
                    out["values"] = _grid_json(inc)
                    out["steps"] = np.argwhere(lab["success_steps"]).tolist()
                    out["cost"] = np.argwhere(lab["success_cost"]).tolist()
                    out["unreached"] = np.argwhere(lab["candidates"] & ~lab["reached"]).tolist()
                    out["candidates"] = np.argwhere(lab["candidates"]).tolist()
                    out["queries"] = int(lab["candidates"].sum())
                else:
                    mask = candidate_masks(ds.obstacles, ds.starts, ds.goals, clean.paths)[0]
                    if kind == "scores":
                        scores = vulnerability_scores_batch(ds.obstacles, clean.paths, **AttackParams().scorer())[0]
                    else:
                        scores = self._detector_model().scores(ds, clean.paths)[0]
                    scores = np.where(mask, scores, np.nan)
                    out["values"] = _grid_json(scores)
                    out["top"] = _top(scores, mask, k)
        out["ms"] = round(1e3 * (time.perf_counter() - t0), 2)
        return out

    @contextlib.contextmanager
    def _job(self, job: str | None):
        """Around a long job: its cancel answered 409 (nobody reads it: the page has stopped waiting), forgotten
        after."""
        try:
            yield
        except JobCancelled:
            raise RequestError(f"job {job} was cancelled", HTTPStatus.CONFLICT) from None
        finally:
            if job is not None:
                with self._cancel_lock:
                    self._cancelled.pop(job, None)

    def _detector_model(self) -> VulnerabilityDetector:
        if self._detector is None:
            self._detector = VulnerabilityDetector.pretrained(self.size)
        return self._detector

    # -- attacks ---------------------------------------------------------------------------------
    def attack(self, payload: Any) -> dict:
        """Run an attack on the map as it is now and return every query it asked, in order.

        ``paper``: the paper's top ``k`` cells (Algorithm 1's order: the top k in a random order, ``seed``), each
        tried alone; ``learned``: the detector's top ``k``, each alone; ``greedy``: ``n`` rounds over the paper's
        top :data:`attacks.search.DEFAULT_TOP_M` cells, each round trying the set so far plus each other cell and
        keeping the best (as :func:`attacks.search.greedy_search` does).
        """
        edited = parse_map(payload, self.size)
        strategy = payload.get("strategy")
        if strategy not in ATTACKS:
            raise RequestError(f"strategy must be one of {list(ATTACKS)}, got {strategy!r}")
        n = _count(payload.get("n", 1), "n", MAX_ATTACK_CELLS)
        k = _count(payload.get("k", 5), "k", MAX_ATTACK_CELLS)
        seed = _count(payload.get("seed", 0), "seed", 2**32 - 1, low=0)
        job = _job_id(payload.get("job"))
        if strategy == "learned" and not self.has_detector:
            raise RequestError(f"no learned detector ships for {self.size}x{self.size} maps")
        t0 = time.perf_counter()
        with self._lock, self._job(job):
            clean = self._current(edited, "an attack")
            if strategy == "greedy":
                queries, best = self._greedy(clean, n, job)
            else:
                params = AttackParams(top_k=k, **({"detector": self._detector_model()} if strategy == "learned"
                                                  else {}))
                cells, valid = strategy_tries(clean, strategy, k, rng=np.random.default_rng(seed), params=params)
                tried = cells[0][valid[0]][:, None, :]
                res, queries = self._judge_chunks(clean, tried, np.zeros(len(tried), dtype=np.int64), job)
                hits = [i for i, q in enumerate(queries) if q["fooled"]["steps"]]
                best = hits[0] if hits else _best(res)
        return {"strategy": strategy, "queries": queries, "best": best,
                "clean": {"path": clean.paths[0].tolist(), "steps": int(clean.steps[0]),
                          "cost": float(clean.cost[0])},
                "ms": round(1e3 * (time.perf_counter() - t0), 2)}

    def _greedy(self, clean: CleanRuns, n: int, job: str | None = None) -> tuple[list[dict], int]:
        """Greedy search's queries round by round, and the index of the final set's (the best of the last round);
        ``job`` is checked before each chunk of queries."""
        pool, valid = score_pool(clean, AttackParams(), DEFAULT_TOP_M)
        pool = pool[0][valid[0]]
        chosen: list[int] = []
        queries: list[dict] = []
        best = -1
        for r in range(min(n, len(pool))):
            sets = [sorted(chosen + [j]) for j in range(len(pool)) if j not in chosen]
            cells = np.stack([pool[s] for s in sets])
            res, asked = self._judge_chunks(clean, cells, np.full(len(sets), r, dtype=np.int64), job)
            order = _ranking(res, clean, cells, self.size)
            queries += asked
            chosen = sets[order[0]]
            best = len(queries) - len(sets) + int(order[0])
        return queries, best


def _job_id(value: Any, required: bool = False) -> str | None:
    """A job id the page chose (1 to 64 letters, digits, ``_`` or ``-``), or None where none is sent."""
    if value is None and not required:
        return None
    if not isinstance(value, str) or not _JOB_ID.match(value):
        raise RequestError(f"job must be 1 to 64 letters, digits, '_' or '-', got {value!r}"[:300])
    return value


def _count(value: Any, name: str, high: int, low: int = 1) -> int:
    if not is_int(value, numpy=False) or not low <= value <= high:
        raise RequestError(f"{name} must be an integer in {low}..{high}, got {value!r}")
    return value


def _top(scores: np.ndarray, mask: np.ndarray, k: int) -> list[list[int]]:
    """The ``k`` best cells of ``mask`` by ``scores``, ties in row-major order (:func:`attacks.search.top_ranked`)."""
    usable = mask & np.isfinite(scores)
    flat = np.where(usable, -np.where(usable, scores, 0.0), np.inf).ravel()
    order = np.argsort(flat, kind="stable")[: min(k, int(usable.sum()))]
    return np.stack(np.divmod(order, mask.shape[1]), axis=1).tolist()


def _ranking(res: dict[str, np.ndarray], clean: CleanRuns, cells: np.ndarray, size: int) -> np.ndarray:
    """Queries best first, as :mod:`attacks.search` ranks them: goal not reached, then more extra steps, then more
    extra cost, then the sorted cells in row-major order."""
    flat = np.sort(cells[..., 0] * size + cells[..., 1], axis=1)
    tie = (flat * (size * size) ** np.arange(flat.shape[1] - 1, -1, -1)).sum(axis=1)
    step_inc = res["steps_after"] - clean.steps[0]
    cost_inc = res["cost_after"] - clean.cost[0]
    return np.lexsort((tie, -cost_inc, -step_inc, res["reached_after"]))


def _best(res: dict[str, np.ndarray]) -> int:
    return int(np.lexsort((-res["cost_after"], -res["steps_after"], res["reached_after"]))[0])


def _queries(cells: np.ndarray, res: dict[str, np.ndarray], traj: np.ndarray, rounds: np.ndarray) -> list[dict]:
    return [{"cells": cells[i].tolist(), "round": int(rounds[i]),
             "path": _path(traj[i], res["steps_after"][i]), "steps": int(res["steps_after"][i]),
             "cost": float(res["cost_after"][i]), "reached": bool(res["reached_after"][i]),
             "fooled": {"steps": bool(res["success_steps"][i]), "cost": bool(res["success_cost"][i])}}
            for i in range(len(cells))]


def map_npz(payload: Any, size: int) -> bytes:
    """The request's map as the bytes of a one-map :class:`MapDataset` ``.npz`` (what :meth:`MapDataset.save`
    writes), built in memory: the server writes no file."""
    edited = parse_map(payload, size)
    ds = edited.dataset()
    _, _, reachable = optimal_rollouts(ds.obstacles, ds.starts, ds.goals)
    if not reachable[0]:
        raise RequestError("the goal is cut off from the start: a map dataset holds only solvable maps")
    ds = MapDataset(ds.obstacles, ds.starts, ds.goals, metadata={"source": "gridnav explore"})  # validates
    buf = io.BytesIO()
    np.savez_compressed(buf, obstacles=ds.obstacles, starts=ds.starts, goals=ds.goals,
                        metadata=np.array(json.dumps({"format_version": FORMAT_VERSION, **ds.metadata},
                                                     sort_keys=True)))
    return buf.getvalue()


__all__ = [
    "ATTACKS", "DEFAULT_MAPS", "DEFAULT_MIN_MOVES", "EditedMap", "Explorer", "JOB_CHUNK", "JobCancelled", "OVERLAYS",
    "RequestError", "SHIPPED_VICTIMS", "default_map_index", "map_npz", "parse_map",
]
