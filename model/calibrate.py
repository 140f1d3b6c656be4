"""Calibration of the kinematic constant K (section 4.1 of the reference paper)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from . import kinematic


def fit_kinematic_constant(Z, Jmax_over_Q, L):
    """K (m) and its standard error from measured (Z, J_max/Q) pairs through (4.5):
    Z/L = (L/K) F^-1(J_max/Q), a line through the origin in the slope c = L/K, fitted by
    least squares in Z/L (as in figure 8a); se(K) = L se(c) / c^2."""
    Z = kinematic.check_positive("Z", Z).ravel()
    j = np.asarray(Jmax_over_Q, dtype=float).ravel()
    kinematic.check_positive("L", L)
    if Z.shape != j.shape:
        raise ValueError(f"Z and Jmax_over_Q differ in length: {Z.size} and {j.size}")
    if len(Z) < 2:
        raise ValueError(f"len(Z) = {len(Z)}: at least 2 heights are needed")
    x = kinematic.height_for_current(j)    # Z^ = F^-1(J/Q); raises outside (0, 1)
    y = Z / L
    c = float(np.dot(x, y) / np.dot(x, x))
    resid = y - c * x
    se_c = float(np.sqrt(np.dot(resid, resid) / (len(x) - 1) / np.dot(x, x)))
    return L / c, L * se_c / c ** 2


def fit_kinematic_constant_profiles(X, Z, W, L, Q, K0=None):
    """K (m) and its standard error from vertical-velocity profiles W(X) (m/s) measured at
    heights Z (m): nonlinear least squares of W - W_0(X, Z; K) over all points.
    X has shape (nx,), Z (nz,), W (nz, nx); NaN entries are ignored."""
    X = np.asarray(X, float)
    Z = kinematic.check_positive("Z", Z)
    W = np.asarray(W, float)
    kinematic.check_positive("L", L)
    kinematic.check_positive("Q", Q)
    if W.shape != (Z.size, X.size):
        raise ValueError(f"W has shape {W.shape}: expected (len(Z), len(X)) = {(Z.size, X.size)}")
    XX, ZZ = np.meshgrid(X, Z)
    ok = np.isfinite(W)
    Xh = np.clip(XX[ok] / L, -1.0, 0.0)
    if K0 is None:
        K0 = 0.01 * L
    kinematic.check_positive("K0", K0)

    def resid(p):
        K = np.exp(p[0])
        return kinematic.vertical_velocity(Xh, ZZ[ok] * K / L ** 2) * Q / L - W[ok]

    r = least_squares(resid, [np.log(K0)], method="lm")
    K = float(np.exp(r.x[0]))
    dof = max(ok.sum() - 1, 1)
    s2 = float(np.dot(r.fun, r.fun) / dof)
    J = r.jac
    cov = s2 / float(J[:, 0] @ J[:, 0])
    return K, K * float(np.sqrt(cov))


# the paper's lambda = K / B for its glass beads (section 4.1, figure 9, L/D = 79-120)
PAPER_LAMBDA = 0.26


def gap_ratio(K, B):
    """lambda = K / B (figure 9; the paper finds lambda = 0.26 for glass beads)."""
    kinematic.check_positive("K", K)
    kinematic.check_positive("B", B)
    return K / B


# ------------------------------------------------------------------ weighted row fits
def default_z_min(b: float, D: float) -> float:
    """Lowest height of a row that enters a fit of (4.5): (4.5) is the point-sink solution,
    and an orifice of opening b is a point sink only for Z >> b^2 / 4K (the spread of the
    Green function must exceed the opening). With K of a few D and b = 5-20 D, Z >= 2 b
    meets that with a factor 2-4 (b^2/4K = b/4 x b/K, b/K <= 8 for K >= b/8), and stays
    clear of the orifice's own height (Z = 0-b). Never below 10 D."""
    kinematic.check_positive("b", b)
    kinematic.check_positive("D", D)
    return max(2.0 * b, 10.0 * D)


_TABLE = {}


def weighted_lstsq(A, y, w):
    """Weighted linear least squares y ~ A p with weights w = 1/se^2 per row: the
    parameters p, their covariance (A^T W A)^-1 before any scaling, chi^2 = sum w (y - A p)^2
    and the degrees of freedom n - k. ``y`` may hold several right-hand sides as columns
    (then chi^2 is per column). The harness's one weighted fit: each caller scales the
    covariance by its own rule (by chi^2/dof when above 1 for measured errors)."""
    A = np.asarray(A, float)
    y = np.asarray(y, float)
    sw = np.sqrt(np.asarray(w, float))
    Aw = A * sw[:, None]
    yw = y * (sw if y.ndim == 1 else sw[:, None])
    p, *_ = np.linalg.lstsq(Aw, yw, rcond=None)
    cov = np.linalg.inv(Aw.T @ Aw)
    r = y - A @ p
    chi2 = np.sum((w * r.T ** 2).T, axis=0) if y.ndim > 1 else float(np.sum(w * r ** 2))
    return p, cov, chi2, A.shape[0] - A.shape[1]


