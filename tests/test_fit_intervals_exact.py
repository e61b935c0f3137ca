"""The fit's interval computation pinned by exact cases: the sandwich covariance against a loop written
here from its formula, the blocks and their lags, the identifiability rules at their thresholds, the
intervals given the coefficients held at zero, the weights (``make mutation``; ``docs/testing.md``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.stats

from pipeline.errors import ParameterError
from pipeline.identify import fit
from pipeline.identify.fit import (
    MAX_INTERVAL_FACTOR,
    SENSITIVITY_FLOOR,
    Z95,
    correlated_covariance,
    correlated_meat,
)

RNG = np.random.default_rng(8)


def _meat_by_hand(J: np.ndarray, r: np.ndarray, sizes: list[int], lags: list[int]) -> np.ndarray:
    """S = sum_b s_b^2 [J_b'J_b + sum_l (1 - l/(L+1)) rho_b(l) (J_b[:-l]'J_b[l:] + transpose)], term by term."""
    p = J.shape[1]
    S = np.zeros((p, p))
    start = 0
    for n, L in zip(sizes, lags, strict=True):
        Jb, rb = J[start:start + n], r[start:start + n]
        start += n
        ss = sum(x * x for x in rb)
        if n < 2 or ss == 0.0:
            S += ss / max(n, 1) * Jb.T @ Jb
            continue
        block = Jb.T @ Jb
        for lag in range(1, min(L, n - 1) + 1):
            rho = sum(rb[i] * rb[i + lag] for i in range(n - lag)) / ss
            for i in range(n - lag):
                outer = np.outer(Jb[i], Jb[i + lag])
                block = block + (1.0 - lag / (L + 1.0)) * rho * (outer + outer.T)
        S += ss / n * block
    return S


@pytest.mark.parametrize(("sizes", "lags"), [([30], [0]), ([30], [4]), ([12, 18], [3, 7]), ([1, 9, 20], [2, 2, 40])])
def test_the_sandwich_is_its_formula(sizes: list[int], lags: list[int]) -> None:
    m, p = sum(sizes), 3
    J = RNG.standard_normal((m, p))
    r = RNG.standard_normal(m)
    S = correlated_meat(J, r, sizes, lags)
    np.testing.assert_allclose(S, _meat_by_hand(J, r, sizes, lags), rtol=1e-12, atol=1e-12)
    inv = np.linalg.inv(J.T @ J)
    np.testing.assert_allclose(correlated_covariance(J, r, sizes, lags), m / (m - p) * inv @ S @ inv, rtol=1e-10)


def test_uncorrelated_residuals_give_the_textbook_covariance() -> None:
    J = RNG.standard_normal((40, 2))
    r = RNG.standard_normal(40)
    s2 = r @ r / 40
    cov = correlated_covariance(J, r, [40], 0)
    np.testing.assert_allclose(cov, 40 / 38 * s2 * np.linalg.inv(J.T @ J), rtol=1e-12)
    # one number of lags is every block's
    np.testing.assert_allclose(correlated_meat(J, r, [15, 25], 3), correlated_meat(J, r, [15, 25], [3, 3]),
                               rtol=1e-15)


def test_a_block_without_residual_or_of_one_bin_adds_what_it_holds() -> None:
    J = RNG.standard_normal((6, 2))
    r = np.array([0.0, 0.0, 0.0, 1.0, -2.0, 0.5])
    S = correlated_meat(J, r, [3, 1, 2], [5, 5, 5])
    assert np.all(np.isfinite(S))
    np.testing.assert_allclose(S, _meat_by_hand(J, r, [3, 1, 2], [5, 5, 5]), rtol=1e-12)
    # as many parameters as residuals: the scale does not divide by zero
    J2 = RNG.standard_normal((2, 2))
    cov = correlated_covariance(J2, np.array([1.0, 1.0]), [2], 0)
    np.testing.assert_allclose(cov, 2 / 1 * np.linalg.inv(J2.T @ J2) @ correlated_meat(J2, np.ones(2), [2], 0)
                               @ np.linalg.inv(J2.T @ J2), rtol=1e-10)


def test_the_default_reach_is_ten_bins_and_a_reach_per_block_must_match_the_blocks() -> None:
    J = RNG.standard_normal((60, 2))
    r = np.cumsum(RNG.standard_normal(60))                          # strongly correlated along frequency
    np.testing.assert_array_equal(correlated_meat(J, r, [60]), correlated_meat(J, r, [60], 10))
    assert not np.allclose(correlated_meat(J, r, [60], 11), correlated_meat(J, r, [60], 10))
    np.testing.assert_array_equal(correlated_covariance(J, r, [60]), correlated_covariance(J, r, [60], 10))
    with pytest.raises(ValueError, match="zip"):
        correlated_meat(J, r, [30, 30], [10])


def test_a_one_bin_block_after_others_adds_to_them() -> None:
    J = RNG.standard_normal((11, 2))
    r = RNG.standard_normal(11)
    S = correlated_meat(J, r, [10, 1], [3, 3])
    np.testing.assert_allclose(S, _meat_by_hand(J, r, [10, 1], [3, 3]), rtol=1e-12)
    np.testing.assert_allclose(S, correlated_meat(J[:10], r[:10], [10], 3) + r[10] ** 2 * np.outer(J[10], J[10]),
                               rtol=1e-12)


def test_a_direction_the_data_do_not_see_is_cut_from_the_inverse() -> None:
    """Two columns that differ by 1e-7: J'J's smaller singular value is about 1e-15 of the larger, below the
    1e-12 cut and above numpy's default (2 eps for a 2 x 2 matrix), so the covariance is that of the
    pseudo-inverse without it (not 1e13 in that direction)."""
    base = RNG.standard_normal(50)
    J = np.column_stack([base, base + 1e-7 * RNG.standard_normal(50)])
    r = RNG.standard_normal(50)
    JtJ = J.T @ J
    inv = np.linalg.pinv(JtJ, rcond=1e-12)
    sv = np.linalg.svd(JtJ, compute_uv=False)
    assert 2 * np.finfo(float).eps < sv[1] / sv[0] < 1e-12       # numpy's default cut: max(M, N) eps
    S = correlated_meat(J, r, [50], 0)
    np.testing.assert_allclose(correlated_covariance(J, r, [50], 0), 50 / 48 * inv @ S @ inv, rtol=1e-9)
    assert np.abs(correlated_covariance(J, r, [50], 0)).max() < 1.0


def test_blocks_that_do_not_add_up_are_refused() -> None:
    J = np.ones((10, 2))
    with pytest.raises(ParameterError, match=r"^covariance: blocks of 9 residuals for a 10-row Jacobian and 10 "):
        correlated_meat(J, np.ones(10), [4, 5], 2)
    with pytest.raises(ParameterError, match=r"and 9 residuals$"):
        correlated_meat(J, np.ones(9), [10], 2)


def test_the_95_percent_quantile_and_the_log_sigma() -> None:
    assert Z95 == pytest.approx(scipy.stats.norm.ppf(0.975), rel=1e-15)
    res = SimpleNamespace(ci_low=np.array([1.0, 2.0]), ci_high=np.array([math.e ** 2, 2.0]))
    np.testing.assert_allclose(fit.FitResult.log_sigma.fget(res), [2.0 / (2 * Z95), 0.0], rtol=1e-15)  # type: ignore[attr-defined]


def test_the_weights_of_the_coherence() -> None:
    np.testing.assert_allclose(fit._weights(np.array([0.0, 0.5, 0.8, 1.0, 1.5, -0.2])),
                               [0.0, 1.0, 2.0, math.sqrt(999.0), math.sqrt(999.0), 0.0], rtol=1e-12)


def _best(J: np.ndarray, theta: np.ndarray, r: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(x=theta, jac=J, fun=r)


def _data(*sizes: int) -> list[SimpleNamespace]:
    """Fit data as the covariance reads them: each FRF's bins (a real and an imaginary block each)."""
    return [SimpleNamespace(freq=np.zeros(n), correlated_bins=0) for n in sizes]


