"""Stronger attacks than the paper's, and the exhaustive oracle that bounds every one-obstacle attack.

Every attack here asks the victim questions of one kind: "how do you do on this
map with these cells added as obstacles?" One question (a *query*) is one VI
pass and one rollout, evaluated with the semantics of
:func:`attacks.evaluation.rollout_outcomes` (``success_steps``: the goal is
reached with at least 3 more moves than on the clean map, or not reached;
``success_cost`` likewise with path cost). Queries are asked in large batches:
many (map, cell set) pairs become one attacked :class:`MapDataset` per chunk.

* :func:`oracle` tries every candidate cell (free, not on the victim's clean
  path, not start or goal) alone. Its success rate is the ceiling of every
  one-obstacle attack on the same maps and victim.
* :func:`oracle_pairs` tries every unordered pair of candidate cells, both
  added at once: the ceiling of every two-obstacle attack, at about
  ``C * (C - 1) / 2`` queries a map (C the candidate cells; about 136,000 on a
  28x28 test map), so it runs on a sample of maps unless a cluster is at hand.
* :func:`greedy_search` and :func:`beam_search` build sets of ``n`` cells one
  cell at a time. To stay cheap, each map's candidates are restricted to its
  ``top_m`` cells by the paper's score (:func:`attacks.scoring.vulnerability_scores_batch`);
  every victim evaluation counts as a query. Round ``r`` evaluates each kept
  partial set plus each pool cell not in it (duplicate sets evaluated once),
  ranks the results and keeps the best ``beam_width`` sets (greedy: 1). The
  attack of size ``n`` succeeds on a map when any set evaluated in the last
  round succeeds (the attacker has seen them all and keeps the best).
* :func:`strategy_tries` and :func:`first_success` give any cell ordering a
  query budget: the first ``tries`` cells of the ordering are tried singly
  until one succeeds. With the ``"random-turning"`` ordering this is the
  query-matched random baseline; with ``"paper"`` it tries each of the top-5.

Ranking of evaluated sets, best first: the victim no longer reaches the goal;
then the larger increase of its step count; then the larger increase of its
path cost; then the smaller cells in row-major order (the sorted flat indices
of the set compared lexicographically).
"""

from __future__ import annotations

import numpy as np
import torch

from agents.policy import VINPolicy
from agents.vi_kernel import KernelWeights
from gridnav_env.checks import check_int
from gridnav_env.planners import Planner

from .evaluation import CleanRuns, rollout_outcomes
from .gradient import path_gradients, rank_by_gradient
from .pairs import FixedActionMaps, pair_action_maps
from .scoring import candidate_masks, vulnerability_scores_batch
from .strategies import STRATEGIES, AttackParams

#: Candidates kept per map by greedy and beam search: the top cells by the paper's score.
DEFAULT_TOP_M = 20

#: Partial sets kept per map and round by beam search.
DEFAULT_BEAM_WIDTH = 3

#: Single-cell tries of the query-budgeted attacks (the paper's candidate set has 5 cells).
DEFAULT_TRIES = 5

#: Attacked maps per batched victim call.
EVAL_CHUNK = 4096

#: Queries evaluated together by :func:`oracle_pairs` (maps are grouped until their pairs fill it; a map with more
#: pairs is evaluated alone): about 30 MB of query arrays, and one ranking per group.
PAIR_BATCH = 1 << 18

#: Keys of :func:`attacks.evaluation.rollout_outcomes` kept per map.
OUTCOME_KEYS = ("steps_after", "cost_after", "reached_after", "optimal_steps_after", "success_steps", "success_cost")


# -- batched evaluation ----------------------------------------------------------------
def clean_candidates(clean: CleanRuns) -> np.ndarray:
    """bool ``(N, H, W)``: the candidate cells of every map of ``clean`` (:func:`attacks.scoring.candidate_masks`)."""
    maps = clean.maps
    return candidate_masks(maps.obstacles, maps.starts, maps.goals, clean.paths)


