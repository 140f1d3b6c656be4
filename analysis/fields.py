"""Derived continuum fields: streamfunction, horizontal current, free surface and the
depth-integrated quantities of the avalanching layer. Kinematics of averaging only; no
theory of the flow. Arrays are indexed (Z, X) as on ``Grid``.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import RegularGridInterpolator

from model.scales import G

# the edges of the avalanching layer, one rule for the coarse-graining and the analysis:
# its free surface is where the solid fraction falls through this share of the packed
# bed's c0 ...
SURFACE_PHI_SHARE = 0.5
# ... and its base where the speed relative to the deep flow, |V - V0|, falls below this
# share of its peak over the window
LAYER_SPEED_SHARE = 0.1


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


def tilted_stress(sxx, szz, sxz, alpha):
    """A silo-frame stress (x, z components) in the tilted frame at ``alpha``: downslope
    t = (cos a, -sin a), normal n = (sin a, cos a). Returns sigma_tt, sigma_tn, sigma_nn."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    stt = sxx * ca * ca - 2 * sxz * ca * sa + szz * sa * sa
    stn = (sxx - szz) * ca * sa + sxz * (ca * ca - sa * sa)
    snn = sxx * sa * sa + 2 * sxz * sa * ca + szz * ca * ca
    return stt, stn, snn