def test_identifiability_at_its_thresholds() -> None:
    m = 200
    r = RNG.standard_normal(m) * 1e-3
    J = np.zeros((m, 4))
    J[:, 0] = RNG.standard_normal(m)                                 # well seen
    J[:, 1] = SENSITIVITY_FLOOR * 0.5 * J[:, 0].std() * RNG.standard_normal(m) / 1.0   # below the floor
    J[:, 2] = RNG.standard_normal(m)                                 # seen, but pinned at the bound
    J[:, 3] = RNG.standard_normal(m) * 1e-2
    theta = np.array([0.0, 0.0, -5.0 + 1e-7, 0.0])
    sig, corr, sens, ok = fit._uncertainty(_best(J, theta, r), _data(50, 50), -5.0, 5.0)
    np.testing.assert_allclose(sens, np.sqrt(np.sum(J ** 2, axis=0) / m), rtol=1e-15)
    cov = correlated_covariance(J, r, [50, 50, 50, 50], [0, 0, 0, 0])
    np.testing.assert_allclose(sig, np.sqrt(np.diag(cov)), rtol=1e-12)
    np.testing.assert_allclose(np.diag(corr), 1.0, rtol=1e-12)
    assert ok.tolist() == [True, False, False, True]
    # the interval factor: the same data with a residual large enough to widen column 3's interval past 3x
    scale = math.log(MAX_INTERVAL_FACTOR) / (Z95 * sig[3])
    _, _, _, wide = fit._uncertainty(_best(J, theta, r * scale * 1.01), _data(50, 50), -5.0, 5.0)
    _, _, _, narrow = fit._uncertainty(_best(J, theta, r * scale * 0.99), _data(50, 50), -5.0, 5.0)
    assert not wide[3]
    assert narrow[3]
    theta_hi = np.array([0.0, 0.0, 5.0 - 1e-7, 0.0])               # the upper bound pins too
    assert not fit._uncertainty(_best(J, theta_hi, r), _data(50, 50), -5.0, 5.0)[3][2]
    theta_in = np.array([0.0, 0.0, -5.0 + 2e-6, 0.0])              # just off the bound: free
    assert fit._uncertainty(_best(J, theta_in, r), _data(50, 50), -5.0, 5.0)[3][2]
    on_lo = np.array([0.0, 0.0, -5.0 + 1e-6, 0.0])                 # on the bound's tolerance: pinned
    assert not fit._uncertainty(_best(J, on_lo, r), _data(50, 50), -5.0, 5.0)[3][2]
    on_hi = np.array([0.0, 0.0, 5.0 - 1e-6, 0.0])
    assert not fit._uncertainty(_best(J, on_hi, r), _data(50, 50), -5.0, 5.0)[3][2]
    half = np.array([0.0, 0.0, 5.0 - 0.5, 0.0])                    # well inside: free
    assert fit._uncertainty(_best(J, half, r), _data(50, 50), -5.0, 5.0)[3][2]


