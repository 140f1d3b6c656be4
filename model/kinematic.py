"""Deep-flow kinematics of Nedderman & Tuzun (1979) in a narrow silo: section 2.1 of the
reference paper ("Granular surface avalanching induced by drainage from a narrow silo"),
dimensionless and dimensional.

Dimensionless ("hat") variables, half silo or side-orifice silo, X^ in [-1, 0]:
    X^ = X / L,  Z^ = Z K / L^2,  W^ = W L / Q,  U^ = U L^2 / (K Q),  Psi^ = Psi / Q.

Two equivalent representations of the solution of (2.3)-(2.5):
- mirrored Green functions (2.7)-(2.10), good for small Z^ (few images needed);
- the cosine series W^ = -1 - 2 sum_n cos(n pi X^) exp(-(n pi)^2 Z^), good for large Z^.
For each Z^ the representation and the number of terms are chosen from rigorous bounds on
the truncation error so that the result is accurate to ``tol`` (default 1e-10).

The horizontal current (4.2)-(4.4) is returned in its non-negative form
J^ = X^ - Psi^0 (>= 0, zero at both walls); the printed (4.2)-(4.4) carry the opposite sign.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import erf

DEFAULT_TOL = 1e-10
SQRT_PI = math.sqrt(math.pi)


# ----------------------------------------------------------------------------- checks
def _array(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if np.isnan(a).any():
        raise ValueError(f"{name} = {value!r}: contains NaN")
    return a


def check_positive(name: str, value) -> np.ndarray:
    a = _array(name, value)
    if (a <= 0).any() or np.isinf(a).any():
        bad = a[(a <= 0) | np.isinf(a)].flat[0]
        raise ValueError(f"{name} = {bad!r}: must be finite and > 0")
    return a


def _check_xhat(X) -> np.ndarray:
    a = _array("X^", X)
    if ((a < -1 - 1e-12) | (a > 1e-12)).any():
        bad = a[(a < -1 - 1e-12) | (a > 1e-12)].flat[0]
        raise ValueError(f"X^ = {bad!r}: allowed range is [-1, 0]")
    return np.clip(a, -1.0, 0.0)


# ------------------------------------------------------------------- term selection
def image_terms(Z: np.ndarray, tol: float) -> np.ndarray:
    """Number n of image pairs in (2.8)-(2.9) for an error below tol on X^ in [-1, 0].
    The first omitted pair is at distance >= 2n + 1 from every X^, and each omitted
    term is bounded by (pi Z)^-1/2 exp(-d^2 / 4Z); the tail sums to less than twice it."""
    amp = np.maximum(np.log(4.0 / (tol * np.sqrt(np.pi * Z))), 1.0)
    d = np.sqrt(4.0 * Z * amp)
    return np.maximum(np.ceil((d - 1.0) / 2.0), 0).astype(int) + 1


def series_terms(Z: np.ndarray, tol: float) -> np.ndarray:
    """Number N of cosine-series terms for an error below tol: the tail after N terms is
    bounded by 2 exp(-((N + 1) pi)^2 Z) / (1 - exp(-3 pi^2 Z)) times ((N + 1) pi)/(pi^2 Z)
    for the derivative; we take the margin on the log."""
    amp = np.log(4.0 / tol) + np.log1p(1.0 / (np.pi ** 2 * Z)) * 2
    return np.maximum(np.ceil(np.sqrt(amp / Z) / np.pi), 1).astype(int)


def use_series(Z: np.ndarray, tol: float) -> np.ndarray:
    return series_terms(Z, tol) < 2 * image_terms(Z, tol) + 1


# ----------------------------------------------------------------- core evaluators
def _images(X, Z, n, kind):
    """Sum over images k = -n..n of G, G' (dG/dX) or Phi at X - 2k."""
    k = np.arange(-n, n + 1)
    Xs = X[..., None] - 2.0 * k
    Zs = Z[..., None]
    if kind == "phi":
        return erf(Xs / (2.0 * np.sqrt(Zs))).sum(-1)
    G = np.exp(-Xs ** 2 / (4.0 * Zs)) / np.sqrt(np.pi * Zs)
    if kind == "G":
        return G.sum(-1)
    return (-Xs / (2.0 * Zs) * G).sum(-1)  # dG/dX


def _series(X, Z, N, kind):
    n = np.arange(1, N + 1) * np.pi
    e = np.exp(-(n ** 2) * Z[..., None])
    arg = n * X[..., None]
    if kind == "1+W":   # 1 + W^ = -2 sum cos(n pi X) e_n
        return -2.0 * (np.cos(arg) * e).sum(-1)
    if kind == "U":     # U^ = -dW^/dX^ = -2 sum n pi sin(n pi X) e_n
        return -2.0 * (n * np.sin(arg) * e).sum(-1)
    if kind == "J":     # J^ = X^ - Psi^ = -2 sum sin(n pi X) e_n / (n pi)
        return -2.0 * (np.sin(arg) * e / n).sum(-1)
    raise ValueError(kind)


