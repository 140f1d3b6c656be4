"""Field operators against analytic fields: free surface, surface angle, streamfunction,
current, and the Gaussian kernel's weights."""
import math

import numpy as np
import pytest

from analysis import fields as fl
from analysis.grid import Accumulator, Grid
from analysis.synthetic import sliding_layer, window_grid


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
    # compared in units of V (values up to ~0.15) with no absolute tolerance: np.allclose's
    # default atol of 1e-8 would exceed every cell's volume (<= 5.2e-10) and pass anything;
    # 1e-12 relative is what erf differences reach in double precision
    scaled = got[kept] * ref[kept].sum() / got[kept].sum() / V
    np.testing.assert_allclose(scaled, ref[kept] / V, rtol=1e-11, atol=0)
    # the kept mass is renormalised by the product of the erf values at the cut, which
    # differs from the sum of the kept cells' erf differences by ~4e-9 here
    assert got.sum() / V == pytest.approx(1.0, rel=1e-8, abs=0)
    assert ref[~kept].sum() < 6e-3 * V


def test_layer_profiles_of_a_synthetic_layer():
    """A layer of depth h with the profile (2.15), u = u-bar f(eta) downslope, under a
    surface tilted at alpha through (-L/2, 0), over a uniform deep flow V0. The base is
    where |V - V0| falls below 10 % of its peak, u-bar f(0) = 7/3 u-bar, i.e. at the
    eta_b with f(eta_b) = 0.7/3 (solved here); then h = eta_b h, q = u-bar h int_0^eta_b f
    and k = u-bar^2 h / 2 int_0^eta_b f^2. The grid (0.5 mm) and the sampling of the normal
    lines (dz/4) put h within 0.3 mm and q, k within 3 % away from the walls."""
    from scipy.integrate import quad
    from scipy.optimize import brentq
    L, c0, a = 0.03, 0.6, math.radians(24.0)
    h, ub, w0 = 0.004, 0.02, -0.01
    f = lambda e: 7 / 3 - 35 / 6 * e ** 1.5 + 3.5 * e ** 2.5
    X = np.linspace(-L + 0.00025, -0.00025, 60)
    Z = np.linspace(-0.6 * L + 0.00025, 0.4 * L - 0.00025, 60)
    XX, ZZ = np.meshgrid(X, Z)
    ca, sa = math.cos(a), math.sin(a)
    dX, dZ = XX + L / 2, ZZ
    zt = dX * sa + dZ * ca                      # normal coordinate, 0 on the surface
    eta = -zt / h
    phi = 0.5 * c0 * (1 - np.tanh(zt / 0.0003))
    # above the surface (where the smoothed phi still counts) grains move with it
    u = np.where(eta <= 1, ub * f(np.clip(eta, 0, 1)), 0.0)
    U0, W0 = np.zeros_like(XX), np.full_like(XX, w0)
    U, W = U0 + u * ca, W0 - u * sa
    # the deep flow descends with the surface (W0 = Hdot): in the descending frame the
    # total downslope velocity is the layer's own, so q_flux (no V0 subtracted) equals q
    p = fl.layer_profiles(X, Z, phi, U, W, U0, W0, a, -L / 2, 0.0, c0, 0.5 * c0, hdot=w0)
    eb = brentq(lambda e: f(e) - 0.1 * 7 / 3, 0.01, 1.0)
    mid = np.abs(p["x"]) < 0.3 * L / ca          # clear of the walls
    # the peak sits at the surface, which the sampled points reach only to within dz/4
    assert p["peak_speed"] == pytest.approx(7 / 3 * ub, rel=0.03)
    assert np.abs(p["h"][mid] - eb * h).max() < 3e-4
    assert np.allclose(p["zsurf"][mid], 0.0, atol=1e-4)
    q_ref = ub * h * quad(f, 0, eb)[0]
    k_ref = 0.5 * ub ** 2 * h * quad(lambda e: f(e) ** 2, 0, eb)[0]
    assert np.allclose(p["q"][mid], q_ref, rtol=0.03)
    assert np.allclose(p["q_flux"][mid], q_ref, rtol=0.03)
    assert np.allclose(p["k"][mid], k_ref, rtol=0.03)