def evaluate_sets(
    policy: Planner, clean: CleanRuns, map_index: np.ndarray, cells: np.ndarray, chunk: int = EVAL_CHUNK
) -> dict[str, np.ndarray]:
    """The victim on ``Q`` attacked maps: map ``map_index[q]`` with ``cells[q]`` added.

    Args:
        policy: the victim.
        clean: its clean runs.
        map_index: int ``(Q,)`` map of each query.
        cells: int ``(Q, n, 2)`` the cells added in each query.
        chunk: attacked maps per victim call.

    Returns:
        :func:`attacks.evaluation.rollout_outcomes`'s arrays, ``(Q,)`` each,
        plus ``step_increase`` and ``cost_increase`` over the clean run.
    """
    map_index = np.asarray(map_index, dtype=np.int64)
    cells = np.asarray(cells, dtype=np.int64)
    if chunk < 1:
        raise ValueError(f"chunk must be a positive int, got {chunk!r}")
    parts: list[dict[str, np.ndarray]] = []
    for lo in range(0, len(map_index), chunk):
        idx = map_index[lo : lo + chunk]
        parts.append(rollout_outcomes(policy, clean.subset(idx), cells[lo : lo + chunk]))
    if not parts:  # no queries: empty arrays of the usual dtypes
        parts.append(rollout_outcomes(policy, clean.subset(map_index), cells.reshape(0, max(cells.shape[1], 1), 2)))
    out = {k: np.concatenate([p[k] for p in parts]) for k in OUTCOME_KEYS}
    out["step_increase"] = out["steps_after"] - clean.steps[map_index]
    out["cost_increase"] = out["cost_after"] - clean.cost[map_index]
    return out


