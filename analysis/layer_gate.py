"""Where the avalanching layer exists, and where the quasi-steady layer model may be judged
(VALIDATION.md sections 7-8): one rule, used by every layer mean, fit, table and figure.

A descent window has a layer (``window_gate``) when
- the layer's base lies inside the window's sampling domain: at no more than
  GATE_FLOOR_SHARE of the stations with a layer does the base sit on the domain's floor
  (there h is the window's depth, not a layer's);
- the deep flow V0 is measured, not extrapolated, at the base: at least GATE_V0_SHARE of
  the layer's stations have their base at or below the deep grid's top row, and so does
  the peak of |V - V0| that sets the base's threshold;
- the surface carries a lateral flux above its noise: q at its peak at least
  GATE_FLUX_SIGMAS of its block standard errors.

The model is quasi-steady, not stationary: it predicts that the layer drifts with
H^ = H B / L^2. So a window is judged by the term the model drops from (2.27), the
surface's own rate of change in the descending frame, against the subsidence that drives
the layer: the unsteadiness ratio rms(dZ~/dt) / rms(W - W-bar) just below the surface
(``unsteadiness``). Verdict windows are gated windows whose ratio lies below
QUASI_STEADY_MAX and whose DEM - model residuals show no trend against the drawdown beyond
2 s.e. (``residual_trends``, the window errors from blocks of frames).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model import stats

GATE_FLOOR_SHARE = 0.10    # stations whose base sits on the sampling floor, at most
GATE_V0_SHARE = 0.90       # stations whose base lies where V0 is measured, at least
GATE_FLUX_SIGMAS = 3.0     # peak lateral flux over its standard error, at least
# the quasi-steady model drops dZ~/dt against the subsidence: a window is judged when that
# term is below this share of the forcing (the model's own neglect, stated)
QUASI_STEADY_MAX = 0.10
BELOW_SURFACE_D = 2.0      # the subsidence is read this many grains below the surface


@dataclass
class Gate:
    has_layer: bool
    reason: str
    stations_with_layer: int
    base_on_floor_share: float | None
    v0_measured_share: float | None
    peak_measured: bool | None
    flux_over_se: float | None

    def to_json(self) -> dict:
        return dict(self.__dict__)


def _floor_normal(x, alpha, X, Zrel):
    """The lowest normal coordinate inside the window grid on the normal line at station
    x of the tilted frame through (-L/2, 0) (analysis.fields._tilted_lines)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    L = X[-1] - X[0] + (X[1] - X[0])
    x0 = -0.5 * L
    # the line's own end zs = -L/2, Z = -x sa + zs ca >= Zrel[0], and, going down,
    # X = x0 + x ca + zs sa stays in [X0, X-1]
    f = np.maximum(-0.5 * L, (Zrel[0] + x * sa) / ca)
    if sa > 1e-9:
        f = np.maximum(f, (X[0] - (x0 + x * ca)) / sa)
    elif sa < -1e-9:
        f = np.maximum(f, (X[-1] - (x0 + x * ca)) / sa)
    return f


def window_gate(w, X, Zrel, deep_Z_top, c0, phi_share) -> Gate:
    """The layer gate of one descent window ``w`` (fields.h5 ``surface/window_NN``): ``X``,
    ``Zrel`` the window grid, ``deep_Z_top`` the deep grid's highest measured row (m),
    c0 and phi_share the surface's solid-fraction threshold."""
    a = w["attrs"]
    alpha, H = float(a["alpha"]), float(a["H"])
    if not np.isfinite(alpha) or "h" not in w:
        return Gate(False, "no surface angle or no layer profiles", 0, None, None, None, None)
    x, h, zs = np.asarray(w["x"]), np.asarray(w["h"]), np.asarray(w["zsurf"])
    lay = np.isfinite(h) & np.isfinite(zs) & (h > 0)
    n = int(lay.sum())
    if n == 0:
        return Gate(False, "no station has a layer", 0, None, None, None, None)
    cell = float(X[1] - X[0])
    zb = zs[lay] - h[lay]
    floor = _floor_normal(x[lay], alpha, X, Zrel)
    on_floor = float(np.mean(zb <= floor + cell))
    ca, sa = math.cos(alpha), math.sin(alpha)
    Zb = H + (-x[lay] * sa + zb * ca)
    v0 = float(np.mean(Zb <= deep_Z_top + 0.5 * cell))
    # the peak of |V - V0| inside the bed: where V0 there is measured
    ds, phi = np.asarray(w["dspeed"], float), np.asarray(w["phi"], float)
    inside = np.isfinite(ds) & np.isfinite(phi) & (phi >= phi_share * c0)
    peak_ok = None
    if inside.any():
        iz, _ = np.unravel_index(np.argmax(np.where(inside, ds, -np.inf)), ds.shape)
        peak_ok = bool(H + Zrel[iz] <= deep_Z_top + 0.5 * cell)
    q, q_se = np.asarray(w["q"], float), np.asarray(w.get("q_se", np.full_like(w["q"], np.nan)), float)
    flux = None
    if np.isfinite(q).any():
        i = int(np.nanargmax(q))
        flux = float(q[i] / q_se[i]) if np.isfinite(q_se[i]) and q_se[i] > 0 else None
    reasons = []
    if on_floor > GATE_FLOOR_SHARE:
        reasons.append(f"base on the sampling floor at {on_floor:.0%} of {n} stations")
    if v0 < GATE_V0_SHARE:
        reasons.append(f"V0 extrapolated at the base of {1 - v0:.0%} of the stations")
    if peak_ok is False:
        reasons.append("the peak of |V - V0| lies where V0 is extrapolated")
    if flux is None:
        reasons.append("the lateral flux's noise is unknown (a fields.h5 without window errors)")
    elif flux < GATE_FLUX_SIGMAS:
        reasons.append(f"lateral flux within its noise ({flux:.1f} s.e.)")
    return Gate(not reasons, "; ".join(reasons) or "layer", n, on_floor, v0, peak_ok, flux)


