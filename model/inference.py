"""Deep-flow inference that can fail: (4.5) fitted to a run's rows with the rows' bootstrap
covariance (model.stats), and the tests of the fit that can come out either way.

In Z^ = Z K / L^2, (4.5) reads J_max/Q = F(x) with x = (K/L) (Z/L) - c: with y = Z/L, K
through the origin is K = L dx/dy (c = 0), and a virtual origin Z0 = L c / (K/L) adds the
intercept. The fits are made on the rows' J_max/Q themselves, whose noise is additive (a
mean over blocks of frames), not on F^-1(J_max/Q), which the steep inverse biases where
the current has decayed (by about -4 % in K on synthetic rows at the committed runs'
errors). Every resample of the block bootstrap over frames gives each row's J_max/Q, hence
the covariance C of the rows. Adjacent rows correlate at about 0.97, so:

- the fits are generalised least squares in the leading modes of C (model.stats), by
  Gauss-Newton on J_max/Q = F(x(p)); a resample's parameters are the fit's linear
  response to its rows' change (the Gauss-Newton step at the solution);
- the goodness of fit counts those modes, and since C is itself estimated from
  ``n_blocks`` blocks of frames, chi^2 is referred to Hotelling's T^2 law,
  (n - k) / (dof (n - 1)) chi^2 ~ F(dof, n - k), not to chi^2(dof); the modes are capped
  at (n_blocks - 1) // 2 so that the law has degrees of freedom left;
- the curvature of x(y) gives dK/dZ with its error (a K that grows with height curves the
  line);
- out of sample: the virtual-origin line fitted to the lower half of the rows predicts the
  upper half; the misses are tested under their own bootstrap covariance (each resample
  refitted and predicted with the same estimator);
- the local K is origin-free, dx/dy on non-overlapping windows of consecutive rows, none
  spanning a gap; its errors keep the windows' correlations (their covariance over the
  resamples).

Rows whose current is not measured (j < MEASURED_SIGMAS j_se) are not data: the callers
pass measured rows only.
"""
from __future__ import annotations

import numpy as np
from scipy import stats as _st

from model import stats
from model.calibrate import _F_inverse_and_slope

MEASURED_SIGMAS = 3.0   # a row's current counts as measured when j >= 3 j_se
LOCAL_ROWS = 6          # rows per window of the origin-free local K
GAP_FACTOR = 1.5        # consecutive rows further apart than this many row spacings: a gap


def measured(j, j_se):
    """Rows whose J_max/Q lies MEASURED_SIGMAS standard errors or more above zero."""
    j, s = np.asarray(j, float), np.asarray(j_se, float)
    return np.isfinite(j) & np.isfinite(s) & (j >= MEASURED_SIGMAS * s)


_TABLE = {}


def current(x):
    """F(x) = J^max(Z^ = x) of (4.5) and dF/dx, from a monotone cubic table in log x
    (1e-6 <= x <= 10, built once from model.kinematic.max_current; the table's error is
    below 1e-7 of F). x below the table's end is clipped to it (F -> 1)."""
    from scipy.interpolate import PchipInterpolator
    from model import kinematic
    if "F" not in _TABLE:
        lx = np.linspace(np.log(1e-6), np.log(10.0), 4000)
        _TABLE["F"] = PchipInterpolator(lx, kinematic.max_current(np.exp(lx))[0])
        _TABLE["dF"] = _TABLE["F"].derivative()
    x = np.clip(np.asarray(x, float), 1e-6, 10.0)
    lx = np.log(x)
    return _TABLE["F"](lx), _TABLE["dF"](lx) / x


def hotelling_p(chi2: float, dof: int, k: int, n: int) -> float | None:
    """The p-value of chi^2 on ``k`` modes with ``dof`` left after the parameters, when the
    covariance comes from ``n`` independent blocks: F = (n - k) chi^2 / (dof (n - 1)) on
    (dof, n - k) degrees of freedom."""
    if dof <= 0 or n - k <= 0:
        return None
    f = (n - k) * chi2 / (dof * (n - 1))
    return float(_st.f.sf(f, dof, n - k))


