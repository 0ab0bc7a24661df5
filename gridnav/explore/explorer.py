"""``gridnav explore``: a local web page to watch a planner being fooled, cell by cell.

:class:`Explorer` answers the page's questions about a map (the victim's path, the shortest path, whether the
obstacles added since the map was picked fool the victim, the overlays, the attacks); :func:`make_server` serves it
and the page's static files (``gridnav/explore/static/``) with the standard library's :mod:`http.server` (an
:class:`~http.server.HTTPServer` with a bounded set of threads, :class:`ExploreServer`).

A map travels as JSON: ``{"obstacles": [[0, 1, ...], ...], "start": [r, c], "goal": [r, c]}``. A request about an
edited map also sends ``"base"``, the obstacles of the map as it was picked: the obstacles of the map that are not in
``base`` are the attack's cells, and the reference the victim is judged against is the map without them (with the
same start and goal). The judgement is :func:`attacks.evaluation.rollout_outcomes`'s: ``steps`` (the goal not
reached, or reached with at least :data:`attacks.evaluation.MIN_EXTRA_STEPS` more moves) and ``cost`` (the goal not
reached, or a costlier path), and only where the victim solves the reference map (``fails_clean`` otherwise: then
nothing is called fooled, and the oracle and the attacks answer 422). The page keeps the map and its edits and sends
the whole map each time, one request at a time; the oracle and the attacks carry a ``"job"`` id, and
``POST /api/cancel {"job": ID}`` stops such a job at its next chunk of :data:`JOB_CHUNK` victim queries.

The server writes no file; it answers only requests whose ``Host`` (and ``Origin``, when sent) is the address it
serves (others get 403), and serves only the files of its static folder. No client can hold it: one thread that never
blocks reads each request whole (:data:`TIMEOUT` seconds for all of it, a body of at most :data:`MAX_BODY` bytes, JSON
at most :data:`~gridnav_env.storage.MAX_JSON_DEPTH` deep) and sends each answer; one of a bounded set of threads
computes the answer in between (:data:`WORKERS`, with :data:`QUEUED` requests more waiting; beyond that, 503 at once).
A client that hangs up is let go quietly; nothing a client sends puts a traceback on the terminal.
"""

from __future__ import annotations

import contextlib
import io
import json
import queue
import re
import selectors
import socket
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, HTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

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
from gridnav_env.storage import loads_json

#: Where the page's files lie in the installed package.
STATIC_PACKAGE = "gridnav.explore"
STATIC_DIR = "static"

#: Content types of the static files the server may serve, by suffix.
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml"}

#: The most bytes a request body may have (a 28x28 map as JSON is about 3 KB); a larger one is answered 413.
MAX_BODY = 1 << 20

#: The most bytes of a request's line and headers; more is answered 431.
MAX_HEADERS = 64 * 1024

#: Seconds a client has to send its whole request (and each write of the answer may wait); more is answered 408.
TIMEOUT = 10.0

#: Threads that answer requests, and requests that may wait for one; a request beyond both is answered 503.
WORKERS = 4
QUEUED = 16

#: Connections whose request is still arriving or whose answer is still leaving (each holds a socket and its bytes,
#: no thread); more are answered 503.
MAX_CONNECTIONS = 128

#: Seconds a client answered 503 is asked to wait (``Retry-After``).
RETRY_AFTER = 1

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

_NAME = re.compile(r"^[A-Za-z0-9_-]+\.[a-z]+$")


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


# -- the server ------------------------------------------------------------------------------------
def static_files() -> dict[str, Path]:
    """The page's files by name (the only files the server serves)."""
    root = resources.files(STATIC_PACKAGE) / STATIC_DIR
    return {p.name: Path(str(p)) for p in root.iterdir()
            if p.is_file() and _NAME.match(p.name) and Path(p.name).suffix in CONTENT_TYPES}


def _content_length(text: str | None) -> int | None:
    """The byte count a ``Content-Length`` value announces; None if it is missing or not a plain decimal number."""
    if text is None or not re.fullmatch(r"[0-9]+", text.strip()):
        return None
    digits = text.strip().lstrip("0") or "0"
    return int(digits) if len(digits) <= 18 else 10**18  # a number that long is too large all the same


