"""Depth profiles of steady inclined flows and the mu(I) law (paper section 3, (3.1)).

Slabs of thickness dz across the periodic box, averaged over the sampled frames:
- solid fraction phi(z) = grain volume / slab volume (grain centres binned);
- mass-weighted velocity u(z) and the shear rate du/dz (central differences);
- stress, kinetic part from the velocity fluctuations about the slab's mean velocity,
  sigma^k_ab = sum m (v_a - <v_a>)(v_b - <v_b>) / V, and contact part from the per-grain
  virial of LIGGGHTS's ``compute stress/atom pair`` (each contact shared between its two
  grains), sigma^c_ab = -sum s_ab / V;
- pressure P = sigma_zz (normal stress), shear stress tau = sigma_xz, mu = tau / P and the
  inertia number I = (du/dz) D / (P / rho_s)^1/2.
In steady, fully developed flow the momentum balance gives mu = tan(theta) at every depth
and P(z) = rho_s g cos(theta) integral of phi above z: both are checked on the profiles.
Steadiness is measured, not assumed: the trend of the mean speed over the sampled frames
(``steadiness``); the fit of (3.1) uses only flowing, steady inclinations.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from model.scales import G, mu_of_inertia

from . import dumps



def chute_profiles(run_dir, dz=None) -> dict:
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "chute.json").read_text())
    D, Lx, Ly, rho = meta["D"], meta["Lx"], meta["Ly"], meta["density"]
    dz = dz or 0.5 * D
    files = sorted((run_dir / "dumps").glob("chute.*.bin"), key=lambda f: int(f.name.split(".")[1]))
    if not files:
        raise ValueError(f"{run_dir}: no chute dumps")
    edges = np.arange(0.0, 200 * D, dz)
    nb = len(edges) - 1
    acc = {k: np.zeros(nb) for k in ("vol", "m", "mu", "mw", "muu", "mww", "muw", "szz", "sxz", "n")}
    nf = 0
    u_frames = []   # mean downslope speed of the flowing grains, frame by frame
    for fr in dumps.read_frames([str(f) for f in files], columns=meta["columns"]):
        z = fr["z"]
        flow = z > meta["zbase"]
        u_frames.append(float(np.mean(fr["vx"][flow])) if flow.any() else float("nan"))
        i = np.clip((z / dz).astype(int), 0, nb - 1)
        r = fr["radius"]
        v = 4 / 3 * np.pi * r ** 3
        m = rho * v
        u, w = fr["vx"], fr["vz"]
        for k, val in (("vol", v), ("m", m), ("mu", m * u), ("mw", m * w), ("muu", m * u * u),
                       ("mww", m * w * w), ("muw", m * u * w), ("szz", fr["sc_zz"]),
                       ("sxz", fr["sc_xz"]), ("n", np.ones_like(z))):
            acc[k] += np.bincount(i, weights=val, minlength=nb)
        nf += 1
    V = Lx * Ly * dz * nf
    zc = 0.5 * (edges[1:] + edges[:-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = acc["vol"] / V
        u = acc["mu"] / acc["m"]
        wbar = acc["mw"] / acc["m"]
        # one sign convention, compressive-positive (P > 0): the kinetic parts are
        # rho <w'w'> and rho <u'w'>; LIGGGHTS's per-atom stress (times volume) is
        # tensile-positive, so the contact parts change sign
        kin_zz = (acc["mww"] - acc["m"] * wbar ** 2) / V
        kin_xz = (acc["muw"] - acc["m"] * u * wbar) / V
        con_zz = -acc["szz"] / V
        con_xz = -acc["sxz"] / V
    P = np.nan_to_num(con_zz) + np.nan_to_num(kin_zz)
    # tau: the downslope traction of the material above on the material below, i.e.
    # minus the compressive-positive sigma_xz (positive in a flow down +x)
    tau = -(np.nan_to_num(con_xz) + np.nan_to_num(kin_xz))
    keep = acc["n"] > 0
    last = np.flatnonzero(keep)[-1] + 1
    sl = slice(0, last)
    zc, phi, u, P, tau = zc[sl], phi[sl], u[sl], P[sl], tau[sl]
    gamma = np.gradient(np.nan_to_num(u), zc)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = tau / P
        I = gamma * D / np.sqrt(P / rho)
    theta = math.radians(meta["theta_deg"])
    # lithostatic check: P(z) = rho g cos(theta) * integral of phi from z to the top
    P_weight = rho * G * math.cos(theta) * np.cumsum((phi * dz)[::-1])[::-1]
    return {"z": zc, "phi": phi, "u": u, "gamma": gamma, "P": P, "tau": tau,
            "P_kinetic": kin_zz[sl], "P_contact": con_zz[sl], "tau_kinetic": -kin_xz[sl],
            "tau_contact": -con_xz[sl], "mu": mu, "I": I, "P_weight": P_weight,
            "theta_deg": meta["theta_deg"], "D": D, "zbase": meta["zbase"], "frames": nf,
            "density": rho, "u_frames": np.array(u_frames)}


STEADY_TOLERANCE = 0.05   # relative change of the mean speed over the sample that still counts as steady


def steadiness(u_frames) -> dict:
    """Is the sampled flow steady? The linear trend of the flowing grains' mean speed over
    the sampled frames, as a relative change across the whole sample; steady when below
    STEADY_TOLERANCE (an accelerating chute, above the angle of steady flow, is not)."""
    u = np.asarray(u_frames, float)
    u = u[np.isfinite(u)]
    if u.size < 4 or not np.mean(u) > 0:
        return {"steady": False, "u_change_over_sample": float("nan")}
    k = np.arange(u.size)
    slope = np.polyfit(k, u, 1)[0]
    change = float(slope * (u.size - 1) / np.mean(u))
    return {"steady": bool(abs(change) < STEADY_TOLERANCE), "u_change_over_sample": change}


def bulk(profile) -> dict:
    """Averages over the bulk of the flowing layer: from 3 D above the base to 3 D below
    the free surface (where phi falls below half its bulk value); standard errors from
    the spread over the slabs."""
    z, phi, D = profile["z"], profile["phi"], profile["D"]
    core = (z > profile["zbase"] + 3 * D)
    c_bulk = np.nanmedian(phi[core & (phi > 0.3)]) if np.any(core & (phi > 0.3)) else np.nan
    top = z[np.flatnonzero(phi > 0.5 * c_bulk)[-1]] if np.isfinite(c_bulk) else np.nan
    sel = core & (z < top - 3 * D)
    if sel.sum() < 2:
        raise ValueError(f"theta = {profile['theta_deg']}: flowing layer too thin for a bulk region")
    def mean_se(a):
        a = a[sel]
        return float(np.mean(a)), float(np.std(a, ddof=1) / math.sqrt(len(a)))
    mu, mu_se = mean_se(profile["mu"])
    I, I_se = mean_se(profile["I"])
    c, c_se = mean_se(profile["phi"])
    P_err = float(np.max(np.abs(profile["P"][sel] - profile["P_weight"][sel]) / profile["P_weight"][sel]))
    return {"theta_deg": profile["theta_deg"], "mu": mu, "mu_se": mu_se, "I": I, "I_se": I_se,
            "phi": c, "phi_se": c_se, "surface": float(top), "slabs": int(sel.sum()),
            "u_surface": float(np.nanmax(profile["u"])), "P_vs_weight_max_rel": P_err,
            "kinetic_share_of_P": float(np.mean(profile["P_kinetic"][sel] / profile["P"][sel])),
            "flowing": bool(I > 1e-4),
            **(steadiness(profile["u_frames"]) if "u_frames" in profile else {"steady": True})}


# the law (3.1) itself lives with the model
mu_i = mu_of_inertia


def fit_mu_i(points, require_steady=True) -> dict:
    """Fit of (3.1) to bulk (I, mu) points of the flowing inclinations (and steady ones,
    unless ``require_steady`` is False), weighted by the standard errors of mu; parameter
    uncertainties from the covariance."""
    pts = [p for p in points if p["flowing"] and (p.get("steady", True) or not require_steady)]
    if len(pts) < 3:
        what = "flowing, steady" if require_steady else "flowing"
        raise ValueError(f"{len(pts)} {what} inclinations: at least 3 are needed to fit (3.1)")
    I = np.array([p["I"] for p in pts])
    mu = np.array([p["mu"] for p in pts])
    # the uncertainty of each point: its own standard error, and the error that the
    # uncertainty of I implies through the slope of the law
    sig = np.array([max(p["mu_se"], 1e-4) for p in pts])
    p0 = (mu.min() - 0.02, mu.max() + 0.2, 0.3)
    popt, pcov = curve_fit(mu_i, I, mu, p0=p0, sigma=sig, absolute_sigma=True,
                           bounds=([0.0, 0.0, 1e-3], [2.0, 3.0, 10.0]), maxfev=20000)
    for _ in range(2):   # add the x-error contribution (effective variance), refit
        eps = 1e-6
        slope = (mu_i(I + eps, *popt) - mu_i(I - eps, *popt)) / (2 * eps)
        sig = np.sqrt(np.array([max(p["mu_se"], 1e-4) for p in pts]) ** 2
                      + (slope * np.array([p["I_se"] for p in pts])) ** 2)
        popt, pcov = curve_fit(mu_i, I, mu, p0=popt, sigma=sig, absolute_sigma=True,
                               bounds=([0.0, 0.0, 1e-3], [2.0, 3.0, 10.0]), maxfev=20000)
    err = np.sqrt(np.diag(pcov))
    resid = (mu - mu_i(I, *popt)) / sig
    return {"mu_s": float(popt[0]), "mu_2": float(popt[1]), "I0": float(popt[2]),
            "covariance": pcov.tolist(),
            "mu_s_se": float(err[0]), "mu_2_se": float(err[1]), "I0_se": float(err[2]),
            "residual_over_sigma": resid.tolist(), "sigma": sig.tolist(),
            "within_uncertainty": bool(np.all(np.abs(resid) <= 2.0))}