def _F_inverse_and_slope(j):
    """Z^ = F^-1(j) of (4.5) and dZ^/dj = 1 / F'(Z^). The inverse starts from a monotone
    cubic table of F in log Z^ (built once, 1e-6 <= Z^ <= 10) and takes two Newton steps
    on F itself, so it agrees with kinematic.height_for_current to round-off at a tiny
    fraction of its cost (the fits call it for every bootstrap and sliding window); F' by
    a central difference in log Z^ (relative step 1e-5: error below 1e-8)."""
    from scipy.interpolate import PchipInterpolator
    j = np.asarray(j, float)
    if ((j <= 0) | (j >= 1)).any():
        bad = j[(j <= 0) | (j >= 1)].flat[0]
        raise ValueError(f"J^max = {bad!r}: allowed range is (0, 1)")
    if "inv" not in _TABLE:
        lz = np.linspace(np.log(1e-6), np.log(10.0), 3000)
        F = kinematic.max_current(np.exp(lz))[0]
        keep = np.concatenate([[True], np.diff(F) < -1e-14])   # strictly falling
        _TABLE["inv"] = PchipInterpolator(F[keep][::-1], lz[keep][::-1])
    e = 1e-5

    def F_and_slope(x):
        f = kinematic.max_current(x)[0]
        dF = (kinematic.max_current(x * (1 + e))[0] - kinematic.max_current(x * (1 - e))[0]) / (2 * e * x)
        return f, dF
    x = np.exp(_TABLE["inv"](j))
    for _ in range(2):
        f, dF = F_and_slope(x)
        x = np.clip(x - (f - j) / dF, 1e-12, 60.0)
    _, dF = F_and_slope(x)
    return x, 1.0 / dF


def fit_rows(Z, j, j_se, L, virtual_origin=False, boot=None) -> dict:
    """K from rows (Z, J_max/Q +- se) through (4.5), weighted by the rows' errors.

    In Z^ = Z K / L^2, (4.5) reads F^-1(J_max/Q) = (K/L) Z/L: the measured x = F^-1(j)
    carries the error se_x = |dF^-1/dj| se_j and y = Z/L is exact, so kappa = K/L is a
    weighted line through the origin, x = kappa y (the paper's fit), or with a virtual
    origin, x = kappa (y - y0). Standard errors from the row errors, multiplied by
    sqrt(chi^2/dof) when that exceeds 1 (the model then does not describe the rows to
    their errors: chi2_dof says by how much).

    ``boot`` (rows x resamples): the rows' J_max/Q in each resample of a bootstrap over the
    frames. The rows share frames and the normalising Q, so their errors are correlated
    and the error propagation above, which treats them as independent, can be too small;
    with ``boot`` the fit is repeated on every resample (same weights) and K_se is the
    larger of the two: K_se_rows (propagation) and K_se_bootstrap (spread of the refits)."""
    Z = kinematic.check_positive("Z", Z).ravel()
    j = np.asarray(j, float).ravel()
    s = np.asarray(j_se, float).ravel()
    kinematic.check_positive("L", L)
    if not (Z.shape == j.shape == s.shape):
        raise ValueError(f"Z, j and j_se differ in length: {Z.size}, {j.size}, {s.size}")
    npar = 2 if virtual_origin else 1
    if len(Z) < npar + 1:
        raise ValueError(f"len(Z) = {len(Z)}: at least {npar + 1} rows are needed")
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError("j_se: every row needs a positive, finite standard error")
    x, dx = _F_inverse_and_slope(j)
    sx = np.abs(dx) * s
    y = Z / L
    w = 1.0 / sx ** 2
    if virtual_origin:
        A = np.column_stack([y, -np.ones_like(y)])     # x = kappa y - kappa y0 = a y + c
        p, cov, _, _ = weighted_lstsq(A, x, w)
        kappa, c = p
        resid = x - A @ p
    else:
        kappa = float(np.sum(w * x * y) / np.sum(w * y * y))
        cov = np.array([[1.0 / np.sum(w * y * y)]])
        resid = x - kappa * y
    chi2 = float(np.sum(w * resid ** 2))
    dof = len(Z) - npar
    scale = max(1.0, chi2 / dof)
    cov = cov * scale
    out = {"K": float(kappa * L), "K_se": float(np.sqrt(cov[0, 0]) * L), "chi2_dof": chi2 / dof,
           "rows": int(len(Z)), "residual": resid, "residual_se": sx,
           "Zhat": x, "Zhat_se": sx}
    out["K_se_rows"] = out["K_se"]
    if boot is not None:
        kb = _refit_resamples(np.asarray(boot, float), y, w, virtual_origin)
        if kb is not None:
            out["K_se_bootstrap"] = float(np.std(kb, ddof=1) * L)
            out["K_se"] = max(out["K_se_rows"], out["K_se_bootstrap"])
    if virtual_origin:
        y0 = c / kappa
        # y0 = c / kappa: error by propagation with the covariance of (kappa, c)
        g = np.array([-c / kappa ** 2, 1.0 / kappa])
        out.update(Z0=float(y0 * L), Z0_se=float(np.sqrt(g @ cov @ g) * L))
    # trend of the residuals with height (a model that holds leaves none); a line through
    # the residuals needs three rows
    if len(Z) < 3:
        out["residual_trend"] = out["residual_trend_se"] = float("nan")
        return out
    sl = np.polyfit(y, resid, 1, w=1 / sx)
    Aw = np.column_stack([y, np.ones_like(y)]) / sx[:, None]
    cs = np.linalg.inv(Aw.T @ Aw) * scale
    out["residual_trend"] = float(sl[0] / L)          # per m of height, in units of Z^
    out["residual_trend_se"] = float(np.sqrt(cs[0, 0]) / L)
    return out


