"""Confidence statistics of Monte Carlo results: how sure, and how many runs are enough.

- :func:`mean_se`: the mean and its Monte Carlo standard error ``s / sqrt(n)``
  (``s`` with ``ddof = 1``), and the relative standard error ``se / |mean|``.
- :func:`replications_needed`: the sample count at which the relative standard
  error reaches ``rel``: ``ceil((s / (rel * |mean|))**2)`` (the usual
  normal-theory planning formula, with the sample's ``s`` and mean).
- :func:`quantile_interval`: a distribution-free interval on the ``p``-quantile
  from order statistics: ranks ``l < u`` with
  ``P(X_(l) <= xi_p < X_(u)) = F(u-1) - F(l-1) >= confidence``, ``F`` the
  Binomial(n, p) CDF, ``l`` and ``u`` the binomial ``alpha/2`` and
  ``1 - alpha/2`` points. A bound that would need a rank outside ``1..n`` is
  None (too few samples for that confidence), and the exact coverage is given.
- :func:`paired_ratio`: bootstrap intervals on the per-replicate ratio
  ``ref_i / case_i``. Common random numbers make the samples paired (the same
  replicate sees the same disturbance in both cases), so replicates are
  resampled as pairs. Two statistics: the median of the per-replicate ratios
  (percentile interval) and the ratio of the means ``mean(ref) / mean(case)``
  (BCa interval), both through ``scipy.stats.bootstrap`` with a keyed generator.

Every function takes the finite values only (NaN / inf are dropped and counted by
the caller); they are pure and deterministic.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

#: Seed of the bootstrap generator (results must not change from run to run).
BOOTSTRAP_SEED = 0x6D727377
N_RESAMPLES = 1999
CONFIDENCE = 0.95


def _finite(x: npt.ArrayLike) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def mean_se(x: npt.ArrayLike) -> dict[str, float]:
    """``{"mean", "se", "rel_se", "sd", "n"}`` of the finite values of ``x``."""
    a = _finite(x)
    n = len(a)
    if n == 0:
        return {"mean": math.nan, "se": math.nan, "rel_se": math.nan, "sd": math.nan, "n": 0}
    mean = float(a.mean())
    sd = float(a.std(ddof=1)) if n > 1 else math.nan
    se = sd / math.sqrt(n) if n > 1 else math.nan
    rel = se / abs(mean) if mean != 0 and n > 1 else math.nan
    return {"mean": mean, "se": se, "rel_se": rel, "sd": sd, "n": n}


def replications_needed(x: npt.ArrayLike, rel: float) -> int | None:
    """Samples for a relative standard error ``rel`` of the mean (None: unknown,
    fewer than 2 values or a zero mean)."""
    if not rel > 0:
        raise ValueError(f"rel must be > 0, got {rel!r}")
    s = mean_se(x)
    if s["n"] < 2 or not math.isfinite(s["sd"]) or s["mean"] == 0:
        return None
    return max(2, math.ceil((s["sd"] / (rel * abs(s["mean"]))) ** 2))


def order_statistic_ranks(n: int, p: float, confidence: float = CONFIDENCE) -> tuple[int, int]:
    """1-based ranks ``(l, u)`` of the interval on the ``p``-quantile; ``l = 0``
    or ``u = n + 1`` mean that side is unbounded at this ``n``."""
    from scipy.stats import binom

    alpha = 1.0 - confidence
    lo = int(binom.ppf(alpha / 2, n, p))
    hi = int(binom.ppf(1 - alpha / 2, n, p)) + 1
    return max(lo, 0), min(hi, n + 1)


def order_statistic_coverage(n: int, p: float, lo: int, hi: int) -> float:
    """``P(X_(lo) <= xi_p < X_(hi))`` for continuous data (rank 0: -inf, n+1: +inf)."""
    from scipy.stats import binom

    return float(binom.cdf(hi - 1, n, p) - (binom.cdf(lo - 1, n, p) if lo >= 1 else 0.0))


def quantile_interval(x: npt.ArrayLike, p: float, confidence: float = CONFIDENCE) -> dict[str, Any]:
    """``{"p", "value", "lo", "hi", "coverage", "n"}``: the sample quantile (numpy's
    default, linear) and its order-statistic interval (see the module doc)."""
    a = np.sort(_finite(x))
    n = len(a)
    if n == 0:
        return {"p": p, "value": math.nan, "lo": None, "hi": None, "coverage": 0.0, "n": 0}
    lo, hi = order_statistic_ranks(n, p, confidence)
    return {
        "p": p,
        "value": float(np.quantile(a, p)),
        "lo": float(a[lo - 1]) if lo >= 1 else None,
        "hi": float(a[hi - 1]) if hi <= n else None,
        "coverage": order_statistic_coverage(n, p, lo, hi),
        "n": n,
    }


def paired_ratio(
    ref: npt.ArrayLike,
    case: npt.ArrayLike,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """Bootstrap intervals on ``ref / case``, pair by pair (arrays aligned by replicate;
    pairs with a non-finite or non-positive member are dropped and counted)."""
    from scipy.stats import bootstrap

    a = np.asarray(ref, dtype=np.float64).ravel()
    b = np.asarray(case, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in length: {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    a, b = a[keep], b[keep]
    n = len(a)
    out: dict[str, Any] = {"n": n, "dropped": int((~keep).sum()), "confidence": confidence}
    nan = {"value": math.nan, "lo": math.nan, "hi": math.nan}
    if n < 3:
        out["median_ratio"] = dict(nan)
        out["ratio_of_means"] = dict(nan)
        return out
    r = a / b
    rng = np.random.default_rng(seed)
    med = bootstrap(
        (r,), np.median, confidence_level=confidence, n_resamples=n_resamples,
        method="percentile", rng=rng,
    ).confidence_interval  # fmt: skip
    if np.ptp(r) == 0:  # BCa is undefined for a constant sample
        rom = (float(r[0]), float(r[0]))
    else:
        ci = bootstrap(
            (a, b), lambda x, y, axis=-1: x.mean(axis=axis) / y.mean(axis=axis),
            paired=True, vectorized=True, confidence_level=confidence,
            n_resamples=n_resamples, method="BCa", rng=rng,
        ).confidence_interval  # fmt: skip
        rom = (float(ci.low), float(ci.high))
    out["median_ratio"] = {
        "value": float(np.median(r)),
        "lo": float(med.low),
        "hi": float(med.high),
    }
    out["ratio_of_means"] = {"value": float(a.mean() / b.mean()), "lo": rom[0], "hi": rom[1]}
    return out


def confidence(
    x: npt.ArrayLike,
    precision: float = 0.01,
    confidence: float = CONFIDENCE,
    samples_per_replication: int = 1,
) -> dict[str, Any]:
    """Everything the report gives about one case mean: ``mean_se``, the 5 % and
    95 % quantiles with their intervals, and the samples (and replications, at
    ``samples_per_replication`` samples per replication) for a relative standard
    error ``precision``."""
    out: dict[str, Any] = dict(mean_se(x))
    out["confidence"] = confidence
    out["p05"] = quantile_interval(x, 0.05, confidence)
    out["p95"] = quantile_interval(x, 0.95, confidence)
    need = replications_needed(x, precision) if out["n"] >= 2 else None
    out["precision"] = precision
    out["samples_needed"] = need
    out["replications_needed"] = (
        None if need is None else math.ceil(need / max(samples_per_replication, 1))
    )
    return out