def _line_angle(X, Zs, se, mask):
    """The angle (deg) of a line through the surface columns ``mask``, weighted by their
    errors ``se`` when every one is finite and positive (else by the residuals' scatter),
    with its standard error; NaN with fewer than 3 columns."""
    if mask.sum() < 3:
        return float("nan"), float("nan")
    s = se[mask]
    weighted = bool(np.all(np.isfinite(s) & (s > 0)))
    w = 1 / s ** 2 if weighted else np.ones(mask.sum())
    A = np.column_stack([X[mask], np.ones(mask.sum())])
    cov = np.linalg.inv(A.T @ (w[:, None] * A))
    p = cov @ A.T @ (w * Zs[mask])
    if not weighted:
        r = Zs[mask] - A @ p
        cov = cov * float(np.sum(r ** 2) / max(mask.sum() - 2, 1))
    return math.degrees(math.atan(-p[0])), math.degrees(math.sqrt(cov[0, 0]) / (1 + p[0] ** 2))


def _surface(X, Zs, Zs_se, exclude):
    X, Zs = np.asarray(X, float), np.asarray(Zs, float)
    se = np.asarray(Zs_se, float) if Zs_se is not None else np.full_like(Zs, np.nan)
    ok = np.isfinite(Zs) & (X > X[0] + exclude) & (X < X[-1] - exclude)
    return X, Zs, se, ok


def half_angles(X, Zs, Zs_se, exclude):
    """The surface angle (deg) of the far half (X < -L/2) and the orifice half, each by a
    weighted line through the surface columns (Zs_se, the block errors; columns within
    ``exclude`` of a wall left out), with its standard error."""
    X, Zs, se, ok = _surface(X, Zs, Zs_se, exclude)
    cell = X[1] - X[0]
    mid = X[0] - 0.5 * cell + 0.5 * (X[-1] - X[0] + cell)   # X = -L/2
    return {"far": _line_angle(X, Zs, se, ok & (X < mid)), "orifice": _line_angle(X, Zs, se, ok & (X >= mid))}


def surface_angle_se(X, Zs, Zs_se, exclude):
    """The whole surface's angle (deg) by a weighted line through the columns, with its
    standard error (as half_angles, over the full width)."""
    X, Zs, se, ok = _surface(X, Zs, Zs_se, exclude)
    return _line_angle(X, Zs, se, ok)


