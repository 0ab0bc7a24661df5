"""The rows that ``gridnav reproduce --attacks all`` adds to Table 1: stronger attacks than the paper's.

On the same test maps and VIN: the query-matched baselines (each of a
strategy's first five cells tried alone), the gradient attack, greedy and beam
search over the paper's top-20 cells, and the exhaustive one-obstacle oracle
(:mod:`attacks.search`, :mod:`attacks.gradient`). Each row is one unit of the
experiment, keyed ``"<method>/n=<n>"``.
"""

from __future__ import annotations

import numpy as np

from agents.policy import VINPolicy
from attacks.evaluation import CleanRuns
from attacks.gradient import gradient_attack
from attacks.search import (
    DEFAULT_BEAM_WIDTH,
    DEFAULT_TOP_M,
    DEFAULT_TRIES,
    beam_search,
    greedy_search,
    matched_tries,
    oracle,
)
from attacks.strategies import AttackParams

#: Attacks added by ``--attacks all``, in table order, with their labels.
BEYOND_LABELS = {
    "random-turning-x5": f"random near turning points, {DEFAULT_TRIES} tries",
    "paper-x5": f"paper method, each of top-{DEFAULT_TRIES}",
    "gradient": f"gradient of VIN log-likelihood, top-{DEFAULT_TRIES}",
    "greedy": f"greedy over top-{DEFAULT_TOP_M} by score",
    "beam": f"beam (B={DEFAULT_BEAM_WIDTH}) over top-{DEFAULT_TOP_M} by score",
    "oracle": "exhaustive oracle (every cell)",
}

#: The search settings of those rows (recorded in the results' config).
BEYOND_SETTINGS = {"tries": DEFAULT_TRIES, "top_m": DEFAULT_TOP_M, "beam_width": DEFAULT_BEAM_WIDTH}


def beyond_keys(n_values) -> list[str]:
    """Unit keys of the added rows: the one-obstacle attacks, then greedy and beam for each ``n >= 2``."""
    keys = [f"{m}/n=1" for m in ("random-turning-x5", "paper-x5", "gradient", "greedy", "oracle")]
    for n in n_values:
        if n >= 2:
            keys += [f"greedy/n={n}", f"beam/n={n}"]
    return keys


def run_beyond_attack(
    policy: VINPolicy, clean: CleanRuns, method: str, n: int, *, seed: int, params: AttackParams
) -> dict[str, np.ndarray]:
    """Per-map arrays of one added row (``method`` a key of :data:`BEYOND_LABELS`)."""
    rng = np.random.default_rng([seed, 0xBE70D, list(BEYOND_LABELS).index(method), n])
    if method in ("random-turning-x5", "paper-x5", "gradient", "oracle") and n != 1:
        raise ValueError(f"{method} attacks with one obstacle, got n={n}")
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
    raise ValueError(f"unknown attack {method!r}; expected one of {list(BEYOND_LABELS)}")


def format_beyond_table(results: dict) -> list[str]:
    """Markdown lines of the added rows in ``results["units"]`` (none when there are none)."""
    keys = [k for k in results["units"] if k.split("/")[0] in BEYOND_LABELS]
    if not keys:
        return []
    lines = [
        "| attack | n | success (steps) | 95% CI | success (cost) | 95% CI (cost) | not reached | "
        "queries/map | McNemar p vs paper (steps / cost) | seconds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key in keys:
        u = results["units"][key]
        method, n = key.split("/n=")
        (slo, shi), (clo, chi) = u["steps"]["ci95"], u["cost"]["ci95"]
        vs = u.get("vs_paper")
        p = "" if vs is None else f"{vs['steps']['p']:.3g} / {vs['cost']['p']:.3g}"
        lines.append(
            f"| {BEYOND_LABELS[method]} | {n} | {100 * u['steps']['success']:.2f}% | "
            f"{100 * slo:.2f}-{100 * shi:.2f}% | "
            f"{100 * u['cost']['success']:.2f}% | {100 * clo:.2f}-{100 * chi:.2f}% | {100 * u['not_reached']:.2f}% | "
            f"{u['queries_per_map']:.1f} | {p} | {u['seconds']:.1f} |"
        )
    return lines


__all__ = ["BEYOND_LABELS", "BEYOND_SETTINGS", "beyond_keys", "format_beyond_table", "run_beyond_attack"]