BOOT_MIN = 20   # resamples with every fitted row present, for a bootstrap error


def _refit_resamples(boot, y, w, virtual_origin):
    """kappa = K/L refitted on each bootstrap resample whose rows are all usable."""
    if boot.ndim != 2 or boot.shape[0] != y.size:
        raise ValueError(f"boot has shape {boot.shape}: expected ({y.size}, resamples)")
    good = np.all(np.isfinite(boot) & (boot > 0) & (boot < 1), axis=0)
    if good.sum() < BOOT_MIN:
        return None
    xb = _F_inverse_and_slope(boot[:, good].ravel())[0].reshape(y.size, -1)
    if not virtual_origin:
        return (w * y) @ xb / np.sum(w * y * y)
    p = weighted_lstsq(np.column_stack([y, -np.ones_like(y)]), xb, w)[0]
    return p[0]


def local_K(Z, j, j_se, L, window: int = 5) -> dict:
    """K through the origin on sliding windows of ``window`` consecutive rows: K(Z) at the
    windows' mean heights with standard errors. One K describes the run only if K(Z) is
    flat within its errors."""
    Z = np.asarray(Z, float)
    o = np.argsort(Z)
    Z, j, s = Z[o], np.asarray(j, float)[o], np.asarray(j_se, float)[o]
    zc, K, se = [], [], []
    for i in range(0, len(Z) - window + 1):
        f = fit_rows(Z[i:i + window], j[i:i + window], s[i:i + window], L)
        zc.append(float(Z[i:i + window].mean()))
        K.append(f["K"])
        se.append(f["K_se"])
    return {"Z": np.array(zc), "K": np.array(K), "K_se": np.array(se), "window": window}


# The K errors of fit_rows (propagated row errors, scaled by sqrt(chi^2/dof), or the
# spread of the bootstrap refits) are smaller than the scatter of K over independent
# realisations of one flow: on synthetic dumps of the kinematic model with a known K at the
# demo geometry (DEM-sized velocity noise, 16 realisations, tests/analysis/test_instrument.py)
# the scatter is 2.0-2.1 times the mean quoted error with packing-like (jittered) grain
# positions and 1.35-1.6 times with Poisson positions, and the rows scatter about the fit
# by sqrt(chi^2/dof) = 1.4 on average. The block bootstrap over frames thus misses part of
# the rows' variance and of their correlation; the cause is not located. fit_deep_flow
# multiplies its K errors by this measured factor when asked (scripts/fit.py does), so
# that a quoted error covers the truth as often as it claims on data of known K.
INSTRUMENT_SE_FACTOR = 2.0

