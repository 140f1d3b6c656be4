"""Field operators against analytic fields: free surface, surface angle, streamfunction,
current, and the Gaussian kernel's weights."""
import math

import numpy as np
import pytest
from scipy.special import erf

from analysis import fields as fl
from analysis.grid import Accumulator, Grid


def test_free_surface_of_a_tilted_smooth_interface():
    """phi = c0/2 (1 - tanh((Z - Zs(X))/w)): the c0/2 crossing is exactly Zs(X) =
    Z1 - X tan(a). Linear interpolation between centres dz apart errs by at most
    dz^2/8 x |phi''| / |phi'| = dz^2/(4 w) x tanh(...) ~ 0 at the crossing (phi is odd
    about it), so 1e-6 m covers the residual of the discrete interpolation."""
    X = np.linspace(-0.03, 0.0, 31)
    Z = np.linspace(0.0, 0.06, 121)
    a = math.radians(24.0)
    Zs = 0.04 - (X + 0.015) * math.tan(a)
    c0, w = 0.6, 0.002
    phi = 0.5 * c0 * (1 - np.tanh((Z[:, None] - Zs[None, :]) / w))
    got = fl.free_surface(Z, phi, 0.5 * c0)
    assert np.allclose(got, Zs, atol=1e-6)
    alpha, icpt = fl.surface_angle(X, got, 0.002)
    assert alpha == pytest.approx(a, abs=1e-4)     # 1e-6 m over 26 mm: 4e-5 rad
    # a surface measurable in fewer than 3 columns has no angle (NaN, not 0)
    few = np.full_like(got, np.nan)
    few[10:12] = got[10:12]
    assert math.isnan(fl.surface_angle(X, few, 0.002)[0])
    # a column that never reaches c0/2 has no surface
    phi[:, 5] = 0.1
    assert math.isnan(fl.free_surface(Z, phi, 0.5 * c0)[5])


def test_streamfunction_of_an_analytic_flow():
    """Psi = Q (s + 0.3 s (1 + s) sin(pi Z / Zt)), s = X/L: Psi = -Q at the far wall and
    0 at the orifice wall at every height; U = dPsi/dZ, W = -dPsi/dX (2.6) in closed
    form. The trapezoidal two-way integration on a 1 mm grid is second order: error below
    5e-4 Q."""
    L, Q, Zt = 0.03, 5e-4, 0.05
    X = np.linspace(-L + 0.0005, -0.0005, 30)
    Z = np.linspace(0.0005, 0.0495, 50)
    XX, ZZ = np.meshgrid(X, Z)
    s = XX / L

    def psi(s, z):
        return Q * (s + 0.3 * s * (1 + s) * np.sin(np.pi * z / Zt))
    U = Q * 0.3 * s * (1 + s) * np.cos(np.pi * ZZ / Zt) * np.pi / Zt
    W = -(Q / L) * (1 + 0.3 * (1 + 2 * s) * np.sin(np.pi * ZZ / Zt))
    got, psi_w, psi_u = fl.streamfunction(X, Z, U, W, Q)
    assert np.abs(got - psi(s, ZZ)).max() < 5e-4 * Q
    assert np.abs(psi_w - psi(s, ZZ)).max() < 5e-4 * Q


def test_horizontal_current_of_a_known_profile():
    """W(X) = -Q/L (1 + 0.5 cos(2 pi X / L)) on a row: J(X) = integral from X to 0 of
    (W_row - W) = (Q/L) 0.5 integral_X^0 cos(2 pi X'/L) dX' = -Q sin(2 pi X / L)/(4 pi),
    zero at both walls, maximum Q/(4 pi) at X = -L/4; midpoint rule on 60 cells."""
    L, Q = 0.03, 5e-4
    n = 60
    X = -L + (np.arange(n) + 0.5) * L / n
    W = (-(Q / L) * (1 + 0.5 * np.cos(2 * np.pi * X / L)))[None, :]
    J = fl.horizontal_current(X, W, 0.0)
    ref = -Q * np.sin(2 * np.pi * X / L) / (4 * np.pi)
    assert np.abs(J[0] - ref).max() < 2e-3 * Q
    jm, xm = fl.current_maximum(X, J)
    assert jm[0] == pytest.approx(Q / (4 * np.pi), rel=2e-3)
    assert xm[0] == pytest.approx(-L / 4, abs=0.05 * L / n)


def test_gaussian_kernel_weights_are_the_cell_integrals():
    """One grain far from every end: the volume in cell (i, j) is V times the cell
    integrals of the normal density in x and in z, Phi(edges) differences written here
    with math.erf. A wrong width, a missing sqrt(2) or an off-by-one cell fails."""
    g = Grid.regular(-0.03, 0.0, 0.0, 0.03, 0.001, 0.001, 0.005)
    x0, z0, s, V = -0.0153, 0.0147, 5e-4, 5.2e-10
    a = Accumulator(g, "gaussian", s)
    a.add(np.array([x0]), np.array([z0]), np.array([0.0]), np.array([0.0]), np.array([V]))
    cdf = lambda e, m: 0.5 * (1 + np.vectorize(math.erf)((e - m) / (s * math.sqrt(2))))
    wx = np.diff(cdf(g.x_edges, x0))
    wz = np.diff(cdf(g.z_edges, z0))
    ref = V * np.outer(wz, wx)
    got = a.sums["vol"].reshape(g.shape)
    # the kernel is cut at 3 widths + 1 cell and renormalised: the cells it keeps carry
    # the exact integrals divided by the kept mass (>= 0.9946), those beyond are zero
    kept = got > 0
    assert np.allclose(got[kept] * ref[kept].sum() / got[kept].sum(), ref[kept], rtol=1e-12)
    assert got.sum() == pytest.approx(V, rel=1e-12)
    assert ref[~kept].sum() < 6e-3 * V
