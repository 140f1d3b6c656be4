"""The avalanching layer of one run against the paper's layer model (sections 2.2-2.3):
the model's profiles and surface angle at the DEM's descent windows, the closures chi and
mu_w fitted as a check, the layer's momentum balance closure by closure, the mobilised
wall friction, the local mu(I) inside the layer and the stationarity of every quantity
across the windows. Computes and returns only; scripts/fit.py writes fit.json.

``F`` is a run's fields.h5 as analysis.fields_io.load_fields returns it."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import fields as fl
from analysis import layer_gate, stationarity
from analysis.results import UNSET, Result, quantity
from analysis.scoring import nrms
from model import avalanche, scales, stats

CALIBRATION_DIR = Path(__file__).resolve().parent.parent / "dem_cases" / "calibration"

# the layer's cells in a descent window: inside the edges the layer's depth h(x) is
# measured between (analysis.fields: |V - V0| above LAYER_SPEED_SHARE of its peak, the
# solid fraction above SURFACE_PHI_SHARE of the packed bed's c0)
LAYER_SPEED_SHARE = fl.LAYER_SPEED_SHARE
SURFACE_PHI_SHARE = fl.SURFACE_PHI_SHARE


# the no-tuning prediction matches when, in the mean over the verdict windows, the model's
# surface angle and its k_max each lie within 2 s.e. of the DEM's (model.stats.consistent;
# errors from the windows' blocks of frames): layer_verdict


# the descent windows compared: the model's tilted line clear of the orifice by this many D
WINDOW_MARGIN_D = 2.0


def window_applies(H, L, alpha, D) -> bool:
    """Whether a descent window at mean height H is compared with the model: above the
    model's lowest height (model.avalanche.lowest_height) by WINDOW_MARGIN_D grains."""
    return H > avalanche.lowest_height(L, alpha) + WINDOW_MARGIN_D * D


def windows(fields) -> list[dict]:
    """The descent windows of fields.h5 (``surface/window_NN``), in order."""
    s = fields.get("surface", {})
    return [s[k] for k in sorted(s) if k.startswith("window_")]


def layer_cells(w, c0) -> np.ndarray:
    """The avalanching layer's cells in a descent window: |V - V0| above LAYER_SPEED_SHARE
    of its peak and a solid fraction above SURFACE_PHI_SHARE of the packed bed's ``c0``,
    the edges its depth h(x) is measured between (none when the window has no finite
    |V - V0|)."""
    ds = w.get("dspeed")
    if ds is None or not np.isfinite(ds).any():
        return np.zeros(np.shape(w["phi"]), bool)
    with np.errstate(invalid="ignore"):
        return (ds > LAYER_SPEED_SHARE * np.nanmax(ds)) & (w["phi"] > SURFACE_PHI_SHARE * c0)


def wall_slip_speed(deep):
    """The grains' speed at the front wall (the deep front layer's), else the gap average."""
    return deep["front"]["speed"] if "front" in deep and "speed" in deep["front"] else deep["speed"]


def layer_model(L, K, Q, B, D, mu_w, mu0, chi):
    return avalanche.AvalancheModel(L=L, K=K, Q=Q, B=B, D=D, mu_w=mu_w, mu0=mu0, chi=chi)


def model_profiles(m, win):
    """Model q(x) and k(x) at the DEM stations of one descent window."""
    sol = m.solve(float(win["attrs"]["H"]))
    d = m.dimensional(sol)
    x = win["x"]
    return (np.interp(x, d["x"], d["q"]), np.interp(x, d["x"], d["k"]), d)


def model_surface_angle(m, d):
    """The model's mean surface angle (rad): the tilted base line at alpha = atan(mu0) plus
    the mean slope of its free surface z~(x) over the middle 80 % of the line."""
    x, z = d["x"], d["z"]
    mid = np.abs(x) < 0.4 * m.ell
    return m.alpha - math.atan(np.polyfit(x[mid], z[mid], 1)[0])


def fit_chi(L, K, Q, B, D, mu_w, mu0, wins):
    """chi and mu_w of the layer model fitted together to what the layer's closures set,
    its depth h(x) and its surface slope, over the descent windows (mu0 held): weighted
    least squares on log chi and log mu_w, each window's h(x) at the DEM stations scaled
    by its mean depth, each window's surface angle by 1 deg (about its window-to-window
    scatter in a stationary run). The standard errors come from the Jacobian at the
    optimum, scaled by the residuals (sqrt of chi^2/dof when above 1); a parameter driven
    to its bound (chi in [0.02, 50], mu_w in [0.01, 2]) is named in ``at_bound`` and its
    error is then not meaningful. Returns a dict."""
    from scipy.optimize import least_squares

    def resid(p):
        m = layer_model(L, K, Q, B, D, math.exp(p[1]), mu0, math.exp(p[0]))
        r = []
        for w in wins:
            sol = m.solve(float(w["attrs"]["H"]))
            d = m.dimensional(sol)
            hd = np.asarray(w["h"], float)
            ok = hd > 0
            hm = np.interp(np.asarray(w["x"])[ok], d["x"], d["h"])
            r.append((hm - hd[ok]) / max(np.mean(hd[ok]), 1e-12) / math.sqrt(max(ok.sum(), 1)))
            r.append([(model_surface_angle(m, d) - float(w["attrs"]["alpha"])) / math.radians(1.0)])
        return np.concatenate(r)
    p0 = np.log([1.0, mu_w])
    res = least_squares(resid, p0, bounds=(np.log([0.02, 0.01]), np.log([50.0, 2.0])),
                        x_scale=1.0, diff_step=1e-3)
    J = res.jac
    dof = max(len(res.fun) - 2, 1)
    s2 = max(float(np.sum(res.fun ** 2)) / dof, 1.0)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        se = np.sqrt(np.diag(cov))
    except np.linalg.LinAlgError:
        se = np.array([np.nan, np.nan])
    chi, mw = float(math.exp(res.x[0])), float(math.exp(res.x[1]))
    at_bound = [name for name, v, lo, hi in (("chi", chi, 0.02, 50.0), ("mu_w", mw, 0.01, 2.0))
                if v < 1.02 * lo or v > hi / 1.02]
    out = {"chi": chi, "chi_se": chi * float(se[0]), "mu_w": mw, "mu_w_se": mw * float(se[1]),
           "at_bound": at_bound, "chi_optimum": chi, "mu_w_optimum": mw}
    # a parameter at the optimiser's bound is not a measurement: no value, no error
    for name in at_bound:
        out[name] = out[f"{name}_se"] = None
    return {**out,
            "mu0_held": mu0, "chi2_dof": float(np.sum(res.fun ** 2)) / dof,
            "fitted_to": "h(x) and the surface angle of each descent window (mu0 held)"}


