"""Fits of the kinematic constant K on synthetic data made with a known K."""
import numpy as np
import pytest

from model import calibrate, kinematic


def test_fit_recovers_K_from_exact_data():
    L, K = 0.06, 1.3e-3
    Z = np.linspace(0.01, 0.3, 12)
    J = kinematic.max_current(Z * K / L ** 2)[0]
    Kf, se = calibrate.fit_kinematic_constant(Z, J, L)
    # exact data: the inverse of (4.5) is solved to ~1e-10, so K comes back to ~1e-9
    assert Kf == pytest.approx(K, rel=1e-8)
    assert se < 1e-6 * K


def test_fit_recovers_K_with_noise(rng):
    # 0.5 % noise on J_max: K within a few standard errors, and the error is honest
    L, K = 0.06, 0.9e-3
    Z = np.linspace(0.01, 0.3, 30)
    J = kinematic.max_current(Z * K / L ** 2)[0] * (1 + 0.005 * rng.standard_normal(Z.size))
    Kf, se = calibrate.fit_kinematic_constant(Z, J, L)
    assert abs(Kf - K) < 4 * se
    assert 0 < se < 0.05 * K


def test_profile_fit_recovers_K(rng):
    L, K, Q = 0.06, 1.1e-3, 5e-4
    X = np.linspace(-L, 0, 25)
    Z = np.array([0.02, 0.04, 0.08, 0.15])
    W = kinematic.DeepFlow(L, K, Q).W(X[None, :], Z[:, None])
    Kf, se = calibrate.fit_kinematic_constant_profiles(X, Z, W + 1e-5 * rng.standard_normal(W.shape), L, Q)
    assert Kf == pytest.approx(K, rel=0.02)
    assert abs(Kf - K) < 5 * se


def test_bad_input():
    with pytest.raises(ValueError, match="J\\^max = "):
        calibrate.fit_kinematic_constant([0.01, 0.02], [0.5, 1.5], 0.06)
    with pytest.raises(ValueError, match="Z = "):
        calibrate.fit_kinematic_constant([0.0, 0.02], [0.5, 0.4], 0.06)
    with pytest.raises(ValueError, match="L = "):
        calibrate.fit_kinematic_constant([0.01, 0.02], [0.5, 0.4], -1)
    assert calibrate.gap_ratio(1.3e-3, 5e-3) == pytest.approx(0.26)


def _rows(K, L, Z, rng=None, rel_se=0.0):
    j = kinematic.max_current(Z * K / L ** 2)[0]
    se = np.maximum(rel_se * j, 1e-12) if rel_se else np.full_like(j, 1e-6)
    if rng is not None:
        j = j + se * rng.standard_normal(j.size)
    return j, se


def test_weighted_fit_recovers_K_and_its_error_covers_it(rng):
    """Rows from (4.5) with known K: exact rows give K to round-off; with Gaussian noise of
    the stated size, K -+ K_se covers the true K in about 68 % of 400 seeds (binomial
    sd 2.3 %; the chi^2 inflation of the error when chi^2/dof > 1 adds a few per cent):
    accepted 0.60-0.82."""
    L, K = 0.03, 1.7e-3
    Z = np.linspace(0.02, 0.05, 16)
    j, se = _rows(K, L, Z)
    f = calibrate.fit_rows(Z, j, se, L)
    assert f["K"] == pytest.approx(K, rel=1e-6)
    fv = calibrate.fit_rows(Z, j, se, L, virtual_origin=True)
    assert fv["K"] == pytest.approx(K, rel=1e-5) and abs(fv["Z0"]) < 1e-6
    hits, hits_v = 0, 0
    for _ in range(400):
        jn, sn = _rows(K, L, Z, rng, rel_se=0.03)
        f = calibrate.fit_rows(Z, jn, sn, L)
        hits += abs(f["K"] - K) <= f["K_se"]
        fv = calibrate.fit_rows(Z, jn, sn, L, virtual_origin=True)
        hits_v += abs(fv["K"] - K) <= fv["K_se"]
    assert 0.60 <= hits / 400 <= 0.82
    assert 0.60 <= hits_v / 400 <= 0.82