def test_layer_momentum_balance_of_a_uniform_sliding_layer():
    """A layer sliding down a bed, uniform along the slope, in exact equilibrium: solid
    fraction phi0 below the surface (a linear ramp over delta at the surface), downslope
    velocity u(d) growing towards the surface, a wall traction growing with depth d,
    f_t = -c d, and the shear stress that balances gravity and walls at every depth,
    sigma_tn(d) = -(rho g sin a Phi(d) - c d^2 / 2), Phi(d) = integral of phi. Closed forms:
    G = rho g sin a Phi(h), F_w = -c h^2 / 2, T_b = -(G + F_w), no momentum-flux gradient,
    residual 0, and sigma_nn at the base = rho g cos a Phi(h). Linear interpolation of these
    piecewise-polynomial fields on a 0.375 mm grid leaves under 1 % of G (the quadratic
    terms' interpolation error is O(dx^2 / h^2))."""
    L, a, rho, B = 0.03, math.radians(24.0), 2500.0, 0.005
    phi0, delta, h, c, u0 = 0.6, 0.002, 0.006, 2.0e5, 0.05
    ca, sa, g = math.cos(a), math.sin(a), 9.81
    X, Z, fields = sliding_layer(L, a, rho, B, phi0, delta, h, c, u0, wall_normal=0.8)
    xs = np.linspace(-0.3, 0.3, 25) * L
    b = fl.layer_momentum_balance(X, Z, fields, a, -L / 2, 0.0, xs, np.zeros_like(xs),
                                  np.full_like(xs, h), rho, B)
    Ph = phi0 * (h - delta / 2)
    G = rho * g * sa * Ph
    assert np.allclose(b["G"], G, rtol=0.01)
    assert np.allclose(b["F_w"], -c * h ** 2 / 2, rtol=0.01)
    assert np.allclose(b["T_b"], -(G - c * h ** 2 / 2), rtol=0.01)
    assert np.abs(b["residual"]).max() < 0.01 * G
    assert np.abs(b["dMk_dx"]).max() < 0.01 * G
    assert np.allclose(b["sigma_nn_b"], rho * g * ca * Ph, rtol=0.01)
    assert np.allclose(b["overburden"], rho * g * ca * Ph, rtol=0.01)
    # kinetic momentum flux: rho phi0 u0^2 integral (1 - d/h)^4 dd over the ramped column
    from scipy.integrate import quad
    Mk = rho * quad(lambda s: phi0 * min(s / delta, 1) * u0 ** 2 * (1 - s / h) ** 4, 0, h)[0]
    assert np.allclose(b["Mk"], Mk, rtol=0.02)
    # the hydrostatic overburden integrated over the layer, rho g cos a int_0^h Phi(d) dd,
    # and the wall normal stress set to 0.8 of it
    ob = rho * g * ca * phi0 * (delta ** 2 / 6 + (h ** 2 - delta ** 2) / 2 - delta / 2 * (h - delta))
    assert np.allclose(b["overburden_int"], ob, rtol=0.01)
    assert np.allclose(b["wall_sn_int"], 0.8 * ob, rtol=0.01)


def test_layer_momentum_balance_of_a_static_wedge_in_a_tilted_frame():
    """A static pile whose surface (slope beta) is not parallel to the frame (alpha), with a
    varying layer depth h(x): lithostatic isotropic stress p = rho g integral of phi down
    the vertical, held by a horizontal wall force f_x = rho g phi dZs/dX. The momentum-flux
    gradient and the Leibniz term of the moving base are then both non-zero and must add
    up to G + F_w = rho g Phi (sin a - cos a tan beta) with T_b = 0 (isotropic stress has
    no shear); residual under 1.5 % of |G| (interpolation of the ramped fields, and the
    centred differences along x of M and n_b)."""
    L, rho, B = 0.03, 2500.0, 0.005
    a, beta = math.radians(25.0), math.radians(18.0)
    phi0, delta, g = 0.6, 0.002, 9.81
    ca, sa, tb = math.cos(a), math.sin(a), math.tan(beta)
    X, Z = window_grid(L)
    XX, ZZ = np.meshgrid(X, Z)
    dv = np.clip(-tb * (XX + L / 2) - ZZ, 0, None)   # vertical depth below Zs = -tan b (X + L/2)
    phi = phi0 * np.clip(dv / delta, 0, 1)
    p = rho * g * phi0 * np.where(dv < delta, dv ** 2 / (2 * delta), dv - delta / 2)
    fx = rho * g * phi * (-tb)
    zero = np.zeros_like(XX)
    fields = {"phi": phi, "U": zero, "W": zero, "sigma_xx": p, "sigma_zz": p, "sigma_xz": zero,
              "wall_tx": fx * B / 2, "wall_tz": zero}
    xs = np.linspace(-0.3, 0.3, 41) * L
    zsurf = xs * math.tan(a - beta)
    h = 0.006 * (1 + 0.4 * xs / xs.max())
    b = fl.layer_momentum_balance(X, Z, fields, a, -L / 2, 0.0, xs, zsurf, h, rho, B)
    G = b["G"]
    assert np.allclose(b["F_w"], -ca * tb / sa * G, rtol=0.01)
    assert np.abs(b["T_b"]).max() < 1e-9 * G.max()
    inner = slice(1, -1)                          # one-sided differences at the ends
    assert np.abs(b["leibniz"][inner]).min() > 0.05 * G.max()   # the term is really exercised
    assert np.abs(b["residual"][inner]).max() < 0.015 * G.max()


