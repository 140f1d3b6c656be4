"""Avalanching layer (2.15)-(2.37) and (4.6) against closed forms and its own equations."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

from model import avalanche as av


def test_profile_integrals_exact():
    # (2.15)-(2.29): integral f = 1, integral f^2 = 77/48, half integral f^3 = kappa.
    # With eta = s^2 the integrands f(s^2)^n 2 s are polynomials of degree <= 16, which
    # 20-node Gauss-Legendre integrates exactly (to round-off)
    s, w = np.polynomial.legendre.leggauss(20)
    s, w = 0.5 * (s + 1), 0.5 * w
    mom = lambda n: np.dot(w, av.profile(s ** 2) ** n * 2 * s)
    assert mom(1) == pytest.approx(1.0, abs=1e-14)
    assert mom(2) == pytest.approx(77 / 48, abs=1e-14)
    assert 0.5 * mom(3) == pytest.approx(av.KAPPA, abs=1e-14)
    assert 0.5 * quad(lambda e: av.profile(e) ** 3, 0, 1, epsabs=1e-13)[0] == pytest.approx(av.KAPPA, abs=1e-9)
    assert av.KAPPA == pytest.approx(1.469101, abs=1e-6)


def test_profile_shape_and_streamfunction():
    # zero shear at the base eta = 1 (yield locus): f'(1) = -35/4 + 35/4 = 0, f(1) = 0
    e = 1e-6
    assert av.profile(1.0) == pytest.approx(0.0, abs=1e-14)
    assert (av.profile(1.0) - av.profile(1 - e)) / e == pytest.approx(0.0, abs=1e-4)
    # (2.16)-(2.17): F' = f and psi~ - psi_ = h u-bar
    eta = np.linspace(0.01, 0.99, 50)
    dF = (av.profile_integral(eta + e) - av.profile_integral(eta - e)) / (2 * e)
    assert np.allclose(dF, av.profile(eta), atol=1e-8)
    assert av.layer_streamfunction(1.0, 0.003, 0.2) == pytest.approx(-0.003 * 0.2)


def test_inertialess_limit():
    # (2.36) as Q^ -> 0: the solution of (2.37) approaches (35 q / 4)^(2/7); the inertia
    # correction is O(Q^8/7), so it shrinks by ~ (10)^(8/7) ~ 14 per decade of Q^
    x = np.linspace(-0.5, 0.5, 201)
    q, dq = av.basal_discharge(x, H=0.2, L=0.06, K=1e-3, alpha=math.atan(0.38))
    errs = []
    for Qhat in (0.3, 0.03, 0.003):
        s = av.solve_layer(x, q, Qhat, dqhat=dq)
        inner = (x > -0.45) & (x < 0.45)
        errs.append(np.abs(s.h[inner] - av.inertialess_depth(q[inner])).max())
        assert np.abs(s.S[inner] - s.h[inner]).max() < 10 * errs[-1] + 1e-6
    assert errs[2] < 1e-3
    assert errs[0] / errs[1] > 8 and errs[1] / errs[2] > 8


def test_layer_equations_residuals():
    # residuals of (2.33) and (2.34) on the solution of (2.37), by finite differences on a
    # fine interior grid; the terms are of order 1 (h^ ~ S^ ~ 1) and the second-order
    # differences on a grid of 5e-4 leave ~1e-5 (measured 4e-6), so 1e-4 flags a real error
    L, K, alpha = 0.06, 0.26 * 3.5e-3, math.atan(0.38)
    x = np.linspace(-0.5, 0.5, 2001)
    q, dq = av.basal_discharge(x, 0.1, L, K, alpha)
    Qhat = 0.38
    s = av.solve_layer(x, q, Qhat, dqhat=dq, n_march=6000)
    Q8 = Qhat ** (8 / 7)
    i = (x > -0.4) & (x < 0.4)
    x, s_q, s_h, s_S = x[i], s.q[i], s.h[i], s.S[i]
    d1 = np.gradient(av.F2 * s_q ** 2 / s_h, x)
    d2 = np.gradient(av.KAPPA * s_q ** 3 / s_h ** 2, x)
    r1 = Q8 * d1 - (s_h * s_S - s_h ** 2)
    r2 = Q8 * d2 - (s_q * s_S - 35 / 9 * s_q ** 2 / s_h ** 2.5 - 5 / 9 * s_h * s_q)
    assert np.abs(r1[2:-2]).max() < 1e-4
    assert np.abs(r2[2:-2]).max() < 1e-4


def test_surface_zero_mean_and_slope():
    x = np.linspace(-0.5, 0.5, 401)
    q, dq = av.basal_discharge(x, 0.15, 0.06, 1e-3, math.atan(0.38))
    s = av.solve_layer(x, q, 0.2, dqhat=dq)
    assert np.trapezoid(s.z, x) == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(np.gradient(s.z, x)[5:-5], -s.S[5:-5], atol=2e-2)
    assert s.h[0] == 0.0 and (s.h[1:-1] > 0).all()


def test_basal_discharge_is_deep_current():
    # (2.26), (2.31): q^ equals J^ at the sampled deep-flow point; dq^/dx^ by differences
    L, K, H, a = 0.06, 1e-3, 0.12, math.atan(0.38)
    x = np.linspace(-0.5, 0.5, 101)
    q, dq = av.basal_discharge(x, H, L, K, a)
    X, Z = av.tilted_line(x, H, L, a)
    # against the series current written in the kinematic tests (independent of the
    # model's images), at the points of the tilted line of PAPER-NOTES:
    # (X, Z) = (-L/2 + x cos a, H - x sin a)
    from tests.model.test_kinematic import series_current
    xx = x * L / math.cos(a)
    assert np.allclose(X, -L / 2 + xx * math.cos(a)) and np.allclose(Z, H - xx * math.sin(a))
    ref = np.array([series_current(X[i] / L, Z[i] * K / L ** 2)[0] for i in range(len(x))])
    assert np.allclose(q, ref, atol=1e-10)
    assert q[0] == pytest.approx(0, abs=1e-12) and q[-1] == pytest.approx(0, abs=1e-12)
    e = 1e-6
    num = (av.basal_discharge(x[1:-1] + e, H, L, K, a)[0] - av.basal_discharge(x[1:-1] - e, H, L, K, a)[0]) / (2 * e)
    assert np.allclose(num, dq[1:-1], atol=1e-6)


def test_composite_streamfunction_matches_deep_flow_below_layer():
    m = av.AvalancheModel(L=0.06, K=0.26 * 5e-3, Q=6.6e-4, B=5e-3, D=5e-4,
                          mu_w=math.tan(math.radians(13.1)), mu0=0.38, chi=1.21)
    H = 0.1
    sol = m.solve(H)
    X = np.linspace(-0.059, -0.001, 30)
    Zlow = np.full_like(X, 0.03)   # far below the layer: deep flow only
    assert np.allclose(m.streamfunction(X, Zlow, H, sol), m.deep.Psi(X, Zlow))
    # the free surface is the zero streamline of the descending frame: Psi + Hdot X = 0
    d = m.dimensional(sol)
    ca, sa = math.cos(m.alpha), math.sin(m.alpha)
    xs = d["x"][20:-20]
    zs = d["z"][20:-20] - 1e-9
    Xs = -m.L / 2 + xs * ca + zs * sa
    Zs = H - xs * sa + zs * ca
    psi = m.streamfunction(Xs, Zs, H, sol)
    # basal matching is applied on the tilted line (2.26), not at the true base, and the
    # deep flow is evaluated at the point itself: the mismatch is bounded by the deep
    # flow's gradient |grad psi_0| = |(U0, W0 - Hdot)| times the distance |z~| + h from
    # the tilted line
    Xl, Zl = av.tilted_line(sol.xhat[20:-20], H, m.L, m.alpha)
    grad = np.hypot(m.deep.U(Xl, Zl), m.deep.W(Xl, Zl) - m.deep.hdot)
    bound = grad.max() * (np.abs(d["z"][20:-20]) + d["h"][20:-20]).max()
    err = np.abs(psi + m.deep.hdot * Xs)
    assert np.isfinite(err).all()
    assert err.max() < bound


@pytest.mark.parametrize("call", [
    lambda: av.inertialess_depth(-0.1),
    lambda: av.basal_discharge(np.array([0.6]), 0.1, 0.06, 1e-3, 0.36),
    lambda: av.basal_discharge(np.array([0.0]), 0.001, 0.06, 1e-3, 0.36),
    lambda: av.solve_layer(np.linspace(-0.5, 0.5, 11), np.ones(11), 0.0),
    lambda: av.solve_layer(np.linspace(-0.5, 0.5, 11), np.ones(11), np.nan),
])
def test_bad_input(call):
    with pytest.raises(ValueError, match=r"(q\^|x\^|H|Q\^) = "):
        call()


def test_dimensional_layer_and_composite_velocity():
    """k(x) of `dimensional` against a quadrature of (u-bar f)^2 / 2 over the depth with
    the profile of PAPER-NOTES written here, f = 7/3 - 35/6 eta^3/2 + 7/2 eta^5/2; and the
    layer speed of `velocity` integrated along a normal line of the tilted frame gives
    back q(x) (Simpson on 2001 points: 1e-6 relative; the interpolation of the layer
    solution between its 201 stations: 1e-3)."""
    m = av.AvalancheModel(L=0.06, K=1.5e-3, Q=6e-4, B=0.005, D=0.0005, mu_w=0.2327, mu0=0.38, chi=1.2)
    H = 0.3
    sol = m.solve(H)
    d = m.dimensional(sol)
    f = lambda e: 7 / 3 - 35 / 6 * e ** 1.5 + 3.5 * e ** 2.5
    eta = np.linspace(0, 1, 2001)
    from scipy.integrate import simpson
    i = len(d["x"]) // 2
    k_ref = 0.5 * d["ubar"][i] ** 2 * d["h"][i] * simpson(f(eta) ** 2, x=eta)
    assert d["k"][i] == pytest.approx(k_ref, rel=1e-6)
    assert d["q"][i] == pytest.approx(d["ubar"][i] * d["h"][i], rel=1e-12)
    # normal line through the station x_i: points from the free surface to the base
    ca, sa = math.cos(m.alpha), math.sin(m.alpha)
    zz = d["z"][i] - eta * d["h"][i]              # tilted-frame normal coordinate
    X = -m.L / 2 + d["x"][i] * ca + zz * sa       # inverse of AvalancheModel.to_tilted
    Z = H - d["x"][i] * sa + zz * ca
    _, _, u = m.velocity(X[1:], Z[1:], H, sol)    # just below the surface: inside the layer
    q_num = simpson(np.concatenate([[u[0]], u]), x=eta * d["h"][i])
    assert q_num == pytest.approx(d["q"][i], rel=1e-3)
