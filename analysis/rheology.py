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

from model.scales import G, mu_of_inertia, sphere_volume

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
        v = sphere_volume(r)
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


# ------------------------------------------------------------------ the shear cell
# Pressure-imposed plane shear between rough plates, no gravity (dem_cases/template/
# in.shear.tmpl). By the momentum balance the shear and normal stresses are uniform across
# the gap, so mu is the ratio of the plates' own contact forces; the shear rate is the
# slope of the velocity profile in the core, away from the plates.
SHEAR_ROW = 8          # step time atoms drive[1] load[3] hold[1] hold[3] lid
PLATE_CLEARANCE = 2.0  # grain diameters of the profile left out next to each plate


def shear_rows(log_text: str) -> np.ndarray:
    """The thermo rows of the sampled stage of a shear-cell log (after SHEAR-SAMPLE)."""
    if "SHEAR-SAMPLE" not in log_text:
        raise ValueError("shear-cell log has no sampled stage (no SHEAR-SAMPLE line)")
    rows = []
    for ln in log_text.split("SHEAR-SAMPLE", 1)[1].splitlines():
        parts = ln.split()
        if len(parts) == SHEAR_ROW and parts[0].isdigit():
            try:
                rows.append([float(v) for v in parts])
            except ValueError:
                continue
    if len(rows) < 8:
        raise ValueError(f"shear-cell log: {len(rows)} sampled thermo rows, at least 8 needed")
    return np.array(rows)


def _blocks(a, n):
    """Means of ``n`` contiguous blocks of the rows of ``a`` (the block means of a
    correlated series are nearly independent once a block spans its correlation time)."""
    k = len(a) // n
    return np.array([a[i * k:(i + 1) * k].mean(axis=0) for i in range(n)])


def plate_friction(rows: np.ndarray, area: float, blocks: int = 10) -> dict:
    """mu, the normal stress and their standard errors from the plates' forces. Both
    plates' forces enter (the lid's drag and push, and the bottom plate's pull and load);
    block means over ``blocks`` contiguous blocks give the errors."""
    lid_x, lid_z = -rows[:, 3], rows[:, 4]        # grains on the lid: drag against U, push up
    bot_x, bot_z = rows[:, 5], -rows[:, 6]        # grains on the bottom plate: pull along U, push down
    b = _blocks(np.column_stack([lid_x, lid_z, bot_x, bot_z]), blocks)
    mu_b = (b[:, 0] + b[:, 2]) / (b[:, 1] + b[:, 3])
    P_b = (b[:, 1] + b[:, 3]) / (2 * area)
    se = lambda a: float(np.std(a, ddof=1) / math.sqrt(len(a)))
    half = blocks // 2
    return {"mu": float(np.mean(mu_b)), "mu_se": se(mu_b), "P": float(np.mean(P_b)), "P_se": se(P_b),
            "mu_lid": float(np.sum(lid_x) / np.sum(lid_z)), "mu_bottom": float(np.sum(bot_x) / np.sum(bot_z)),
            "mu_halves": [float(np.mean(mu_b[:half])), float(np.mean(mu_b[half:]))],
            "mu_halves_se": [se(mu_b[:half]), se(mu_b[half:])], "blocks": int(blocks)}


def shear_profile(run_dir, frames=None, dz=None) -> dict:
    """Solid fraction and mass-weighted velocity u(z) of the sheared grains, binned in z,
    averaged over the given dump files (all of the run's by default)."""
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "shear.json").read_text())
    D, rho = meta["D"], meta["density"]
    dz = dz or 0.5 * D
    files = frames if frames is not None else shear_dump_files(run_dir)
    edges = np.arange(0.0, 400 * D, dz)
    nb = len(edges) - 1
    vol, m, mu_ = np.zeros(nb), np.zeros(nb), np.zeros(nb)
    n = 0
    for fr in dumps.read_frames([str(f) for f in files], columns=meta["columns"]):
        i = np.clip((fr["z"] / dz).astype(int), 0, nb - 1)
        v = sphere_volume(fr["radius"])
        vol += np.bincount(i, weights=v, minlength=nb)
        m += np.bincount(i, weights=rho * v, minlength=nb)
        mu_ += np.bincount(i, weights=rho * v * fr["vx"], minlength=nb)
        n += 1
    if n == 0:
        raise ValueError(f"{run_dir}: no shear-cell dumps")
    last = np.flatnonzero(m > 0)[-1] + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        u = mu_[:last] / m[:last]
    return {"z": 0.5 * (edges[1:last + 1] + edges[:last]), "phi": vol[:last] / (meta["Lx"] * meta["Ly"] * dz * n),
            "u": u, "frames": n}