def test_virtual_origin_and_the_verdict_see_a_shifted_sink(rng):
    """Rows of a sink displaced to Z0 = -8 mm: the fit with a virtual origin finds Z0 and
    K; through the origin the halves disagree and the residuals trend with Z."""
    L, K, Z0 = 0.03, 1.7e-3, -0.008
    Z = np.linspace(0.015, 0.06, 24)
    j, se = _rows(K, L, Z - Z0)
    se = np.full_like(j, 2e-3)
    j = j + se * rng.standard_normal(j.size)
    v = calibrate.fit_deep_flow(Z, j, se, L, z_min=0.015)
    fv = v["virtual_origin"]
    assert fv["K"] == pytest.approx(K, abs=3 * fv["K_se"])
    assert fv["Z0"] == pytest.approx(Z0, abs=3 * fv["Z0_se"])
    assert not v["halves_agree"] and v["trend_flag"]
    assert v["local"]["K"][-1] < v["local"]["K"][0]    # local K falls with height
    # the same rows from a sink at the origin: one K, no flag
    j0, _ = _rows(K, L, Z)
    v0 = calibrate.fit_deep_flow(Z, j0 + se * rng.standard_normal(j.size), se, L, z_min=0.015)
    assert v0["halves_agree"] and not v0["trend_flag"]


def test_fit_rule_and_bad_rows():
    assert calibrate.default_z_min(0.010, 0.001) == pytest.approx(0.020)
    assert calibrate.default_z_min(0.005, 0.001) == pytest.approx(0.010)
    # 20 rows from 10 to 60 mm: 2 above 55 mm, fewer than the 4 a K with an error needs
    with pytest.raises(ValueError, match=r"z_min = 0.055 m: only 2 usable rows"):
        calibrate.fit_deep_flow(np.linspace(0.01, 0.06, 20), np.full(20, 0.3), np.full(20, 0.01), 0.03, 0.055)
    with pytest.raises(ValueError, match="j_se: every row needs a positive"):
        calibrate.fit_rows(np.linspace(0.01, 0.06, 5), np.full(5, 0.3), np.zeros(5), 0.03)


def test_fit_script_lowers_z_min_for_a_shallow_run_and_says_so():
    """A run whose deep rows stop just above 2 b (the demo: rows to about 22 mm with
    b = 10 mm): the fit uses the 4 highest usable rows and records why."""
    from analysis.deep_flow import deep_verdict
    L, K, b, D = 0.03, 1.7e-3, 0.010, 0.001
    Z = np.arange(0.0055, 0.0225, 0.001)
    j = kinematic.max_current(Z * K / L ** 2)[0]
    deep = {"Z": Z, "Jmax": j * 8e-4, "jmax_over_Q_se": np.full(Z.size, 0.005),
            "row_frames": np.ones(Z.size), "Xmax": np.full(Z.size, -0.01)}
    v = deep_verdict(deep, 8e-4, L, b, D)
    assert v.rows_used == 4 and v.z_min == pytest.approx(Z[-4])
    assert "lowered from 20.0 mm" in v.z_min_rule and "near field" in v.z_min_rule
    assert f"to {Z[-4] * 1e3:.1f} mm" in v.z_min_rule
    # exact rows: the fit is exact to the inversion of (4.5) (bisection to ~1e-16; 1e-12
    # leaves room for the floating-point sums)
    assert v.K == pytest.approx(K, rel=1e-12)


def test_four_rows_give_halves_of_two(rng):
    """Four rows (the fewest a fit takes): each half is a fit of two rows through the
    origin with the error of its rows (one degree of freedom; no residual trend, which
    needs three rows). Rows of one K: the halves agree; rows of a sink 4 mm above Z = 0
    (as the reference runs' virtual origins) with errors of 0.002: through the origin the
    upper half's K is larger by more than 2 combined standard errors, the sign the
    reference runs show."""
    L, K = 0.03, 1.7e-3
    Z = np.array([0.0126, 0.0136, 0.0146, 0.0156])
    j, _ = _rows(K, L, Z)
    se = np.full_like(j, 2e-3)
    v = calibrate.fit_deep_flow(Z, j + se * rng.standard_normal(4), se, L, z_min=0.012)
    assert v["lower"]["rows"] == v["upper"]["rows"] == 2
    assert np.isnan(v["lower"]["residual_trend"])
    assert v["halves_agree"] and v["local"] is None
    js, _ = _rows(K, L, Z - 0.004)
    vs = calibrate.fit_deep_flow(Z, js, se, L, z_min=0.012)
    assert not vs["halves_agree"] and vs["halves_differ_by"] > 0
    with pytest.raises(ValueError, match="at least 2 rows"):
        calibrate.fit_rows(Z[:1], j[:1], se[:1], L)


