"""Honest success rates.

Wilson intervals and McNemar's exact paired test, each one call of ``scipy.stats.binomtest``; the relative
reduction of a success rate between two paired methods with a paired bootstrap interval
(``scipy.stats.bootstrap``).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats

from gridnav_env.checks import check_int


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Returns ``(low, high)``; ``(0.0, 1.0)`` when ``trials`` is 0.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got successes={successes}, trials={trials}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    if trials == 0:
        return (0.0, 1.0)
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def mcnemar_test(a_only: int, b_only: int) -> float:
    """Exact (binomial) McNemar p-value for paired outcomes.

    Args:
        a_only: pairs where method A succeeded and B failed.
        b_only: pairs where B succeeded and A failed.

    Returns:
        The two-sided p-value of "A and B succeed equally often".
    """
    if a_only < 0 or b_only < 0:
        raise ValueError(f"counts must be non-negative, got {a_only}, {b_only}")
    n = a_only + b_only
    if n == 0:
        return 1.0
    return float(stats.binomtest(int(a_only), int(n), 0.5).pvalue)


def paired_test(a: np.ndarray, b: np.ndarray) -> dict:
    """McNemar's exact test of two per-map success arrays on the same maps (``a`` the reference method).

    Returns ``p``, and the discordant counts ``reference_only`` and ``attack_only``.
    """
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"a and b must be paired outcomes of one shape, got {a.shape} and {b.shape}")
    a_only = int((a & ~b).sum())
    b_only = int((b & ~a).sum())
    return {"p": mcnemar_test(a_only, b_only), "reference_only": a_only, "attack_only": b_only}


#: Resamples of :func:`reduction_interval` unless told otherwise.
BOOTSTRAP_RESAMPLES = 10_000


def reduction_interval(
    reference: np.ndarray, other: np.ndarray, confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> dict:
    """How much less often ``other`` succeeds than ``reference`` on the same maps: 1 - rate(other) / rate(reference).

    The interval is a paired percentile bootstrap over the maps (both arrays resampled together).

    Returns ``reduction`` and ``ci`` (``[low, high]``), both ``None`` when ``reference`` never succeeds;
    ``ci`` alone is ``None`` when some resample holds no reference success (too few to bound the reduction).
    """
    a = np.asarray(reference, dtype=bool)
    b = np.asarray(other, dtype=bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"reference and other must be paired 1-d outcomes of one shape, got {a.shape} and {b.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    check_int("resamples", resamples, minimum=1)
    if not a.any():
        return {"reduction": None, "ci": None}

    def reduction(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1 - y.mean(axis=axis) / x.mean(axis=axis)

    # A resample without a reference success has no reduction (0/0 or x/0): it makes the interval undefined.
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        res = stats.bootstrap((a.astype(np.float64), b.astype(np.float64)), reduction, paired=True, vectorized=True,
                              n_resamples=int(resamples), confidence_level=confidence, method="percentile",
                              rng=np.random.default_rng(seed))
    low, high = (float(v) for v in res.confidence_interval)
    ci = [low, high] if np.isfinite(low) and np.isfinite(high) else None
    return {"reduction": float(reduction(a, b)), "ci": ci}
