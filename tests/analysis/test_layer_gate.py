"""The layer gate, the quasi-steadiness test and the verdict windows (analysis.layer_gate,
analysis.layer.verdict_windows), each shown coming out both ways on hand-built windows."""
import math

import numpy as np
import pytest

from analysis import layer_gate as lg
from analysis.layer import verdict_windows

L, D, CELL = 0.030, 0.001, 0.001
X = np.arange(-L + CELL / 2, 0, CELL)
ZREL = np.arange(-0.6 * L + CELL / 2, 0.4 * L, CELL)
C0 = 0.6


def window(h=0.005, H=0.040, alpha_deg=20.0, q_peak=1e-4, q_se=1e-5, peak_at=-0.003):
    """A descent window with a layer of depth h under a surface on the tilted line: its
    stations, surface, q with its error, and |V - V0| peaking at Zrel = ``peak_at``."""
    a = math.radians(alpha_deg)
    half = 0.5 * L / math.cos(a)
    x = np.linspace(-half, half, 41)
    q = q_peak * (1 - (2 * x / (2 * half)) ** 2)
    phi = np.where(ZREL[:, None] < 0.0, C0, 0.0) * np.ones((1, X.size))
    ds = np.zeros_like(phi)
    ds[np.argmin(np.abs(ZREL - peak_at)), :] = 0.1
    return {"attrs": {"alpha": a, "H": H, "t0": 0.0, "t1": 1.0}, "x": x, "h": np.full(41, h),
            "zsurf": np.zeros(41), "q": q, "q_se": np.full(41, q_se), "dspeed": ds, "phi": phi}


def gate(w, deep_top=0.060):
    return lg.window_gate(w, X, ZREL, deep_top, C0, 0.5)


def test_a_layer_passes_the_gate():
    g = gate(window())
    assert g.has_layer, g.reason
    # the stations at the far wall end: their normal lines leave the silo through the wall
    # just below the surface (4 of 41 here), which the share allows
    assert g.base_on_floor_share <= lg.GATE_FLOOR_SHARE
    assert g.v0_measured_share == 1 and g.flux_over_se == pytest.approx(10)


def test_a_window_deep_to_its_floor_is_no_layer():
    """h = 20 mm reaches below the normal lines' end (L/2 = 15 mm): the 'base' is the
    domain's floor, as in the long run's first windows."""
    g = gate(window(h=0.020))
    assert not g.has_layer and g.base_on_floor_share == 1 and "sampling floor" in g.reason


def test_extrapolated_deep_flow_at_the_base_is_no_layer():
    """The deep grid's top 30 mm lies below the base (H = 40 mm, base 5 mm below the
    tilted surface): V0 there is copied from the top row, not measured."""
    g = gate(window(), deep_top=0.030)
    assert not g.has_layer and g.v0_measured_share < 0.9 and "extrapolated" in g.reason


def test_a_flux_within_its_noise_is_no_layer():
    g = gate(window(q_se=5e-5))              # peak 2 s.e.
    assert not g.has_layer and "noise" in g.reason
    g = gate({**window(), "q_se": np.full(41, np.nan)})
    assert not g.has_layer and "unknown" in g.reason


def _surface_windows(rate, n=5, forcing=2e-3):
    """Windows 1 s apart whose surface Zs rises by ``rate`` (m/s) in the descending frame,
    over a subsidence W whose excess over its mean is +-forcing across the width."""
    ws = []
    for i in range(n):
        Zs = 0.004 * np.linspace(1, -1, X.size) + rate * i
        W = -0.01 + forcing * np.sign(X + L / 2)[None, :] * np.ones((ZREL.size, 1))
        ws.append({"attrs": {"t0": float(i), "t1": float(i + 1)}, "Zs": Zs,
                   "Zs_se": np.full(X.size, 1e-6), "W": W})
    return ws


def test_unsteadiness_ratio_both_ways():
    """A surface fixed in the descending frame: ratio 0 (quasi-steady). One rising at
    0.5 mm/s against an excess subsidence of 2 mm/s: ratio 0.25 (not quasi-steady)."""
    still = lg.unsteadiness(_surface_windows(0.0), X, ZREL, D)
    assert all(u["ratio"] == pytest.approx(0.0, abs=1e-3) for u in still)
    assert all(lg.quasi_steady(u) for u in still)
    moving = lg.unsteadiness(_surface_windows(5e-4), X, ZREL, D)
    assert all(u["ratio"] == pytest.approx(0.25, rel=1e-3) for u in moving)
    assert not any(lg.quasi_steady(u) for u in moving)


def test_residual_trends_and_verdict_windows_both_ways():
    """Residuals flat within their errors: every steady window is a verdict window. A
    planted trend in the first windows (the residual falls by 2 deg per L over them, 0.1
    deg errors) is dropped from the front until the rest is flat; a trend throughout
    leaves no verdict."""
    dd = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    rng = np.random.default_rng(0)
    flat = [(float(v), 0.1) for v in rng.normal(0, 0.1, 6)]
    idx, trends = verdict_windows(dd, {"a": flat}, [True] * 6)
    assert idx == list(range(6)) and not trends["a"]["significant"]
    early = [(-2.0 * (1.5 - d) if d < 1.5 else 0.0) + e for d, (e, _) in zip(dd, flat)]
    idx, _ = verdict_windows(dd, {"a": [(v, 0.1) for v in early]}, [True] * 6)
    assert idx and idx[0] >= 1
    steep = [(-2.0 * d, 0.1) for d in dd]
    idx, trends = verdict_windows(dd, {"a": steep}, [True] * 6)
    assert idx == [] and trends["a"]["significant"]
    # windows that are not quasi-steady never become verdict windows
    idx, _ = verdict_windows(dd, {"a": flat}, [False, False, True, True, True, True])
    assert idx == [2, 3, 4, 5]