def _evaluate(X, Z, tol, kind):
    """kind in {"1+W", "U", "J"}; broadcasts X and Z, chooses the method per element."""
    X = _check_xhat(X)
    Z = check_positive("Z^", Z)
    X, Z = np.broadcast_arrays(X, Z)
    out = np.empty(X.shape)
    ser = use_series(Z, tol)
    if ser.any():
        Xs, Zs = X[ser], Z[ser]
        out[ser] = _series(Xs, Zs, int(series_terms(Zs, tol).max()), kind)
    img = ~ser
    if img.any():
        Xi, Zi = X[img], Z[img]
        n = int(image_terms(Zi, tol).max())
        if kind == "1+W":
            out[img] = 1.0 - _images(Xi, Zi, n, "G")
        elif kind == "U":
            out[img] = _images(Xi, Zi, n, "dG")
        else:
            out[img] = Xi - _images(Xi, Zi, n, "phi")
    return out


def _scalar_or_array(a, *inputs):
    return a.item() if all(np.ndim(v) == 0 for v in inputs) else a


# ----------------------------------------------------------------------- public API
def vertical_velocity(X, Z, tol: float = DEFAULT_TOL):
    """W^0(X^, Z^), eq. (2.8) or its cosine series: -1 on average, -2 delta(X^) at Z^ = 0."""
    return _scalar_or_array(_evaluate(X, Z, tol, "1+W") - 1.0, X, Z)


def vertical_velocity_excess(X, Z, tol: float = DEFAULT_TOL):
    """1 + W^0 = W'^0 of (4.1) in hat units, computed without cancellation at large Z^."""
    return _scalar_or_array(_evaluate(X, Z, tol, "1+W"), X, Z)


def horizontal_velocity(X, Z, tol: float = DEFAULT_TOL):
    """U^0 = -dW^0/dX^, eq. (2.1) in hat units (positive towards the orifice at X^ = 0)."""
    return _scalar_or_array(_evaluate(X, Z, tol, "U"), X, Z)


def streamfunction(X, Z, tol: float = DEFAULT_TOL):
    """Psi^0, eq. (2.9)-(2.10): dPsi/dX = -W, dPsi/dZ = U; -1 at X^ = -1, 0 at X^ = 0."""
    X_ = _check_xhat(X)
    return _scalar_or_array(X_ - _evaluate(X, Z, tol, "J"), X, Z)


def current(X, Z, tol: float = DEFAULT_TOL):
    """Non-negative horizontal current J^ = X^ - Psi^0, eqs. (4.2)-(4.4) with the sign
    fixed (see the module docstring); equals the basal avalanche discharge q^ (2.31)."""
    return _scalar_or_array(_evaluate(X, Z, tol, "J"), X, Z)


def max_current(Z, tol: float = DEFAULT_TOL, iterations: int = 60):
    """(J^max, X^max)(Z^): the maximum of J^ over X^ in [-1, 0] and where it is reached.

    dJ^/dX^ = 1 + W^0 decreases monotonically in X^ (W^0 is most negative at the sink), so
    X^max is the unique root of 1 + W^0 = 0, found by vectorised bisection (60 halvings
    give X^ to 1e-18, below double precision)."""
    Z = check_positive("Z^", Z)
    shape = Z.shape
    Zf = Z.ravel()
    lo = np.full(Zf.shape, -1.0)   # 1 + W > 0 here (or = 0 in the limit Z^ -> infinity)
    hi = np.zeros(Zf.shape)        # 1 + W < 0 here
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        pos = _evaluate(mid, Zf, tol, "1+W") > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
        if np.all(hi - lo < 4e-16):
            break
    xm = 0.5 * (lo + hi)
    jm = _evaluate(xm, Zf, tol, "J")
    jm, xm = jm.reshape(shape), xm.reshape(shape)
    if Z.ndim == 0:
        return jm.item(), xm.item()
    return jm, xm


def height_for_current(Jmax, tol: float = DEFAULT_TOL):
    """Z^ = F^-1(J^max), the inverse of J^max = F(Z^) used in (4.5); F falls from 1 at
    Z^ -> 0 to 0 at Z^ -> infinity. Vectorised bisection on log Z^."""
    J = _array("J^max", Jmax)
    if ((J <= 0) | (J >= 1)).any():
        bad = J[(J <= 0) | (J >= 1)].flat[0]
        raise ValueError(f"J^max = {bad!r}: allowed range is (0, 1)")
    Jf = J.ravel()
    lo = np.full(Jf.shape, math.log(1e-12))
    hi = np.full(Jf.shape, math.log(60.0))
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        above = max_current(np.exp(mid), tol)[0] > Jf   # F decreasing: root lies higher
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    Z = np.exp(0.5 * (lo + hi)).reshape(J.shape)
    return Z.item() if J.ndim == 0 else Z