def _material_key(mat: dict) -> dict:
    """A material's parameters without the grain diameter: mu(I), with I = gamma-dot D /
    (P / rho_s)^1/2, and the wall friction are dimensionless, and for grains this stiff
    (E / (rho_s g D) ~ 1e6) they depend on the size only through I (GDR MiDi 2004), so
    one calibration serves every D of the material."""
    grains = {k: v for k, v in mat["grains"].items() if k != "diameter"}
    return _rounded({**mat, "grains": grains})


def _rounded(v):
    """Numbers to 12 significant digits: a case's friction = 0.685 is the search's
    0.6849999999999999 (the material is the same; the float is the optimiser's)."""
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, float) and math.isfinite(v) and v != 0.0:
        return float(f"{v:.12g}")
    return v


def calibration_for_case(case):
    """The committed calibration (dem_cases/calibration/*.json) of this case's material
    (its parameters equal but for the grain diameter), or (None, None)."""
    mat = {"grains": case["params"]["grains"], "contact": case["params"]["contact"],
           "timestep_fraction": case["params"]["numerics"]["timestep_fraction"]}
    for path in sorted(CALIBRATION_DIR.glob("*.json")):
        cal = json.loads(path.read_text())
        if "material_parameters" in cal and _material_key(cal["material_parameters"]) == _material_key(mat):
            return cal, str(path.relative_to(CALIBRATION_DIR.parent.parent))
    return None, None


def calibrated_mu_w(cal: dict, gap_D: float) -> tuple[float, str]:
    """The wall friction of a calibration for a silo of gap B = gap_D grain diameters: the
    friction mobilised along the flow in the confined chute of the nearest gap (the walls
    mobilise it where it acts), else the calibration's single mu_w."""
    conf = cal.get("mu_w_confined") or []
    if conf:
        w = min(conf, key=lambda c: abs(math.log(c["gap_D"] / gap_D)))
        return float(w["mu_along"]), f"confined chute at B = {w['gap_D']:g} D"
    return float(cal["mu_w"]), "calibration mu_w"


def window_stationarity(F, cand, lm, L, D) -> stationarity.WindowStationarity:
    """analysis.stationarity on the descent windows ``cand``: the layer's closures from the
    momentum balance (``lm``, per window), its mean depth, the peak of k(x) and the surface
    angle, each against the drawdown since the opening (in L)."""
    H0 = float(np.asarray(F["timeseries"]["H"])[0])
    n = len(cand)
    dd = [(H0 - float(w["attrs"]["H"])) / L for w in cand]
    q = {"surface_angle_deg": [math.degrees(float(w["attrs"]["alpha"])) for w in cand],
         "layer_depth_over_D": [float(np.nanmean(w["h"])) / D if np.any(np.isfinite(w["h"])) else float("nan")
                                for w in cand],
         "k_max": [float(np.nanmax(w["k"])) if np.any(np.isfinite(w["k"])) else float("nan") for w in cand]}
    if lm:
        for k in ("mu_base", "wall_share", "wall_mu_mobilised", "flux_share"):
            v = [float("nan")] * n
            for r in lm.windows:
                v[r["window"]] = r[k]
            q[k] = v
    return stationarity.windows_stationarity(dd, q)


@dataclass
class LayerRheology(Result):
    """The layer's local mu(I) (layer_rheology): the cells measured, the quartiles of mu in
    bins of I (``by_I``: I_range, median, q1, q3, cells and, with a calibration, its
    mu(I) at the bin's geometric centre), every cell's I and mu, and the calibration's
    mu_s, mu_2 and I0 (None without one)."""
    cells: int = quantity("layer cells with a measured mu and I", fmt="d")
    by_I: list = quantity()
    I: list = quantity()
    mu: list = quantity()
    calibration: dict | None = quantity()


