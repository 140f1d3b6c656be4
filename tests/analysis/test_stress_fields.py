"""Stress and wall-traction fields (analysis.coarse_grain.stress_fields) from synthetic
dumps whose per-grain columns are built from a known, uniform state: the coarse-grained
fields must return that state, with the documented sign convention (compressive
positive)."""
import numpy as np
import pytest

from analysis import coarse_grain as cg
from dem_cases.case import STRESS_COLUMNS

from analysis.synthetic import COLUMNS, case_info, make_frames, write_binary

P0, TAU0, SN0, MUW, S_KIN = 120.0, 15.0, 40.0, 0.3, 0.01   # Pa, Pa, Pa, 1, m/s


def _with_stress_columns(rng, frames, B, c):
    """Per grain: the contact virial of a uniform state (sigma_xx = sigma_yy = sigma_zz =
    P0, sigma_xz = TAU0, compressive positive) written as LIGGGHTS does (stress times
    volume, tensile positive): each grain carries its share of the region's volume, its own
    volume over the solid fraction. Walls: normal stress SN0 on each wall, shear traction
    MUW SN0 along -z, each grain's share the wall area per grain (2 walls, gap B). A
    velocity fluctuation of standard deviation S_KIN in x only."""
    out = []
    for step, d in frames:
        vol = 4 / 3 * np.pi * d[:, 8] ** 3
        share = vol / c                         # region volume per grain
        area = 2 * share / B                    # wall area (both walls) per grain
        n = len(d)
        d = d.copy()
        d[:, 5] += S_KIN * rng.standard_normal(n)
        sk = np.zeros((n, 4))                    # the ke part is not used by the fields
        sc = np.column_stack([-P0 * share, -P0 * share, -P0 * share, -TAU0 * share])
        wf = np.column_stack([np.zeros(n), -MUW * SN0 * area / 2 * 2, SN0 * area])
        out.append((step, np.column_stack([d, sk, sc, wf])))
    return out


def coarse_grained_interior(tmp_path, frames, L, B, D):
    """Coarse-grain stress-column frames; the deep fields and the interior cells (two D
    from the side walls, above the floor region)."""
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    columns = COLUMNS + STRESS_COLUMNS
    assert set(cg.STRESS_INPUTS) <= set(columns)
    res = cg.coarse_grain(case_info(L, B, D), str(tmp_path / "dump.*.bin"), tmp_path / "f.h5",
                          quiet=True, columns=columns, deep_margin=0.01)
    deep = res["deep"]
    X, Z = deep["X"], deep["Z"]
    inner = (X > -L + 2 * D) & (X < -2 * D)
    rows = (Z > 3 * D) & np.isfinite(deep["phi"]).all(axis=1)
    return res, deep, np.ix_(rows, inner)


def test_uniform_stress_state_is_recovered_with_its_sign(tmp_path):
    rng = np.random.default_rng(7)
    L, B, D, c = 0.03, 0.005, 0.001, 0.58
    # no mean flow (K irrelevant, Q tiny) so that the kinetic stress is the fluctuation only
    frames = make_frames(rng, L=L, B=B, D=D, K=1.5e-3, Q=1e-7, H0=0.05, n_frames=12, c=c,
                         frame_dt=0.1, positions="jittered")
    frames = _with_stress_columns(rng, frames, B, c)
    res, deep, sel = coarse_grained_interior(tmp_path, frames, L, B, D)
    # in the interior cells the kernel of width D/2 sums each grain's share exactly, so the
    # fields equal the state to the density noise of a jittered packing in a cell of ~10
    # grains x 12 frames (2 %)
    phi = np.nanmean(deep["phi"][sel])
    assert phi == pytest.approx(c, rel=0.02)
    # sign: a compressed state gives a positive pressure (a sign slip would
    # give -P0 here, or mu below its value when the kinetic part was added with the
    # opposite sign)
    assert np.nanmean(deep["pressure"][sel]) == pytest.approx(P0 + 2450 * phi * S_KIN ** 2 / 3, rel=0.02)
    assert np.nanmean(deep["sigma_zz"][sel]) == pytest.approx(P0, rel=0.02)
    assert np.nanmean(deep["sigma_xz"][sel]) == pytest.approx(TAU0, rel=0.05)
    # kinetic stress: rho_s phi <u'^2> of the x fluctuation, on top of the contact P0
    kin = np.nanmean(deep["sigma_xx"][sel]) - P0
    assert kin == pytest.approx(2450 * phi * S_KIN ** 2, rel=0.1)   # 10 %: sampling of u'^2
    # walls: normal stress and the mobilised friction of the traction
    assert np.nanmean(deep["wall_sn"][sel]) == pytest.approx(SN0, rel=0.02)
    assert np.nanmean(deep["wall_mu"][sel]) == pytest.approx(MUW, rel=0.02)
    assert np.nanmean(deep["wall_tz"][sel]) < 0
    # the window (descending-frame) fields carry the same state
    w = res["surface"][0]["fields"]
    assert np.nanmedian(w["sigma_zz"][np.isfinite(w["sigma_zz"]) & (w["phi"] > 0.5)]) == pytest.approx(P0, rel=0.05)


def test_kinetic_shear_stress_has_the_sign_of_the_momentum_flux(tmp_path):
    """Velocity fluctuations correlated between x and z, u' = w' = S xi (one standard
    normal xi per grain and frame), and no contact shear: the kinetic shear stress is the
    momentum flux rho_s phi <u'w'> = rho_s phi S^2, positive in the compressive-positive
    convention (as sigma_xx's kinetic part is rho_s phi <u'^2>). A sign slip in the
    kinetic xz term gives -rho_s phi S^2."""
    rng = np.random.default_rng(11)
    L, B, D, c, S = 0.03, 0.005, 0.001, 0.58, 0.05
    frames = make_frames(rng, L=L, B=B, D=D, K=1.5e-3, Q=1e-7, H0=0.05, n_frames=12, c=c,
                         frame_dt=0.1, positions="jittered")
    out = []
    for step, d in frames:
        d = d.copy()
        vol = 4 / 3 * np.pi * d[:, 8] ** 3
        share = vol / c
        n = len(d)
        xi = S * rng.standard_normal(n)
        d[:, 5] += xi
        d[:, 7] += xi
        sc = np.column_stack([-P0 * share, -P0 * share, -P0 * share, np.zeros(n)])
        wf = np.column_stack([np.zeros(n), np.zeros(n), SN0 * 2 * share / B])
        out.append((step, np.column_stack([d, np.zeros((n, 4)), sc, wf])))
    _, deep, sel = coarse_grained_interior(tmp_path, out, L, B, D)
    phi = np.nanmean(deep["phi"][sel])
    want = 2450 * phi * S ** 2          # 3.6 Pa
    # 10 %: the sampling of <xi^2> over ~10 grains x 12 frames per cell, averaged over
    # the interior cells, and the density noise of the packing
    assert np.nanmean(deep["sigma_k_xz"][sel]) == pytest.approx(want, rel=0.1)
    assert np.nanmean(deep["sigma_xz"][sel]) == pytest.approx(want, rel=0.1)
    # and the normal kinetic stresses carry the same fluctuation (x and z)
    assert np.nanmean(deep["sigma_zz"][sel]) - P0 == pytest.approx(want, rel=0.1)
