"""The synthetic dumps' deep flow (an image sum) against closed forms."""
import numpy as np
import pytest

from analysis.synthetic import ImageSumFlow


def test_image_sum_against_the_cosine_series():
    """PAPER-NOTES: W^0 = -1 - 2 sum_n cos(n pi X^) exp(-(n pi)^2 Z^), summed here at
    Z^ = 0.05, 0.2, 1 where 60 terms converge to 1e-15."""
    L, K, Q = 0.03, 2e-3, 5e-4
    f = ImageSumFlow(L, K, Q)
    X = np.linspace(-L, 0, 13)
    for Zh in (0.05, 0.2, 1.0):
        Z = Zh * L ** 2 / K
        n = np.arange(1, 61)[:, None]
        series = -1 - 2 * np.sum(np.cos(n * np.pi * X / L) * np.exp(-(n * np.pi) ** 2 * Zh), axis=0)
        np.testing.assert_allclose(f.W(X, Z) * L / Q, series, rtol=0, atol=1e-12)
        dseries = 2 * np.sum(n * np.pi * np.sin(n * np.pi * X / L) * np.exp(-(n * np.pi) ** 2 * Zh), axis=0)
        # U^ = -dW^/dX^
        np.testing.assert_allclose(f.U(X, Z) * L ** 2 / (K * Q), -dseries, rtol=0, atol=1e-10)


def test_image_sum_conserves_the_discharge_and_continuity():
    """Every row carries Q (integral of W over the width is -Q), and dU/dX + dW/dZ = 0
    by central differences (step 1e-6 m: truncation ~1e-9 of the terms)."""
    L, K, Q = 0.03, 2e-3, 5e-4
    f = ImageSumFlow(L, K, Q)
    X = np.linspace(-L, 0, 20001)
    for Z in (0.003, 0.02, 0.1):
        W = f.W(X, Z)
        assert np.sum(0.5 * (W[1:] + W[:-1]) * np.diff(X)) == pytest.approx(-Q, rel=1e-6)
    x, z, h = np.array([-0.02, -0.011, -0.004]), 0.015, 1e-6
    div = (f.U(x + h, z) - f.U(x - h, z)) / (2 * h) + (f.W(x, z + h) - f.W(x, z - h)) / (2 * h)
    scale = np.abs(f.W(x, z)).max() / z
    assert np.all(np.abs(div) < 1e-6 * scale)