def layer_rheology(F, rho_s, D, L, c0, cal=None) -> LayerRheology | None:
    """The local friction coefficient against the inertia number inside the avalanching
    layer (fields from output.stresses), the closure (2.14) of the layer model measured
    where it acts. Per descent window, in the frame of the measured surface slope alpha
    (downslope t = (cos a, -sin a) towards the orifice wall, normal n = (sin a, cos a)):
    mu = |t.sigma.n| / n.sigma.n, I = |d u_t / d n| D / (n.sigma.n / rho_s)^1/2, with u_t
    the downslope velocity and the derivative by central differences on the window grid.
    Cells: the layer's (layer_cells), 2 D clear of the side walls. Medians and quartiles
    of mu in bins of I, and the calibration's mu(I)."""
    out_I, out_mu = [], []
    for w in windows(F):
        if "sigma_xz" not in w or "dspeed" not in w:
            continue
        a = float(w["attrs"]["alpha"])
        if not np.isfinite(a):
            continue
        ca, sa = math.cos(a), math.sin(a)
        _, stn, snn = fl.tilted_stress(w["sigma_xx"], w["sigma_zz"], w["sigma_xz"], a)
        ut = w["U"] * ca - w["W"] * sa
        X, Z = F["surface"]["X"], F["surface"]["Zrel"]
        dz, dx = np.gradient(ut, Z, X)
        rate = np.abs(sa * dx + ca * dz)
        xx = np.broadcast_to(X[None, :], ut.shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = (layer_cells(w, c0) & (snn > 0) & np.isfinite(stn)
                 & np.isfinite(rate) & (xx > -L + 2 * D) & (xx < -2 * D))
            I = rate * D / np.sqrt(snn / rho_s)
            mu = np.abs(stn) / snn
        out_I.append(I[m])
        out_mu.append(mu[m])
    if not out_I:
        return None
    I, mu = np.concatenate(out_I), np.concatenate(out_mu)
    ok = np.isfinite(I) & np.isfinite(mu) & (I > 0)
    I, mu = I[ok], mu[ok]
    if I.size < 10:
        return None
    edges = np.logspace(np.log10(max(I.min(), 1e-4)), np.log10(I.max()), 7)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        q = _quartiles(mu[(I >= lo) & (I <= hi)])
        if q:
            Ic = float(np.sqrt(lo * hi))
            b = {"I_range": [float(lo), float(hi)], **q}
            if cal:
                b["mu_calibration"] = float(scales.mu_of_inertia(Ic, cal["mu_s"], cal["mu_2"], cal["I0"]))
            bins.append(b)
    return LayerRheology(cells=int(I.size), by_I=bins, I=I.tolist(), mu=mu.tolist(),
                         calibration=({k: cal[k] for k in ("mu_s", "mu_2", "I0")} if cal else None))


ANGLE_TOLERANCE_DEG = fl.ANGLE_TOLERANCE_DEG


def stationary_windows(alphas_rad) -> dict:
    """The stationarity test of the descent windows: the surface has stopped changing from
    the first window whose angle and every later one's lie within ANGLE_TOLERANCE_DEG of
    their median, over three windows or more (two windows 3 deg apart would each lie within
    1.5 deg of their median). ``first`` is None when no such stretch exists. The verdicts
    rest on window_stationarity, which tests every quantity for a trend."""
    a = np.degrees(np.asarray(alphas_rad, float))
    first = fl.stationary_from(a, ANGLE_TOLERANCE_DEG, min_tail=3)
    return {"angles_deg": a.tolist(), "tolerance_deg": ANGLE_TOLERANCE_DEG, "first": first,
            "stationary": first is not None}


def _quartiles(v):
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "cells": int(v.size)}


@dataclass
class WallFriction(Result):
    """The mobilised wall friction (wall_friction_summary): the assumed contact value, the
    quartiles of |tau_w| / sigma_n in the deep flow, binned by the slip speed (where 20
    cells or more have one) and in the avalanching layer (where the windows measure it)."""
    assumed: float = quantity("sphere-wall contact friction")
    deep: dict | None = quantity()
    by_slip_speed: list = quantity(default=UNSET)
    layer: dict = quantity(default=UNSET)


def wall_friction_summary(F, mu_w_assumed, c0) -> WallFriction | None:
    """The wall friction the grains mobilise (fields from output.stresses): |tau_w| /
    sigma_n of the front and back walls, in the deep flow (cells with a measurable normal
    stress) and in the avalanching layer of each descent window (its cells, layer_cells),
    against the assumed contact value. Also binned by the slip speed (the deep front
    layer's speed)."""
    deep = F["deep"]
    if "wall_mu" not in deep:
        return None
    mu, sn = deep["wall_mu"], deep["wall_sn"]
    ok = np.isfinite(mu) & (sn > 0)
    out = WallFriction(assumed=float(mu_w_assumed), deep=_quartiles(mu[ok]))
    slip = wall_slip_speed(deep)
    okb = ok & np.isfinite(slip) & (slip > 0)
    if okb.sum() >= 20:
        edges = np.percentile(slip[okb], np.linspace(0, 100, 7))
        out.by_slip_speed = [
            {"slip_speed_range": [float(a), float(b)], **(_quartiles(mu[okb][(slip[okb] >= a) & (slip[okb] <= b)]) or {})}
            for a, b in zip(edges[:-1], edges[1:])]
    layer = []
    for w in windows(F):
        if "wall_mu" not in w:
            continue
        m = layer_cells(w, c0) & np.isfinite(w["wall_mu"]) & (w["wall_sn"] > 0)
        layer.append(w["wall_mu"][m])
    if layer:
        out.layer = _quartiles(np.concatenate(layer))
    return out


@dataclass
class LayerMomentum(Result):
    """The layer's momentum balance over the descent windows used: per window (``windows``)
    and as means with their standard errors across windows (``mean``: name -> {"mean",
    "se"}), the model's closures, the measured and the inertialess model slope, each
    closure's departure (``closure_gaps``), the largest of them, and the verdict (that
    largest departure, or None when no window is stationary)."""
    windows: list
    mean: dict
    mu0_model: float
    mu_w_model: float
    slope_model_inertialess: float
    slope_measured: float
    closure_gaps: dict
    largest_gap: str
    closure_verdict: str | None = None


