"""The coarse-graining and the K fit as an instrument of known bias: synthetic dumps whose
grains carry the kinematic model's velocities with a known K and Q, at the geometries of
the shipped cases (side and bottom orifice, the narrowest gap, the larger grain) and over
the coarse-graining settings, go through the whole chain (binary dumps,
SiloCoarseGraining, block bootstrap, fit_deep_flow with the default row rule) and come
back with K and Q. Grain positions are packing-like (one grain per cell of a jittered
lattice): a Poisson gas overstates the density noise of a dense packing several times.

Targets (the issue's): at the default settings (Gaussian of width D/2, cell D) K within
2 % and Q within 1 %; at every setting within 5 %; with DEM-sized velocity noise the
quoted K error (times model.calibrate.INSTRUMENT_SE_FACTOR) describes the scatter over
realisations. The measured values are printed by `python scripts/instrument.py`."""
import numpy as np
import pytest

from analysis import coarse_grain as cg
from model import calibrate

from .synthetic import DEM_NOISE, case_info, make_frames, write_binary

# (name, L, B, D, b, K, Q, H0, orifice): the shipped cases' geometry, a K of lambda ~ 0.3 B
# and the metered Q of their DEM runs. The shipped bottom-orifice case (ci-tiny-bottom) is
# too shallow for rows above z_min; "bottom" is its geometry 1.5 times wider and twice as
# deep.
GEOMETRIES = [
    ("demo", 0.03, 0.005, 0.001, 0.010, 1.7e-3, 8.6e-4, 0.055, "side"),
    ("ci-tiny", 0.012, 0.004, 0.001, 0.007, 1.3e-3, 4.4e-4, 0.037, "side"),
    ("campaign-b4-o10", 0.03, 0.004, 0.001, 0.010, 1.5e-3, 8.0e-4, 0.055, "side"),
    ("campaign-b6-d15", 0.03, 0.006, 0.0015, 0.010, 2.1e-3, 6.0e-4, 0.055, "side"),
    ("ref-l30-b5", 0.03, 0.005, 0.001, 0.006, 1.4e-3, 3.4e-4, 0.09, "side"),
    ("ref-l20-b5-tall", 0.02, 0.005, 0.001, 0.005, 1.5e-3, 2.2e-4, 0.07, "side"),
    ("ref-l45-b5", 0.045, 0.005, 0.001, 0.009, 1.8e-3, 7.2e-4, 0.135, "side"),
    ("ref-l60-b5", 0.06, 0.005, 0.001, 0.012, 1.8e-3, 1.17e-3, 0.15, "side"),
    ("ref-l30-b8", 0.03, 0.008, 0.001, 0.006, 2.0e-3, 3.7e-4, 0.09, "side"),
    ("ref-l30-b10", 0.03, 0.010, 0.001, 0.006, 2.1e-3, 3.8e-4, 0.09, "side"),
    ("ref-l60-b8", 0.06, 0.008, 0.001, 0.012, 2.3e-3, 1.40e-3, 0.12, "side"),
    ("ref-l60-b4", 0.06, 0.004, 0.001, 0.012, 1.7e-3, 1.13e-3, 0.12, "side"),
    ("ref-l30-b4", 0.03, 0.004, 0.001, 0.006, 1.5e-3, 3.3e-4, 0.09, "side"),
    ("ref-l30-b4-d125", 0.0375, 0.005, 0.00125, 0.0075, 1.7e-3, 4.3e-4, 0.1125, "side"),
    ("ref-l60-b4-d125", 0.075, 0.005, 0.00125, 0.015, 2.0e-3, 1.57e-3, 0.15, "side"),
    ("bottom", 0.015, 0.004, 0.001, 0.007, 1.3e-3, 4.4e-4, 0.05, "bottom"),
]
SETTINGS = [("gaussian", 0.25, 1.0), ("gaussian", 0.5, 1.0), ("gaussian", 1.0, 1.0),
            ("bins", None, 1.0), ("gaussian", 0.5, 0.5)]   # kernel, width / D, cell / D


