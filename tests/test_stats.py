"""mrsweep.stats against outside truth: coverage on known distributions, the
binomial order-statistic formula summed independently, the planning formula
with the population's own moments."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mrsweep import stats


def test_standard_error_matches_spread_of_means():
    # Truth: the standard deviation of the sample mean over many independent samples.
    rng = np.random.default_rng(7)
    samples = rng.exponential(3.0, size=(4000, 50))
    se = np.array([stats.mean_se(s)["se"] for s in samples[:400]])
    spread = samples.mean(axis=1).std(ddof=1)  # 3 / sqrt(50) = 0.424 in theory
    assert spread == pytest.approx(3.0 / math.sqrt(50), rel=0.03)
    # Measured: mean SE 0.4198 against 0.4243 (1.1 %); allow 5 %.
    assert se.mean() == pytest.approx(3.0 / math.sqrt(50), rel=0.05)


def test_standard_error_interval_covers_the_mean():
    rng = np.random.default_rng(11)
    hits = 0
    trials = 2000
    for s in rng.normal(10.0, 2.0, size=(trials, 100)):
        m = stats.mean_se(s)
        hits += abs(m["mean"] - 10.0) <= 1.96 * m["se"]
    # Measured 0.950; binomial sd of the estimate is 0.005.
    assert 0.935 <= hits / trials <= 0.965


def test_mean_se_drops_non_finite_values():
    m = stats.mean_se([1.0, 2.0, np.nan, np.inf, 3.0])
    assert m["n"] == 3 and m["mean"] == 2.0 and m["se"] == pytest.approx(1 / math.sqrt(3))


def test_replications_needed_matches_population_formula():
    # Normal(10, 2), rel 1 %: n = (2 / (0.01 * 10))**2 = 400 exactly in theory.
    rng = np.random.default_rng(3)
    x = rng.normal(10.0, 2.0, 20000)
    # Measured 397 (0.75 % off); allow 3 % (the sd estimate's own error is 0.5 %).
    assert stats.replications_needed(x, 0.01) == pytest.approx(400, rel=0.03)
    assert stats.replications_needed([1.0], 0.01) is None
    with pytest.raises(ValueError):
        stats.replications_needed(x, 0.0)


def _binomial_cdf(k: int, n: int, p: float) -> float:
    return sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k + 1))


@pytest.mark.parametrize("n,p", [(100, 0.05), (100, 0.95), (400, 0.05), (73, 0.5), (1000, 0.95)])
def test_order_statistic_ranks_against_binomial_sums(n, p):
    lo, hi = stats.order_statistic_ranks(n, p, 0.95)
    # Independent truth: coverage F(hi-1) - F(lo-1) by exact sums with math.comb.
    cov = _binomial_cdf(hi - 1, n, p) - (_binomial_cdf(lo - 1, n, p) if lo >= 1 else 0.0)
    assert cov >= 0.95
    assert stats.order_statistic_coverage(n, p, lo, hi) == pytest.approx(cov, abs=1e-12)
    # Each end is the tightest one with the alpha/2 tail: moving it inward loses coverage.
    if lo >= 1:
        assert _binomial_cdf(lo - 1, n, p) <= 0.025 < _binomial_cdf(lo, n, p)
    if hi <= n:
        assert 1 - _binomial_cdf(hi - 1, n, p) <= 0.025 < 1 - _binomial_cdf(hi - 2, n, p)


def test_quantile_interval_needs_enough_samples():
    # P(X_(1) <= xi_0.05) = 1 - 0.95^n < 0.975 for n < 72: no lower bound yet.
    assert stats.quantile_interval(np.arange(71.0), 0.05)["lo"] is None
    assert stats.quantile_interval(np.arange(72.0), 0.05)["lo"] == 0.0


@pytest.mark.parametrize("p", [0.05, 0.95])
def test_quantile_interval_coverage_on_a_known_distribution(p):
    # Truth: the exponential(1) p-quantile is -ln(1 - p).
    truth = -math.log(1 - p)
    rng = np.random.default_rng(5)
    trials, hits, nominal = 2000, 0, None
    for s in rng.exponential(1.0, size=(trials, 200)):
        q = stats.quantile_interval(s, p)
        nominal = q["coverage"]
        hits += q["lo"] <= truth <= q["hi"]
    # The exact coverage at n = 200 is 0.967; measured 0.961 (p05) / 0.980 (p95), sd 0.004.
    assert nominal == pytest.approx(0.9672, abs=1e-3)
    assert abs(hits / trials - nominal) < 0.02


def test_paired_ratio_bootstrap_coverage():
    # Paired lognormal samples: ref = exp(1 + e + u), case = exp(e + v), e ~ N(0, 0.5)
    # shared by the pair (the common disturbance), u, v ~ N(0, 0.3) independent. Truth:
    # the median of ref / case = exp(1 + u - v) is e, and mean(ref) / mean(case) -> e.
    rng = np.random.default_rng(9)
    trials, n = 300, 100
    hit_med = hit_rom = 0
    for _ in range(trials):
        e = rng.normal(0.0, 0.5, n)
        ref = np.exp(1.0 + e + rng.normal(0.0, 0.3, n))
        case = np.exp(e + rng.normal(0.0, 0.3, n))
        r = stats.paired_ratio(ref, case, n_resamples=999, seed=int(rng.integers(2**32)))
        hit_med += r["median_ratio"]["lo"] <= math.e <= r["median_ratio"]["hi"]
        hit_rom += r["ratio_of_means"]["lo"] <= math.e <= r["ratio_of_means"]["hi"]
    # Measured 0.947 (median) and 0.930 (ratio of means: BCa under-covers a little for
    # this skewed ratio, 0.91 at n = 60); the estimate's sd is 0.013.
    assert 0.91 <= hit_med / trials <= 0.99
    assert 0.89 <= hit_rom / trials <= 0.98


def test_paired_ratio_pairing_narrows_the_interval():
    # The shared disturbance cancels in ref / case: the paired interval is much narrower
    # than the spread of either sample would allow.
    rng = np.random.default_rng(2)
    e = rng.normal(0.0, 1.0, 100)
    ref, case = np.exp(1.0 + e), np.exp(e)  # ratio exactly e in every pair
    r = stats.paired_ratio(ref, case)
    assert r["median_ratio"]["lo"] == pytest.approx(math.e, rel=1e-12)
    assert r["ratio_of_means"]["hi"] == pytest.approx(math.e, rel=1e-12)


def test_paired_ratio_drops_bad_pairs_and_is_deterministic():
    ref = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0, 7.0])
    case = np.array([1.0, 1.0, 1.0, 0.0, 2.0, 3.0, 2.5])
    r1, r2 = stats.paired_ratio(ref, case), stats.paired_ratio(ref, case)
    assert r1["n"] == 5 and r1["dropped"] == 2
    assert r1 == r2
    with pytest.raises(ValueError):
        stats.paired_ratio([1.0, 2.0], [1.0])