def test_rows_are_weighted_by_their_errors():
    """Rows whose J_max/Q come from an independent J^max (the cosine series of
    tests/model/test_estimators.py) at Z^ = K Z / L^2 + delta, with one row far off
    (delta = 0.1) but measured badly (se 25 times the others'). The fit must be the
    weighted line through the origin in Z^, kappa = sum(w x y) / sum(w y^2) with
    w = (|dZ^/dj| se)^-2, computed here from the series; with equal weights the bad row
    would pull K up by about 15 %."""
    from tests.model.test_estimators import jmax_cosine_series
    L, K = 0.03, 2e-3
    Z = np.linspace(0.02, 0.08, 8)
    delta = np.zeros(Z.size)
    delta[-1] = 0.1
    x = K * Z / L ** 2 + delta
    j = jmax_cosine_series(x)
    se = np.full(Z.size, 0.002)
    se[-1] = 0.05
    h = 1e-5
    slope = (jmax_cosine_series(x + h) - jmax_cosine_series(x - h)) / (2 * h)
    w = 1 / (se / np.abs(slope)) ** 2
    y = Z / L
    K_weighted = float(np.sum(w * x * y) / np.sum(w * y * y)) * L
    K_equal = float(np.sum(x * y) / np.sum(y * y)) * L
    assert abs(K_equal / K_weighted - 1) > 0.1        # the test can tell the two apart
    f = calibrate.fit_rows(Z, j, se, L)
    # 1e-5: the series' maximum on a grid of 4001 points against the model's inverse
    assert f["K"] == pytest.approx(K_weighted, rel=1e-5)


def test_weighted_lstsq_is_the_weighted_mean_for_a_constant_model():
    """A = 1: p is the weighted mean sum(w y) / sum(w), its variance 1 / sum(w) and chi^2 =
    sum w (y - p)^2 (closed forms), for one right-hand side and for several at once
    (each column its own fit: the bootstrap refits use that form)."""
    from model.calibrate import weighted_lstsq
    y = np.array([1.0, 2.0, 4.0, 7.0])
    w = np.array([1.0, 4.0, 2.0, 0.5])
    A = np.ones((4, 1))
    mean = np.sum(w * y) / np.sum(w)
    p, cov, chi2, dof = weighted_lstsq(A, y, w)
    assert p[0] == pytest.approx(mean, rel=1e-14)
    assert cov[0, 0] == pytest.approx(1 / np.sum(w), rel=1e-14)
    assert chi2 == pytest.approx(np.sum(w * (y - mean) ** 2), rel=1e-13) and dof == 3
    Y = np.column_stack([y, 2 * y + 1])
    P, _, C2, _ = weighted_lstsq(A, Y, w)
    assert P[0] == pytest.approx([mean, 2 * mean + 1], rel=1e-14)
    assert C2 == pytest.approx([chi2, 4 * chi2], rel=1e-13)


def test_the_near_field_fallback_needs_only_four_usable_rows():
    """Five rows above b/2, all below z_min: the fit falls back to the highest four (the
    fewest a fit takes), and exact rows give K back (a survivor of the mutation run asked
    for more rows than four)."""
    from analysis.deep_flow import deep_verdict
    L, K, b, D = 0.03, 1.7e-3, 0.010, 0.001
    Z = np.array([0.0065, 0.0095, 0.0125, 0.0155, 0.0185])
    j = kinematic.max_current(Z * K / L ** 2)[0]
    deep = {"Z": Z, "Jmax": j * 8e-4, "jmax_over_Q_se": np.full(Z.size, 0.005),
            "row_frames": np.ones(Z.size), "Xmax": np.full(Z.size, -0.01)}
    v = deep_verdict(deep, 8e-4, L, b, D)
    assert v.rows_used == 4 and v.z_min == pytest.approx(Z[-4])
    assert v.K == pytest.approx(K, rel=1e-12)      # exact rows, as above
