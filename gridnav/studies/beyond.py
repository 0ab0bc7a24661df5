"""The rows that ``gridnav reproduce --attacks all`` adds to Table 1: stronger attacks than the paper's.

On the same test maps and VIN: the query-matched baselines (each of a
strategy's first five cells tried alone), the gradient attack, greedy and beam
search over the paper's top-20 cells, the exhaustive one-obstacle oracle
(:mod:`attacks.search`, :mod:`attacks.gradient`), and the learned detector
(:mod:`attacks.detector`): its top n cells in one query, each of its top 5
tried alone, greedy over its top 5 for n >= 2, and the recall curves (each
ordering's first 20 cells tried alone: the learned detector, the paper's
score, the gradient and random candidates). Each row is one unit of the
experiment, keyed ``"<method>/n=<n>"``.

``--attacks ...,oracle2`` adds the exhaustive two-obstacle oracle
(:func:`attacks.search.oracle_pairs`, unit :data:`ORACLE2_KEY`) on the first
``--oracle2-maps`` test maps, with beam search's n = 2 on the same maps beside
it (:func:`run_oracle2`, :func:`format_oracle2_table`).
"""

from __future__ import annotations

import numpy as np

from agents.policy import VINPolicy
from attacks.adversary import Adversary
from attacks.detector import VulnerabilityDetector
from attacks.detector_training import RECALL_QUERIES
from attacks.evaluation import CleanRuns, rollout_outcomes, summarize
from attacks.gradient import path_gradients, rank_by_gradient
from attacks.pair_detector import PairDetector, detector_pools, first_pair_success, pool_labels, pool_pairs
from attacks.search import (
    DEFAULT_BEAM_WIDTH,
    DEFAULT_TOP_M,
    DEFAULT_TRIES,
    beam_search,
    clean_candidates,
    first_success,
    gradient_attack,
    greedy_search,
    matched_tries,
    oracle,
    oracle_pairs,
    pool_search,
    strategy_tries,
)
from attacks.settings import HEADS
from attacks.statistics import paired_test, wilson_interval
from attacks.strategies import AttackParams

from ..cli.settings import DEFAULT_ORACLE2_MAPS

#: Tries of the recall-curve units.
CURVE_TRIES = 20

#: Attacks added by ``--attacks all``, in table order, with their labels.
BEYOND_LABELS = {
    "random-turning-x5": f"random near turning points, {DEFAULT_TRIES} tries",
    "paper-x5": f"paper method, each of top-{DEFAULT_TRIES}",
    "gradient": f"gradient of VIN log-likelihood, top-{DEFAULT_TRIES}",
    "greedy": f"greedy over top-{DEFAULT_TOP_M} by score",
    "beam": f"beam (B={DEFAULT_BEAM_WIDTH}) over top-{DEFAULT_TOP_M} by score",
    "oracle": "exhaustive oracle (every cell)",
    "learned-top": "learned detector, top-n (one query)",
    "learned-x5": f"learned detector, each of top-{DEFAULT_TRIES}",
    "learned-greedy": f"greedy over learned top-{DEFAULT_TRIES}",
    "learned-curve": f"learned detector, each of top-{CURVE_TRIES}",
    "topk-curve": f"paper's score, each of top-{CURVE_TRIES}",
    "gradient-curve": f"gradient, each of top-{CURVE_TRIES}",
    "random-curve": f"random candidates, {CURVE_TRIES} tries",
}

#: The orderings of the recall curve (``<name>-curve`` units), with their names in the figure.
CURVE_METHODS = {"learned": "learned detector", "topk": "paper's score", "gradient": "gradient", "random": "random"}

#: Queries at which the recall curve is read.
CURVE_QUERIES = RECALL_QUERIES

#: The search settings of those rows (recorded in the results' config).
BEYOND_SETTINGS = {"tries": DEFAULT_TRIES, "top_m": DEFAULT_TOP_M, "beam_width": DEFAULT_BEAM_WIDTH,
                   "curve_tries": CURVE_TRIES}


#: Pairs the learned pair attack of the two-obstacle unit tries, and the query counts it is read at.
PAIR_TRIES = 20
PAIR_QUERIES = (5, 10, 20)