def test_the_sensitivity_floor_is_relative_to_the_largest_and_exclusive() -> None:
    m = 200
    r = RNG.standard_normal(m) * 1e-6
    J = np.column_stack([np.full(m, 1000.0), np.full(m, 1.0), RNG.standard_normal(m)])
    sig, _, sens, ok = fit._uncertainty(_best(J, np.zeros(3), r), _data(100), -5.0, 5.0)
    assert sens[1] == SENSITIVITY_FLOOR * sens[0] == 1.0            # exactly on the floor: not identified
    assert not ok[1]
    J = np.column_stack([np.full(m, 100.0), np.full(m, 0.05), RNG.standard_normal(m)])
    sig, _, sens, ok = fit._uncertainty(_best(J, np.zeros(3), r), _data(100), -5.0, 5.0)
    assert sens[1] == pytest.approx(0.05, rel=1e-12)               # far above 1e-3 itself, below 1e-3 x 100
    assert Z95 * sig[1] < math.log(MAX_INTERVAL_FACTOR)             # its interval alone would pass
    assert not ok[1]
    J[:, 1] = 0.2
    assert fit._uncertainty(_best(J, np.zeros(3), r), _data(100), -5.0, 5.0)[3][1]


def test_a_column_the_data_do_not_touch_gives_no_warning() -> None:
    m = 40
    J = np.column_stack([RNG.standard_normal(m), np.zeros(m)])
    r = RNG.standard_normal(m)
    sig, corr, sens, ok = fit._uncertainty(_best(J, np.zeros(2), r), _data(20), -5.0, 5.0)
    assert sig[1] == 0.0
    assert np.isnan(corr[1, 1])
    assert sens[1] == 0.0
    assert ok.tolist() == [True, False]
    s2, c2 = fit._given_zero(_best(J, np.zeros(2), r), _data(20), np.array([False, True]), sig, corr)
    assert s2[1] == 0.0
    assert np.isnan(c2[1, 1])


