"""The mu(I) fit against points drawn from a known law."""
import numpy as np
import pytest

from analysis import rheology


def test_fit_recovers_known_law(rng):
    mu_s, mu_2, I0 = 0.38, 0.64, 0.28
    I = np.array([0.005, 0.02, 0.05, 0.1, 0.2, 0.4])
    se = 0.004
    mu = rheology.mu_i(I, mu_s, mu_2, I0) + se * rng.standard_normal(I.size)
    pts = [{"I": i, "I_se": 0.0, "mu": m, "mu_se": se, "flowing": True} for i, m in zip(I, mu)]
    fit = rheology.fit_mu_i(pts)
    # within 4 standard errors of the truth (noise of 0.004 on each mu)
    assert abs(fit["mu_s"] - mu_s) < 4 * fit["mu_s_se"]
    assert abs(fit["mu_2"] - mu_2) < 4 * fit["mu_2_se"]
    assert abs(fit["I0"] - I0) < 4 * fit["I0_se"]
    assert fit["within_uncertainty"]


def test_fit_needs_three_flowing_points():
    pts = [{"I": 0.1, "I_se": 0, "mu": 0.5, "mu_se": 0.01, "flowing": True}] * 2
    with pytest.raises(ValueError, match="at least 3"):
        rheology.fit_mu_i(pts)
