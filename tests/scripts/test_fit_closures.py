"""The layer model's chi and mu_w fitted to h(x) and the surface angle (scripts/fit.py)."""
import numpy as np
import pytest

from scripts.fit import fit_chi, layer_model, model_surface_angle


def _windows(m, heights, L):
    out = []
    xs = np.linspace(-0.45, 0.45, 31) * m.ell
    for H in heights:
        d = m.dimensional(m.solve(H))
        out.append({"x": xs, "h": np.interp(xs, d["x"], d["h"]),
                    "attrs": {"H": H, "alpha": model_surface_angle(m, d)}})
    return out


def test_chi_and_wall_friction_come_back_from_depth_and_slope():
    """Windows made by the model itself at two heights with chi = 1.2, mu_w = 0.15 (mu0 =
    0.36 held): the fit recovers both within 2 % (the stopping tolerance of the least
    squares on log parameters), starting from mu_w = 0.233 and chi = 1. The depth sets
    chi^(2/7) mu_w^(-2/7) and the slope mu_w^(5/7) chi^(2/7), so the two are separable."""
    L, K, Q, B, D = 0.03, 1.5e-3, 8e-4, 0.005, 0.001
    m = layer_model(L, K, Q, B, D, 0.15, 0.36, 1.2)
    wins = _windows(m, [0.045, 0.035], L)
    r = fit_chi(L, K, Q, B, D, 0.233, 0.36, wins)
    assert r["chi"] == pytest.approx(1.2, rel=0.02)
    assert r["mu_w"] == pytest.approx(0.15, rel=0.02)
    assert r["at_bound"] == []
    assert r["chi2_dof"] < 1e-4


def test_calibrated_wall_friction_of_the_nearest_gap():
    """The model's mu_w for a silo is the friction mobilised in the confined chute of the
    nearest gap (in ratio), else the calibration's single value."""
    from scripts.fit import calibrated_mu_w
    cal = {"mu_w": 0.2, "mu_w_confined": [{"gap_D": 4.0, "mu_along": 0.11}, {"gap_D": 5.0, "mu_along": 0.12},
                                          {"gap_D": 8.0, "mu_along": 0.14}]}
    assert calibrated_mu_w(cal, 5.0) == (0.12, "confined chute at B = 5 D")
    assert calibrated_mu_w(cal, 6.5)[0] == 0.14     # 6.5/5 = 1.3 > 8/6.5 = 1.23
    assert calibrated_mu_w(cal, 3.3)[0] == 0.11
    assert calibrated_mu_w({"mu_w": 0.2}, 5.0) == (0.2, "calibration mu_w")
