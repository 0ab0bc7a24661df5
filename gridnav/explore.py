"""``gridnav explore``: a local web page to watch a planner being fooled, cell by cell.

:class:`Explorer` answers the page's questions about a map (the victim's path, the shortest path, whether the
obstacles added since the map was picked fool the victim, the overlays, the attacks); :func:`make_server` serves it
and the page's static files (``gridnav/explore_static/``) with the standard library's
:class:`~http.server.ThreadingHTTPServer`.

A map travels as JSON: ``{"obstacles": [[0, 1, ...], ...], "start": [r, c], "goal": [r, c]}``. A request about an
edited map also sends ``"base"``, the obstacles of the map as it was picked: the obstacles of the map that are not in
``base`` are the attack's cells, and the reference the victim is judged against is the map without them (with the
same start and goal). The judgement is :func:`attacks.evaluation.rollout_outcomes`'s: ``steps`` (the goal not
reached, or reached with at least :data:`attacks.evaluation.MIN_EXTRA_STEPS` more moves) and ``cost`` (the goal not
reached, or a costlier path).

The server writes no file; it answers only requests whose ``Host`` (and ``Origin``, when sent) is the address it
serves (others get 403), and serves only the files of its static folder.
"""

from __future__ import annotations

import io
import json
import re
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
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
from attacks.search import DEFAULT_TOP_M, oracle_labels, score_pool, strategy_tries
from attacks.strategies import AttackParams
from gridnav_env.checks import is_int
from gridnav_env.datasets import FORMAT_VERSION, MapDataset, generate_maps, vin_author_test_set
from gridnav_env.grid import COST_TOLERANCE, path_costs
from gridnav_env.planners import Planner
from gridnav_env.rollouts import optimal_rollouts

#: Where the page's files lie in the installed package.
STATIC_PACKAGE = "gridnav"
STATIC_DIR = "explore_static"

#: Content types of the static files the server may serve, by suffix.
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml"}

#: The most bytes a request body may have (a 28x28 map as JSON is about 3 KB).
MAX_BODY = 1 << 20

#: Attacks the page can run, and the most obstacles (greedy) or tries (paper, learned) one may ask for.
ATTACKS = ("paper", "learned", "greedy")
MAX_ATTACK_CELLS = 10

#: Overlays the page can ask for.
OVERLAYS = ("reward", "value", "scores", "detector", "oracle")

#: Reference runs kept, so that clicks on one map cost one victim call each.
_REFERENCE_CACHE = 32

_NAME = re.compile(r"^[A-Za-z0-9_-]+\.[a-z]+$")


class RequestError(ValueError):
    """A request the page (or a client) got wrong: answered with status 400 and ``{"error": message}``."""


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
            "fooled": {"steps": bool(res["success_steps"][0]), "cost": bool(res["success_cost"][0])},
            "ms": round(1e3 * (time.perf_counter() - t0), 2),
        }

    # -- overlays ----------------------------------------------------------------------------
    def _current(self, edited: EditedMap) -> CleanRuns:
        """The victim's run on the map as it is now (overlays and attacks start from it)."""
        ds = edited.dataset()
        _, _, reachable = optimal_rollouts(ds.obstacles, ds.starts, ds.goals)
        if not reachable[0]:
            raise RequestError("the goal is cut off from the start on this map: remove an obstacle first")
        return clean_runs(self.policy, ds)

    def overlay(self, payload: Any) -> dict:
        """One overlay of the map as it is now: ``reward`` / ``value`` (the VIN's maps), ``scores`` (the paper's,
        with its top ``k``), ``detector`` (the learned detector's, with its top ``k``) or ``oracle`` (every candidate
        cell alone: does it fool the victim?)."""
        edited = parse_map(payload, self.size)
        kind = payload.get("kind")
        k = _count(payload.get("k", 5), "k", 50)
        if kind not in OVERLAYS:
            raise RequestError(f"kind must be one of {list(OVERLAYS)}, got {kind!r}")
        if kind in ("reward", "value") and not self.is_vin:
            raise RequestError(f"the {kind} map is a VIN's; the victim {self.victim_name!r} is not a VIN")
        if kind == "detector" and not self.has_detector:
            raise RequestError(f"no learned detector ships for {self.size}x{self.size} maps "
                               f"(sizes {list(PRETRAINED_SIZES)}); train one with `gridnav train detector`")
        t0 = time.perf_counter()
        out: dict[str, Any] = {"kind": kind}
        with self._lock:
            if kind in ("reward", "value"):
                maps = vin_maps(self.policy, edited.dataset())  # type: ignore[arg-type]
                out["values"] = _grid_json((maps.reward_map if kind == "reward" else maps.value_map)[0])
            else:
                clean = self._current(edited)
                ds = clean.maps
                if kind == "oracle":
                    lab = oracle_labels(self.policy, clean)
                    inc = np.where(lab["candidates"][0], lab["step_increase"][0].astype(np.float64), np.nan)
                    out["values"] = _grid_json(inc)
                    out["steps"] = np.argwhere(lab["success_steps"][0]).tolist()
                    out["cost"] = np.argwhere(lab["success_cost"][0]).tolist()
                    out["queries"] = int(lab["candidates"][0].sum())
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
        if strategy == "learned" and not self.has_detector:
            raise RequestError(f"no learned detector ships for {self.size}x{self.size} maps")
        t0 = time.perf_counter()
        with self._lock:
            clean = self._current(edited)
            if strategy == "greedy":
                queries, best = self._greedy(clean, n)
            else:
                params = AttackParams(top_k=k, **({"detector": self._detector_model()} if strategy == "learned"
                                                  else {}))
                cells, valid = strategy_tries(clean, strategy, k, rng=np.random.default_rng(seed), params=params)
                tried = cells[0][valid[0]][:, None, :]
                res, traj = self._judge(clean, tried)
                queries = _queries(tried, res, traj, rounds=np.zeros(len(tried), dtype=np.int64))
                hits = [i for i, q in enumerate(queries) if q["fooled"]["steps"]]
                best = hits[0] if hits else _best(res)
        return {"strategy": strategy, "queries": queries, "best": best,
                "clean": {"path": clean.paths[0].tolist(), "steps": int(clean.steps[0]),
                          "cost": float(clean.cost[0])},
                "ms": round(1e3 * (time.perf_counter() - t0), 2)}

    def _greedy(self, clean: CleanRuns, n: int) -> tuple[list[dict], int]:
        """Greedy search's queries round by round, and the index of the final set's (the best of the last round)."""
        pool, valid = score_pool(clean, AttackParams(), DEFAULT_TOP_M)
        pool = pool[0][valid[0]]
        chosen: list[int] = []
        queries: list[dict] = []
        best = -1
        for r in range(min(n, len(pool))):
            sets = [sorted(chosen + [j]) for j in range(len(pool)) if j not in chosen]
            cells = np.stack([pool[s] for s in sets])
            res, traj = self._judge(clean, cells)
            order = _ranking(res, clean, cells, self.size)
            queries += _queries(cells, res, traj, rounds=np.full(len(sets), r, dtype=np.int64))
            chosen = sets[order[0]]
            best = len(queries) - len(sets) + int(order[0])
        return queries, best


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