def test_the_intervals_given_the_zeros_are_those_of_the_kept_columns() -> None:
    m = 120
    J = RNG.standard_normal((m, 3))
    r = RNG.standard_normal(m)
    best = _best(J, np.zeros(3), r)
    sig0, corr0 = np.array([1.0, 2.0, 3.0]), np.eye(3) * 0.5
    keep = np.array([True, False, True])
    sig, corr = fit._given_zero(best, _data(30, 30), keep, sig0, corr0)
    cov = correlated_covariance(J[:, keep], r, [30, 30, 30, 30], [0, 0, 0, 0])
    np.testing.assert_allclose(sig[keep], np.sqrt(np.diag(cov)), rtol=1e-12)
    assert sig[1] == 2.0                                             # the fixed one keeps what it had
    np.testing.assert_allclose(corr[np.ix_(keep, keep)], cov / np.outer(sig[keep], sig[keep]), rtol=1e-12)
    assert corr[1, 1] == 0.5
    assert sig0.tolist() == [1.0, 2.0, 3.0]                          # the inputs are not changed
    for all_or_none in (np.ones(3, bool), np.zeros(3, bool)):
        s, c = fit._given_zero(best, _data(30, 30), all_or_none, sig0, corr0)
        assert s is sig0
        assert c is corr0


def test_a_coefficient_pinned_at_zero_against_its_prior_widens_its_partners() -> None:
    """Column 1 is pinned at the lower bound (its log-scale column there is c dr/dc, 1e-6 of its linear one)
    and trades against column 0.  With a prior of zero it is taken as zero: column 0's interval is the one
    given it.  With a prior of 4 it enters on the linear scale relative to 4, and column 0's interval is
    the joint one, computed here from the formula; its own interval is unbounded."""
    m = 200
    lo = math.log(1e-6)
    lin = RNG.standard_normal((m, 2))
    lin[:, 1] = 0.9 * lin[:, 0] + 0.1 * RNG.standard_normal(m)       # the two trade against each other
    J = lin.copy()
    J[:, 1] *= 1e-6                                                   # dr/d ln c at c = 1e-6
    r = RNG.standard_normal(m) * 1e-2
    theta = np.array([0.0, lo])
    best = _best(J, theta, r)
    sig0, _, _, ok0 = fit._uncertainty(best, _data(50, 50), lo, 5.0, np.array([1.0, 0.0]))
    sig4, corr4, sens4, ok4 = fit._uncertainty(best, _data(50, 50), lo, 5.0, np.array([1.0, 4.0]))
    blocks = [50, 50, 50, 50]
    alone = correlated_covariance(J, r, blocks, [0, 0, 0, 0])
    mixed = correlated_covariance(lin * np.array([1.0, 4.0]), r, blocks, [0, 0, 0, 0])
    np.testing.assert_allclose(sig0, np.sqrt(np.diag(alone)), rtol=1e-12)
    assert sig4[0] == pytest.approx(math.sqrt(mixed[0, 0]), rel=1e-12)
    assert sig4[0] > 2.0 * sig0[0]
    assert sig4[1] == math.inf
    assert corr4[0, 1] == pytest.approx(mixed[0, 1] / math.sqrt(mixed[0, 0] * mixed[1, 1]), rel=1e-12)
    np.testing.assert_allclose(sens4, np.sqrt(np.sum(J**2, axis=0) / m), rtol=1e-15)   # from the log scale
    assert ok0.tolist() == ok4.tolist() == [True, False]
    # the intervals given the zeros: the column given zero is out, whatever its prior
    s, _ = fit._given_zero(best, _data(50, 50), np.array([True, False]), sig4, corr4, lo, np.array([1.0, 4.0]))
    assert s[0] == pytest.approx(math.sqrt(correlated_covariance(J[:, :1], r, blocks, [0] * 4)[0, 0]), rel=1e-12)


def test_precise_means_both_ends_within_ten_percent() -> None:
    v = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    lo = np.array([1 / 1.1, 1 / 1.1 - 1e-9, 0.95, 0.95, np.nan])
    hi = np.array([1.1, 1.1, 1.1 + 1e-9, 1.05, np.nan])
    ok = np.array([True, True, True, False, False])
    assert fit.precise(v, lo, hi, ok).tolist() == [True, False, False, False, False]
    assert fit.PRECISE_HALF_WIDTH == 0.10