# the rows the deep-flow fit may use, one rule for every caller: a current strictly inside
# ROW_J_RANGE of the discharge (clear of the noise where it has decayed and of the
# orifice's near field where it carries nearly all of Q), seen in at least MIN_FRAME_SHARE
# of the steady frames
ROW_J_RANGE = (0.02, 0.98)
MIN_FRAME_SHARE = 0.25


def usable_current(j):
    """Rows whose J_max/Q lies strictly inside ROW_J_RANGE (NaN is not)."""
    j = np.asarray(j, float)
    return (j > ROW_J_RANGE[0]) & (j < ROW_J_RANGE[1])


DECISIVE_Z_OVER_Z0 = 30.0     # rows this many virtual-origin heights up: Z - Z0 ~ Z
DECISIVE_ZHAT = 0.1           # and this far into (4.5)'s decay, Z K / L^2
MEASURED_SIGMAS = 3.0         # a row's current counts as measured when j >= 3 j_se


def compare_estimators(Z, j, j_se, L, boot=None, se_factor=1.0, virtual=None) -> dict:
    """Whether the choice of estimator decides K. (4.5) is the point-sink solution; a
    virtual origin Z0 shifts it to Z - Z0, which matters only where Z is not >> Z0. Over
    the upper half of the rows (Z above their median) both fits are repeated: they must
    give the same K within 2 combined standard errors where the rows reach far enough
    (Z_max >= DECISIVE_Z_OVER_Z0 Z0 and Z_max K / L^2 >= DECISIVE_ZHAT, Z_max the highest
    row whose current is measured, j >= MEASURED_SIGMAS j_se). Also the
    virtual-origin fit's own halves. Returns a dict (errors ``_se``)."""
    Z, j, s = (np.asarray(a, float) for a in (Z, j, j_se))
    if virtual is None:
        virtual = _scale_errors(fit_rows(Z, j, s, L, virtual_origin=True, boot=boot), se_factor)
    med = np.median(Z)
    hi, lo = Z > med, Z <= med
    # the reach of the rows is that of the rows whose current is measured (j at least
    # MEASURED_SIGMAS errors above zero): rows where J_max has decayed into the noise pass
    # the row rule j > 0.02 only when their noise lifts them, and carry no information
    measured = j >= MEASURED_SIGMAS * s
    z_top = float(Z[measured].max()) if measured.any() else float("nan")
    # the reach in virtual-origin heights; a Z0 within 2 s.e. of zero (or below it) says
    # only that Z0 < Z0 + 2 s.e., so the reach is counted against that bound
    z0, z0_se = virtual["Z0"], virtual["Z0_se"]
    z0_reach = z0 if z0 > 2 * z0_se else z0 + 2 * z0_se
    out = {"Z_max": z_top, "Z_max_all_rows": float(Z.max()), "Z0": z0, "Z0_se": z0_se,
           "Z_max_over_Z0": float(z_top / z0_reach) if z0_reach > 0 else float("inf"),
           "Zhat_max": float(z_top * virtual["K"] / L ** 2)}
    out["decisive_range"] = bool(out["Z_max_over_Z0"] >= DECISIVE_Z_OVER_Z0
                                 and out["Zhat_max"] >= DECISIVE_ZHAT)
    sub = lambda m: None if boot is None else np.asarray(boot, float)[m]
    for name, m in (("upper", hi), ("lower", lo)):
        if m.sum() < 3:
            out[name] = None
            continue
        o = _scale_errors(fit_rows(Z[m], j[m], s[m], L, boot=sub(m)), se_factor)
        v = _scale_errors(fit_rows(Z[m], j[m], s[m], L, virtual_origin=True, boot=sub(m)), se_factor)
        d, d_se = o["K"] - v["K"], float(np.hypot(o["K_se"], v["K_se"]))
        # a line through the origin fitted to x = kappa (y - y0) has the slope
        # kappa (1 - y0 sum(w y) / sum(w y^2)): the ratio the offset alone gives. That the
        # two fits obey it is an identity of weighted least squares (true for any rows), so
        # it is reported as a number, never as a check
        x, dx = _F_inverse_and_slope(j[m])
        w = 1.0 / (np.abs(dx) * s[m]) ** 2
        ratio = 1.0 - v["Z0"] * float(np.sum(w * Z[m]) / np.sum(w * Z[m] ** 2))
        out[name] = {"Z_range": [float(Z[m].min()), float(Z[m].max())], "rows": int(m.sum()),
                     "K_origin": o["K"], "K_origin_se": o["K_se"], "K_origin_chi2_dof": o["chi2_dof"],
                     "K_virtual_origin": v["K"], "K_virtual_origin_se": v["K_se"],
                     "Z0": v["Z0"], "Z0_se": v["Z0_se"], "K_virtual_origin_chi2_dof": v["chi2_dof"],
                     "difference": float(d), "difference_se": d_se,
                     "agree": bool(abs(d) <= 2 * d_se),
                     "origin_over_virtual_expected": float(ratio)}
    up, low = out["upper"], out["lower"]
    out["estimators_agree_upper"] = None if up is None else up["agree"]
    if up is not None and low is not None:
        dv = up["K_virtual_origin"] - low["K_virtual_origin"]
        dv_se = float(np.hypot(up["K_virtual_origin_se"], low["K_virtual_origin_se"]))
        out["virtual_origin_halves_differ_by"] = float(dv)
        out["virtual_origin_halves_differ_se"] = dv_se
        out["virtual_origin_halves_agree"] = bool(abs(dv) <= 2 * dv_se)
    return out


