"""Fits of the kinematic constant K on synthetic data made with a known K."""
import numpy as np
import pytest

from model import calibrate, kinematic


def test_fit_recovers_K_from_exact_data():
    L, K = 0.06, 1.3e-3
    Z = np.linspace(0.01, 0.3, 12)
    J = kinematic.max_current(Z * K / L ** 2)[0]
    Kf, se = calibrate.fit_kinematic_constant(Z, J, L)
    assert Kf == pytest.approx(K, rel=1e-3)   # the target; exact data give ~1e-9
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