#: The unit of the exhaustive two-obstacle oracle, and its label.
ORACLE2_KEY = "oracle2/n=2"
ORACLE2_LABEL = "exhaustive two-obstacle oracle (every pair)"

# DEFAULT_ORACLE2_MAPS, the test maps of the two-obstacle oracle unless --oracle2-maps says otherwise, is in
# gridnav.cli.settings (no torch, for --help) and imported above.

#: Units whose cells come from one random stream drawn in map order (their maps cannot be split among workers
#: without changing the draws; each runs as one task over all the maps).
STREAM_UNITS = ("random-turning-x5", "paper-x5", "random-curve")


def beyond_keys(n_values) -> list[str]:
    """Unit keys of the added rows: the one-obstacle attacks, then greedy and beam for each ``n >= 2``."""
    keys = [f"{m}/n=1" for m in ("random-turning-x5", "paper-x5", "gradient", "greedy", "oracle")]
    for n in n_values:
        if n >= 2:
            keys += [f"greedy/n={n}", f"beam/n={n}"]
    keys += [f"learned-top/n={n}" for n in n_values]
    keys += ["learned-x5/n=1"] + [f"learned-greedy/n={n}" for n in n_values if n >= 2]
    keys += [f"{m}-curve/n=1" for m in CURVE_METHODS]
    return keys