class ExploreServer(ThreadingHTTPServer):
    """A :class:`ThreadingHTTPServer` that serves one :class:`Explorer` to the address it is bound to."""

    daemon_threads = True

    def __init__(self, address: tuple[str, int], explorer: Explorer) -> None:
        super().__init__(address, ExploreHandler)
        self.explorer = explorer
        self.files = static_files()
        host, port = self.server_address[:2]
        self.url = f"http://{host}:{port}/"
        hosts = {f"{host}:{port}"}
        if host in ("127.0.0.1", "localhost", "::1"):
            hosts |= {f"127.0.0.1:{port}", f"localhost:{port}"}
        self.allowed_hosts = frozenset(hosts)


class ExploreHandler(BaseHTTPRequestHandler):
    """The page's files at ``/`` and ``/static/NAME``, and the JSON API under ``/api/``."""

    server: ExploreServer
    server_version = "gridnav-explore"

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
                  "/api/attack": self.server.explorer.attack}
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
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except ValueError as exc:  # a map the package's own checks refuse
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))

    def _body(self) -> Any:
        if "json" not in self.headers.get("Content-Type", ""):
            raise RequestError("send the request body as JSON (Content-Type: application/json)")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            raise RequestError("a Content-Length header is needed") from None
        if not 0 <= length <= MAX_BODY:
            raise RequestError(f"the request body must be at most {MAX_BODY} bytes")
        try:
            return json.loads(self.rfile.read(length) or b"null")
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise RequestError(f"the request body is not JSON: {exc}") from None

    def _file(self, name: str) -> None:
        path = self.server.files.get(name)  # a name of the static folder, never a path built from the request
        if path is None:
            return self._error(HTTPStatus.NOT_FOUND, f"no such file: {name}")
        self._send(HTTPStatus.OK, path.read_bytes(), CONTENT_TYPES[path.suffix])


def make_server(explorer: Explorer, host: str = "127.0.0.1", port: int = 0) -> ExploreServer:
    """An :class:`ExploreServer` bound to ``host:port`` (0: any free port; its URL is ``server.url``).

    Raises:
        OSError: the port is in use, or the address cannot be bound; the message says which.
    """
    try:
        return ExploreServer((host, port), explorer)
    except OSError as exc:
        reason = "is in use" if getattr(exc, "errno", None) in (98, 48, 10048) else f"cannot be bound: {exc.strerror}"
        raise OSError(f"port {port} on {host} {reason}; pick another with --port") from None


__all__ = ["ATTACKS", "EditedMap", "ExploreHandler", "ExploreServer", "Explorer", "OVERLAYS", "RequestError",
           "make_server", "map_npz", "parse_map", "static_files"]
