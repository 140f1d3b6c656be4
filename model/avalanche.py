"""Quasi-steady avalanching layer driven by the deep flow: sections 2.2-2.3 and (4.6) of
the reference paper ("Granular surface avalanching induced by drainage from a narrow silo").

Tilted frame (x, z) at the angle of repose alpha, origin at (X, Z) = (-L/2, H), descending
with the free surface; x^ = x / (L / cos alpha) in [-1/2, 1/2], h^ = h / h_a,
S^ = (-dz~/dx) / S_a, q^ = q / Q, z^ = z~ / (S_a L / cos alpha).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid, trapezoid
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from . import kinematic
from .scales import G

KAPPA = 342853.0 / 233376.0   # half the integral of f^3 over the depth, below (2.29)
F2 = 77.0 / 48.0              # integral of f^2 over the depth, (2.28)
C_NUM = 3 * KAPPA - 77.0 / 24.0
C_DEN = 2 * KAPPA - 77.0 / 48.0


def profile(eta):
    """f(eta) = 7/3 - 35/6 eta^3/2 + 7/2 eta^5/2: u / u-bar of (2.15) with u_ = 0;
    eta = (z~ - z) / h, 0 at the free surface, 1 at the base."""
    eta = np.asarray(eta, dtype=float)
    return 7.0 / 3.0 - 35.0 / 6.0 * eta ** 1.5 + 3.5 * eta ** 2.5


def profile_integral(eta):
    """F(eta) = 7/3 eta - 7/3 eta^5/2 + eta^7/2 = integral_0^eta f: the layer
    streamfunction (2.16) is psi = psi~ - h u-bar F(eta) (with u_ = 0)."""
    eta = np.asarray(eta, dtype=float)
    return 7.0 / 3.0 * eta - 7.0 / 3.0 * eta ** 2.5 + eta ** 3.5


def layer_streamfunction(eta, h, ubar, psi_surface=0.0):
    """psi(eta) of (2.16) with u_ = 0; psi_surface = 0 for the quasi-steady layer (2.31)."""
    return psi_surface - np.asarray(h) * np.asarray(ubar) * profile_integral(eta)


def _check_xhat(xhat):
    x = np.asarray(xhat, dtype=float)
    if np.isnan(x).any():
        raise ValueError(f"x^ = {xhat!r}: contains NaN")
    if ((x < -0.5 - 1e-12) | (x > 0.5 + 1e-12)).any():
        bad = x[(x < -0.5 - 1e-12) | (x > 0.5 + 1e-12)].flat[0]
        raise ValueError(f"x^ = {bad!r}: allowed range is [-1/2, 1/2]")
    return np.clip(x, -0.5, 0.5)


def inertialess_depth(qhat):
    """h^ = (35 q^ / 4)^(2/7), the limit Q^ -> 0 of (2.33)-(2.34), eq. (2.36a); S^ = h^."""
    q = np.asarray(qhat, dtype=float)
    if np.isnan(q).any() or (q < 0).any():
        raise ValueError(f"q^ = {qhat!r}: must be >= 0")
    return (35.0 / 4.0 * q) ** (2.0 / 7.0)


def tilted_line(xhat, H, L, alpha):
    """(X, Z) of the approximate basal interface (2.11) at x^: X = -L/2 + x cos(alpha),
    Z = H - x sin(alpha), with x = x^ L / cos(alpha)."""
    x = _check_xhat(xhat) * L / math.cos(alpha)
    return -L / 2 + x * math.cos(alpha), H - x * math.sin(alpha)


def lowest_height(L, alpha):
    """The lowest mean surface height H for which the model applies: the tilted line of
    slope alpha through the surface centre stays above the orifice, H > L tan(alpha) / 2."""
    return 0.5 * L * math.tan(alpha)


def basal_discharge(xhat, H, L, K, alpha):
    """q^(x^) = -psi_0 / Q sampled along the tilted line (2.26), (2.31), and dq^/dx^.

    In hat units q^ = J^(X^, Z^) = X^ - Psi^0 with X^ = x^ - 1/2 and
    Z^ = (H - x^ L tan(alpha)) K / L^2, so that
    dq^/dx^ = (1 + W^0) + U^0 K tan(alpha) / L."""
    for name, v in (("H", H), ("L", L), ("K", K), ("alpha", alpha)):
        kinematic.check_positive(name, v)
    x = _check_xhat(xhat)
    if H <= lowest_height(L, alpha):
        raise ValueError(f"H = {H!r} m: the tilted line reaches the orifice; allowed range is "
                         f"H > L tan(alpha) / 2 = {lowest_height(L, alpha):.6g} m")
    Xh = x - 0.5
    Zh = (H - x * L * math.tan(alpha)) * K / L ** 2
    q = kinematic.current(Xh, Zh)
    dq = kinematic.vertical_velocity_excess(Xh, Zh) \
        + kinematic.horizontal_velocity(Xh, Zh) * K * math.tan(alpha) / L
    return np.maximum(q, 0.0), dq


@dataclass
class LayerSolution:
    """Solution of (2.37), (2.33) and the free surface on the grid ``xhat``."""
    xhat: np.ndarray
    q: np.ndarray          # q^
    dq: np.ndarray         # dq^/dx^
    h: np.ndarray          # h^
    S: np.ndarray          # S^ from (2.33)
    z: np.ndarray          # free surface z^, zero mean over x^
    Qhat: float
    path_x: np.ndarray     # the phase-plane curve (x^, h^), including the vertical end
    path_h: np.ndarray

    @property
    def inertialess(self) -> np.ndarray:
        return inertialess_depth(self.q)


def _numerator(h, q, dq, Q8):
    return 35.0 / 9.0 * np.sqrt(np.maximum(h, 0.0)) * q - 4.0 / 9.0 * h ** 4 + Q8 * C_NUM * h * q * dq


def _march_bdf2(xf, q, dq, Q8):
    """Variable-step BDF2 (backward Euler for the first step) for (2.37) on the grid xf,
    each step a scalar Newton iteration with the analytic derivative, bisection-safeguarded."""
    n = len(xf)
    h = np.zeros(n)
    sqrt = math.sqrt
    cd = C_DEN * Q8
    cn = C_NUM * Q8
    for i in range(1, n):
        qq, dd = float(q[i]), float(dq[i])
        dx = float(xf[i] - xf[i - 1])
        if i == 1:
            a0, a1, beta = float(h[0]), 0.0, dx
        else:
            w = dx / float(xf[i - 1] - xf[i - 2])
            a0 = (1 + w) ** 2 / (1 + 2 * w) * float(h[i - 1])
            a1 = -(w ** 2) / (1 + 2 * w) * float(h[i - 2])
            beta = (1 + w) / (1 + 2 * w) * dx
        rhs0 = a0 + a1
        den = cd * qq * qq
        if den <= 1e-300:   # q^ = 0 at the wall: the curve drops vertically; keep h^
            h[i] = h[i - 1]
            continue
        c = beta / den
        # g(h) = h - rhs0 - c num(h); num(h) is concave for h > 0, g has one root > 0
        hh = max(float(h[i - 1]), 1e-12)
        lo, hi = 0.0, max(2.0 * hh, (35.0 / 4.0 * qq) ** (2.0 / 7.0) * 2.0, rhs0 * 2.0 + 1e-6)
        for _ in range(100):
            sh = sqrt(hh)
            num = 35.0 / 9.0 * sh * qq - 4.0 / 9.0 * hh ** 4 + cn * hh * qq * dd
            g = hh - rhs0 - c * num
            if g > 0:
                hi = min(hi, hh)
            else:
                lo = max(lo, hh)
            dg = 1.0 - c * (35.0 / 18.0 * qq / sh - 16.0 / 9.0 * hh ** 3 + cn * qq * dd)
            step = g / dg if dg > 0 else 0.0
            new = hh - step
            if not (lo < new < hi) or dg <= 0:
                new = 0.5 * (lo + hi)
            if abs(new - hh) <= 1e-13 * max(hh, 1e-6):
                hh = new
                break
            hh = new
        h[i] = hh
    return h


def solve_layer(xhat, qhat, Qhat, dqhat=None, n_march=1200) -> LayerSolution:
    """Depth h^(x^) of the quasi-steady layer from (2.37), with S^ from (2.33) and z^.

    (2.37) is stiff where q^ -> 0 (the inertia terms carry 1/q^2) but its slow manifold,
    close to the inertialess curve (2.36a), is attracting for increasing x^ (d(num)/dh^ =
    -14/9 h^3 < 0 there). It is therefore integrated in x^ with the L-stable implicit BDF2 scheme and
    the analytic Jacobian, from h^(-1/2) = 0 (the inertialess curve's end) across a grid
    clustered at both ends, where q^ -> 0; the vertical tangent at x^ = +1/2 (the drop of
    h^ at the wall) is appended to the phase-plane path. This replaces the paper's
    arc-length stepping, which needs very small steps along the thin slow manifold. q^ is interpolated by a cubic spline of the samples
    (or of q^ and dq^/dx^ when ``dqhat`` is given, as from ``basal_discharge``).
    """
    x = _check_xhat(xhat)
    if x.ndim != 1 or len(x) < 4 or np.any(np.diff(x) <= 0):
        raise ValueError("x^ must be an increasing 1-D grid of at least 4 points")
    q = np.asarray(qhat, dtype=float)
    if q.shape != x.shape or np.isnan(q).any():
        raise ValueError("q^ must be finite and sampled on x^")
    kinematic.check_positive("Q^", Qhat)
    Q8 = Qhat ** (8.0 / 7.0)
    if dqhat is None:
        spl = CubicSpline(x, q)
        qf, dqf = spl, spl.derivative()
    else:
        dq_ = np.asarray(dqhat, dtype=float)
        spl = CubicHermiteSpline(x, q, dq_)
        qf, dqf = spl, spl.derivative()
    x0, x1 = x[0], x[-1]
    # fine march grid clustered at both ends (spacing ~ (pi/2n)^2 there), where q^ -> 0
    s_ = np.linspace(0.0, 1.0, n_march)
    xf = x0 + (x1 - x0) * 0.5 * (1.0 - np.cos(np.pi * s_))
    qf_ = np.maximum(qf(xf), 0.0)
    dqf_ = dqf(xf)
    hm = _march_bdf2(xf, qf_, dqf_, Q8)
    xm = xf
    # the phase-plane curve ends with the vertical drop to h^ = 0 at the wall
    px = np.concatenate([xm, [x1]])
    ph = np.concatenate([hm, [0.0]])
    h = np.interp(x, xm, hm)
    qx = np.maximum(qf(x), 0.0)
    dqx = dqf(x)
    # S^ from (2.33): S = h + Q8 (77/48) d/dx(q^2/h) / h, with q^2 h' = num / (Q8 C_DEN)
    S = np.zeros_like(h)
    ok = h > 0
    num = _numerator(h[ok], qx[ok], dqx[ok], Q8)
    S[ok] = h[ok] + F2 * (2.0 * Q8 * qx[ok] * dqx[ok] / h[ok] - num / (C_DEN * h[ok] ** 2)) / h[ok]
    z = -cumulative_trapezoid(S, x, initial=0.0)
    z -= trapezoid(z, x) / (x1 - x0)
    return LayerSolution(xhat=x, q=qx, dq=dqx, h=h, S=S, z=z, Qhat=float(Qhat),
                         path_x=px, path_h=ph)


@dataclass
class AvalancheModel:
    """The coupled kinematic-dynamic model at one surface height H (SI units).

    Side-orifice silo of width L (X in [-L, 0]); Q is the outflow per unit gap; K the
    kinematic constant; mu0, chi, mu_w the rheology and wall friction; D, B grain size
    and gap. ``solve`` returns the layer; ``streamfunction`` and ``velocity`` the
    composite fields (4.6) over the silo."""
    L: float
    K: float
    Q: float
    B: float
    D: float
    mu_w: float
    mu0: float
    chi: float
    g: float = G

    def __post_init__(self):
        from . import scales
        for name in ("L", "K", "Q", "B", "D", "mu_w", "mu0", "chi", "g"):
            kinematic.check_positive(name, getattr(self, name))
        self.alpha = scales.repose_angle(self.mu0)
        self.h_a = scales.characteristic_depth(self.Q, self.B, self.D, self.mu_w, self.mu0,
                                               self.chi, self.g)
        self.S_a = scales.characteristic_slope(self.Q, self.B, self.D, self.mu_w, self.mu0,
                                               self.chi, self.g)
        self.Qhat = scales.dimensionless_discharge(self.Q, self.B, self.D, self.L, self.mu_w,
                                                   self.mu0, self.chi, self.g)
        self.deep = kinematic.DeepFlow(self.L, self.K, self.Q, "side")
        self.ell = self.L / math.cos(self.alpha)   # length of the tilted line

    def solve(self, H: float, n: int = 201) -> LayerSolution:
        xhat = np.linspace(-0.5, 0.5, n)
        q, dq = basal_discharge(xhat, H, self.L, self.K, self.alpha)
        return solve_layer(xhat, q, self.Qhat, dqhat=dq)

    def solve_forced(self, xhat, qhat) -> LayerSolution:
        """The layer driven by a given basal discharge q^(x^) (e.g. the DEM's measured q
        across the base) instead of the kinematic deep flow's: the layer's own dynamics
        and closures on that forcing. q^ is taken >= 0 and 0 at both walls."""
        x = np.asarray(xhat, float)
        q = np.maximum(np.asarray(qhat, float), 0.0)
        return solve_layer(x, q, self.Qhat)

    def dimensional(self, sol: LayerSolution) -> dict:
        """x (m), h (m), q (m^2/s), u-bar (m/s), k = (77/96) q^2 / h (m^3/s^2), z~ (m)."""
        x = sol.xhat * self.ell
        h = sol.h * self.h_a
        q = sol.q * self.Q
        with np.errstate(divide="ignore", invalid="ignore"):
            ubar = np.where(h > 0, q / h, 0.0)
        k = 0.5 * F2 * h * ubar ** 2   # integral of u^2 / 2 over depth with profile (2.15)
        return {"x": x, "h": h, "q": q, "ubar": ubar, "k": k, "z": sol.z * self.S_a * self.ell}

    def to_tilted(self, X, Z, H):
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        dX, dZ = np.asarray(X) + self.L / 2, np.asarray(Z) - H
        return dX * ca - dZ * sa, dX * sa + dZ * ca

    def _layer_fields(self, X, Z, H, sol):
        d = self.dimensional(sol)
        x, z = self.to_tilted(X, Z, H)
        zs = np.interp(x, d["x"], d["z"], left=np.nan, right=np.nan)
        hh = np.interp(x, d["x"], d["h"], left=0.0, right=0.0)
        qq = np.interp(x, d["x"], d["q"], left=0.0, right=0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            eta = np.where(hh > 0, (zs - z) / hh, np.inf)
        return d, zs, z, hh, qq, eta

    @staticmethod
    def _above(z, zs):
        """Above the free surface; beyond the ends of the tilted line (zs NaN) the
        surface is taken as the tilted line's end height (z = 0 there)."""
        return np.where(np.isnan(zs), z > 0, z > np.nan_to_num(zs))

    def streamfunction(self, X, Z, H, sol=None):
        """Composite Psi = Psi_0 + psi - psi_ (4.6) in the silo frame (m^2/s): the layer's
        psi relative to its basal value psi_ = -q adds q (1 - F(eta)) to the deep flow
        inside the layer; NaN above the free surface."""
        sol = sol or self.solve(H)
        X, Z = np.broadcast_arrays(np.asarray(X, float), np.asarray(Z, float))
        _, zs, z, hh, qq, eta = self._layer_fields(X, Z, H, sol)
        psi = self.deep.Psi(X, np.maximum(Z, 1e-12))
        inside = (eta >= 0) & (eta <= 1)
        psi = psi + np.where(inside, qq * (1.0 - profile_integral(np.clip(eta, 0, 1))), 0.0)
        return np.where(self._above(z, zs), np.nan, psi)

    def velocity(self, X, Z, H, sol=None):
        """Composite (U, W) (m/s): deep flow plus u-bar f(eta) along the slope inside the
        layer, and the layer's own speed |u| = u-bar f(eta) (the deep flow subtracted, as
        in figure 12); NaN above the free surface."""
        sol = sol or self.solve(H)
        X, Z = np.broadcast_arrays(np.asarray(X, float), np.asarray(Z, float))
        d, zs, z, hh, qq, eta = self._layer_fields(X, Z, H, sol)
        U = self.deep.U(X, np.maximum(Z, 1e-12))
        W = self.deep.W(X, np.maximum(Z, 1e-12))
        inside = (eta >= 0) & (eta <= 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ub = np.where(hh > 0, qq / hh, 0.0)
        u = np.where(inside, ub * profile(np.clip(eta, 0, 1)), 0.0)
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        above = self._above(z, zs)
        nan = lambda a: np.where(above, np.nan, a)
        return nan(U + u * ca), nan(W - u * sa), nan(u)
