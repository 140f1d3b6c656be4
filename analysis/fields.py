"""Derived continuum fields: streamfunction, horizontal current, free surface and the
depth-integrated quantities of the avalanching layer. Kinematics of averaging only; no
theory of the flow. Arrays are indexed (Z, X) as on ``Grid``.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import RegularGridInterpolator


def _zero_nan(a):
    return np.where(np.isfinite(a), a, 0.0)


def streamfunction(X, Z, U, W, Q):
    """Psi from (U, W) by the paper's two-way integration (section 4.2): U column-wise
    from the bottom row, W row-wise from the far wall (Psi = -Q at X = -L, 0 at the
    orifice wall for a side orifice), the two averaged. dPsi/dZ = U, dPsi/dX = -W (2.6).
    Cells without data count as zero velocity; they are NaN in the result."""
    X, Z = np.asarray(X), np.asarray(Z)
    Uz, Wz = _zero_nan(U), _zero_nan(W)
    # integrate from the wall face, half a cell outside the first centre
    x_face = X[0] - 0.5 * (X[1] - X[0])
    xs = np.concatenate([[x_face], X])
    Wext = np.concatenate([Wz[:, :1], Wz], axis=1)
    psi_w = -Q - cumulative_trapezoid(Wext, xs, axis=1)   # (nz, nx): at the centres
    psi_u = psi_w[:1, :] + cumulative_trapezoid(Uz, Z, axis=0, initial=0.0)
    psi = 0.5 * (psi_w + psi_u)
    return np.where(np.isfinite(U) & np.isfinite(W), psi, np.nan), psi_w, psi_u


def horizontal_current(X, W, x_wall):
    """J(X, Z) of (4.2) in its non-negative form, towards the orifice wall at ``x_wall``:
    J(X) = integral from X to the wall of (W_row - W) dX', with W_row the row's mean
    vertical velocity (= Hdot = -Q/L for that row), so that J = 0 at both walls."""
    X = np.asarray(X)
    dx = X[1] - X[0]
    Wz = np.where(np.isfinite(W), W, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # a row without data stays NaN
        wbar = np.nanmean(Wz, axis=1, keepdims=True)
    f = np.nan_to_num(wbar - Wz)
    # cell-centred values: J at the centres by the midpoint rule from the wall inwards
    rev = np.cumsum(f[:, ::-1], axis=1)[:, ::-1] * dx - 0.5 * f * dx
    return rev


def current_maximum(X, J):
    """J_max and X_max per row; X_max refined by a parabola through the three cells
    around the maximum."""
    X = np.asarray(X)
    i = np.nanargmax(np.where(np.isfinite(J), J, -np.inf), axis=1)
    i = np.clip(i, 1, len(X) - 2)
    r = np.arange(J.shape[0])
    a, b, c = J[r, i - 1], J[r, i], J[r, i + 1]
    den = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (a - c) / den, 0.0)
    off = np.clip(off, -0.5, 0.5)
    dx = X[1] - X[0]
    jmax = b - 0.25 * (a - c) * off
    return jmax, X[i] + off * dx


def free_surface(Z, phi, phi_c):
    """Free surface Z~ per column: the highest height where the solid fraction crosses
    phi_c from below (linear interpolation between cell centres), scanning down from the
    top. NaN where a column never reaches phi_c."""
    Z = np.asarray(Z)
    nz, nx = phi.shape
    out = np.full(nx, np.nan)
    p = np.nan_to_num(phi)
    for j in range(nx):
        above = np.flatnonzero(p[:, j] >= phi_c)
        if len(above) == 0:
            continue
        k = above[-1]
        if k == nz - 1:
            out[j] = Z[k]
            continue
        p0, p1 = p[k, j], p[k + 1, j]
        out[j] = Z[k] + (p0 - phi_c) / (p0 - p1) * (Z[k + 1] - Z[k])
    return out


def surface_angle(X, Zs, exclude):
    """Angle (rad) of the least-squares line through the free surface, positive when the
    surface falls towards +X, ignoring columns within ``exclude`` of either wall."""
    X = np.asarray(X)
    ok = np.isfinite(Zs) & (X > X[0] + exclude) & (X < X[-1] - exclude)
    if ok.sum() < 3:
        return float("nan"), float("nan")
    slope, icpt = np.polyfit(X[ok], Zs[ok], 1)
    return float(np.arctan(-slope)), float(icpt)


def layer_profiles(X, Z, phi, U, W, U0, W0, alpha, x_origin, z_origin, c0, phi_c,
                   depth_fraction=0.1, n_x=41, dz=None, hdot=0.0):
    """Depth-integrated layer quantities along the tilted line (section 2.2, figure 13).

    Tilted frame at ``alpha`` through (x_origin, z_origin): x downslope, z normal. On each
    normal line: the free surface z~ is where phi falls through phi_c; the relative
    velocity is V - V0 (V0 the deep flow, same grid); the base of the layer is the first
    depth below z~ where |V - V0| falls below ``depth_fraction`` of its maximum over the
    whole window (so h -> 0 where the layer stops); then h = z~ - z_base,
    q = integral (phi / c0) u dz and k = integral (phi / c0) u^2 / 2 dz with u the
    downslope component of V - V0. Also q_flux: the same integral of the total downslope
    velocity in the frame descending at ``hdot`` (no deep flow subtracted), the layer's
    discharge from the flux itself, the DEM analogue of q = -psi0 (2.31). Returns x (m), h, q
    (m^2/s), q_flux, k (m^3/s^2), z~ (m).
    """
    X, Z = np.asarray(X), np.asarray(Z)
    ca, sa = np.cos(alpha), np.sin(alpha)
    L = X[-1] - X[0] + (X[1] - X[0])
    half = 0.5 * L / ca
    xs = np.linspace(-half, half, n_x)
    dz = dz or 0.25 * (Z[1] - Z[0])
    zs = np.arange(-0.5 * L, 0.5 * L + dz, dz)
    XX = x_origin + xs[:, None] * ca + zs[None, :] * sa
    ZZ = z_origin - xs[:, None] * sa + zs[None, :] * ca
    pts = np.stack([ZZ.ravel(), XX.ravel()], axis=1)

    def sample(a):
        f = RegularGridInterpolator((Z, X), a, bounds_error=False, fill_value=np.nan)
        return f(pts).reshape(XX.shape)
    ph = np.nan_to_num(sample(phi))
    du = np.nan_to_num(sample(U) - sample(U0))
    dw = np.nan_to_num(sample(W) - sample(W0))
    u = du * ca - dw * sa
    ut = np.nan_to_num(sample(U)) * ca - (np.nan_to_num(sample(W)) - hdot) * sa
    rel = np.hypot(du, dw)
    h = np.zeros(n_x)
    q = np.zeros(n_x)
    qf = np.zeros(n_x)
    k = np.zeros(n_x)
    zsurf = np.full(n_x, np.nan)
    inside = ph >= phi_c
    peak = np.max(np.where(inside, rel, 0.0)) if inside.any() else 0.0
    for i in range(n_x):
        idx = np.flatnonzero(inside[i])
        if len(idx) == 0:
            continue
        top = idx[-1]
        zsurf[i] = zs[top]
        if top + 1 < len(zs) and ph[i, top] > ph[i, top + 1]:
            p0, p1 = ph[i, top], ph[i, top + 1]
            zsurf[i] = zs[top] + (p0 - phi_c) / (p0 - p1) * dz
        base = top
        while base > 0 and rel[i, base] >= depth_fraction * peak:
            base -= 1
        h[i] = max(zsurf[i] - zs[base], 0.0) if base < top else 0.0
        seg = slice(base, len(zs))
        wgt = ph[i, seg] / c0
        q[i] = np.trapezoid(wgt * u[i, seg], zs[seg])
        qf[i] = np.trapezoid(wgt * ut[i, seg], zs[seg])
        k[i] = np.trapezoid(wgt * 0.5 * u[i, seg] ** 2, zs[seg])
    return {"x": xs, "h": h, "q": q, "q_flux": qf, "k": k, "zsurf": zsurf, "peak_speed": peak}

