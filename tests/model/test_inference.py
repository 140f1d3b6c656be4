"""The covariance-aware deep-flow inference (model.inference, model.stats) on synthetic rows
built the way the harness builds its rows: 12 blocks of frames, each block's J_max/Q the
exact (4.5) plus noise correlated from row to row (0.97 between adjacent rows, as the
committed runs' bootstrap shows), the run's rows the mean of the blocks and the bootstrap
resamples means of blocks drawn with replacement. Each reported yes/no is shown coming out
both ways: yes on rows of a known (4.5), no on rows planted with another shape."""
import numpy as np
import pytest

from model import kinematic, stats
from model.calibrate import compare_estimators
from model.inference import deep_inference, hotelling_p

L = 0.030
Z = np.arange(0.020, 0.100, 0.001)
N_BLOCKS = 12


def _rows(rng, x_true, sd=0.004, rho=0.97, n_boot=150):
    """Rows of J_max/Q whose Z^ = F^-1(j) is x_true, with block noise of sd (per row, on the
    mean of the blocks) correlated at rho between adjacent rows."""
    j_true = kinematic.max_current(x_true)[0]
    n = len(j_true)
    C = sd ** 2 * N_BLOCKS * rho ** np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    blocks = j_true + rng.multivariate_normal(np.zeros(n), C, size=N_BLOCKS)
    picks = rng.integers(0, N_BLOCKS, size=(n_boot, N_BLOCKS))
    boot = blocks[picks].mean(axis=1).T
    return blocks.mean(axis=0), boot


def _virtual_origin_x(K, Z0):
    return K * (Z - Z0) / L ** 2


def test_consistent_comes_out_both_ways():
    assert stats.consistent(1.0, 1.3, 0.2) and not stats.consistent(1.0, 1.5, 0.2)
    assert not stats.consistent(1.0, np.nan, 0.2)          # an unmeasured value agrees with nothing
    assert stats.significant(0.5, 0.2) and not stats.significant(0.3, 0.2)


def test_hotelling_law_is_uniform_under_the_null():
    """chi^2 of a mean of n Gaussian blocks on k modes of their own sample covariance,
    referred to Hotelling's law, gives p-values uniform on [0, 1]: P(p < 0.1) ~ 0.1.
    2000 trials: the binomial s.e. of the share is 0.007, so 0.1 +- 0.03 is 4 s.e."""
    rng = np.random.default_rng(1)
    n, k = 12, 5
    ps = []
    for _ in range(2000):
        blocks = rng.normal(size=(n, k))
        m = blocks.mean(axis=0)
        S = np.cov(blocks.T) / n
        chi2 = float(m @ np.linalg.solve(S, m))
        ps.append(hotelling_p(chi2, k, k, n))
    assert abs(np.mean(np.array(ps) < 0.1) - 0.1) < 0.03


def test_known_flow_is_recovered_and_passes_every_test():
    """A known virtual-origin flow (K = 3 mm, Z0 = 15 mm): K within 2 s.e. of the truth,
    the virtual-origin fit and the out-of-sample prediction pass, and no curvature, in
    most of 20 seeds. A test at the 1 % level fails in about 1 % of seeds; 'most' allows
    a few failures of each kind, which the planted-data tests below never reach. (With the
    covariance estimated from 12 blocks the pulls of K scatter by about 1.1-1.2, not 1:
    hence 2 s.e. covers about 90 %, not 95 %.)"""
    rng = np.random.default_rng(7)
    K, Z0 = 0.003, 0.015
    hits = fits = oos = flat = 0
    n = 20
    for _ in range(n):
        j, boot = _rows(rng, _virtual_origin_x(K, Z0))
        r = deep_inference(Z, j, boot, L, N_BLOCKS)
        v = r["virtual_origin"]
        hits += stats.consistent(v["K"], K, v["K_se"])
        fits += bool(v["fits"])
        oos += bool(r["out_of_sample"]["passes"])
        flat += not r["curvature"]["significant"]
    # 2 s.e. covers about 90 % here: at least 15 of 20 is 2.5 binomial s.e. below that;
    # the 1 % tests fail in about 1 % of seeds: at least 18 of 20 pass
    assert hits >= 15 and fits >= 18 and oos >= 18 and flat >= 15, (hits, fits, oos, flat)


