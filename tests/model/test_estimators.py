"""Fit through the origin against fit with a virtual origin, on rows made from an
independent J_max: the cosine series of PAPER-NOTES summed here, not model.kinematic."""
import numpy as np
import pytest

from model import calibrate


def jmax_cosine_series(Zhat, nx=4001, nmax=200):
    """J^max(Z^) = max over X^ in [-1, 0] of J^ = X^ - Psi^0 with
    Psi^0 = X^ + (2/pi) sum_n sin(n pi X^) / n exp(-(n pi)^2 Z^) (the integral of the
    cosine series for W^0 from the far wall)."""
    X = np.linspace(-1, 0, nx)[None, :]
    n = np.arange(1, nmax + 1)[:, None]
    return np.array([(-(2 / np.pi) * np.sum(np.sin(n * np.pi * X) / n
                                            * np.exp(-(n * np.pi) ** 2 * z), axis=0)).max()
                     for z in np.atleast_1d(Zhat)])


def test_the_series_reproduces_the_reference_values():
    # PAPER-NOTES: J^max(0.05) = 0.39610, J^max(0.1) = 0.23756 (60 images); the grid of
    # 4001 points in X^ limits the maximum to ~1e-7
    assert jmax_cosine_series([0.05, 0.1]) == pytest.approx([0.39610, 0.23756], abs=2e-5)


L, K, Z0 = 0.03, 2e-3, 4.5e-3


def rows(rng, z_top, rel):
    Z = np.arange(0.018, z_top, 0.002)
    j0 = jmax_cosine_series((Z - Z0) * K / L ** 2)
    return Z, j0 * (1 + rel * rng.standard_normal(Z.size)), rel * j0


@pytest.mark.parametrize("seed", range(4))
def test_rows_far_above_the_virtual_origin_decide_the_estimator(seed):
    """Rows up to 35 Z0 with 3 % noise: the range counts as decisive; the virtual origin
    gives one K over both halves and the true K; the origin fit over the upper rows is low
    by exactly the offset Z0 sum(w Z) / sum(w Z^2) (about 5 %), not by anything else."""
    rng = np.random.default_rng(100 + seed)
    Z, j, se = rows(rng, 0.16, 0.03)
    e = calibrate.compare_estimators(Z, j, se, L)
    assert e["decisive_range"]
    assert e["Z_max_over_Z0"] > 30
    assert e["virtual_origin_halves_agree"]
    u = e["upper"]
    # 2.5 standard errors: four seeds, each within it with probability 0.99
    assert abs(u["K_virtual_origin"] - K) < 2.5 * u["K_virtual_origin_se"]
    assert abs(e["Z0"] - Z0) < 2.5 * e["Z0_se"]
    # the offset Z0 sum(w Z) / sum(w Z^2) over rows at 20-35 Z0: 3-5 %
    assert 0.95 < u["origin_over_virtual_expected"] < 0.975
    # 0.02: the difference's own standard error, about 1.4 % of K here
    assert u["K_origin"] / u["K_virtual_origin"] == pytest.approx(u["origin_over_virtual_expected"], abs=0.02)


def test_rows_within_a_few_virtual_origin_heights_are_not_decisive(rng):
    """Rows at 4-11 Z0 (the committed reference runs' range): not decisive, and the
    origin fit is 10 % low, several standard errors from the virtual-origin K."""
    Z, j, se = rows(rng, 0.05, 0.01)
    e = calibrate.compare_estimators(Z, j, se, L)
    assert not e["decisive_range"]
    u = e["upper"]
    assert not u["agree"]
    assert u["K_origin"] / K == pytest.approx(0.89, abs=0.03)


def test_fit_deep_flow_carries_the_comparison(rng):
    Z, j, se = rows(rng, 0.15, 0.03)
    v = calibrate.fit_deep_flow(Z, j, se, L, z_min=0.0)
    assert v["estimators"]["upper"]["rows"] + v["estimators"]["lower"]["rows"] == v["rows"].sum()
    assert v["estimators"]["Z0"] == v["virtual_origin"]["Z0"]


def test_rows_in_the_noise_do_not_extend_the_reach(rng):
    """Rows far up where J_max has decayed below its error (here j = 0.021 +- 0.012, as the
    few-frame top rows of a tall run) pass the row rule j > 0.02 by their noise alone: the
    reach Z_max is that of the highest row measured to 3 errors."""
    Z, j, se = rows(rng, 0.05, 0.01)
    Zn = np.r_[Z, 0.17, 0.175]
    jn = np.r_[j, 0.021, 0.022]
    sn = np.r_[se, 0.012, 0.012]
    e = calibrate.compare_estimators(Zn, jn, sn, L)
    assert e["Z_max"] == pytest.approx(Z.max())
    assert e["Z_max_all_rows"] == pytest.approx(0.175)


def test_a_virtual_origin_indistinguishable_from_zero_bounds_the_reach(rng):
    """Rows from a point sink at Z0 = 0 over 18-30 mm with 3 % noise: the fitted Z0 lies
    within 2 s.e. of zero (or below it), which says only Z0 < Z0 + 2 s.e.; the reach is
    counted against that bound, so a short run cannot pass as decisive by an infinite
    Z_max / Z0 (a finite reach, and the rows do not reach 30 such heights)."""
    Z = np.arange(0.018, 0.030, 0.002)
    j0 = jmax_cosine_series(Z * K / L ** 2)
    j = j0 * (1 + 0.03 * rng.standard_normal(Z.size))
    e = calibrate.compare_estimators(Z, j, 0.03 * j0, L)
    assert e["Z0"] <= 2 * e["Z0_se"]
    bound = e["Z0"] + 2 * e["Z0_se"]
    assert np.isfinite(e["Z_max_over_Z0"])
    assert e["Z_max_over_Z0"] == pytest.approx(e["Z_max"] / bound, rel=1e-12)
    assert not e["decisive_range"]