def _cap(n_blocks, npar):
    return max(npar + 1, (n_blocks - 1) // 2)


class _Fit:
    """J_max/Q = F(B p) (B the design in x) fitted by Gauss-Newton in the kept modes of C:
    ``p``, ``cov``, chi^2 on the modes, dof, the Hotelling p-value, and ``response``, the
    linear map from a change of the rows to the change of p (for the resamples)."""

    def __init__(self, B, j, C, n_blocks, p0):
        m = stats.modes(C, max_modes=_cap(n_blocks, B.shape[1]))
        P = m.vectors / np.sqrt(m.values)
        p = np.asarray(p0, float)
        for _ in range(50):
            f, df = current(B @ p)
            Jw = P.T @ (df[:, None] * B)
            rw = P.T @ (j - f)
            step = np.linalg.lstsq(Jw, rw, rcond=None)[0]
            p = p + step
            if np.all(np.abs(step) <= 1e-12 * np.maximum(np.abs(p), 1e-12)):
                break
        f, df = current(B @ p)
        Jw = P.T @ (df[:, None] * B)
        if np.linalg.matrix_rank(Jw) < B.shape[1]:
            raise ValueError(f"{m.k} covariance modes cannot determine {B.shape[1]} parameters")
        self.cov = np.linalg.inv(Jw.T @ Jw)
        self.response = self.cov @ Jw.T @ P.T
        self.p = p
        self.residual = j - f
        self.chi2 = stats.chi2_in_modes(self.residual, m)
        self.modes = m.k
        self.dof = m.k - B.shape[1]
        self.p_value = hotelling_p(self.chi2, self.dof, m.k, n_blocks)
        self.fits = None if self.p_value is None else bool(self.p_value >= stats.P_FAIL)
        self.se = np.sqrt(np.diag(self.cov))
        self.B = B

    def predict(self, B):
        return current(B @ self.p)[0]


def _start(y, j, B):
    """A start for Gauss-Newton: the unweighted line of F^-1(j) on the design."""
    x = _F_inverse_and_slope(np.clip(j, 1e-4, 1 - 1e-4))[0]
    return np.linalg.lstsq(B, x, rcond=None)[0]


def deep_inference(Z, j, boot, L, n_blocks) -> dict:
    """The covariance-aware deep-flow results of one run's rows (Z in m, j = J_max/Q, boot
    rows x resamples of j, n_blocks the bootstrap's blocks of frames). Returns a dict of
    plain numbers (errors ``_se``), see the module docstring."""
    Z = np.asarray(Z, float)
    o = np.argsort(Z)
    Z, j, boot = Z[o], np.asarray(j, float)[o], np.asarray(boot, float)[o]
    if len(Z) < 6:
        raise ValueError(f"{len(Z)} rows: at least 6 are needed for the covariance-aware fits")
    good = np.isfinite(boot).all(axis=0)
    if good.sum() < 20:
        raise ValueError(f"{int(good.sum())} complete bootstrap resamples: at least 20 are needed")
    jb = boot[:, good]
    C = np.cov(jb)
    y = Z / L
    one = np.ones_like(y)
    out = {"rows": int(len(Z)), "Z_range": [float(Z[0]), float(Z[-1])], "n_blocks": int(n_blocks),
           "mode_share": stats.MODE_SHARE, "modes_of_rows": stats.effective_modes(C),
           "modes_cap": _cap(n_blocks, 2),
           "test_law": "Hotelling T^2: (n - k) chi^2 / (dof (n - 1)) ~ F(dof, n - k), n blocks, k modes",
           "p_fail": stats.P_FAIL}
    B0 = y[:, None]
    f0 = _Fit(B0, j, C, n_blocks, _start(y, j, B0))
    out["origin"] = {"K": float(f0.p[0] * L), "K_se": float(f0.se[0] * L), "chi2": f0.chi2,
                     "modes": f0.modes, "dof": f0.dof, "p_value": f0.p_value, "fits": f0.fits}
    # virtual origin: x = kappa y - c, Z0 = c / kappa L
    B1 = np.column_stack([y, -one])
    f1 = _Fit(B1, j, C, n_blocks, _start(y, j, B1))
    kappa, c = f1.p
    g = np.array([-c / kappa ** 2, 1.0 / kappa])
    z0_se = float(np.sqrt(g @ f1.cov @ g) * L)
    cov_kz = float((f1.cov[0] @ g) * L * L)
    out["virtual_origin"] = {"K": float(kappa * L), "K_se": float(f1.se[0] * L), "Z0": float(c / kappa * L),
                             "Z0_se": z0_se,
                             "corr_K_Z0": cov_kz / (f1.se[0] * L * z0_se) if z0_se > 0 else None,
                             "chi2": f1.chi2, "modes": f1.modes, "dof": f1.dof, "p_value": f1.p_value,
                             "fits": f1.fits}
    # curvature: x = a y - c + d (y - ybar)^2; K = L dx/dy, so dK/dZ = 2 d
    yc = y - y.mean()
    B2 = np.column_stack([y, -one, yc ** 2])
    f2 = _Fit(B2, j, C, n_blocks, np.append(f1.p, 0.0))
    dk, dk_se = 2 * f2.p[2], 2 * f2.se[2]
    out["curvature"] = {"dK_dZ": float(dk), "dK_dZ_se": float(dk_se),
                        "significant": stats.significant(dk, dk_se),
                        "K_at_mean_row": float((f2.p[0]) * L), "Z_mean_row": float(Z.mean()),
                        "chi2": f2.chi2, "dof": f2.dof, "p_value": f2.p_value}
    out["out_of_sample"] = out_of_sample(y, j, jb, n_blocks)
    out["local_K"] = local_k(Z, j, jb, L, n_blocks)
    return out


def out_of_sample(y, j, jb, n_blocks) -> dict:
    """The virtual-origin line of the lower half of the rows, predicting the upper half:
    the misses and their chi^2 under the misses' own bootstrap covariance (every resample
    refitted on its lower rows, by the fit's linear response, and predicted on its upper
    ones)."""
    med = np.median(y)
    lo, hi = y <= med, y > med
    if lo.sum() < 4 or hi.sum() < 2:
        return {"status": "too few rows for halves"}
    one = np.ones_like(y)
    B = np.column_stack([y, -one])
    f = _Fit(B[lo], j[lo], np.cov(jb[lo]), n_blocks, _start(y[lo], j[lo], B[lo]))
    pred = f.predict(B[hi])
    r = j[hi] - pred
    dp = f.response @ (jb[lo] - j[lo][:, None])
    _, df = current(B[hi] @ f.p)
    rb = (jb[hi] - j[hi][:, None]) - df[:, None] * (B[hi] @ dp)
    t = stats.pulls_test(r, np.cov(rb), max_modes=_cap(n_blocks, 0))
    t["p_value"] = hotelling_p(t["chi2"], t["modes"], t["modes"], n_blocks)
    t["passes"] = None if t["p_value"] is None else bool(t["p_value"] >= stats.P_FAIL)
    t.update(fit_rows=int(lo.sum()), predicted_rows=int(hi.sum()), y_split=float(med))
    return t


def local_k(Z, j, jb, L, n_blocks, rows: int = LOCAL_ROWS) -> dict:
    """The origin-free local K: K = L dx/dy of J_max/Q = F(a y - c) on non-overlapping
    windows of ``rows`` consecutive rows (no window spans a gap wider than GAP_FACTOR row
    spacings), each in its rows' own covariance; the windows' errors and correlations from
    every resample's linear response."""
    Z = np.asarray(Z, float)
    empty = {"Z": [], "K": [], "K_se": [], "rows_per_window": rows, "corr_adjacent": []}
    if len(Z) < rows:
        return empty
    dz = np.median(np.diff(Z))
    breaks = np.flatnonzero(np.diff(Z) > GAP_FACTOR * dz) + 1
    segments = np.split(np.arange(len(Z)), breaks)
    y = Z / L
    zc, K, Kb = [], [], []
    for seg in segments:
        for s in range(0, len(seg) - rows + 1, rows):
            idx = seg[s:s + rows]
            B = np.column_stack([y[idx], -np.ones(rows)])
            try:
                f = _Fit(B, j[idx], np.cov(jb[idx]), n_blocks, _start(y[idx], j[idx], B))
            except (ValueError, np.linalg.LinAlgError):
                continue
            zc.append(float(Z[idx].mean()))
            K.append(float(f.p[0] * L))
            Kb.append((f.response @ (jb[idx] - j[idx][:, None]))[0] * L)
    if not K:
        return empty
    CK = np.atleast_2d(np.cov(np.array(Kb)))
    se = np.sqrt(np.diag(CK))
    corr = CK / np.outer(se, se)
    return {"Z": zc, "K": K, "K_se": se.tolist(), "rows_per_window": rows,
            "corr_adjacent": [float(corr[i, i + 1]) for i in range(len(K) - 1)],
            "segments": len(segments)}


def diffusion_bound_test(Z, Xmax_over_L, cell_over_L) -> dict:
    """The flow's shape against any K(Z) diffusion: for the side-orifice silo every such
    solution (any K(Z), with or without a virtual origin) puts the maximum of the current
    at -1/2 < X_max/L < 0 (the far wall's image keeps it on the orifice's half). A row
    whose X_max/L lies below -1/2 by more than half a cell (the location's resolution) is
    beyond the bound. Returns the count, the lowest height above which the rows beyond
    are the majority, and the extreme X_max/L."""
    Z, x = np.asarray(Z, float), np.asarray(Xmax_over_L, float)
    ok = np.isfinite(Z) & np.isfinite(x)
    Z, x = Z[ok], x[ok]
    o = np.argsort(Z)
    Z, x = Z[o], x[o]
    beyond = x < -0.5 - 0.5 * cell_over_L
    out = {"rows": int(len(Z)), "rows_beyond": int(beyond.sum()), "tolerance_over_L": 0.5 * cell_over_L,
           "Xmax_min_over_L": float(x.min()) if len(x) else None, "beyond_from_Z": None,
           "shape_fails": bool(beyond.sum() >= 3)}
    # the lowest row from which, upwards, more than half of the rows are beyond the bound
    for i in range(len(Z)):
        if beyond[i:].mean() > 0.5 and beyond[i]:
            out["beyond_from_Z"] = float(Z[i])
            break
    return out