def _one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception, in one line of at most 300 characters."""
    text = " ".join(str(exc).split())
    line = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return line if len(line) <= 300 else line[:297] + "..."


def _hung_up(exc: BaseException | None) -> bool:
    """Whether ``exc`` says the client went away or stopped reading (nobody left to answer)."""
    return isinstance(exc, (ConnectionError, TimeoutError))


def _answer_bytes(status: HTTPStatus, message: str, extra: dict[str, str] | None = None) -> bytes:
    """A whole HTTP/1.0 answer ``{"error": message}``, for the I/O thread, which has no handler to write it."""
    body = json.dumps({"error": message}).encode()
    head = [f"HTTP/1.0 {status.value} {status.phrase}", "Server: gridnav-explore", "Content-Type: application/json",
            f"Content-Length: {len(body)}", "Cache-Control: no-store", "X-Content-Type-Options: nosniff",
            "Connection: close", *(f"{k}: {v}" for k, v in (extra or {}).items())]
    return ("\r\n".join(head) + "\r\n\r\n").encode("latin-1") + body


@dataclass
class _Departure:
    """An answer still leaving: its bytes, how many the socket took so far, and until when the client may take the
    rest."""

    data: memoryview
    deadline: float
    sent: int = 0


@dataclass
class _Arrival:
    """A request still arriving: who sends it, until when it may, and its bytes so far."""

    address: tuple
    deadline: float
    data: bytearray = field(default_factory=bytearray)
    body_start: int = -1  # where the body starts, once the headers are in
    body_length: int = 0  # the bytes of body to wait for

    def feed(self, data: bytes) -> bool:
        """Add ``data``; whether the request is now whole: its headers, and the body they announce. A missing, bad
        or too large ``Content-Length`` waits for no body: the handler refuses it without reading one."""
        searched = max(0, len(self.data) - 2)
        self.data += data
        if self.body_start < 0:
            ends = [i for i in (self.data.find(b"\n\r\n", searched), self.data.find(b"\n\n", searched)) if i >= 0]
            if not ends:
                return False
            end = min(ends)
            self.body_start = end + (3 if self.data[end + 1] == 13 else 2)  # after the empty line (13: "\r")
            length = None
            for line in bytes(self.data[:end]).split(b"\n")[1:]:
                name, colon, value = line.partition(b":")
                if colon and name.lower() == b"content-length":
                    length = _content_length(value.decode("latin-1"))
                    break  # the first one, as the handler's headers.get reads it
            self.body_length = length if length is not None and length <= MAX_BODY else 0
        return len(self.data) - self.body_start >= self.body_length


class ExploreServer(HTTPServer):
    """An :class:`~http.server.HTTPServer` that serves one :class:`Explorer` to the address it is bound to, and that
    no client can hold.

    ``serve_forever``'s thread only accepts connections. One I/O thread, which never blocks, does all the reading and
    writing: it reads each request until it is whole (a client has ``request_timeout`` seconds for all of it, else it
    is answered 408) and sends each answer (with as long for the client to take it, else it is closed). In between,
    one of ``workers`` threads computes the answer from the request in memory, never touching the client's socket;
    at most ``queued`` more requests wait for one. Beyond that, or beyond ``max_connections`` connections being read
    or written at once, a connection is answered ``503 Service Unavailable`` with ``Retry-After`` at once, without a
    thread. So a client that stalls, whether it never sends its body or never reads its answer, costs a socket for
    ``request_timeout`` seconds, not a thread, and the server's threads are ``workers`` + 1 however many clients
    connect. They start with the first connection and are daemons (as :class:`~http.server.ThreadingHTTPServer`'s
    ``daemon_threads``): stopping the server does not wait for an answer being computed.
    """

    request_queue_size = 64  # connections the kernel holds before they are accepted (socketserver's 5 drops bursts)

    def __init__(self, address: tuple[str, int], explorer: Explorer, *, request_timeout: float | None = None,
                 workers: int | None = None, queued: int | None = None, max_connections: int | None = None) -> None:
        self.request_timeout = TIMEOUT if request_timeout is None else float(request_timeout)
        self.workers = WORKERS if workers is None else int(workers)
        self.queued = QUEUED if queued is None else int(queued)
        self.max_connections = MAX_CONNECTIONS if max_connections is None else int(max_connections)
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._arrivals: queue.SimpleQueue = queue.SimpleQueue()  # accepted connections, for the I/O thread
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()  # whole requests, for the workers (None stops one)
        self._answers: queue.SimpleQueue = queue.SimpleQueue()  # the workers' answers, for the I/O thread
        self._receiving: dict[socket.socket, _Arrival] = {}  # these two are the I/O thread's own
        self._sending: dict[socket.socket, _Departure] = {}
        self._selector = selectors.DefaultSelector()
        self._wakeup, self._waker = socket.socketpair()  # a byte on _waker wakes the I/O thread
        for sock in (self._wakeup, self._waker):
            sock.setblocking(False)
        self._selector.register(self._wakeup, selectors.EVENT_READ)
        self._count_lock = threading.Lock()
        self._in_flight = 0  # requests handed to the workers and not yet answered
        super().__init__(address, ExploreHandler)  # binds (a failure calls server_close, so the above comes first)
        self.explorer = explorer
        self.files = static_files()
        host, port = self.server_address[:2]
        self.url = f"http://{host}:{port}/"
        hosts = {f"{host}:{port}"}
        if host in ("127.0.0.1", "localhost", "::1"):
            hosts |= {f"127.0.0.1:{port}", f"localhost:{port}"}
        self.allowed_hosts = frozenset(hosts)

    @property
    def receiving(self) -> int:
        """Connections whose request is still arriving."""
        return len(self._receiving)

    @property
    def sending(self) -> int:
        """Connections whose answer is still leaving (more than the socket took at once)."""
        return len(self._sending)

    @property
    def in_flight(self) -> int:
        """Requests being answered or waiting for a worker."""
        return self._in_flight

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        """The server's own threads (the I/O one, then the workers; none before the first connection)."""
        return tuple(self._threads)

    # -- socketserver's hooks ------------------------------------------------------------------------
    def process_request(self, request: socket.socket, client_address: tuple) -> None:  # type: ignore[override]
        """Hand the accepted connection to the I/O thread (the threads start with the first one)."""
        if not self._threads:
            self._threads = [threading.Thread(target=self._serve_io, name="gridnav-explore-io", daemon=True)]
            self._threads += [threading.Thread(target=self._work, name=f"gridnav-explore-{i}", daemon=True)
                              for i in range(self.workers)]
            for thread in self._threads:
                thread.start()
        self._arrivals.put((request, client_address))
        self._wake()

    def handle_error(self, request: Any, client_address: tuple) -> None:
        """One line on the terminal for a fault of the server's own, never a traceback; nothing for a client that
        hung up."""
        exc = sys.exc_info()[1]
        if exc is not None and not _hung_up(exc):
            sys.stderr.write(f"gridnav explore: a request from {client_address[0]} failed: {_one_line(exc)}\n")

    def server_close(self) -> None:
        """Close the listening socket and every connection being read or written; stop the threads (an answer being
        computed is not waited for)."""
        super().server_close()
        self._closed = True
        self._wake()
        if self._threads:
            self._threads[0].join()
            for _ in self._threads[1:]:
                self._jobs.put(None)
        for sock in [*self._receiving, *self._sending]:
            self._drop(sock)
        for waiting in (self._arrivals, self._answers):
            while not waiting.empty():
                self._close(waiting.get()[0])
        self._selector.close()
        self._wakeup.close()
        self._waker.close()

    # -- the I/O thread ---------------------------------------------------------------------------------
    def _wake(self) -> None:
        try:
            self._waker.send(b"\0")
        except OSError:  # the buffer is full (a wake-up is pending anyway) or the server is closed
            pass

    def _serve_io(self) -> None:
        """Read the requests and write the answers as the sockets allow, until the server is closed."""
        while not self._closed:
            deadlines = [c.deadline for c in (*self._receiving.values(), *self._sending.values())]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            for key, _ in self._selector.select(timeout):
                sock = key.fileobj
                try:
                    if sock is self._wakeup:
                        self._take_arrivals()
                        self._take_answers()
                    elif sock in self._receiving:
                        self._read(sock)  # type: ignore[arg-type]
                    elif sock in self._sending:
                        self._write(sock)  # type: ignore[arg-type]
                except Exception as exc:  # noqa: BLE001 - one connection's fault must not stop the thread
                    sys.stderr.write(f"gridnav explore: a connection failed: {_one_line(exc)}\n")
                    if sock is not self._wakeup:
                        self._drop(sock)  # type: ignore[arg-type]
            now = time.monotonic()
            for sock, arrival in list(self._receiving.items()):
                if arrival.deadline <= now:
                    self._refuse(sock, HTTPStatus.REQUEST_TIMEOUT,
                                 f"the request did not arrive whole within {self.request_timeout:g} s")
            for sock, departure in list(self._sending.items()):
                if departure.deadline <= now:  # the client does not read its answer: nobody to tell
                    self._drop(sock)

    def _take_arrivals(self) -> None:
        try:
            while self._wakeup.recv(4096):
                pass
        except OSError:  # nothing more to read
            pass
        while not self._arrivals.empty():
            sock, address = self._arrivals.get()
            held = len(self._receiving) + len(self._sending)
            if held >= self.max_connections:
                self._refuse(sock, HTTPStatus.SERVICE_UNAVAILABLE,
                             f"the server holds {held} connections already; try again in a moment", retry=True)
                continue
            sock.setblocking(False)
            self._receiving[sock] = _Arrival(address, time.monotonic() + self.request_timeout)
            self._selector.register(sock, selectors.EVENT_READ)

    def _read(self, sock: socket.socket) -> None:
        arrival = self._receiving[sock]
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:  # reset by the client
            data = b""
        if not data:  # the client hung up before its request was whole: nobody to answer
            return self._drop(sock)
        if not arrival.feed(data):
            if arrival.body_start < 0 and len(arrival.data) > MAX_HEADERS:
                self._refuse(sock, HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE,
                             f"the request line and headers must be at most {MAX_HEADERS:,} bytes")
            return
        self._selector.unregister(sock)
        del self._receiving[sock]
        with self._count_lock:
            admitted = self._in_flight < self.workers + self.queued
            if admitted:
                self._in_flight += 1
        if not admitted:
            return self._refuse(sock, HTTPStatus.SERVICE_UNAVAILABLE,
                                f"the server is answering {self.workers + self.queued} requests already; "
                                "try again in a moment", retry=True, received=True)
        self._jobs.put((sock, arrival.address, bytes(arrival.data)))

    def _take_answers(self) -> None:
        while not self._answers.empty():
            sock, answer = self._answers.get()
            if not answer:  # nothing to send (a fault that could not be answered)
                self._close(sock)
                continue
            self._sending[sock] = _Departure(memoryview(answer), time.monotonic() + self.request_timeout)
            self._selector.register(sock, selectors.EVENT_WRITE)
            self._write(sock)

    def _write(self, sock: socket.socket) -> None:
        departure = self._sending[sock]
        try:
            departure.sent += sock.send(departure.data[departure.sent:])
        except BlockingIOError:
            return
        except OSError:  # the client hung up: nobody to answer
            return self._drop(sock)
        if departure.sent == len(departure.data):
            self._drop(sock)

    def _refuse(self, sock: socket.socket, status: HTTPStatus, message: str, retry: bool = False,
                received: bool = False) -> None:
        """Answer ``status`` with ``{"error": message}`` (as far as the socket takes it without waiting: a few hundred
        bytes into an empty buffer) and close."""
        try:
            sock.setblocking(False)
            sock.send(_answer_bytes(status, message, {"Retry-After": str(RETRY_AFTER)} if retry else None))
            if not received:  # read what the client sent, so that closing does not reset the connection
                sock.recv(65536)
        except OSError:
            pass
        self._drop(sock)

    def _drop(self, sock: socket.socket) -> None:
        """Forget the connection and close it."""
        self._receiving.pop(sock, None)
        self._sending.pop(sock, None)
        try:
            self._selector.unregister(sock)
        except (KeyError, ValueError):  # not registered, or closed already
            pass
        self._close(sock)

    @staticmethod
    def _close(sock: socket.socket) -> None:
        try:
            sock.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        sock.close()

    # -- the workers ------------------------------------------------------------------------------------
    def _work(self) -> None:
        """Answer whole requests in memory, one at a time, and hand the answers to the I/O thread, until told to
        stop."""
        while (job := self._jobs.get()) is not None:
            sock, address, received = job
            answer = b""
            try:
                handler = self.RequestHandlerClass(sock, address, self, received=received)  # type: ignore[call-arg]
                answer = handler.answer  # type: ignore[attr-defined]
            except Exception:  # noqa: BLE001 - one line on the terminal, the thread goes on
                self.handle_error(sock, address)
            finally:
                with self._count_lock:
                    self._in_flight -= 1
                self._answers.put((sock, answer))
                self._wake()


