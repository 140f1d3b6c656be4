"""Scales of section 2.3 and 3 against Table 1 of the reference paper."""
import math

import numpy as np
import pytest

from model import scales

# Table 1 of the reference paper ("Granular surface avalanching induced by drainage from a narrow silo"): run, B (mm), D (mm), Q (mm^2/s), Q^, I_max
TABLE1 = [
    (1, 3.5, 0.5, 780, 0.44, 0.23), (2, 3.5, 0.5, 460, 0.26, 0.20), (3, 3.5, 0.5, 680, 0.38, 0.22),
    (4, 5, 0.5, 395, 0.23, 0.15), (5, 5, 0.5, 660, 0.39, 0.17), (6, 5, 0.5, 900, 0.52, 0.18),
    (7, 7, 0.5, 720, 0.44, 0.14), (8, 7, 0.5, 1000, 0.61, 0.15), (9, 7, 0.5, 420, 0.26, 0.12),
    (10, 5, 0.76, 300, 0.13, 0.15), (11, 5, 0.76, 840, 0.36, 0.20), (12, 5, 0.76, 600, 0.26, 0.19),
    (13, 7, 0.76, 360, 0.16, 0.13), (14, 7, 0.76, 480, 0.21, 0.14), (15, 7, 0.76, 840, 0.37, 0.16),
]
MU_W = math.tan(math.radians(13.1))   # section 3
MU_S, MU_2, I0, C0 = math.tan(math.radians(20.9)), math.tan(math.radians(32.76)), 0.279, 0.6
L = 0.060


def test_chi_from_rheology():
    # section 3: chi = (mu2 - mu_s) / (I0 c0^1/2) = 1.2 (printed to 2 digits)
    assert scales.chi_from_mu_i(MU_S, MU_2, I0, C0) == pytest.approx(1.2, abs=0.015)


@pytest.mark.parametrize("run,B,D,Q,Qhat,Imax", TABLE1)
def test_table1_columns(run, B, D, Q, Qhat, Imax):
    # chi from (3.1) rather than its rounded 1.2; mu0 = 0.38 as printed. The table gives two
    # decimals, so a recomputation is within 0.01 (half a digit plus rounding of Q)
    chi = scales.chi_from_mu_i(MU_S, MU_2, I0, C0)
    q = scales.dimensionless_discharge(Q * 1e-6, B * 1e-3, D * 1e-3, L, MU_W, 0.38, chi)
    i = scales.max_inertia_number(Q * 1e-6, B * 1e-3, D * 1e-3, MU_W, 0.38, chi, C0)
    assert q == pytest.approx(Qhat, abs=0.01)
    assert i == pytest.approx(Imax, abs=0.01)


def test_inertia_identity():
    # (3.3) is (3.2) at q = Q with the inertialess depth h = h_a (35/4)^(2/7)
    Q, B, D, chi = 6e-4, 5e-3, 5e-4, 1.2
    ha = scales.characteristic_depth(Q, B, D, MU_W, 0.38, chi)
    h = ha * (35 / 4) ** (2 / 7)
    i = scales.depth_averaged_inertia(Q / h, h, D, C0, 0.38)
    assert i == pytest.approx(scales.max_inertia_number(Q, B, D, MU_W, 0.38, chi, C0), rel=1e-12)


def test_mu_of_inertia_limits():
    assert scales.mu_of_inertia(0.0, MU_S, MU_2, I0) == pytest.approx(MU_S)
    assert scales.mu_of_inertia(1e9, MU_S, MU_2, I0) == pytest.approx(MU_2, rel=1e-8)
    # slope at I = 0 is (mu2 - mu_s) / I0: chi c0^1/2
    e = 1e-8
    slope = (scales.mu_of_inertia(e, MU_S, MU_2, I0) - MU_S) / e
    assert slope == pytest.approx(scales.chi_from_mu_i(MU_S, MU_2, I0, C0) * math.sqrt(C0), rel=1e-6)


def test_submergence():
    assert scales.submergence(0.3, 5e-3, 0.06) == pytest.approx(0.3 * 5e-3 / 0.06 ** 2)


@pytest.mark.parametrize("kw", [dict(Q=-1.0), dict(Q=0.0), dict(B=np.nan), dict(chi=-1.0), dict(L=0.0)])
def test_bad_input(kw):
    args = dict(Q=6e-4, B=5e-3, D=5e-4, L=0.06, mu_w=MU_W, mu0=0.38, chi=1.2)
    args.update(kw)
    name = next(iter(kw))
    with pytest.raises(ValueError, match=f"{name} = "):
        scales.dimensionless_discharge(**args)