def measure(tmp_path, rng, L, B, D, b, K, Q, H0, kernel="gaussian", width=None, cell=None, nf=40,
            orifice="side", noise=0.0, positions="jittered"):
    dt_frame = 0.5 * (H0 - b - L / 4) / (Q / L) / nf      # the steady window spans the drain
    frames = make_frames(rng, L=L, B=B, D=D, K=K, Q=Q, H0=H0, n_frames=nf, frame_dt=dt_frame,
                         orifice=orifice, noise=noise, positions=positions)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    info = case_info(L, B, D, dt=dt_frame / 1000, orifice=orifice)
    info["params"]["geometry"]["orifice_opening"] = b
    info["derived"]["dump_every"] = 1000
    res = cg.coarse_grain(info, str(tmp_path / "dump.*.bin"), tmp_path / "f.h5", quiet=True,
                          kernel=kernel, width=width, cell=cell)
    deep, at = res["deep"], res["attrs"]
    v = calibrate.fit_deep_flow(deep["Z"], deep["Jmax_over_Q_row"], deep["jmax_over_Q_se"], L,
                                calibrate.default_z_min(b, D), 0.25, deep["row_frames"],
                                boot=deep["jmax_over_Q_boot"])
    return v["origin"], at["Q"]


def _geo(g):
    return dict(zip(("L", "B", "D", "b", "K", "Q", "H0", "orifice"), g[1:]))


@pytest.mark.slow
@pytest.mark.parametrize("geo", GEOMETRIES, ids=[g[0] for g in GEOMETRIES])
def test_known_K_and_Q_at_every_shipped_geometry(tmp_path, geo):
    g = _geo(geo)
    fit, Qm = measure(tmp_path, np.random.default_rng(20261214), **g)
    # the targets at the default settings: Q within 1 %, K within 2 %
    assert Qm == pytest.approx(g["Q"], rel=0.01)
    assert fit["K"] == pytest.approx(g["K"], rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("kernel,width,cell", SETTINGS, ids=[f"{k}-w{w}-c{c}" for k, w, c in SETTINGS])
def test_known_K_over_the_coarse_graining_settings(tmp_path, kernel, width, cell):
    g = _geo(GEOMETRIES[0])
    D = g["D"]
    fit, Qm = measure(tmp_path, np.random.default_rng(20261214), kernel=kernel,
                      width=None if width is None else width * D, cell=cell * D, **g)
    # the targets over the settings: K and Q within 5 %
    assert Qm == pytest.approx(g["Q"], rel=0.05)
    assert fit["K"] == pytest.approx(g["K"], rel=0.05)


@pytest.mark.slow
def test_quoted_error_covers_the_scatter_with_dem_noise(tmp_path):
    # 16 realisations of the demo geometry with DEM-sized velocity noise: the K error that
    # scripts/fit.py quotes (with INSTRUMENT_SE_FACTOR) must describe the scatter of K
    # over realisations. With 16 realisations the scatter is known to about 18 %, so its
    # ratio to the quoted error must lie in [0.7, 1.4]; about the realisations' mean
    # (the instrument's bias, checked separately: below 2 %) 68 % should fall within one
    # error (allowed 45-90 %: binomial with 16 draws) and 95 % within two (at least 13).
    g = _geo(GEOMETRIES[0])
    K, se = [], []
    for seed in range(16):
        d = tmp_path / f"s{seed}"
        d.mkdir()
        # seeds 5000-5015: not the 1000-1015 on which the factor was measured
        fit, _ = measure(d, np.random.default_rng(5000 + seed), noise=DEM_NOISE, **g)
        K.append(fit["K"] / g["K"])
        se.append(fit["K_se"] * calibrate.INSTRUMENT_SE_FACTOR / g["K"])
    K, se = np.array(K), np.array(se)
    assert abs(K.mean() - 1) < 0.02
    ratio = K.std(ddof=1) / np.sqrt(np.mean(se ** 2))
    assert 0.7 <= ratio <= 1.4, ratio
    pull = np.abs(K - K.mean()) / se
    assert 0.45 <= np.mean(pull < 1) <= 0.9
    assert np.sum(pull < 2) >= 13