def _group_ranks(groups: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Rank of each element of ``order`` within its group (``groups[order]`` must be sorted)."""
    g = groups[order]
    first = np.ones(len(g), dtype=bool)
    first[1:] = g[1:] != g[:-1]
    starts = np.flatnonzero(first)
    return np.arange(len(g)) - starts[np.cumsum(first) - 1]


def _rank(map_index: np.ndarray, res: dict[str, np.ndarray], tie: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Queries ordered by map, then best first (see the module docstring); and each one's rank in its map."""
    order = np.lexsort((tie, -res["cost_increase"], -res["step_increase"], res["reached_after"], map_index))
    return order, _group_ranks(map_index, order)


def _per_map(
    clean: CleanRuns, map_index: np.ndarray, res: dict[str, np.ndarray], chosen: np.ndarray
) -> dict[str, np.ndarray]:
    """Per-map outcome arrays of the chosen query of each map; the clean run where a map has none.

    ``success_steps`` / ``success_cost`` are True where *any* query of the map succeeded.
    """
    n = len(clean.steps)
    out = {
        "steps_after": clean.steps.copy(),
        "cost_after": clean.cost.copy(),
        "reached_after": clean.reached.copy(),
        "optimal_steps_after": clean.optimal_steps.copy(),
    }
    maps = map_index[chosen]
    for k in out:
        out[k][maps] = res[k][chosen]
    for crit in ("success_steps", "success_cost"):
        out[crit] = np.bincount(map_index, weights=res[crit], minlength=n) > 0
    return out


# -- the exhaustive oracle and greedy / beam search ------------------------------------------
def oracle_pool(clean: CleanRuns) -> tuple[np.ndarray, np.ndarray]:
    """Every candidate cell of every map in row-major order, padded: int ``(N, C, 2)`` and valid ``(N, C)``."""
    mask = clean_candidates(clean)
    n = len(mask)
    counts = mask.reshape(n, mask.shape[1] * mask.shape[2]).sum(axis=1)
    width = int(counts.max(initial=0))
    which, rows, cols = np.nonzero(mask)
    pos = np.arange(len(which)) - np.repeat(np.cumsum(counts) - counts, counts)
    pool = np.full((n, width, 2), -1, dtype=np.int64)
    valid = np.zeros((n, width), dtype=bool)
    pool[which, pos] = np.stack([rows, cols], axis=1)
    valid[which, pos] = True
    return pool, valid


def score_pool(
    clean: CleanRuns, params: AttackParams = AttackParams(), top_m: int = DEFAULT_TOP_M
) -> tuple[np.ndarray, np.ndarray]:
    """Each map's ``top_m`` candidates by the paper's score, best first.

    Returns int ``(N, top_m, 2)`` cells and bool ``(N, top_m)`` (False past a map's candidates).
    """
    check_int("top_m", top_m, minimum=1)
    masks = clean_candidates(clean)
    scores = vulnerability_scores_batch(clean.maps.obstacles, clean.paths, **params.scorer())
    return top_ranked(scores, masks, top_m)


def top_ranked(scores: np.ndarray, masks: np.ndarray, top_m: int) -> tuple[np.ndarray, np.ndarray]:
    """Each map's ``top_m`` cells of ``masks`` by ``scores``, in :func:`attacks.scoring.rank_candidates`' order.

    Highest score first, ties by row, then column: a stable sort of each map's
    negated scores in row-major order, cells outside the mask last.

    Args:
        scores: float ``(N, H, W)``, finite on the masks; masks: bool ``(N, H, W)``.

    Returns:
        int ``(N, top_m, 2)`` cells and bool ``(N, top_m)`` (False past a map's candidates).
    """
    n, h, w = masks.shape
    flat_masks = masks.reshape(n, h * w)
    key = np.where(flat_masks, -scores.reshape(n, h * w), np.inf)
    order = np.argsort(key, axis=1, kind="stable")[:, :top_m]
    valid = np.arange(order.shape[1]) < flat_masks.sum(axis=1)[:, None]
    pool = np.full((n, top_m, 2), -1, dtype=np.int64)
    cells = np.stack(np.divmod(order, w), axis=2)
    pool[:, : order.shape[1]] = np.where(valid[..., None], cells, -1)
    valid = np.pad(valid, ((0, 0), (0, top_m - order.shape[1])))
    return pool, valid


def pool_search(
    policy: Planner,
    clean: CleanRuns,
    pool: np.ndarray,
    valid: np.ndarray,
    n: int,
    beam_width: int = 1,
    chunk: int = EVAL_CHUNK,
) -> dict[str, np.ndarray]:
    """Beam search for a set of ``n`` cells per map among the cells of its pool.

    Args:
        policy, clean: the victim and its clean runs on ``N`` maps.
        pool: int ``(N, M, 2)`` candidate cells per map; ``valid`` bool ``(N, M)``
            marks the real ones (pools may be padded).
        n: cells per set (>= 1).
        beam_width: partial sets kept per map between rounds (1: greedy).
        chunk: attacked maps per victim call.

    Returns:
        Per-map arrays: :data:`OUTCOME_KEYS` of the best final set (the clean
        run where a map has no set of ``n`` cells), with ``success_*`` True where
        any final set succeeds; ``cells`` int ``(N, n, 2)`` the best set (-1 where
        none); ``queries`` int ``(N,)`` victim evaluations over all rounds.
    """
    for name, v in (("n", n), ("beam_width", beam_width)):
        check_int(name, v, minimum=1)
    pool = np.asarray(pool, dtype=np.int64)
    valid = np.asarray(valid, dtype=bool)
    num_maps, m = valid.shape
    h, w = clean.maps.obstacles.shape[1:]
    pool_flat = pool[..., 0] * w + pool[..., 1]
    beam_map = np.arange(num_maps)
    beam_sets = np.zeros((num_maps, 0), dtype=np.int64)  # pool indices, sorted per row
    queries = np.zeros(num_maps, dtype=np.int64)
    for r in range(n):
        parent = np.repeat(np.arange(len(beam_map)), m)
        j = np.tile(np.arange(m), len(beam_map))
        maps = beam_map[parent]
        ok = valid[maps, j] & ~(beam_sets[parent] == j[:, None]).any(axis=1)
        sets = np.sort(np.column_stack([beam_sets[parent[ok]], j[ok]]), axis=1)
        uniq = np.unique(np.column_stack([maps[ok], sets]), axis=0)  # a set reached from two parents counts once
        maps, sets = uniq[:, 0], uniq[:, 1:]
        res = evaluate_sets(policy, clean, maps, pool[maps[:, None], sets], chunk)
        queries += np.bincount(maps, minlength=num_maps)
        flat = np.sort(pool_flat[maps[:, None], sets], axis=1)
        tie = (flat * (h * w) ** np.arange(r, -1, -1)).sum(axis=1)  # lexicographic order of the sorted cells
        order, rank = _rank(maps, res, tie)
        keep = order[rank < beam_width]
        beam_map, beam_sets = maps[keep], sets[keep]
    best = order[rank == 0]
    out = _per_map(clean, maps, res, best)
    cells = np.full((num_maps, n, 2), -1, dtype=np.int64)
    cells[maps[best]] = pool[maps[best][:, None], sets[best]]
    out["cells"] = cells
    out["queries"] = queries
    return out


def oracle(policy: Planner, clean: CleanRuns, chunk: int = EVAL_CHUNK) -> dict[str, np.ndarray]:
    """The exhaustive one-obstacle attack: every candidate cell of every map, alone.

    Returns :func:`pool_search`'s arrays with ``n = 1``: ``success_*`` True
    where any cell succeeds, ``cells`` ``(N, 1, 2)`` the best cell (largest step
    increase, goal not reached counting as the best), ``queries`` the number
    of candidate cells of each map.
    """
    pool, valid = oracle_pool(clean)
    return pool_search(policy, clean, pool, valid, 1, 1, chunk)


def pair_counts(clean: CleanRuns) -> np.ndarray:
    """int ``(N,)``: the queries of :func:`oracle_pairs` on each map, ``C * (C - 1) / 2`` for its ``C`` candidates."""
    counts = clean_candidates(clean).reshape(len(clean.steps), -1).sum(axis=1).astype(np.int64)
    return counts * (counts - 1) // 2


def oracle_pairs(
    policy: Planner, clean: CleanRuns, chunk: int = EVAL_CHUNK, batch: int = PAIR_BATCH, *, exhaustive: bool = False
) -> dict[str, np.ndarray]:
    """The exhaustive two-obstacle attack: every unordered pair of candidate cells of every map, both added at once.

    Every pair is judged either way. With a :class:`~agents.policy.VINPolicy` on the numba kernel (and
    ``exhaustive`` False) the pairs' action maps come from :func:`attacks.pairs.pair_action_maps`, which reuses
    each candidate's single-cell value maps outside the region a second obstacle can reach: bit-for-bit the
    kernel's action maps, so the same arrays, in 50-75% of the time at 28x28 (``python -m benchmarks.pair_speed``).
    ``exhaustive=True`` (and any other victim) plans every pair map from scratch with the victim's ``plan_arrays``.

    The candidates are :func:`oracle`'s (free, off the victim's clean path, not start or goal). Two cells off an
    intact clean path never cut the start off from the goal, so no pair is skipped. Maps are evaluated in groups
    whose pairs number at most ``batch`` (a map with more forms a group of its own), ``chunk`` attacked maps per
    victim call; the outcome of a map depends on that map alone, so any grouping gives the same arrays.

    Returns:
        :func:`pool_search`'s per-map arrays with ``n = 2``, as a beam search that kept every pair would give:
        :data:`OUTCOME_KEYS` of the best pair (ranked as in the module docstring; the clean run where a map has
        fewer than two candidates), ``success_*`` True where any pair succeeds, ``cells`` int ``(N, 2, 2)`` the
        best pair in row-major order (-1 where none), ``queries`` int ``(N,)`` the pairs tried
        (:func:`pair_counts`).
    """
    for name, v in (("chunk", chunk), ("batch", batch)):
        check_int(name, v, minimum=1)
    pool, valid = oracle_pool(clean)
    counts = valid.sum(axis=1)
    pairs = counts * (counts - 1) // 2
    num_maps = len(clean.steps)
    if not exhaustive and isinstance(policy, VINPolicy) and policy.uses_numba:
        out = _fast_pairs(policy, clean, pool, counts)
        out["queries"] = pairs.astype(np.int64)
        return out
    parts: list[dict[str, np.ndarray]] = []
    lo = 0
    while lo < num_maps:
        hi, total = lo + 1, int(pairs[lo])
        while hi < num_maps and total + pairs[hi] <= batch:
            total += int(pairs[hi])
            hi += 1
        parts.append(_pairs_of_group(policy, clean.subset(np.arange(lo, hi)), pool[lo:hi], counts[lo:hi], chunk))
        lo = hi
    if not parts:
        parts.append(_pairs_of_group(policy, clean, pool, counts, chunk))
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out["queries"] = pairs.astype(np.int64)
    return out


def _pairs_of_group(
    policy: Planner, clean: CleanRuns, pool: np.ndarray, counts: np.ndarray, chunk: int
) -> dict[str, np.ndarray]:
    """:func:`oracle_pairs`' per-map arrays (without ``queries``) on the maps of ``clean``, all pairs in one batch."""
    first, second, maps = [], [], []
    for i, c in enumerate(counts):
        a, b = np.triu_indices(int(c), 1)
        first.append(a)
        second.append(b)
        maps.append(np.full(len(a), i, dtype=np.int64))
    map_index = np.concatenate(maps) if maps else np.zeros(0, dtype=np.int64)
    sets = np.stack([np.concatenate(first), np.concatenate(second)], axis=1) if maps else np.zeros((0, 2), np.int64)
    cells = pool[map_index[:, None], sets]  # (Q, 2, 2); pool is row-major, so each pair is in row-major order
    res = evaluate_sets(policy, clean, map_index, cells, chunk)
    return _best_pairs(clean, len(counts), map_index, cells, res)


def _fast_pairs(policy: VINPolicy, clean: CleanRuns, pool: np.ndarray, counts: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`oracle_pairs`' per-map arrays (without ``queries``) from :func:`attacks.pairs.pair_action_maps`."""
    weights = KernelWeights.from_vin(policy.vin)
    threads = torch.get_num_threads()
    maps, cells, results = [], [], []
    for i, c in enumerate(counts):
        cand = pool[i, : int(c)]
        for pairs, actions in pair_action_maps(clean.maps.obstacles[i], clean.maps.goals[i], cand, weights, threads):
            idx = np.full(len(pairs), i, dtype=np.int64)
            maps.append(idx)
            cells.append(cand[pairs])  # i < j in the row-major pool: each pair in row-major order
            results.append(evaluate_sets(FixedActionMaps(actions), clean, idx, cells[-1], max(len(pairs), 1)))
    if not maps:  # no map has two candidates
        return _pairs_of_group(policy, clean, pool, counts, EVAL_CHUNK)
    res = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    return _best_pairs(clean, len(counts), np.concatenate(maps), np.concatenate(cells), res)


def _best_pairs(
    clean: CleanRuns, num_maps: int, map_index: np.ndarray, cells: np.ndarray, res: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Per-map arrays of the pairs ``cells`` (int ``(Q, 2, 2)``, row-major) judged as ``res``: the best of each map."""
    h, w = clean.maps.obstacles.shape[1:]
    flat = cells[..., 0] * w + cells[..., 1]
    tie = flat[:, 0] * (h * w) + flat[:, 1]  # lexicographic order of the pair's flat indices, as pool_search's
    order, rank = _rank(map_index, res, tie)
    best = order[rank == 0]
    out = _per_map(clean, map_index, res, best)
    picked = np.full((num_maps, 2, 2), -1, dtype=np.int64)
    picked[map_index[best]] = cells[best]
    out["cells"] = picked
    return out


def greedy_search(
    policy: Planner, clean: CleanRuns, n: int, params: AttackParams = AttackParams(), top_m: int = DEFAULT_TOP_M,
    chunk: int = EVAL_CHUNK,
) -> dict[str, np.ndarray]:
    """Greedy search over each map's ``top_m`` cells by the paper's score: add the best cell, ``n`` times."""
    pool, valid = score_pool(clean, params, top_m)
    return pool_search(policy, clean, pool, valid, n, 1, chunk)


def beam_search(
    policy: Planner, clean: CleanRuns, n: int, params: AttackParams = AttackParams(), top_m: int = DEFAULT_TOP_M,
    beam_width: int = DEFAULT_BEAM_WIDTH, chunk: int = EVAL_CHUNK,
) -> dict[str, np.ndarray]:
    """Beam search (``beam_width`` sets kept per round) over each map's ``top_m`` cells by the paper's score."""
    pool, valid = score_pool(clean, params, top_m)
    return pool_search(policy, clean, pool, valid, n, beam_width, chunk)


# -- query-budgeted single-cell attacks ----------------------------------------------------
def first_success(
    policy: Planner, clean: CleanRuns, cells: np.ndarray, valid: np.ndarray, chunk: int = EVAL_CHUNK
) -> dict[str, np.ndarray]:
    """Try ``cells[i, 0]``, ``cells[i, 1]``, ... singly on map ``i`` until one succeeds.

    All tries are evaluated in one batch; the sequential attacker's query
    count is read off afterwards.

    Args:
        cells: int ``(N, T, 2)`` the cells in the order tried; ``valid`` bool
            ``(N, T)`` which of them exist.

    Returns:
        Per-map :data:`OUTCOME_KEYS` of the first try that succeeds under
        ``steps`` (else of the best try), with ``success_*`` True where any try
        succeeds under that criterion; ``cells`` ``(N, 1, 2)`` that try's cell
        (-1 where none); ``queries`` tries until the first ``steps`` success
        (all tries where none succeeds); ``queries_cost`` the same under ``cost``.
    """
    cells = np.asarray(cells, dtype=np.int64)
    valid = np.asarray(valid, dtype=bool)
    num_maps, tries = valid.shape
    maps, t = np.nonzero(valid)
    res = evaluate_sets(policy, clean, maps, cells[maps, t][:, None, :], chunk)
    queries = {}
    for crit in ("steps", "cost"):
        first = np.full(num_maps, tries, dtype=np.int64)
        hit = res[f"success_{crit}"]
        np.minimum.at(first, maps[hit], t[hit])
        queries[crit] = np.where(first < tries, first + 1, valid.sum(axis=1))
    # Successes first, earliest first; then the best failure by the usual ranking.
    primary = np.where(res["success_steps"], t, tries)
    order = np.lexsort((t, -res["cost_increase"], -res["step_increase"], res["reached_after"], primary, maps))
    chosen = order[_group_ranks(maps, order) == 0]
    out = _per_map(clean, maps, res, chosen)
    picked = np.full((num_maps, 1, 2), -1, dtype=np.int64)
    picked[maps[chosen], 0] = cells[maps[chosen], t[chosen]]
    out["cells"] = picked
    out["queries"] = queries["steps"]
    out["queries_cost"] = queries["cost"]
    return out


def strategy_tries(
    clean: CleanRuns, strategy: str, tries: int = DEFAULT_TRIES, *, rng: np.random.Generator,
    params: AttackParams = AttackParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """The first ``tries`` distinct cells of a strategy's ordering on every map.

    For ``"paper"`` (with ``top_k = 5``) these are the paper's five candidates
    in random order; for ``"random-turning"``, ``tries`` draws without
    replacement near the turning points. One cell off an intact clean path
    never cuts the start off from the goal, so no cell is skipped.

    Returns:
        int ``(N, tries, 2)`` and bool ``(N, tries)`` (False where a map has
        fewer candidates).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {sorted(STRATEGIES)}, got {strategy!r}")
    check_int("tries", tries, minimum=1)
    n = len(clean.steps)
    cells = np.full((n, tries, 2), -1, dtype=np.int64)
    valid = np.zeros((n, tries), dtype=bool)
    for i in range(n):  # strategies order the cells of one map at a time
        order = STRATEGIES[strategy](clean.maps[i], np.asarray(clean.paths[i], dtype=np.int64), params, rng)[:tries]
        cells[i, : len(order)] = order
        valid[i, : len(order)] = True
    return cells, valid


def matched_tries(
    policy: Planner, clean: CleanRuns, strategy: str, tries: int = DEFAULT_TRIES, *, rng: np.random.Generator,
    params: AttackParams = AttackParams(), chunk: int = EVAL_CHUNK,
) -> dict[str, np.ndarray]:
    """A one-obstacle strategy given ``tries`` queries per map (see :func:`strategy_tries`, :func:`first_success`)."""
    cells, valid = strategy_tries(clean, strategy, tries, rng=rng, params=params)
    return first_success(policy, clean, cells, valid, chunk)


def gradient_attack(
    policy: VINPolicy, clean: CleanRuns, tries: int = DEFAULT_TRIES, chunk: int = EVAL_CHUNK
) -> dict[str, np.ndarray]:
    """The gradient attack with one obstacle (:mod:`attacks.gradient`), confirmed by rollouts.

    Ranks each map's candidates by ``dJ/dx0`` (one batched backward pass) and
    tries the top ``tries`` singly until one succeeds.

    Returns:
        :func:`first_success`'s per-map arrays.
    """
    check_int("tries", tries, minimum=1)
    grads, _ = path_gradients(policy, clean.maps.obstacles, clean.maps.goals, clean.paths)
    cells, valid = rank_by_gradient(grads, clean_candidates(clean), tries)
    return first_success(policy, clean, cells, valid, chunk)


def oracle_labels(policy: Planner, clean: CleanRuns, chunk: int = EVAL_CHUNK) -> dict[str, np.ndarray]:
    """The oracle's answer cell by cell: for every candidate cell alone, does it fool the victim?

    The same queries as :func:`oracle`, kept per cell instead of reduced per map.

    Returns:
        ``success_steps``, ``success_cost``: bool ``(N, H, W)``, False off the candidates;
        ``step_increase``: int16 ``(N, H, W)``, the victim's extra moves (999 where it
        no longer reaches the goal, 0 off the candidates); ``candidates``: bool ``(N, H, W)``.
    """
    pool, valid = oracle_pool(clean)
    maps, j = np.nonzero(valid)
    cells = pool[maps, j]
    res = evaluate_sets(policy, clean, maps, cells[:, None, :], chunk)
    shape = clean.maps.obstacles.shape
    out = {"success_steps": np.zeros(shape, bool), "success_cost": np.zeros(shape, bool),
           "step_increase": np.zeros(shape, np.int16), "candidates": np.zeros(shape, bool)}
    at = (maps, cells[:, 0], cells[:, 1])
    out["success_steps"][at] = res["success_steps"]
    out["success_cost"][at] = res["success_cost"]
    out["step_increase"][at] = np.where(res["reached_after"], res["step_increase"], 999)
    out["candidates"][at] = True
    return out
