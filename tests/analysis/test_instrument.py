"""The coarse-graining and the K fit as an instrument of known bias: synthetic dumps whose
grains carry the kinematic model's velocities with a known K and Q, at the geometries of
the shipped side-orifice cases and over the coarse-graining settings, go through the
whole chain (binary dumps, SiloCoarseGraining, block bootstrap, fit_deep_flow with the
default row rule) and come back with K and Q.

Measured (seed 20261213, 40 frames): at the default settings (Gaussian of width D/2,
cell D) K / K_true = 1.012, 0.970, 0.969, 1.003 at the four geometries below, each within
3 of its standard errors (0.9-1.3 %); over the settings at the demo geometry K / K_true =
1.007 (width D/4), 1.012 (D/2), 1.040 (D), 0.986 (bins), 1.031 (cell D/2): a wider
kernel flattens the current profile and lowers J_max, a bias of 3-4 % at width D or a
finer cell, beyond the standard errors. Q / Q_true 0.986-1.012 throughout.
Tolerances: Q within 1.5 % (the bins' 1.4 % comes from cells cut by the grid's top
edge); K within 5 % everywhere, and at the default settings also within 4 of its own
standard errors (the bias there is not resolved by the errors)."""
import numpy as np
import pytest

from analysis import coarse_grain as cg
from model import calibrate

from .synthetic import case_info, make_frames, write_binary

# (name, L, B, D, b, K, Q, H0): the shipped cases' geometry, a K of lambda ~ 0.3 B and the
# metered Q of their DEM runs
GEOMETRIES = [
    ("demo", 0.03, 0.005, 0.001, 0.010, 1.7e-3, 8.6e-4, 0.055),
    ("ci-tiny", 0.012, 0.004, 0.001, 0.007, 1.3e-3, 4.4e-4, 0.037),
    ("campaign-b4-o10", 0.03, 0.004, 0.001, 0.010, 1.5e-3, 8.0e-4, 0.055),
    ("campaign-b6-d15", 0.03, 0.006, 0.0015, 0.010, 2.1e-3, 6.0e-4, 0.055),
]
SETTINGS = [("gaussian", 0.25, 1.0), ("gaussian", 0.5, 1.0), ("gaussian", 1.0, 1.0),
            ("bins", None, 1.0), ("gaussian", 0.5, 0.5)]   # kernel, width / D, cell / D


def measure(tmp_path, rng, L, B, D, b, K, Q, H0, kernel="gaussian", width=None, cell=None, nf=40,
            orifice="side", noise=0.0):
    dt_frame = 0.5 * (H0 - b - L / 4) / (Q / L) / nf      # the steady window spans the drain
    frames = make_frames(rng, L=L, B=B, D=D, K=K, Q=Q, H0=H0, n_frames=nf, frame_dt=dt_frame,
                         orifice=orifice, noise=noise)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    info = case_info(L, B, D, dt=dt_frame / 1000, orifice=orifice)
    info["params"]["geometry"]["orifice_opening"] = b
    info["derived"]["dump_every"] = 1000
    res = cg.coarse_grain(info, str(tmp_path / "dump.*.bin"), tmp_path / "f.h5", quiet=True,
                          kernel=kernel, width=width, cell=cell)
    deep, at = res["deep"], res["attrs"]
    v = calibrate.fit_deep_flow(deep["Z"], deep["Jmax"] / at["Q"], deep["jmax_over_Q_se"], L,
                                calibrate.default_z_min(b, D), 0.25, deep["row_frames"],
                                boot=deep["jmax_over_Q_boot"])
    return v["origin"], at["Q"]


@pytest.mark.slow
@pytest.mark.parametrize("geo", GEOMETRIES, ids=[g[0] for g in GEOMETRIES])
def test_known_K_and_Q_at_every_shipped_geometry(tmp_path, geo):
    rng = np.random.default_rng(20261213)
    _, L, B, D, b, K, Q, H0 = geo
    fit, Qm = measure(tmp_path, rng, L, B, D, b, K, Q, H0)
    assert Qm == pytest.approx(Q, rel=0.015)
    assert fit["K"] == pytest.approx(K, rel=0.05)
    assert abs(fit["K"] - K) < 4 * fit["K_se"]


@pytest.mark.slow
@pytest.mark.parametrize("kernel,width,cell", SETTINGS, ids=[f"{k}-w{w}-c{c}" for k, w, c in SETTINGS])
def test_known_K_over_the_coarse_graining_settings(tmp_path, kernel, width, cell):
    rng = np.random.default_rng(20261213)
    _, L, B, D, b, K, Q, H0 = GEOMETRIES[0]
    fit, Qm = measure(tmp_path, rng, L, B, D, b, K, Q, H0, kernel,
                      None if width is None else width * D, cell * D)
    assert Qm == pytest.approx(Q, rel=0.015)
    assert fit["K"] == pytest.approx(K, rel=0.05)
