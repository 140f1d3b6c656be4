"""The coarse-graining and the K fit as an instrument of known bias: synthetic dumps whose
grains carry the kinematic model's velocities with a known K and Q, at the geometries of
the shipped cases (side and bottom orifice, the narrowest gap, the larger grain) and over
the coarse-graining settings, go through the whole chain (binary dumps,
SiloCoarseGraining, block bootstrap, fit_deep_flow with the default row rule) and come
back with K and Q. Grain positions are packing-like (one grain per cell of a jittered
lattice): a Poisson gas overstates the density noise of a dense packing several times.

Targets: at the default settings (Gaussian of width D/2, cell D) K within
2 % and Q within 1 %; at every setting within 5 %; with DEM-sized velocity noise the
quoted K error (times model.calibrate.INSTRUMENT_SE_FACTOR) describes the scatter over
realisations. The measured values are printed by `python scripts/instrument.py`; the
geometries and the chain are analysis.instrument's."""
import numpy as np
import pytest

from analysis.instrument import SETTINGS, geometries, measure
from analysis.synthetic import DEM_NOISE
from model import calibrate

GEOMETRIES = geometries()
# make test takes the geometries that bound the others: the default case, the bottom
# orifice, the widest silo with the widest gap, and the larger grain in the narrowest gap;
# make test-all adds every other shipped geometry
BOUNDING = {"demo", "bottom", "ref-l60-b8", "ref-l30-b4-d125"}


@pytest.mark.slow
@pytest.mark.parametrize("geo", [g if g[0] in BOUNDING else pytest.param(g, marks=pytest.mark.exhaustive)
                                 for g in GEOMETRIES], ids=[g[0] for g in GEOMETRIES])
def test_known_K_and_Q_at_every_shipped_geometry(tmp_path, geo):
    g = geo[1]
    fit, Qm = measure(tmp_path, np.random.default_rng(20261214), **g)
    # the instrument's targets at the default settings: Q within 1 %, K within 2 %
    assert Qm == pytest.approx(g["Q"], rel=0.01)
    assert fit["K"] == pytest.approx(g["K"], rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("kernel,width,cell", SETTINGS, ids=[f"{k}-w{w}-c{c}" for k, w, c in SETTINGS])
def test_known_K_over_the_coarse_graining_settings(tmp_path, kernel, width, cell):
    g = GEOMETRIES[0][1]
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
    g = GEOMETRIES[0][1]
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