def shear_dump_files(run_dir):
    return sorted((Path(run_dir) / "dumps").glob("shear.*.bin"), key=lambda f: int(f.name.split(".")[1]))


def core_shear_rate(z, u, lo, hi) -> tuple[float, float]:
    """Slope of u(z) over lo < z < hi by least squares, with its standard error."""
    sel = (z > lo) & (z < hi) & np.isfinite(u)
    if sel.sum() < 4:
        raise ValueError(f"core of the shear cell ({lo:.4g} to {hi:.4g} m) holds {sel.sum()} bins, at least 4 needed")
    A = np.column_stack([z[sel], np.ones(sel.sum())])
    coef, res, *_ = np.linalg.lstsq(A, u[sel], rcond=None)
    r = u[sel] - A @ coef
    cov = np.linalg.inv(A.T @ A) * (r @ r) / max(sel.sum() - 2, 1)
    return float(coef[0]), float(math.sqrt(cov[0, 0]))


def shear_cell_point(run_dir) -> dict:
    """One (I, mu) point of the shear cell with its errors and its steadiness: the plates'
    mu (both halves of the sample agree), the core shear rate (both halves within
    STEADY_TOLERANCE) and the lid's load (the plates carry the imposed normal stress)."""
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "shear.json").read_text())
    D, rho = meta["D"], meta["density"]
    rows = shear_rows((run_dir / "log.shear").read_text(errors="replace"))
    pf = plate_friction(rows, meta["Lx"] * meta["Ly"])
    files = shear_dump_files(run_dir)
    if len(files) < 4:
        raise ValueError(f"{run_dir}: {len(files)} shear-cell dumps, at least 4 needed")
    lid = float(np.mean(rows[:, 7]))                  # mean height of the lid's grains
    lo, hi = meta["zbase"] + PLATE_CLEARANCE * D, lid - 0.75 * D - PLATE_CLEARANCE * D
    prof = shear_profile(run_dir, files)
    gdot, gdot_se = core_shear_rate(prof["z"], prof["u"], lo, hi)
    halves = []
    for part in (files[:len(files) // 2], files[len(files) // 2:]):
        h = shear_profile(run_dir, part)
        halves.append(core_shear_rate(h["z"], h["u"], lo, hi)[0])
    core = (prof["z"] > lo) & (prof["z"] < hi)
    phi = prof["phi"][core]
    I = gdot * D / math.sqrt(pf["P"] / rho)
    I_se = I * math.hypot(gdot_se / gdot, 0.5 * pf["P_se"] / pf["P"]) if gdot > 0 else float("nan")
    d_mu = abs(pf["mu_halves"][0] - pf["mu_halves"][1])
    # mu steady: the halves agree within two combined standard errors, or within the
    # relative change STEADY_TOLERANCE (the block errors of a slowly fluctuating packing
    # are themselves uncertain)
    mu_steady = d_mu <= max(2 * math.hypot(*pf["mu_halves_se"]), STEADY_TOLERANCE * abs(pf["mu"]))
    rate_change = (halves[1] - halves[0]) / gdot if gdot > 0 else float("nan")
    gap = lid - 0.75 * D - meta["zbase"]
    # a lid still dilating or compacting is pushed by less or more than its load: steady
    # only when the plates' mean normal stress is the imposed one within STEADY_TOLERANCE
    # (or two of its standard errors, if larger)
    P_off = (pf["P"] - meta["pressure"]) / meta["pressure"]
    load_steady = abs(P_off) <= max(STEADY_TOLERANCE, 2 * pf["P_se"] / meta["pressure"])
    return {"source": "shear cell", "inertia_target": meta["inertia_target"], "I": I, "I_se": I_se,
            "mu": pf["mu"], "mu_se": pf["mu_se"], "mu_lid": pf["mu_lid"], "mu_bottom": pf["mu_bottom"],
            "mu_halves": pf["mu_halves"], "P": pf["P"], "P_se": pf["P_se"], "P_imposed": meta["pressure"],
            "phi": float(np.mean(phi)), "phi_se": float(np.std(phi, ddof=1) / math.sqrt(len(phi))),
            "shear_rate": gdot, "shear_rate_se": gdot_se, "shear_rate_imposed": meta["shear_rate"],
            "gap": gap, "shear_rate_change_over_sample": float(rate_change), "frames": prof["frames"],
            "P_off_imposed": P_off, "flowing": bool(I > 1e-4),
            "steady": bool(mu_steady and abs(rate_change) < STEADY_TOLERANCE and load_steady)}


# ------------------------------------------------------------------ the confined chute
WALL_SLIDING = 0.98   # a wall contact slides when |F_t| >= 0.98 mu_w |F_n| (Coulomb limit)


def confined_wall_friction(run_dir, speed_bins=8) -> dict:
    """The friction the front/back walls mobilise on the grains of a chute confined at the
    gap B: from the per-grain wall forces (F_x, F_z along the wall, F_n normal) and the
    grains' velocities and spins, over every sampled frame.

    - ``mu_along``: -sum F_x / sum F_n, the wall's retarding force along the flow per unit
      normal force: the quantity the layer model's mu_w stands for;
    - ``mu_tangential``: sum |F_t| / sum F_n (|F_t| <= mu_w,contact F_n contact by contact);
    - ``sliding_fraction``: the share of the normal force carried by contacts at the
      Coulomb limit; the rest roll or stick;
    - the contact-point slip speed |v + omega x r_c| against the centre speed: a grain
      rolling along the wall has a slip much below its speed;
    - the same ratios in bins of the grain's speed along the flow (the figure).
    Standard errors from the spread over frames.
    """
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "chute.json").read_text())
    if not meta.get("gap_D"):
        raise ValueError(f"{run_dir}: not a confined chute (chute.json has no gap_D)")
    mu_c = meta["material"]["contact"]["wall_friction"]
    files = sorted((run_dir / "dumps").glob("chute.*.bin"), key=lambda f: int(f.name.split(".")[1]))
    B = meta["Ly"]
    per_frame, recs = [], []
    for fr in dumps.read_frames([str(f) for f in files], columns=meta["columns"]):
        on = fr["wf_n"] > 0
        if not on.any():
            continue
        fx, fz, fn = fr["wf_x"][on], fr["wf_z"][on], fr["wf_n"][on]
        y, r = fr["y"][on], fr["radius"][on]
        # the contact point relative to the centre: -r y^ at the front wall (y = 0), +r y^
        # at the back wall (y = B)
        s = np.where(y < 0.5 * B, -1.0, 1.0) * r
        wx, wy, wz = fr["omegax"][on], fr["omegay"][on], fr["omegaz"][on]
        vx, vz = fr["vx"][on], fr["vz"][on]
        # omega x (0, s, 0) = (-wz s, 0, wx s)
        slip_x, slip_z = vx - wz * s, vz + wx * s
        ft = np.hypot(fx, fz)
        per_frame.append((-fx.sum() / fn.sum(), ft.sum() / fn.sum(),
                          fn[ft >= WALL_SLIDING * mu_c * fn].sum() / fn.sum()))
        recs.append(np.column_stack([vx, np.hypot(slip_x, slip_z), np.hypot(vx, vz), fx, ft, fn]))
    if len(per_frame) < 4:
        raise ValueError(f"{run_dir}: {len(per_frame)} frames with wall contacts, at least 4 needed")
    pf = np.array(per_frame)
    R = np.vstack(recs)
    se = lambda a: float(np.std(a, ddof=1) / math.sqrt(len(a)))
    edges = np.quantile(R[:, 0], np.linspace(0, 1, speed_bins + 1))
    idx = np.clip(np.searchsorted(edges, R[:, 0], side="right") - 1, 0, speed_bins - 1)
    bins = []
    for k in range(speed_bins):
        sel = idx == k
        if sel.sum() < 10:
            continue
        fn = R[sel, 5]
        bins.append({"speed": float(np.mean(R[sel, 0])), "mu_along": float(-R[sel, 3].sum() / fn.sum()),
                     "mu_tangential": float(R[sel, 4].sum() / fn.sum()),
                     "slip_over_speed": float(np.median(R[sel, 1] / np.maximum(R[sel, 2], 1e-12))),
                     "contacts": int(sel.sum())})
    return {"gap_D": meta["gap_D"], "theta_deg": meta["theta_deg"], "mu_w_contact": mu_c,
            "mu_along": float(np.mean(pf[:, 0])), "mu_along_se": se(pf[:, 0]),
            "mu_tangential": float(np.mean(pf[:, 1])), "mu_tangential_se": se(pf[:, 1]),
            "sliding_fraction": float(np.mean(pf[:, 2])),
            "slip_over_speed_median": float(np.median(R[:, 1] / np.maximum(R[:, 2], 1e-12))),
            "mean_speed_at_wall": float(np.mean(R[:, 0])), "frames": int(len(pf)), "speed_bins": bins}