def unsteadiness(wins, X, Zrel, D) -> list[dict]:
    """Per window: the rms over the columns of the surface's rate of change in the
    descending frame, dZs/dt by central differences of the windows' surfaces (one-sided at
    the ends), with its error from the surfaces' block errors; the rms of the excess
    subsidence W - W-bar BELOW_SURFACE_D grains below the surface; their ratio with its
    error (from the rate's)."""
    out = []
    t = [0.5 * (float(w["attrs"]["t0"]) + float(w["attrs"]["t1"])) for w in wins]
    for i, w in enumerate(wins):
        lo, hi = max(i - 1, 0), min(i + 1, len(wins) - 1)
        if hi == lo:
            out.append({"ratio": None, "ratio_se": None})
            continue
        z1, z0 = np.asarray(wins[hi]["Zs"], float), np.asarray(wins[lo]["Zs"], float)
        s1 = np.asarray(wins[hi].get("Zs_se", np.full_like(z1, np.nan)), float)
        s0 = np.asarray(wins[lo].get("Zs_se", np.full_like(z0, np.nan)), float)
        dt = t[hi] - t[lo]
        ok = np.isfinite(z1) & np.isfinite(z0)
        rate = (z1 - z0)[ok] / dt
        rate_se = np.hypot(s1, s0)[ok] / dt
        Zs = np.asarray(w["Zs"], float)
        W = np.asarray(w["W"], float)
        sub = []
        for c in np.flatnonzero(np.isfinite(Zs)):
            zq = Zs[c] - BELOW_SURFACE_D * D
            col = W[:, c]
            good = np.isfinite(col)
            if good.sum() >= 2 and Zrel[good][0] <= zq <= Zrel[good][-1]:
                sub.append(np.interp(zq, Zrel[good], col[good]))
        if len(sub) < 3 or ok.sum() < 3:
            out.append({"ratio": None, "ratio_se": None})
            continue
        sub = np.asarray(sub)
        forcing = float(np.sqrt(np.mean((sub - sub.mean()) ** 2)))
        num = float(np.sqrt(np.mean(rate ** 2)))
        # rms of a noisy rate is biased up by its noise: the bias removed in quadrature
        noise = float(np.sqrt(np.nanmean(rate_se ** 2))) if np.isfinite(rate_se).any() else float("nan")
        num_c = math.sqrt(max(num ** 2 - (noise ** 2 if np.isfinite(noise) else 0.0), 0.0))
        ratio = num_c / forcing if forcing > 0 else None
        ratio_se = noise / forcing if forcing > 0 and np.isfinite(noise) else None
        out.append({"surface_rate_rms": num_c, "surface_rate_noise": noise, "forcing_rms": forcing,
                    "ratio": ratio, "ratio_se": ratio_se})
    return out


def quasi_steady(u: dict) -> bool:
    """A window whose unsteadiness ratio lies below QUASI_STEADY_MAX (by more than its
    error counts only as below: ratio + 2 s.e. below the threshold is not required, the
    ratio itself is)."""
    return u.get("ratio") is not None and u["ratio"] < QUASI_STEADY_MAX


def residual_trends(drawdown, residuals: dict) -> dict:
    """The trend against the drawdown (per L) of each DEM - model residual, each a list of
    (value, se) per window, by a weighted line: slope, its error, and whether it departs
    from zero by more than 2 s.e. (model.stats.significant)."""
    x = np.asarray(drawdown, float)
    out = {}
    for name, vals in residuals.items():
        v = np.array([a for a, _ in vals], float)
        s = np.array([b for _, b in vals], float)
        ok = np.isfinite(v) & np.isfinite(s) & (s > 0)
        if ok.sum() < 3 or np.ptp(x[ok]) == 0:
            out[name] = {"slope": None, "slope_se": None, "significant": None, "windows": int(ok.sum())}
            continue
        w = 1 / s[ok] ** 2
        A = np.column_stack([x[ok], np.ones(ok.sum())])
        cov = np.linalg.inv(A.T @ (w[:, None] * A))
        p = cov @ A.T @ (w * v[ok])
        r = v[ok] - A @ p
        chi2_dof = float(np.sum(w * r ** 2) / max(ok.sum() - 2, 1))
        # residuals scattering beyond their errors widen the slope's error (never narrow it)
        se = math.sqrt(cov[0, 0] * max(1.0, chi2_dof))
        out[name] = {"slope": float(p[0]), "slope_se": se, "significant": stats.significant(p[0], se),
                     "chi2_dof": chi2_dof, "windows": int(ok.sum())}
    return out


def smooth_discharge(xhat, q, q_se=None):
    """A smooth q(x^) through the DEM stations, vanishing at both walls:
    q = (1/4 - x^2) (a0 + a1 x + a2 x^2 + a3 x^3), weighted by the stations' errors."""
    x, q = np.asarray(xhat, float), np.asarray(q, float)
    ok = np.isfinite(q) & (np.abs(x) < 0.5)
    w = np.ones(ok.sum())
    if q_se is not None:
        s = np.asarray(q_se, float)[ok]
        if np.all(np.isfinite(s) & (s > 0)):
            w = 1 / s ** 2
    base = 0.25 - x[ok] ** 2
    A = np.column_stack([base * x[ok] ** k for k in range(4)])
    c = np.linalg.lstsq(A * np.sqrt(w)[:, None], q[ok] * np.sqrt(w), rcond=None)[0]
    return lambda xx: (0.25 - np.asarray(xx) ** 2) * sum(c[k] * np.asarray(xx) ** k for k in range(4))