def _scale_errors(fit, factor):
    if factor != 1.0:
        for k in ("K_se", "K_se_rows", "K_se_bootstrap", "Z0_se"):
            if k in fit:
                fit[k] = fit[k] * factor
    return fit


def fit_deep_flow(Z, j, j_se, L, z_min, min_frames=None, row_frames=None, boot=None,
                  se_factor=1.0) -> dict:
    """The deep-flow verdict of one run: the rows used (Z >= z_min, finite errors,
    j inside ROW_J_RANGE and at least MEASURED_SIGMAS errors above zero, and seen in at least ``min_frames`` of the steady frames when
    given), K through the origin and with a virtual origin, K from the lower and the upper
    half of the rows, the local K(Z), and whether the halves agree (within 2 combined
    standard errors) and the residuals show a trend (beyond 2 standard errors). ``boot``
    (rows x resamples, all rows): the bootstrap resamples of j, see fit_rows. ``se_factor``
    multiplies every K error (INSTRUMENT_SE_FACTOR for coarse-grained rows)."""
    Z, j, s = (np.asarray(a, float) for a in (Z, j, j_se))
    # rows whose current is not measured (j < MEASURED_SIGMAS j_se) are not data
    ok = (Z >= z_min) & np.isfinite(j) & np.isfinite(s) & (s > 0) & usable_current(j) & (j >= MEASURED_SIGMAS * s)
    if row_frames is not None and min_frames is not None:
        ok &= np.asarray(row_frames, float) >= min_frames
    n = int(ok.sum())
    if n < 4:
        raise ValueError(f"z_min = {z_min:.4g} m: only {n} usable rows above it (4 needed for a "
                         "K with an error and its halves); lower z_min or give a deeper run")
    Zr, jr, sr = Z[ok], j[ok], s[ok]
    br = None if boot is None else np.asarray(boot, float)[ok]
    origin = _scale_errors(fit_rows(Zr, jr, sr, L, boot=br), se_factor)
    virtual = _scale_errors(fit_rows(Zr, jr, sr, L, virtual_origin=True, boot=br), se_factor)
    out = {"rows": ok, "z_min": float(z_min), "origin": origin, "virtual_origin": virtual,
           "trend_flag": bool(abs(origin["residual_trend"]) > 2 * origin["residual_trend_se"]),
           "lower": None, "upper": None, "halves_differ_by": float("nan"),
           "halves_differ_se": float("nan"), "halves_agree": None, "local": None}
    # halves of >= 2 rows each (a half's K error comes from its rows' own errors, scaled by
    # its residuals), and sliding windows of >= 3 rows once there are 6 rows
    med = np.median(Zr)
    lo, hi = Zr <= med, Zr > med
    lower = _scale_errors(fit_rows(Zr[lo], jr[lo], sr[lo], L, boot=None if br is None else br[lo]), se_factor)
    upper = _scale_errors(fit_rows(Zr[hi], jr[hi], sr[hi], L, boot=None if br is None else br[hi]), se_factor)
    diff = upper["K"] - lower["K"]
    diff_se = float(np.hypot(upper["K_se"], lower["K_se"]))
    out.update(lower=lower, upper=upper, halves_differ_by=float(diff), halves_differ_se=diff_se,
               halves_agree=bool(abs(diff) <= 2 * diff_se))
    out["estimators"] = compare_estimators(Zr, jr, sr, L, br, se_factor, virtual)
    if n >= 6:
        local = local_K(Zr, jr, sr, L, window=max(3, min(7, n // 3)))
        local["K_se"] = local["K_se"] * se_factor
        out["local"] = local
    out["se_factor"] = float(se_factor)
    return out