def test_a_growing_k_is_caught():
    """K(Z) = K0 (1 + Z / Z1) with Z1 = 30 mm: x = K0 (Z + Z^2 / (2 Z1)) / L^2. The
    curvature is found (dK/dZ = K0/Z1 = 0.067 within 2 s.e.), the out-of-sample
    prediction from the lower rows fails in most seeds."""
    rng = np.random.default_rng(8)
    K0, Z1 = 0.0015, 0.030
    x = K0 * (Z + Z ** 2 / (2 * Z1)) / L ** 2
    caught = oos_fail = 0
    for _ in range(12):
        j, boot = _rows(rng, x)
        r = deep_inference(Z, j, boot, L, N_BLOCKS)
        c = r["curvature"]
        caught += c["significant"] and stats.consistent(c["dK_dZ"], K0 / Z1, c["dK_dZ_se"])
        oos_fail += r["out_of_sample"]["passes"] is False
    # the curvature is 6 s.e. from zero here: found in nearly every seed. The out-of-sample
    # test is the weaker one (its covariance has 5 modes from 12 blocks): it fails in about
    # 70 % of seeds at this growth, so at least 7 of 12
    assert caught >= 10 and oos_fail >= 7, (caught, oos_fail)


def test_random_rows_fail_the_goodness_of_fit():
    """Rows of no flow at all (J_max/Q drawn at random, then smoothed as the rows are):
    the virtual-origin fit fails on its modes in nearly every seed."""
    rng = np.random.default_rng(9)
    fails = 0
    for _ in range(12):
        x = np.exp(np.cumsum(rng.normal(0, 0.2, Z.size)))   # a random walk of Z^
        x = 0.02 + 0.3 * x / x.max()
        j, boot = _rows(rng, x)
        fails += deep_inference(Z, j, boot, L, N_BLOCKS)["virtual_origin"]["fits"] is False
    assert fails >= 10, fails


def test_the_retired_offset_check_was_an_identity():
    """'The offset Z0 explains the difference between the estimators' held for any rows:
    kappa_origin = kappa_vo (1 - y0 sum(w y) / sum(w y^2)) is an identity of weighted
    least squares. On random rows its leftover is zero to rounding, so it tested nothing
    and is no longer reported as a check."""
    rng = np.random.default_rng(3)
    j = rng.uniform(0.05, 0.9, Z.size)
    est = compare_estimators(Z, j, np.full(Z.size, 0.01), L)
    for half in ("upper", "lower"):
        h = est[half]
        left = h["K_origin"] - h["K_virtual_origin"] * h["origin_over_virtual_expected"]
        assert abs(left) < 1e-9 * h["K_origin"]
        assert "offset_explains_difference" not in h


def test_diffusion_bound_both_ways():
    """The kinematic model's own X_max (any Z^) stays within -1/2 < X_max/L < 0, so no row
    is beyond the bound; rows planted at X_max/L = -0.7 above 40 mm are counted, from 40 mm."""
    from model.inference import diffusion_bound_test
    x = kinematic.max_current(_virtual_origin_x(0.003, 0.015))[1]
    assert ((x > -0.5) & (x < 0)).all()
    r = diffusion_bound_test(Z, x, 1 / 30)
    assert r["rows_beyond"] == 0 and not r["shape_fails"] and r["beyond_from_Z"] is None
    planted = np.where(Z > 0.040, -0.7, x)
    r = diffusion_bound_test(Z, planted, 1 / 30)
    assert r["shape_fails"] and r["rows_beyond"] == int((Z > 0.040).sum())
    assert r["beyond_from_Z"] == pytest.approx(Z[Z > 0.040][0])