def layer_momentum(F, use, rho_s, B, L, D, mu_w, mu0) -> LayerMomentum | None:
    """The layer's downslope momentum balance (2.21) from DEM terms in each descent window
    used (``analysis.fields.layer_momentum_balance``), over the stations 2 D clear of the
    side walls (the whole column, base to surface), and each closure of (2.28) tested on
    its own. Dividing every term by the
    hydrostatic overburden rho_s g cos(a) Phi on the base (Phi the column's solid depth)
    splits the measured slope: tan(a) = G / overburden =
        mu_base r_base    (basal friction: -T_b / sigma_nn,b, times sigma_nn,b / overburden)
      + wall              (-F_w / overburden: the walls' share)
      + flux              (momentum-flux gradient and moving base: inertia and sigma_tt)
      - residual / overburden.
    The model's closures are mu_base = mu0 with r_base = 1 (a hydrostatic base), and
    F_w = -(2 mu_w / B) times the overburden integrated over the layer, i.e. a wall normal
    stress equal to the hydrostatic overburden (ratio 1) mobilising mu_w. Means over the
    windows with the standard error of the mean across them (the windows are disjoint
    stretches of the run)."""
    per = []
    for i, w in enumerate(use):
        if "sigma_xz" not in w or "h" not in w:
            continue
        a = float(w["attrs"]["alpha"])
        if not np.isfinite(a):
            continue
        fields = {k: w[k] for k in ("phi", "U", "W", "sigma_xx", "sigma_zz", "sigma_xz",
                                    "wall_tx", "wall_tz", "wall_sn")}
        def balance(h):
            return fl.layer_momentum_balance(F["surface"]["X"], F["surface"]["Zrel"], fields, a, -L / 2,
                                             0.0, w["x"], w["zsurf"], h, rho_s, B,
                                             hdot=float(F["attrs"]["Hdot"]))
        h = np.asarray(w["h"], float)
        b = balance(h)
        xs = np.asarray(w["x"])
        # stations whose whole column, base to surface, lies 2 D clear of the side walls
        zsf = np.asarray(w["zsurf"], float)
        x_top = -L / 2 + xs * math.cos(a) + zsf * math.sin(a)
        x_base = x_top - h * math.sin(a)
        with np.errstate(invalid="ignore"):
            m = ((np.minimum(x_top, x_base) > -L + 2 * D) & (np.maximum(x_top, x_base) < -2 * D)
                 & np.isfinite(b["residual"]) & (b["overburden"] > 0))
        if m.sum() < 3:
            continue
        # where the base is put matters for the basal friction: the same with the base one
        # D deeper and one D shallower (stations keeping a layer)
        mu_shift = []
        for dh in (D, -D):
            bs = balance(np.where(h + dh > 0.5 * D, h + dh, 0.0))
            ms = m & np.isfinite(bs["T_b"]) & (bs["sigma_nn_b"] > 0)
            mu_shift.append(float(-np.sum(bs["T_b"][ms]) / np.sum(bs["sigma_nn_b"][ms])) if ms.sum() >= 3
                            else float("nan"))
        S = {k: float(np.sum(b[k][m])) for k in ("G", "F_w", "T_b", "dM_dx", "dMk_dx", "leibniz",
                                                    "residual", "sigma_nn_b", "overburden",
                                                    "wall_sn_int", "overburden_int")}
        ob = S["overburden"]
        per.append({
            "window": i, "stations": int(m.sum()),   # index among the windows given
            "tan_alpha": math.tan(a), "G_over_ob": S["G"] / ob,
            "mu_base": -S["T_b"] / S["sigma_nn_b"], "r_base": S["sigma_nn_b"] / ob,
            "mu_base_deeper_by_D": mu_shift[0], "mu_base_shallower_by_D": mu_shift[1],
            "base_share": -S["T_b"] / ob, "wall_share": -S["F_w"] / ob,
            "flux_share": (S["dM_dx"] + S["leibniz"]) / ob, "inertia_share": S["dMk_dx"] / ob,
            "residual_share": S["residual"] / ob, "residual_over_G": S["residual"] / S["G"],
            "wall_normal_ratio": S["wall_sn_int"] / S["overburden_int"],
            "wall_mu_mobilised": -S["F_w"] / (2.0 / B * S["wall_sn_int"]) if S["wall_sn_int"] > 0 else float("nan"),
            "wall_share_model": 2.0 * mu_w / B * S["overburden_int"] / ob,
            "G_Pa": S["G"] / m.sum(), "F_w_Pa": S["F_w"] / m.sum(), "T_b_Pa": S["T_b"] / m.sum(),
            "flux_Pa": (S["dM_dx"] + S["leibniz"]) / m.sum(), "residual_Pa": S["residual"] / m.sum(),
        })
    if not per:
        return None
    keys = [k for k in per[0] if k not in ("window", "stations")]
    mean = {}
    for k in keys:
        v = np.array([p[k] for p in per], float)
        v = v[np.isfinite(v)]
        mean[k] = {"mean": float(v.mean()) if v.size else float("nan"),
                   "se": float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan")}
    # the closure that accounts for the gap between the measured slope and the model's
    # inertialess slope mu0 + wall_share_model: each term's departure from its closure
    gaps = {"base": mean["base_share"]["mean"] - mu0,
            "wall": mean["wall_share"]["mean"] - mean["wall_share_model"]["mean"],
            "flux": mean["flux_share"]["mean"], "residual": -mean["residual_share"]["mean"]}
    return LayerMomentum(windows=per, mean=mean, mu0_model=mu0, mu_w_model=mu_w,
                         slope_model_inertialess=mu0 + mean["wall_share_model"]["mean"],
                         slope_measured=mean["tan_alpha"]["mean"], closure_gaps=gaps,
                         largest_gap=max(gaps, key=lambda k: abs(gaps[k])))


@dataclass
class Avalanche(Result):
    """The layer model against the DEM layer (fit.json's ``avalanche``): the closures the
    model used and where each came from, the windows compared, the no-tuning prediction's
    two numbers (surface angle and k_max, model against DEM) and its verdict, the model's
    scales, and the NRMS of q and k. Only ``status`` is set when no layer is compared; a
    field left UNSET is not written, and ``prediction_matches`` is None (null) when no
    window is stationary, so no verdict."""
    status: str = quantity("avalanche comparison", default=UNSET)
    mu_w: float = quantity("mu_w of the layer model", fmt=".4f", default=UNSET)
    mu_w_source: str = quantity(default=UNSET)
    mu0: float = quantity("mu0 of the layer model", fmt=".4f", default=UNSET)
    mu0_source: str = quantity(default=UNSET)
    stationarity: dict = quantity(default=UNSET)
    windows_used: int = quantity("descent windows used", fmt="d", default=UNSET)
    verdict_windows: str = quantity("windows the verdicts rest on", default=UNSET)
    chi: float = quantity("chi of the layer model", fmt=".3g", default=UNSET)
    chi_source: str = quantity(default=UNSET)
    chi_predicted: float = quantity("chi predicted by the calibration", fmt=".3g", default=UNSET)
    chi_predicted_se: float | None = quantity(json="chi_predicted_se", default=UNSET)
    mu0_fitted: float = quantity("tan(measured surface angle)", fmt=".4f", default=UNSET)
    chi_fitted: float | None = quantity("chi fitted with mu_w to h(x) and the surface angle", fmt=".3g",
                                        none="not determined (at the optimiser's bound)", default=UNSET)
    closure_fit: dict = quantity(default=UNSET)
    per_window: list = quantity(default=UNSET)
    angle_model_minus_dem_deg: float = quantity("surface angle, model - DEM, mean over the windows", "deg",
                                                fmt=".2f", default=UNSET)
    k_max_model_over_dem: float = quantity("k_max, model / DEM, mean over the windows", default=UNSET)
    depth_dem_over_model: float = quantity("layer depth, DEM / model, mean over the windows", default=UNSET)
    prediction_matches: bool | None = quantity("the layer prediction matches (verdict windows, 2 s.e.)",
                                               none="no verdict: no gated, quasi-steady window", default=UNSET)
    Qhat: float = quantity("Q^ (2.35)", default=UNSET)
    h_a: float = quantity("depth scale h_a", "mm", 1e3, default=UNSET)
    S_a: float = quantity("slope scale S_a", fmt=".4f", default=UNSET)
    I_max: float = quantity("I_max (3.3)", default=UNSET)
    nrms_q: float = quantity("NRMS q", default=UNSET)
    nrms_k: float = quantity("NRMS k", default=UNSET)
    nrms_q_flux: float = quantity("NRMS q from the total flux over the layer", default=UNSET)
    H_windows: list = quantity(default=UNSET)
    layer_depth_over_D: float = quantity("layer depth in grains (mean h / D of the windows used)", fmt=".1f",
                                         default=UNSET)
    gates: list = quantity(default=UNSET)                  # analysis.layer_gate per window
    windows_model: list = quantity(default=UNSET)          # the model's angle at every window's H
    gated_windows: list = quantity(default=UNSET)
    verdict_window_indices: list = quantity(default=UNSET)
    residual_trends: dict = quantity(default=UNSET)
    angle_model_minus_dem_se_deg: float = quantity(default=UNSET)
    k_max_model_over_dem_se: float = quantity(default=UNSET)


def layer_gates(F, wins, c0) -> list:
    """analysis.layer_gate.window_gate for each descent window of fields.h5."""
    deep = F["deep"]
    measured_rows = np.isfinite(np.asarray(deep["W"], float)).any(axis=1)
    ztop = float(np.asarray(deep["Z"])[measured_rows].max()) if measured_rows.any() else -np.inf
    X, Zrel = F["surface"]["X"], F["surface"]["Zrel"]
    return [layer_gate.window_gate(w, X, Zrel, ztop, c0, SURFACE_PHI_SHARE) for w in wins]


def _peak(v, se):
    v = np.asarray(v, float)
    if not np.isfinite(v).any():
        return float("nan"), float("nan")
    i = int(np.nanargmax(v))
    s = float(np.asarray(se, float)[i]) if se is not None else float("nan")
    return float(v[i]), s


def model_half_angles(m, d, H, L, D):
    """The model's surface angle (deg) over the far half and the orifice half, from its free
    surface z~(x) on the tilted line at alpha = atan(mu0), mapped to the silo frame."""
    a = m.alpha
    X = -L / 2 + d["x"] * math.cos(a) + d["z"] * math.sin(a)
    Z = H - d["x"] * math.sin(a) + d["z"] * math.cos(a)
    out = {}
    for name, sel in (("far", X < -L / 2), ("orifice", X >= -L / 2)):
        sel = sel & (X > -L + 2 * D) & (X < -2 * D)
        out[name] = math.degrees(math.atan(-np.polyfit(X[sel], Z[sel], 1)[0])) if sel.sum() >= 3 else float("nan")
    return out


def forced_prediction(m, w, alpha_dem):
    """The layer model driven by the DEM's own measured q(x) across the base of window ``w``
    (a smooth fit through its stations, zero at both walls), instead of the kinematic deep
    flow's: mean depth, k_max and surface angle at the DEM's stations."""
    ell_dem = float(np.ptp(w["x"]))
    xh = np.asarray(w["x"], float) / ell_dem
    qfun = layer_gate.smooth_discharge(xh, np.asarray(w["q"], float) / m.Q,
                                       np.asarray(w["q_se"], float) / m.Q if "q_se" in w else None)
    grid = np.linspace(-0.5, 0.5, 201)
    sol = m.solve_forced(grid, qfun(grid))
    d = m.dimensional(sol)
    xs = grid * m.ell
    h = np.interp(xh * m.ell, xs, d["h"], left=0.0, right=0.0)
    return {"depth_mean_model_dem_q": float(np.mean(h)), "k_max_model_dem_q": float(np.max(d["k"])),
            "angle_model_dem_q_deg": math.degrees(model_surface_angle(m, d)),
            "q_max_dem_q_fit": float(np.max(qfun(grid)) * m.Q)}


def verdict_windows(drawdown, residuals, steady) -> tuple[list[int], dict]:
    """Among the windows flagged ``steady`` (gated, quasi-steady), the verdict windows: the
    latest stretch over which no DEM - model residual trends against the drawdown beyond
    2 s.e. (the earliest window dropped while one does, down to 3 windows). Returns their
    indices and the trend test of the final stretch."""
    idx = [i for i, ok in enumerate(steady) if ok]
    while True:
        sub = {k: [v[i] for i in idx] for k, v in residuals.items()}
        trends = layer_gate.residual_trends([drawdown[i] for i in idx], sub)
        if not any(t["significant"] for t in trends.values()) or len(idx) <= 3:
            break
        idx = idx[1:]
    if any(t["significant"] for t in trends.values()):
        return [], trends
    return idx, trends


def layer_verdict(case, F, K, Q, B, D, L, c0) -> dict:
    """The layer's comparison for one run: the fit.json keys ``surface_angle_deg``,
    ``surface_angle_deg_windows`` and ``avalanche`` (an Avalanche) always, and
    ``layer_rheology``, ``window_stationarity`` and ``layer_momentum`` where the run has an
    avalanching layer, each as its JSON.

    Every window is first gated (analysis.layer_gate.window_gate: a layer exists there);
    means, fits and closures use gated windows only. Each gated window gets the model's
    prediction (driven by the kinematic deep flow, and by the DEM's own q across the base),
    its DEM - model residuals with their block errors, and its unsteadiness ratio. The
    verdict windows are the gated, quasi-steady ones whose residuals show no trend
    (verdict_windows); none gives no verdict. The raw quantities' trends
    (window_stationarity) are reported as numbers, not used as a gate."""
    p = case["params"]
    c = p["contact"]
    out = {}
    wins = [w for w in windows(F) if "k" in w]
    alphas = [float(w["attrs"]["alpha"]) for w in wins if np.isfinite(w["attrs"]["alpha"])]
    out["surface_angle_deg"] = float(np.degrees(np.mean(alphas))) if alphas else float("nan")
    out["surface_angle_deg_windows"] = [float(np.degrees(a)) for a in alphas]
    dr = p["drain"]
    if dr.get("recirculate") and dr.get("reinsert", "rain") == "rain":
        # grains re-inserted above the surface rain onto the layer: not the paper's layer
        out["avalanche"] = Avalanche(status="recirculating drain: the re-inserted grains rain onto the "
                                            "layer, so it is not compared (deep flow only)").to_json()
        return out
    if not wins or not alphas:
        out["avalanche"] = Avalanche(status="no descent window with a layer profile").to_json()
        return out
    X, Zrel = F["surface"]["X"], F["surface"]["Zrel"]
    gates = layer_gates(F, wins, c0)
    unst = layer_gate.unsteadiness(wins, X, Zrel, D)
    gated = [w for w, g in zip(wins, gates) if g.has_layer]
    table = [{"window": i, "H": float(w["attrs"]["H"]), **g.to_json(), "unsteadiness": u}
             for i, (w, g, u) in enumerate(zip(wins, gates, unst))]
    av = Avalanche(gates=table, gated_windows=[i for i, g in enumerate(gates) if g.has_layer])
    if not gated:
        av.status = "no descent window has a layer (analysis.layer_gate): no comparison"
        av.windows_used = 0
        out["avalanche"] = av.to_json()
        return out
    g_alpha = [float(w["attrs"]["alpha"]) for w in gated]
    mu_w = c["wall_friction"]
    mu0 = math.tan(float(np.mean(g_alpha)))
    alpha = math.atan(mu0)
    av.mu_w, av.mu_w_source = mu_w, "case contact.wall_friction"
    av.mu0, av.mu0_source = mu0, "tan(mean surface angle of the gated windows)"
    cand_i = [i for i, w in enumerate(wins) if gates[i].has_layer
              and window_applies(float(w["attrs"]["H"]), L, alpha, D)]
    cand = [wins[i] for i in cand_i]
    av.stationarity = stationary_windows([float(w["attrs"]["alpha"]) for w in cand])
    if not cand:
        av.status = "every gated window too close to the orifice for the tilted line"
        av.windows_used = 0
        out["avalanche"] = av.to_json()
        return out
    cal, cal_path = calibration_for_case(case)
    rheo = layer_rheology({**F, "surface": {**{k: v for k, v in F["surface"].items()
                                              if not k.startswith("window_")},
                                           **{f"window_{i:02d}": wins[i] for i in cand_i}}},
                          p["grains"]["density"], D, L, c0, cal)
    out["layer_rheology"] = rheo.to_json() if rheo is not None else None
    mu0_model = cal["mu0"] if cal else mu0
    mu_w_model = calibrated_mu_w(cal, B / D)[0] if cal and "mu_w" in cal else mu_w
    rho_s = p["grains"]["density"]
    # the raw quantities' trends over every window the tilted line allows (reported numbers,
    # not a gate); the closures there from the gated windows only
    every_i = [i for i, w in enumerate(wins) if window_applies(float(w["attrs"]["H"]), L, alpha, D)]
    lm_all = layer_momentum(F, [wins[i] if gates[i].has_layer else {"attrs": wins[i]["attrs"]} for i in every_i],
                            rho_s, B, L, D, mu_w_model, mu0_model)
    settled = window_stationarity(F, [wins[i] for i in every_i], lm_all, L, D)
    out["window_stationarity"] = settled.to_json()
    if cal:
        av.mu0, av.mu0_source, av.chi, av.chi_source = cal["mu0"], cal_path, cal["chi"], cal_path
        av.chi_predicted, av.chi_predicted_se, av.mu0_fitted = cal["chi"], cal.get("chi_se"), mu0
        if "mu_w" in cal:
            mw, where = calibrated_mu_w(cal, B / D)
            av.mu_w, av.mu_w_source = mw, f"{cal_path} ({where})"
    m_fit = None
    if not cal:
        fitted = fit_chi(L, K, Q, B, D, mu_w, mu0, cand)
        av.chi, av.mu_w, av.closure_fit = fitted["chi_optimum"], fitted["mu_w_optimum"], fitted
        av.chi_fitted = fitted["chi"]
        av.chi_source = "fitted with mu_w to h(x) and the surface angle of the gated windows (no calibration)"
        av.mu_w_source = "fitted with chi to h(x) and the surface angle of the gated windows (no calibration)"
    m = layer_model(L, K, Q, B, D, av.mu_w, av.mu0, av.chi)
    # the wall friction each gated window mobilises along the slope (layer_momentum)
    mobilised = {every_i[r["window"]]: r["wall_mu_mobilised"] for r in (lm_all.windows if lm_all else [])}
    H0 = float(np.asarray(F["timeseries"]["H"])[0])
    # the model's surface angle at every window's H (a description of the drawdown; the
    # comparison itself uses the gated windows)
    av.windows_model = []
    for i in every_i:
        w = wins[i]
        _, _, dm_i = model_profiles(m, w)
        av.windows_model.append({"window": i, "H": float(w["attrs"]["H"]), "has_layer": gates[i].has_layer,
                                 "angle_dem_deg": math.degrees(float(w["attrs"]["alpha"])),
                                 "angle_model_deg": math.degrees(model_surface_angle(m, dm_i))})
    per, resid = [], {"angle_far_deg": [], "angle_orifice_deg": [], "depth_ratio": [],
                      "q_max_ratio": [], "k_max_ratio": []}
    for i, w in zip(cand_i, cand):
        q_, k_, dm = model_profiles(m, w)
        Hw = float(w["attrs"]["H"])
        ang, ang_se = layer_gate.surface_angle_se(X, w["Zs"], w.get("Zs_se"), 2 * D)
        halves = layer_gate.half_angles(X, w["Zs"], w.get("Zs_se"), 2 * D)
        mh = model_half_angles(m, dm, Hw, L, D)
        k_dem, k_se = _peak(w["k"], w.get("k_se"))
        q_dem, q_se = _peak(w["q"], w.get("q_se"))
        h_mod = np.interp(w["x"], dm["x"], dm["h"], left=0.0, right=0.0)
        h_dem = float(np.nanmean(w["h"]))
        h_se = float(np.nanmean(w["h_se"])) if "h_se" in w else float("nan")
        row = {"window": i, "H": Hw, "Hhat": Hw * B / L ** 2, "drawdown_L": (H0 - Hw) / L,
               "angle_dem_deg": math.degrees(float(w["attrs"]["alpha"])), "angle_dem_se_deg": ang_se,
               "angle_model_deg": math.degrees(model_surface_angle(m, dm)),
               "angle_far_dem_deg": halves["far"][0], "angle_far_dem_se_deg": halves["far"][1],
               "angle_orifice_dem_deg": halves["orifice"][0], "angle_orifice_dem_se_deg": halves["orifice"][1],
               "angle_far_model_deg": mh["far"], "angle_orifice_model_deg": mh["orifice"],
               "k_max_dem": k_dem, "k_max_dem_se": k_se, "k_max_model": float(np.nanmax(k_)),
               "q_max_dem": q_dem, "q_max_dem_se": q_se, "q_max_model": float(np.nanmax(q_)),
               "depth_mean_dem": h_dem, "depth_mean_dem_se": h_se, "depth_mean_model": float(np.mean(h_mod)),
               "h_over_L": h_dem / L, "h_over_B": h_dem / B,
               "unsteadiness_ratio": unst[i].get("ratio"), "unsteadiness_ratio_se": unst[i].get("ratio_se"),
               "quasi_steady": layer_gate.quasi_steady(unst[i])}
        # transport below repose: the far half's angle against the material's repose angle
        # atan(mu_s) (the calibration's), and the share of the layer's discharge it carries
        xw, qw = np.asarray(w["x"], float), np.nan_to_num(np.asarray(w["q"], float))
        tot = float(np.trapezoid(np.clip(qw, 0, None), xw))
        row["q_far_share"] = float(np.trapezoid(np.clip(qw[xw <= 0], 0, None), xw[xw <= 0]) / tot) if tot > 0 else None
        if cal and "mu_s" in cal:
            rep = math.degrees(math.atan(cal["mu_s"]))
            row["repose_angle_deg"] = rep
            row["far_half_below_repose"] = bool(stats.significant(rep - halves["far"][0], halves["far"][1])
                                                and halves["far"][0] < rep)
        try:
            row.update(forced_prediction(m, w, float(w["attrs"]["alpha"])))
        except (ValueError, np.linalg.LinAlgError) as exc:
            row["forced_prediction"] = f"not solved: {exc}"
        # the closure inputs made explicit: the prediction with the wall friction of the
        # confined chute (the model's), the layer's own mobilised value in this window,
        # and the paper's tan 13.1 deg
        variants = {"model": av.mu_w, "paper_tan_13.1deg": math.tan(math.radians(13.1))}
        mob = mobilised.get(i)
        if mob is not None and np.isfinite(mob) and mob > 0:
            variants["mobilised_in_window"] = float(mob)
        row["mu_w_variants"] = {}
        for name, mw in variants.items():
            mv = layer_model(L, K, Q, B, D, mw, av.mu0, av.chi)
            qv, kv, dv = model_profiles(mv, w)
            hv = np.interp(w["x"], dv["x"], dv["h"], left=0.0, right=0.0)
            row["mu_w_variants"][name] = {"mu_w": float(mw), "angle_model_deg": math.degrees(model_surface_angle(mv, dv)),
                                          "k_max_model": float(np.nanmax(kv)), "depth_mean_model": float(np.mean(hv))}
        per.append(row)
        resid["angle_far_deg"].append((halves["far"][0] - mh["far"], halves["far"][1]))
        resid["angle_orifice_deg"].append((halves["orifice"][0] - mh["orifice"], halves["orifice"][1]))
        dmod = row["depth_mean_model"]
        resid["depth_ratio"].append((h_dem / dmod if dmod > 0 else float("nan"), h_se / dmod if dmod > 0 else float("nan")))
        resid["q_max_ratio"].append((q_dem / row["q_max_model"], q_se / row["q_max_model"]))
        resid["k_max_ratio"].append((k_dem / row["k_max_model"], k_se / row["k_max_model"]))
    dd = [r["drawdown_L"] for r in per]
    vidx, trends = verdict_windows(dd, resid, [r["quasi_steady"] for r in per])
    av.residual_trends = trends
    av.per_window = per
    use = [cand[i] for i in vidx] if vidx else cand
    av.windows_used = len(use)
    av.verdict_windows = ("none: no gated window is quasi-steady with trend-free residuals (no verdict)"
                          if not vidx else "windows " + ", ".join(str(cand_i[i]) for i in vidx))
    av.verdict_window_indices = [cand_i[i] for i in vidx]
    lm = layer_momentum(F, use, rho_s, B, L, D, mu_w_model, mu0_model)
    if lm is not None:
        lm.closure_verdict = lm.largest_gap if vidx else None
    out["layer_momentum"] = lm.to_json() if lm is not None else None
    if cal:
        fitted = fit_chi(L, K, Q, B, D, av.mu_w, av.mu0, use)
        av.chi_fitted, av.closure_fit = fitted["chi"], fitted
    sel = [per[i] for i in vidx] if vidx else per
    dang = np.array([x["angle_model_deg"] - x["angle_dem_deg"] for x in sel])
    dang_se = np.array([x["angle_dem_se_deg"] for x in sel])
    kr = np.array([x["k_max_model"] / x["k_max_dem"] for x in sel])
    kr_se = np.array([x["k_max_model"] * x["k_max_dem_se"] / x["k_max_dem"] ** 2 for x in sel])
    av.angle_model_minus_dem_deg = float(np.nanmean(dang))
    av.angle_model_minus_dem_se_deg = float(np.sqrt(np.nansum(dang_se ** 2)) / max(np.isfinite(dang_se).sum(), 1))
    av.k_max_model_over_dem = float(np.nanmean(kr))
    av.k_max_model_over_dem_se = float(np.sqrt(np.nansum(kr_se ** 2)) / max(np.isfinite(kr_se).sum(), 1))
    av.depth_dem_over_model = float(np.nanmean([x["depth_mean_dem"] / x["depth_mean_model"]
                                                if x["depth_mean_model"] > 0 else np.nan for x in sel]))
    # over the verdict windows only (None: none, so no verdict): the model's angle and
    # k_max each within 2 s.e. of the DEM's, errors from the windows' blocks
    av.prediction_matches = (bool(stats.consistent(av.angle_model_minus_dem_deg, 0.0, av.angle_model_minus_dem_se_deg)
                                  and stats.consistent(av.k_max_model_over_dem, 1.0, av.k_max_model_over_dem_se))
                             if vidx else None)
    av.Qhat, av.h_a, av.S_a = m.Qhat, m.h_a, m.S_a
    av.I_max = scales.max_inertia_number(Q, B, D, av.mu_w, av.mu0, av.chi, c0)
    prof = [model_profiles(m, w) for w in use]   # one solve per window
    qm = [p_[0] for p_ in prof]
    km = [p_[1] for p_ in prof]
    av.nrms_q = nrms(np.concatenate(qm), np.concatenate([w["q"] for w in use]))
    av.nrms_k = nrms(np.concatenate(km), np.concatenate([w["k"] for w in use]))
    av.nrms_q_flux = (nrms(np.concatenate(qm), np.concatenate([w["q_flux"] for w in use]))
                      if all("q_flux" in w for w in use) else float("nan"))
    av.H_windows = [float(w["attrs"]["H"]) for w in use]
    av.layer_depth_over_D = float(np.nanmean(np.concatenate([w["h"] for w in use]))) / D
    av.status = "ok"
    out["avalanche"] = av.to_json()
    return out
