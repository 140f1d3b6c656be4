"""The layer momentum summary of analysis.layer on a synthetic descent window with a known
balance (analysis.synthetic.sliding_layer): the slope split and each closure."""
import math

import numpy as np
import pytest

from analysis.layer import layer_momentum
from analysis.synthetic import sliding_layer


def _window(L, a, h, k, **kw):
    X, Z, f = sliding_layer(L, a, 2500.0, 0.005, 0.6, 0.002, h, **kw)
    xs = np.linspace(-0.5, 0.5, 41) * L / math.cos(a)
    w = dict(f, x=xs, zsurf=np.zeros_like(xs), h=np.full_like(xs, h),
             attrs={"alpha": a, "H": 0.05, "window": k})
    return X, Z, w


def test_layer_momentum_splits_the_slope_into_its_closures():
    """Two windows of a uniform sliding layer at 24 deg (h = 6 mm, ramp delta = 2 mm,
    Phi(h) = 0.6 (h - delta / 2)): the walls carry c h^2 / 2 of the overburden
    rho g cos a Phi(h), the base the rest of tan(a) with sigma_nn,b equal to the overburden
    (r_base = 1), no momentum-flux gradient; the walls press with 0.8 of the hydrostatic
    stress and mobilise (c h^2 / 2) / ((2 / B) 0.8 int Phi); the model's wall share is
    (2 mu_w / B) int Phi / Phi(h). Tolerances: the 1 % interpolation error of the balance
    (tests/analysis/test_fields.py); stations whose column reaches within 2 D of a side
    wall are left out."""
    L, a, h, c, B, rho, g = 0.03, math.radians(24.0), 0.006, 2.0e5, 0.005, 2500.0, 9.81
    ca = math.cos(a)
    X, Z, w0 = _window(L, a, h, 0, c=c, u0=0.05)
    _, _, w1 = _window(L, a, h, 1, c=c, u0=0.03)
    F = {"surface": {"X": X, "Zrel": Z, "window_00": w0, "window_01": w1}, "attrs": {"Hdot": 0.0}}
    r = layer_momentum(F, [w0, w1], rho, B, L, 0.001, mu_w=0.2, mu0=0.38)
    m = {k: v["mean"] for k, v in r.mean.items()}
    phi0, delta = 0.6, 0.002
    ob = rho * g * ca * phi0 * (h - delta / 2)
    ob_int = rho * g * ca * phi0 * (delta ** 2 / 6 + (h ** 2 - delta ** 2) / 2 - delta / 2 * (h - delta))
    wall = c * h ** 2 / 2 / ob
    assert m["tan_alpha"] == pytest.approx(math.tan(a))
    assert m["G_over_ob"] == pytest.approx(math.tan(a), rel=0.01)
    assert m["wall_share"] == pytest.approx(wall, rel=0.01)
    assert m["base_share"] == pytest.approx(math.tan(a) - wall, rel=0.02)
    assert m["r_base"] == pytest.approx(1.0, abs=0.01)
    assert m["mu_base"] == pytest.approx(math.tan(a) - wall, rel=0.02)
    assert abs(m["flux_share"]) < 0.01 * math.tan(a)
    assert abs(m["residual_over_G"]) < 0.01
    assert m["wall_normal_ratio"] == pytest.approx(0.8, rel=0.01)
    assert m["wall_mu_mobilised"] == pytest.approx(c * h ** 2 / 2 / (2 / B * 0.8 * ob_int), rel=0.01)
    assert m["wall_share_model"] == pytest.approx(2 * 0.2 / B * ob_int / ob, rel=0.01)
    # identical windows: no scatter between them
    assert r.mean["wall_share"]["se"] < 1e-6
    # the gaps of each closure from the model's, and the largest named
    assert r.closure_gaps["base"] == pytest.approx(m["base_share"] - 0.38, abs=1e-9)
    assert r.closure_gaps["wall"] == pytest.approx(m["wall_share"] - m["wall_share_model"], abs=1e-9)
    assert r.largest_gap == max(r.closure_gaps, key=lambda k: abs(r.closure_gaps[k]))