def _tilted_lines(X, Z, alpha, x_origin, z_origin, xs, dz):
    """Normal lines of the tilted frame at the stations ``xs``: the normal coordinates zs
    (spacing dz, spanning +-L/2) and a sampler of (Z, X) grid fields on them (NaN outside
    the grid), shape (stations, len(zs))."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    L = X[-1] - X[0] + (X[1] - X[0])
    zs = np.arange(-0.5 * L, 0.5 * L + dz, dz)
    XX = x_origin + xs[:, None] * ca + zs[None, :] * sa
    ZZ = z_origin - xs[:, None] * sa + zs[None, :] * ca
    pts = np.stack([ZZ.ravel(), XX.ravel()], axis=1)

    def sample(a):
        f = RegularGridInterpolator((Z, X), a, bounds_error=False, fill_value=np.nan)
        return f(pts).reshape(XX.shape)
    return zs, sample


def layer_profiles(X, Z, phi, U, W, U0, W0, alpha, x_origin, z_origin, c0, phi_c,
                   depth_fraction=LAYER_SPEED_SHARE, n_x=41, dz=None, hdot=0.0):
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
    zs, sample = _tilted_lines(X, Z, alpha, x_origin, z_origin, xs, dz)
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



def layer_momentum_balance(X, Z, fields, alpha, x_origin, z_origin, xs, zsurf, h, rho_s, B,
                           hdot=0.0, g=G, dz=None):
    """The downslope momentum balance of the avalanching layer, every term from the DEM
    fields of one descent window (the measured analogue of (2.21), of which (2.28) is the
    closed form).

    Tilted frame at ``alpha`` through (x_origin, z_origin) as in ``layer_profiles``:
    t = (cos a, -sin a) downslope, n = (sin a, cos a). ``xs``, ``zsurf`` and ``h`` are the
    layer's stations, surface and depth (``layer_profiles``); the base is n_b = zsurf - h.
    ``fields`` holds phi, U, W (silo frame; the balance is taken in the frame descending
    at ``hdot``, where the flow is steady), sigma_xx, sigma_zz, sigma_xz (compressive
    positive, Pa) and wall_tx, wall_tz (traction of one wall on the grains, Pa).

    Integrating rho phi (u.grad) u_t = -div(sigma).t + rho phi g_t + f_t over the column
    above the base (no stress and no grains above the surface), per unit gap:

        dM/dx + A_b dn_b/dx = G + F_w + T_b

    with A = rho_s phi u_t^2 + sigma_tt and M = integral of A (momentum flux, its kinetic
    part M_k), G = rho_s g sin(a) integral phi (gravity), F_w = (2/B) integral of the wall
    traction along t, T_b = sigma_tn + rho_s phi u_t u_n at the base (the deposit's pull
    on the layer: negative when it resists). Returns per station (N/m^2): G, F_w, T_b,
    dM/dx, dMk/dx, the Leibniz term A_b dn_b/dx, the residual R = dM/dx + A_b dn_b/dx -
    G - F_w - T_b; and at the base sigma_nn, the overburden rho_s g cos(a) integral phi
    (the weight per unit area the model puts on the base) and the column's solid depth
    integral phi (m); for the wall closure, the integral over the layer of the wall normal
    stress (wall_sn, when given) and of the hydrostatic overburden rho_s g cos(a) Phi(n),
    Phi(n) the solid depth above n (N/m): the model's wall term is -(2 mu_w / B) times the
    latter. Stations without a layer (h = 0) are NaN."""
    X, Z = np.asarray(X), np.asarray(Z)
    xs, zsurf, h = (np.asarray(a, float) for a in (xs, zsurf, h))
    ca, sa = np.cos(alpha), np.sin(alpha)
    dz = dz or 0.25 * (Z[1] - Z[0])
    zs, sample_nan = _tilted_lines(X, Z, alpha, x_origin, z_origin, xs, dz)

    def sample(name):
        return np.nan_to_num(sample_nan(fields[name]))
    ph = sample("phi")
    U, Wr = sample("U"), sample("W") - hdot
    wtx, wtz = sample("wall_tx"), sample("wall_tz")
    wsn = sample("wall_sn") if "wall_sn" in fields else np.zeros_like(ph)
    ut, un = U * ca - Wr * sa, U * sa + Wr * ca
    stt, stn, snn = tilted_stress(sample("sigma_xx"), sample("sigma_zz"), sample("sigma_xz"), alpha)
    kin = rho_s * ph * ut * ut
    A = kin + stt
    ft = 2.0 / B * (wtx * ca - wtz * sa)
    n = len(xs)
    nb = np.where(h > 0, zsurf - h, np.nan)
    out = {k: np.full(n, np.nan) for k in ("M", "Mk", "G", "F_w", "T_b", "A_b", "sigma_nn_b",
                                           "overburden", "solid_depth", "wall_sn_int",
                                           "overburden_int")}
    for i in range(n):
        if not np.isfinite(nb[i]):
            continue
        above = zs >= nb[i]
        zz = np.concatenate([[nb[i]], zs[above]])

        def col(a):
            return np.concatenate([[np.interp(nb[i], zs, a[i])], a[i, above]])
        cph = np.trapezoid(col(ph), zz)
        out["M"][i] = np.trapezoid(col(A), zz)
        out["Mk"][i] = np.trapezoid(col(kin), zz)
        out["G"][i] = rho_s * g * sa * cph
        out["F_w"][i] = np.trapezoid(col(ft), zz)
        pb = np.interp(nb[i], zs, ph[i])
        out["T_b"][i] = (np.interp(nb[i], zs, stn[i])
                         + rho_s * pb * np.interp(nb[i], zs, ut[i]) * np.interp(nb[i], zs, un[i]))
        out["A_b"][i] = np.interp(nb[i], zs, A[i])
        out["sigma_nn_b"][i] = np.interp(nb[i], zs, snn[i])
        out["overburden"][i] = rho_s * g * ca * cph
        out["solid_depth"][i] = cph
        cp = col(ph)
        Phi = cumulative_trapezoid(cp[::-1], -zz[::-1], initial=0.0)[::-1]   # solid depth above
        out["overburden_int"][i] = rho_s * g * ca * np.trapezoid(Phi, zz)
        out["wall_sn_int"][i] = np.trapezoid(col(wsn), zz)
    out["dM_dx"] = np.gradient(out["M"], xs)
    out["dMk_dx"] = np.gradient(out["Mk"], xs)
    out["leibniz"] = out["A_b"] * np.gradient(nb, xs)
    out["residual"] = out["dM_dx"] + out["leibniz"] - out["G"] - out["F_w"] - out["T_b"]
    out["x"] = xs
    return out


ANGLE_TOLERANCE_DEG = 1.5   # stationarity of the surface angle (degrees): the layer prediction's angle test


def grain_surface_angle(x, z, r, xlo, xhi, D, side=True):
    """Surface angle (radians, positive when the surface falls towards the orifice) of one
    frame from the grains themselves: the top of the highest grain in columns 2 D wide,
    2 D clear of the side walls, fitted by a line. A side orifice at x = xhi; a bottom
    orifice at the centre, each half fitted on its own and the two angles averaged. NaN
    with fewer than 4 columns."""
    x, z, r = (np.asarray(a, float) for a in (x, z, r))

    def half(lo, hi, sign):
        edges = np.arange(lo, hi + 1e-12, 2 * D)
        if len(edges) < 3:
            return np.nan
        idx = np.digitize(x, edges) - 1
        ok = (idx >= 0) & (idx < len(edges) - 1)
        top = np.full(len(edges) - 1, -np.inf)
        np.maximum.at(top, idx[ok], (z + r)[ok])
        xc = 0.5 * (edges[1:] + edges[:-1])
        m = np.isfinite(top)
        if m.sum() < 4:
            return np.nan
        return float(np.arctan(-sign * np.polyfit(xc[m], top[m], 1)[0]))
    if side:
        return half(xlo + 2 * D, xhi - 2 * D, 1.0)
    mid = 0.5 * (xlo + xhi)
    return float(np.nanmean([half(xlo + 2 * D, mid - 2 * D, 1.0), half(mid + 2 * D, xhi - 2 * D, -1.0)]))


def stationary_from(series_deg, tol_deg=ANGLE_TOLERANCE_DEG, smooth=1, min_tail=2):
    """The first index from which a series (an angle, degrees) has stopped changing: its
    running median over ``smooth`` points (centred, odd), from there to the end, stays
    within ``tol_deg`` of the median of that tail, and the tail holds ``min_tail`` points
    or more. None when no such index exists (or a NaN lies in every tail)."""
    a = np.asarray(series_deg, float)
    n = len(a)
    if smooth > 1:
        k = smooth // 2
        a = np.array([np.median(a[max(0, i - k):i + k + 1]) for i in range(n)])
    for i in range(0, n - min_tail + 1):
        tail = a[i:]
        if np.all(np.isfinite(tail)) and np.all(np.abs(tail - np.median(tail)) <= tol_deg):
            return i
    return None