# ---------------------------------------------------------------- dimensional wrapper
class DeepFlow:
    """Dimensional deep flow for the two geometries of figure 1 (SI units).

    side:   width L, orifice in the wall X = 0, X in [-L, 0]; Q = full outflow / gap.
    bottom: X in [-L, L] around a centred bottom orifice; Q = half the outflow / gap.
    Use ``DeepFlow.from_outflow`` to pass the full outflow per unit gap in either case.
    """

    def __init__(self, L: float, K: float, Q: float, geometry: str = "side",
                 tol: float = DEFAULT_TOL):
        for name, v in (("L", L), ("K", K), ("Q", Q)):
            check_positive(name, v)
        if geometry not in ("side", "bottom"):
            raise ValueError(f"geometry = {geometry!r}: allowed values are 'side', 'bottom'")
        self.L, self.K, self.Q, self.geometry, self.tol = float(L), float(K), float(Q), geometry, tol

    @classmethod
    def from_outflow(cls, L, K, outflow_per_gap, geometry="side", **kw):
        check_positive("outflow_per_gap", outflow_per_gap)
        q = outflow_per_gap / 2.0 if geometry == "bottom" else outflow_per_gap
        return cls(L, K, q, geometry, **kw)

    @property
    def hdot(self) -> float:
        """Descent rate of the mean free surface, Hdot = -Q/L (section 4.1)."""
        return -self.Q / self.L

    def _hat(self, X, Z):
        X = _array("X", X)
        Z = check_positive("Z", Z)
        lim = (-self.L, 0.0) if self.geometry == "side" else (-self.L, self.L)
        tol = 1e-9 * self.L
        if ((X < lim[0] - tol) | (X > lim[1] + tol)).any():
            bad = X[(X < lim[0] - tol) | (X > lim[1] + tol)].flat[0]
            raise ValueError(f"X = {bad!r} m: allowed range is [{lim[0]}, {lim[1]}] m")
        sign = np.where(X > 0, -1.0, 1.0)   # mirror image for the right half (bottom)
        Xh = np.clip(-np.abs(X) / self.L, -1.0, 0.0)
        return Xh, Z * self.K / self.L ** 2, sign

    def W(self, X, Z):
        Xh, Zh, _ = self._hat(X, Z)
        return vertical_velocity(Xh, Zh, self.tol) * self.Q / self.L

    def U(self, X, Z):
        Xh, Zh, s = self._hat(X, Z)
        return s * horizontal_velocity(Xh, Zh, self.tol) * self.K * self.Q / self.L ** 2

    def Psi(self, X, Z):
        Xh, Zh, s = self._hat(X, Z)
        return s * streamfunction(Xh, Zh, self.tol) * self.Q

    def J(self, X, Z):
        """Horizontal current towards the orifice (m^2/s), non-negative form of (4.2)."""
        Xh, Zh, _ = self._hat(X, Z)
        return current(Xh, Zh, self.tol) * self.Q

    def max_current(self, Z):
        """(J_max in m^2/s, X_max in m) at heights Z (m) above the orifice."""
        Zh = check_positive("Z", Z) * self.K / self.L ** 2
        j, x = max_current(Zh, self.tol)
        return np.asarray(j) * self.Q, np.asarray(x) * self.L


def surface_tilt(L: float, K: float, Q: float, H0: float, H, margin: float = 0.0, z0: float = 0.0,
                 n: int = 400) -> np.ndarray:
    """tan(alpha) of a free surface that starts flat at height H0 and descends with the
    deep flow alone (no avalanche), when the mean surface has reached each height in ``H``:
    every point of the surface moves down with W(X, H(t)) at the mean height, so the
    surface's least-squares slope over X in [-L + margin, -margin] is the time integral of
    the slope of W(X, H), with dt = dH / |Hdot| and |Hdot| = Q / L (side geometry). With
    ``z0`` the flow is the virtual-origin one, W(X, H - z0). The tilt a flat fill gains
    before it first reaches the angle of repose: the kinematic model's own transient of
    the surface."""
    for name, v in (("L", L), ("K", K), ("Q", Q), ("H0", H0)):
        check_positive(name, v)
    if not 0.0 <= margin < 0.5 * L:
        raise ValueError(f"margin = {margin!r} m: allowed range is [0, L/2) = [0, {0.5 * L}) m")
    H = np.atleast_1d(np.asarray(H, float))
    lo = float(np.min(H))
    if lo - z0 <= 0 or np.max(H) > H0:
        raise ValueError(f"H = {lo!r}-{float(np.max(H))!r} m: allowed range is ({z0}, H0 = {H0}] m")
    flow = DeepFlow(L, K, Q)
    X = np.linspace(-L + margin, -margin, 81)
    Hs = np.linspace(H0, lo, n)
    slope_W = np.array([np.polyfit(X, flow.W(X, np.full_like(X, h - z0)), 1)[0] for h in Hs])
    # dZs/dX accumulates d W / dX dt, dt = -dH L / Q (the surface falls)
    tilt = np.concatenate([[0.0], np.cumsum(0.5 * (slope_W[1:] + slope_W[:-1]) * -np.diff(Hs))]) * L / Q
    return np.interp(H, Hs[::-1], np.abs(tilt)[::-1])