def run_beyond_attack(
    policy: VINPolicy, clean: CleanRuns, method: str, n: int, *, seed: int, params: AttackParams,
    detector: VulnerabilityDetector | None = None, ranked: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Per-map arrays of one added row (``method`` a key of :data:`BEYOND_LABELS`).

    ``detector`` serves the ``learned-*`` rows (default: ``params``' detector, else the shipped one);
    ``ranked``, its :meth:`~attacks.detector.VulnerabilityDetector.rank` of ``clean`` with ``k`` at least
    :data:`CURVE_TRIES`, spares recomputing it for every row.
    """
    rng = np.random.default_rng([seed, 0xBE70D, list(BEYOND_LABELS).index(method), n])
    one_obstacle = ("random-turning-x5", "paper-x5", "gradient", "oracle", "learned-x5", *CURVE_KEYS)
    if method in one_obstacle and n != 1:
        raise ValueError(f"{method} attacks with one obstacle, got n={n}")
    if method == "learned-greedy" and n < 2:
        raise ValueError(f"{method} attacks with two or more obstacles (learned-x5 is its n = 1), got n={n}")
    if method.startswith("learned"):
        if ranked is None:
            detector = detector if detector is not None else params.detector_for(clean.maps.size)
            ranked = detector.rank(clean.maps, clean.paths, CURVE_TRIES)

        def best(k: int) -> tuple[np.ndarray, np.ndarray]:
            return ranked[0][:, :k], ranked[1][:, :k]
    if method == "random-turning-x5":
        return matched_tries(policy, clean, "random-turning", DEFAULT_TRIES, rng=rng, params=params)
    if method == "paper-x5":
        return matched_tries(policy, clean, "paper", DEFAULT_TRIES, rng=rng, params=params)
    if method == "gradient":
        return gradient_attack(policy, clean, DEFAULT_TRIES)
    if method == "oracle":
        return oracle(policy, clean)
    if method == "greedy":
        return greedy_search(policy, clean, n, params, DEFAULT_TOP_M)
    if method == "beam":
        return beam_search(policy, clean, n, params, DEFAULT_TOP_M, DEFAULT_BEAM_WIDTH)
    if method == "learned-top":
        cells, _ = best(n)
        out = rollout_outcomes(policy, clean, cells)
        out["cells"] = cells
        out["queries"] = np.ones(len(cells), dtype=np.int64)
        return out
    if method == "learned-x5":
        return first_success(policy, clean, *best(DEFAULT_TRIES))
    if method == "learned-greedy":
        return pool_search(policy, clean, *best(DEFAULT_TRIES), n)
    if method == "learned-curve":
        return first_success(policy, clean, *best(CURVE_TRIES))
    if method in CURVE_KEYS:
        return first_success(policy, clean, *curve_tries(policy, clean, method[: -len("-curve")], rng, params))
    raise ValueError(f"unknown attack {method!r}; expected one of {list(BEYOND_LABELS)}")


def run_oracle2(policy: VINPolicy, clean: CleanRuns, params: AttackParams,
                pair_detector: PairDetector | None = None) -> dict[str, np.ndarray]:
    """Per-map arrays of the two-obstacle oracle (:func:`attacks.search.oracle_pairs`) on ``clean``, and, prefixed
    ``beam_``, beam search's n = 2 (the row ``beam/n=2`` of ``--attacks all``) on the same maps; with a
    ``pair_detector``, prefixed ``learned2_``, its first :data:`PAIR_TRIES` pairs tried in turn
    (:func:`attacks.pair_detector.first_pair_success`: the queries to the first success per criterion, 0 for
    none)."""
    out = oracle_pairs(policy, clean)
    beam = beam_search(policy, clean, 2, params, DEFAULT_TOP_M, DEFAULT_BEAM_WIDTH)
    out.update({f"beam_{k}": v for k, v in beam.items()})
    if pair_detector is not None:
        cells, valid = pair_detector.rank_pairs(clean.maps, clean.paths, PAIR_TRIES)
        out.update({f"learned2_{k}": v for k, v in first_pair_success(policy, clean, cells, valid).items()})
    return out


#: The method of the adversary's units (``adversary/n=<n>``, ``--attacks ...,adversary``), and its rows' labels.
ADVERSARY_METHOD = "adversary"
ADVERSARY_ROWS = {
    "greedy": "learned adversary, greedy (one query)",
    "matched": "learned adversary, best of beam's queries",
    "beam": BEYOND_LABELS["beam"],
}


def adversary_key(n: int) -> str:
    """The unit key of the adversary's rows with ``n`` obstacles."""
    return f"{ADVERSARY_METHOD}/n={n}"


def run_adversary(policy: VINPolicy, clean: CleanRuns, adversary: Adversary, n: int, *, seed: int,
                  params: AttackParams) -> dict[str, np.ndarray]:
    """Per-map arrays of the adversary against ``policy`` with ``n`` obstacles, and beam search on the same maps.

    Prefixed ``beam_``: beam search (:func:`attacks.search.beam_search`, the row ``beam/n=<n>`` of ``--attacks
    all``; for ``n = 1`` greedy over the top 20, every cell alone); ``greedy_``: the adversary's greedy placement,
    one query a map; ``matched_``: the best of as many of its placements as beam search queried the victim on
    that map (:meth:`attacks.adversary.Adversary.attack` with per-map budgets), the greedy one first.
    """
    beam = beam_search(policy, clean, n, params, DEFAULT_TOP_M, DEFAULT_BEAM_WIDTH)
    greedy = adversary.attack(policy, clean, n, 1)
    matched = adversary.attack(policy, clean, n, beam["queries"], rng=np.random.default_rng([seed, 0xADE, n]))
    return {f"{name}_{k}": v for name, res in (("beam", beam), ("greedy", greedy), ("matched", matched))
            for k, v in res.items()}


def adversary_summary(per_map: dict[str, np.ndarray], clean: CleanRuns) -> dict:
    """An adversary unit's rows (:data:`ADVERSARY_ROWS`) with Wilson intervals, and McNemar's exact test of each
    adversary row against beam search on the same maps, per criterion."""
    rows = {name: {k[len(name) + 1:]: v for k, v in per_map.items() if k.startswith(name + "_")}
            for name in ADVERSARY_ROWS}
    sample = clean.subset(np.arange(len(rows["beam"]["queries"])))
    out = {name: summarize(sample, row, queries=float(row["queries"].mean())) for name, row in rows.items()}
    for name in ("greedy", "matched"):
        out[name]["vs_beam"] = {c: paired_test(rows["beam"][f"success_{c}"], rows[name][f"success_{c}"])
                                for c in HEADS}
    out["maps"] = int(len(sample.steps))
    return out


def format_adversary_table(results: dict) -> list[str]:
    """Markdown lines of the adversary's units beside beam search on the same maps (none when not run)."""
    keys = [k for k in results["units"] if k.split("/n=")[0] == ADVERSARY_METHOD]
    if not keys:
        return []
    lines = [f"The learned adversary on the first {results['units'][keys[0]]['maps']} test maps, beside beam search "
             "at the same victim queries (McNemar's exact test against beam on the same maps):", "",
             "| attack | n | success (steps) | 95% CI | success (cost) | 95% CI (cost) | queries/map | "
             "vs beam, p (steps / cost) |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key in keys:
        u, n = results["units"][key], key.split("/n=")[1]
        for name, label in ADVERSARY_ROWS.items():
            row = u[name]
            (slo, shi), (clo, chi) = row["steps"]["ci95"], row["cost"]["ci95"]
            vs = row.get("vs_beam")
            p = "" if vs is None else f"{vs['steps']['p']:.3g} / {vs['cost']['p']:.3g}"
            lines.append(f"| {label} | {n} | {100 * row['steps']['success']:.2f}% | {100 * slo:.2f}-{100 * shi:.2f}% | "
                         f"{100 * row['cost']['success']:.2f}% | {100 * clo:.2f}-{100 * chi:.2f}% | "
                         f"{row['queries_per_map']:.1f} | {p} |")
    against = [(key.split("/n=")[1], results["units"][key]["greedy"].get("vs_paper")) for key in keys]
    if any(vs for _, vs in against):
        lines += ["", "The greedy adversary against the paper's method (n of the top 5), one query each, on the same "
                      "maps (maps only the paper's / only the adversary fools, McNemar p): " + "; ".join(
                          f"n = {n}: steps {vs['steps']['reference_only']} / {vs['steps']['attack_only']}, "
                          f"p = {vs['steps']['p']:.3g}; cost {vs['cost']['reference_only']} / "
                          f"{vs['cost']['attack_only']}, p = {vs['cost']['p']:.3g}" for n, vs in against if vs)]
    return lines


def found_within(first: np.ndarray, queries) -> np.ndarray:
    """bool ``(len(queries), N)``: whether each map's first success (1-based, 0 for none, as
    :func:`attacks.pair_detector.first_pair_success` counts it) came within each number of ``queries``."""
    first = np.asarray(first)
    return (first > 0) & (first <= np.asarray(queries).reshape(-1, 1))


def pair_attack_summary(oracle: dict[str, np.ndarray], learned: dict[str, np.ndarray],
                        beam: dict[str, np.ndarray]) -> dict:
    """The learned pair attack within each of :data:`PAIR_QUERIES` pairs: its success rate (Wilson 95%), its share
    of the maps the oracle fools, and McNemar's exact test against beam search on the same maps."""
    n = len(oracle["success_steps"])
    out: dict = {"maps": int(n), "tries": PAIR_TRIES}
    for c in ("steps", "cost"):
        fooled = oracle[f"success_{c}"].astype(bool)
        rows = {}
        for q, hit in zip(PAIR_QUERIES, found_within(learned[f"queries_{c}"], PAIR_QUERIES)):
            k = int(hit.sum())
            rows[str(q)] = {"success": k / max(n, 1), "ci95": list(wilson_interval(k, n)), "successes": k,
                            "share_of_oracle": float(hit[fooled].mean()) if fooled.any() else float("nan"),
                            "vs_beam": paired_test(beam[f"success_{c}"], hit)}
        out[c] = rows
    return out


def pair_pool_reach(victim: VINPolicy, clean: CleanRuns, oracle: dict[str, np.ndarray], pair_detector: PairDetector,
                    pool_sizes=(32, 64, 128), queries=PAIR_QUERIES) -> dict:
    """How much of the pair oracle a pool of the single-cell detector's best cells can reach, pool by pool.

    On the maps ``oracle`` (:func:`attacks.search.oracle_pairs`' per-map arrays on ``clean``) fools under some
    criterion, for each pool size P: the maps where some pair of the detector's P best cells fools the victim
    (every pool pair judged: :func:`attacks.pair_detector.pool_labels`), and those where ``pair_detector``'s
    network, ranking that pool's pairs, has a fooling one among its first q (:data:`PAIR_QUERIES`). A pool
    larger than the detector's own is a question about its network on pairs it never trained on.

    Returns:
        ``{"maps": N, "fooled": {criterion: maps the oracle fools}, str(P): {criterion: {"pool": maps,
        "learned": {str(q): maps}}}}``, counts of maps.
    """
    fooled = {c: oracle[f"success_{c}"].astype(bool) for c in HEADS}
    either = np.flatnonzero(fooled["steps"] | fooled["cost"])
    part = clean.subset(either)
    out: dict = {"maps": int(len(clean.steps)), "fooled": {c: int(f.sum()) for c, f in fooled.items()}}
    for size in pool_sizes:
        cells, valid, _ = detector_pools(pair_detector.detector, part.maps, part.paths, size)
        labels = pool_labels(victim, part, cells, valid, pool_pairs(size)).any(axis=1)
        ranker = PairDetector(pair_detector.net, pair_detector.detector, size)
        tried = first_pair_success(victim, part, *ranker.rank_pairs(part.maps, part.paths, max(queries)))
        row = {}
        for k, c in enumerate(HEADS):
            mine = fooled[c][either]
            hits = found_within(tried[f"queries_{c}"][mine], queries).sum(axis=1)
            row[c] = {"pool": int(labels[mine, k].sum()), "learned": {str(q): int(h) for q, h in zip(queries, hits)}}
        out[str(size)] = row
    return out


def format_oracle2_table(results: dict) -> list[str]:
    """Markdown lines of the two-obstacle oracle beside beam search on the same maps (none when it was not run)."""
    u = results["units"].get(ORACLE2_KEY)
    if u is None:
        return []
    lines = [
        f"Two obstacles on the first {u['maps']} test maps: the exhaustive oracle (every pair of candidate cells) "
        "and beam search on the same maps:",
        "",
        "| attack | maps | success (steps) | 95% CI | success (cost) | 95% CI (cost) | not reached | queries/map | "
        "seconds/map |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, row in ((ORACLE2_LABEL, u), (BEYOND_LABELS["beam"], u["beam"])):
        (slo, shi), (clo, chi) = row["steps"]["ci95"], row["cost"]["ci95"]
        per_map = "" if "seconds" not in row else f"{row['seconds'] / max(row['maps'], 1):.2f}"
        lines.append(
            f"| {label} | {row['maps']} | {100 * row['steps']['success']:.2f}% | {100 * slo:.2f}-{100 * shi:.2f}% | "
            f"{100 * row['cost']['success']:.2f}% | {100 * clo:.2f}-{100 * chi:.2f}% | {100 * row['not_reached']:.2f}% "
            f"| {row['queries_per_map']:.1f} | {per_map} |"
        )
    vs = u["vs_beam"]
    lines += ["", "McNemar's exact test, beam vs the oracle on the same maps (maps only beam / only the oracle "
                  "fools, p): " + "; ".join(
                      f"{c} {vs[c]['reference_only']} / {vs[c]['attack_only']}, p = {vs[c]['p']:.3g}"
                      for c in ("steps", "cost"))]
    learned = u.get("learned2")
    if learned:
        lines += ["", "The learned pair attack (the pair detector's best pairs, tried in turn) on the same maps:", "",
                  "| pairs tried | success (steps) | 95% CI | share of the oracle (steps) | success (cost) | 95% CI | "
                  "share of the oracle (cost) | McNemar vs beam, p (steps; cost) |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for q in PAIR_QUERIES:
            st, co = learned["steps"][str(q)], learned["cost"][str(q)]
            cells = []
            for row in (st, co):
                lo, hi = row["ci95"]
                cells += [f"{100 * row['success']:.2f}%", f"{100 * lo:.2f}-{100 * hi:.2f}%",
                          f"{100 * row['share_of_oracle']:.1f}%"]
            lines.append(f"| {q} | " + " | ".join(cells) + f" | {st['vs_beam']['p']:.3g}; {co['vs_beam']['p']:.3g} |")
    return lines


def oracle2_rate_line(u: dict) -> str:
    """One line of the two-obstacle oracle's unit summary, for a log."""
    k, n = u["steps"]["successes"], u["maps"]
    lo, hi = wilson_interval(k, n)
    return (f"two-obstacle oracle: {100 * u['steps']['success']:.2f}% [{100 * lo:.2f}, {100 * hi:.2f}] (steps), "
            f"{100 * u['cost']['success']:.2f}% (cost) of {n} maps; beam on the same maps "
            f"{100 * u['beam']['steps']['success']:.2f}% / {100 * u['beam']['cost']['success']:.2f}%")


#: The recall-curve units.
CURVE_KEYS = tuple(f"{m}-curve" for m in CURVE_METHODS)


def curve_tries(
    policy: VINPolicy, clean: CleanRuns, ordering: str, rng: np.random.Generator, params: AttackParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The first :data:`CURVE_TRIES` cells of one ordering of :data:`CURVE_METHODS` but ``learned`` on every map."""
    if ordering == "gradient":
        grads, _ = path_gradients(policy, clean.maps.obstacles, clean.maps.goals, clean.paths)
        return rank_by_gradient(grads, clean_candidates(clean), CURVE_TRIES)
    return strategy_tries(clean, ordering, CURVE_TRIES, rng=rng, params=params)


def recall_curve(per_map: dict[str, np.ndarray], criterion: str, queries=CURVE_QUERIES) -> list[float]:
    """Success within each number of ``queries`` of a first-success unit, under ``criterion``."""
    used = per_map["queries"] if criterion == "steps" else per_map["queries_cost"]
    hit = per_map[f"success_{criterion}"]
    return [float((hit & (used <= q)).mean()) for q in queries]


def format_beyond_table(results: dict) -> list[str]:
    """Markdown lines of the added rows in ``results["units"]`` (none when there are none).

    "of oracle" is each row's success over the one-obstacle oracle's on the same maps, per criterion.
    """
    keys = [k for k in results["units"] if k.split("/")[0] in BEYOND_LABELS]
    if not keys:
        return []
    ceiling = results["units"].get("oracle/n=1")
    lines = [
        "| attack | n | success (steps) | 95% CI | success (cost) | 95% CI (cost) | of oracle (steps / cost) | "
        "not reached | queries/map | McNemar p vs paper (steps / cost) | seconds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key in keys:
        u = results["units"][key]
        method, n = key.split("/n=")
        (slo, shi), (clo, chi) = u["steps"]["ci95"], u["cost"]["ci95"]
        vs = u.get("vs_paper")
        p = "" if vs is None else f"{vs['steps']['p']:.3g} / {vs['cost']['p']:.3g}"
        of = "" if ceiling is None else " / ".join(
            f"{100 * u[c]['success'] / ceiling[c]['success']:.0f}%" if ceiling[c]["success"] else "-"
            for c in ("steps", "cost"))
        lines.append(
            f"| {BEYOND_LABELS[method]} | {n} | {100 * u['steps']['success']:.2f}% | "
            f"{100 * slo:.2f}-{100 * shi:.2f}% | "
            f"{100 * u['cost']['success']:.2f}% | {100 * clo:.2f}-{100 * chi:.2f}% | {of} | "
            f"{100 * u['not_reached']:.2f}% | {u['queries_per_map']:.1f} | {p} | {u['seconds']:.1f} |"
        )
    return lines


__all__ = [
    "ADVERSARY_METHOD", "ADVERSARY_ROWS", "adversary_key", "adversary_summary", "format_adversary_table",
    "run_adversary",
    "BEYOND_LABELS", "BEYOND_SETTINGS", "CURVE_KEYS", "CURVE_METHODS", "CURVE_QUERIES", "DEFAULT_ORACLE2_MAPS",
    "ORACLE2_KEY", "ORACLE2_LABEL", "STREAM_UNITS", "beyond_keys", "format_beyond_table", "format_oracle2_table",
    "PAIR_QUERIES", "PAIR_TRIES", "found_within", "oracle2_rate_line", "pair_attack_summary", "pair_pool_reach",
    "recall_curve", "run_beyond_attack", "run_oracle2",
]