class ExploreHandler(BaseHTTPRequestHandler):
    """The page's files at ``/`` and ``/static/NAME``, and the JSON API under ``/api/``.

    ``received`` is the whole request, as :class:`ExploreServer` read it: the handler reads it from memory and writes
    its answer to memory (``answer``, for the server to send), never touching the client's socket. None reads and
    writes the socket, as a stdlib handler does.
    """

    server: ExploreServer
    server_version = "gridnav-explore"
    _answered = False  # whether the answer's headers went out (a fault after that cannot be answered 500)

    def __init__(self, request: Any, client_address: tuple, server: Any, *, received: bytes | None = None) -> None:
        self.received = received
        self.answer = b""
        super().__init__(request, client_address, server)

    def setup(self) -> None:
        if self.received is None:
            self.timeout = getattr(self.server, "request_timeout", TIMEOUT)  # each read and write of the socket
            return super().setup()
        self.connection = self.request
        self.rfile = io.BytesIO(self.received)
        self.wfile = io.BytesIO()

    def finish(self) -> None:
        if self.received is not None:
            self.answer = self.wfile.getvalue()
        super().finish()

    def handle(self) -> None:
        """Answer the request. A fault of the server's own is answered 500 (when the client still listens) and shown
        on the terminal in one line; a client that hangs up or stops reading (on a socket the handler reads and
        writes itself) is let go quietly."""
        try:
            super().handle()
        except Exception as exc:  # noqa: BLE001 - whatever a client sends, no traceback on the terminal
            self.close_connection = True
            if not _hung_up(exc):
                self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        line = _one_line(exc)
        request = " ".join(getattr(self, "requestline", "").split()[:2])[:200] or "a request"
        sys.stderr.write(f"gridnav explore: {request} failed: {line}\n")
        if self.received is not None:  # nothing has left yet: the 500 replaces what was written
            self.wfile = io.BytesIO()
        elif self._answered:
            return
        self._headers_buffer = []
        try:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"the server failed on this request ({line})")
        except OSError:
            pass

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        """Quiet: the terminal shows the URL, not every click."""

    # -- answers -------------------------------------------------------------------------------
    def _send(self, status: int, body: bytes, content_type: str, extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self' blob: data:")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self._answered = True
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _same_origin(self) -> bool:
        """Whether the request comes from the page this server serves (Host, and Origin when sent)."""
        if self.headers.get("Host", "") not in self.server.allowed_hosts:
            return False
        origin = self.headers.get("Origin")
        if origin is not None and origin not in {f"http://{h}" for h in self.server.allowed_hosts}:
            return False
        return self.headers.get("Sec-Fetch-Site", "same-origin") in ("same-origin", "none")

    # -- methods ---------------------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        if not self._same_origin():
            return self._error(HTTPStatus.FORBIDDEN, "requests from other origins are refused")
        url = urlsplit(self.path)
        try:
            if url.path in ("/", "/index.html"):
                return self._file("index.html")
            if url.path.startswith("/static/"):
                return self._file(url.path[len("/static/"):])
            if url.path == "/api/info":
                return self._json(HTTPStatus.OK, self.server.explorer.info())
            if url.path == "/api/map":
                query = parse_qs(url.query)
                source = query.get("source", ["authors"])[0]
                key = "seed" if source == "generated" else "index"
                text = query.get(key, ["0"])[0]
                if not re.fullmatch(r"\d{1,10}", text):
                    raise RequestError(f"{key} must be a non-negative integer, got {text!r}")
                return self._json(HTTPStatus.OK, self.server.explorer.map(source, int(text)))
        except RequestError as exc:
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        return self._error(HTTPStatus.NOT_FOUND, f"no such page: {url.path}")

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        if not self._same_origin():
            return self._error(HTTPStatus.FORBIDDEN, "requests from other origins are refused")
        routes = {"/api/plan": self.server.explorer.plan, "/api/overlay": self.server.explorer.overlay,
                  "/api/attack": self.server.explorer.attack, "/api/cancel": self.server.explorer.cancel}
        path = urlsplit(self.path).path
        if path not in routes and path != "/api/npz":
            return self._error(HTTPStatus.NOT_FOUND, f"no such endpoint: POST {path}")
        try:
            payload = self._body()
            if path == "/api/npz":
                body = map_npz(payload, self.server.explorer.size)
                return self._send(HTTPStatus.OK, body, "application/octet-stream",
                                  {"Content-Disposition": 'attachment; filename="gridnav_map.npz"'})
            return self._json(HTTPStatus.OK, routes[path](payload))
        except RequestError as exc:
            return self._error(exc.status, str(exc))
        except ValueError as exc:  # a map the package's own checks refuse
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))

    def _body(self) -> Any:
        """The request's JSON, its length checked before a byte of it is read; :class:`RequestError` (400, 411 or
        413) with what is wrong: no or a bad ``Content-Length``, too large, not JSON, not UTF-8, nested too deep."""
        text = self.headers.get("Content-Length")
        if text is None:
            raise RequestError("send the request body with a Content-Length header", HTTPStatus.LENGTH_REQUIRED)
        length = _content_length(text)
        if length is None:
            raise RequestError(f"Content-Length must be a number of bytes, got {text[:40]!r}")
        if length > MAX_BODY:
            raise RequestError(f"the request body must be at most {MAX_BODY:,} bytes, its Content-Length is "
                               f"{text.strip()[:40]}", HTTPStatus.REQUEST_ENTITY_TOO_LARGE)
        if "json" not in self.headers.get("Content-Type", ""):
            raise RequestError("send the request body as JSON (Content-Type: application/json)")
        data = self.rfile.read(length)
        if len(data) < length:
            raise RequestError(f"the request body ended after {len(data):,} of the {length:,} bytes its "
                               "Content-Length announced")
        try:
            return loads_json(data or b"null", "the request body", max_bytes=MAX_BODY)
        except ValueError as exc:  # too large, too deep, not UTF-8, not JSON: one line saying which
            raise RequestError(str(exc)) from None

    def _file(self, name: str) -> None:
        path = self.server.files.get(name)  # a name of the static folder, never a path built from the request
        if path is None:
            return self._error(HTTPStatus.NOT_FOUND, f"no such file: {name}")
        self._send(HTTPStatus.OK, path.read_bytes(), CONTENT_TYPES[path.suffix])


def make_server(explorer: Explorer, host: str = "127.0.0.1", port: int = 0, **limits: Any) -> ExploreServer:
    """An :class:`ExploreServer` bound to ``host:port`` (0: any free port; its URL is ``server.url``); ``limits``
    are its keywords ``request_timeout``, ``workers``, ``queued`` and ``max_connections`` (default: the module's
    :data:`TIMEOUT`, :data:`WORKERS`, :data:`QUEUED`, :data:`MAX_CONNECTIONS`).

    Raises:
        OSError: the port is in use, or the address cannot be bound; the message says which.
    """
    try:
        return ExploreServer((host, port), explorer, **limits)
    except OSError as exc:
        reason = "is in use" if getattr(exc, "errno", None) in (98, 48, 10048) else f"cannot be bound: {exc.strerror}"
        raise OSError(f"port {port} on {host} {reason}; pick another with --port") from None


__all__ = ["ATTACKS", "DEFAULT_MAPS", "EditedMap", "ExploreHandler", "ExploreServer", "Explorer", "OVERLAYS",
           "RequestError", "default_map_index", "make_server", "map_npz", "parse_map", "static_files"]