@pytest.mark.parametrize("side", [True, False])
def test_grain_surface_angle_of_a_tilted_bed(rng, side):
    """Grains filling a box below a plane at 23 deg (falling towards the side orifice, or
    a V towards a centred bottom orifice): the column tops lie within one grain below the
    plane, a bias that is the same in every column, so the fitted angle is within 0.5 deg
    (the random tops scatter by about D/3 over 12 columns of 2 D)."""
    L, D, a = 0.03, 0.001, math.radians(23.0)
    lo, hi = (-L, 0.0) if side else (-L, L)
    n = 40000
    x = rng.uniform(lo, hi, n)
    z = rng.uniform(0, 0.05, n)
    zs = 0.03 - math.tan(a) * (x + L / 2) if side else 0.03 - math.tan(a) * (L / 2 - np.abs(x))
    keep = z < zs
    r = np.full(keep.sum(), 0.5 * D)
    got = fl.grain_surface_angle(x[keep], z[keep], r, lo, hi, D, side)
    assert math.degrees(got) == pytest.approx(23.0, abs=0.5)


def test_stationary_from_finds_the_knee_and_refuses_a_ramp(rng):
    """A ramp to a plateau with noise of 0.3 deg: the smoothed series enters the 1.5 deg band
    around the plateau within a few frames of the knee (frame 20); a ramp that never stops
    (0.5 deg per frame: 4.5 deg across any tail of 10 frames, more than the +-1.5 deg band)
    has no stationary tail; a NaN in the tail defers the
    start past it."""
    k = np.arange(60)
    a = np.minimum(k, 20) * 1.0 + 0.3 * rng.standard_normal(60)
    i = fl.stationary_from(a, 1.5, smooth=7, min_tail=10)
    assert 17 <= i <= 21
    assert fl.stationary_from(0.5 * k, 1.5, smooth=1, min_tail=10) is None
    b = np.full(30, 10.0)
    b[12] = np.nan
    assert fl.stationary_from(b, 1.5, smooth=1, min_tail=5) == 13


def test_stationary_from_never_accepts_a_tail_shorter_than_min_tail():
    """A series that settles only over its last two points has no tail of three: None
    (an off-by-one in the loop's range would accept the two-point tail; a survivor of the
    mutation run)."""
    a = np.array([0.0, 10.0, 20.0, 30.0, 30.0])
    assert fl.stationary_from(a, 1.5, smooth=1, min_tail=3) is None
    assert fl.stationary_from(a, 1.5, smooth=1, min_tail=2) == 3


def test_grain_surface_angle_uses_every_column():
    """Grains in exactly four columns of 2 D, the last of them the one beside the orifice
    wall, their tops on a plane at 20 deg: the fit needs all four (fewer than 4 columns
    gives NaN), and returns the plane's angle to rounding (tops exact)."""
    L, D, a = 0.03, 0.001, math.radians(20.0)
    lo, hi = -L, 0.0
    edges = np.arange(lo + 2 * D, hi - 2 * D + 1e-12, 2 * D)
    cols = [0, 3, 6, len(edges) - 2]                  # the last column is len(edges) - 2
    xc = 0.5 * (edges[np.array(cols)] + edges[np.array(cols) + 1])
    r = 0.5 * D
    z = 0.03 - math.tan(a) * (xc + L / 2) - r          # top of each grain on the plane
    got = fl.grain_surface_angle(xc, z, np.full(4, r), lo, hi, D, side=True)
    assert got == pytest.approx(a, abs=1e-12)


def test_the_layer_base_stops_at_the_bottom_of_the_window():
    """A window where every depth moves relative to the deep flow (uniform slip u): the
    base search runs to the bottom of the normal line and must stop there, so h is the
    surface height above the line's lowest sample, not zero, and q = u (phi / c0) h."""
    L, c0, a = 0.03, 0.6, math.radians(24.0)
    X = np.linspace(-L + 0.00025, -0.00025, 60)
    Z = np.linspace(-0.6 * L + 0.00025, 0.4 * L - 0.00025, 60)
    XX, ZZ = np.meshgrid(X, Z)
    ca, sa = math.cos(a), math.sin(a)
    zt = (XX + L / 2) * sa + ZZ * ca
    phi = np.where(zt < 0, c0, 0.0)                   # filled below the tilted surface
    u = 0.01
    U0, W0 = np.zeros_like(XX), np.zeros_like(XX)
    U, W = U0 + u * ca, W0 - u * sa                    # the same slip at every depth
    p = fl.layer_profiles(X, Z, phi, U, W, U0, W0, a, -L / 2, 0.0, c0, 0.5 * c0, dz=0.0005)
    zs = np.arange(-0.5 * (X[-1] - X[0] + X[1] - X[0]), 0.5 * (X[-1] - X[0] + X[1] - X[0]) + 0.0005, 0.0005)
    # the middle stations' normal lines start inside the grid: the base is the line's
    # first sample where phi is defined, at most one sample above zs[0]
    mid = np.abs(p["x"]) < 0.1 * L
    assert np.all(p["h"][mid] > 0)
    assert np.all(p["h"][mid] >= p["zsurf"][mid] - zs[0] - 1e-12)
