"""Model-vs-DEM report of one run: runs/<case>/report/ (figures, summary.json, index.html)

    python scripts/report.py runs/<case>

Figures follow the comparisons of the reference paper ("Granular surface avalanching
induced by drainage from a narrow silo", sections 4.1-4.2): J_max(Z) and the fit of K (figure 8a), W and J profiles with the X_max locus (8b, c), streamlines model
beside DEM (11), layer speed with the deep flow subtracted (12), q(x) and k(x) (13), and
the layer depth with the free surface.
"""
from __future__ import annotations

import html
import math
import shutil
import sys
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dem_cases.atomic import atomic_write
from scripts.silo_io import (atomic_json, command_line, load_fit, load_json_output, load_run, require_writable,  # noqa: E402
                              replace_dir, save_figure)

from analysis.deep_flow import DeepVerdict  # noqa: E402
from analysis.layer import (Avalanche, layer_cells,  # noqa: E402
                            wall_slip_speed, windows)

from model import avalanche, calibrate, kinematic  # noqa: E402
from analysis import fields as afields, layer_gate, stationarity  # noqa: E402

plt.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})


def fig_wall_friction(F, fit, out):
    """Mobilised wall friction |tau_w| / sigma_n against the slip speed: deep cells (grey),
    the avalanching layer of each window (colours), the assumed contact value (line)."""
    wf = fit["wall_friction_mobilised"]
    deep = F["deep"]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    slip = wall_slip_speed(deep)
    ok = np.isfinite(deep["wall_mu"]) & (deep["wall_sn"] > 0) & np.isfinite(slip) & (slip > 0)
    ax.plot(slip[ok] * 1e3, deep["wall_mu"][ok], ".", color="0.6", ms=2, label="deep flow (silo frame)")
    for i, w in enumerate(windows(F)):
        if "wall_mu" not in w or w.get("dspeed") is None or not np.isfinite(w["dspeed"]).any():
            continue
        m = layer_cells(w, float(F["attrs"]["c0"])) & np.isfinite(w["wall_mu"]) & (w["wall_sn"] > 0)
        ax.plot(w["speed"][m] * 1e3, w["wall_mu"][m], ".", ms=3, label=f"layer, window {i}")
    ax.axhline(wf["assumed"], color="k", ls="--", lw=1,
               label=f"sphere-wall contact coefficient = {wf['assumed']:.3f}")
    mu_model = (fit.get("avalanche") or {}).get("mu_w")
    if mu_model is not None and abs(mu_model - wf["assumed"]) > 1e-9:
        ax.axhline(mu_model, color="tab:red", ls=":", lw=1.2,
                   label=f"mu_w of the layer model = {mu_model:.3f}")
    ax.set_xscale("log")
    ax.set_xlabel("slip speed at the walls (mm/s)")
    ax.set_ylabel(r"mobilised $|\tau_w| / \sigma_n$")
    ax.set_ylim(0, max(0.6, 1.3 * wf["assumed"]))
    ax.legend(fontsize=6)
    ax.set_title("Wall friction the grains mobilise")
    save_figure(fig, out)


def fig_layer_momentum(fit, out):
    """The layer's downslope momentum balance per descent window (left): the measured slope
    tan(alpha) split into what the base, the walls and the momentum-flux gradient carry
    (stacked, with the residual), beside the model's closures at the measured depth (base
    mu0, walls 2 mu_w / B x overburden). Right: each closure's measured value per window
    against the model's."""
    lm = fit["layer_momentum"]
    per = lm["windows"]
    # legends below the panels, where they cover no bar or line
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.5, 4.8), layout="constrained")
    i = np.arange(len(per))
    base = np.array([p["base_share"] for p in per])
    wall = np.array([p["wall_share"] for p in per])
    flux = np.array([p["flux_share"] for p in per])
    res = -np.array([p["residual_share"] for p in per])
    wd = 0.38
    # positive shares stack up from zero and negative ones down from it, so that each bar
    # shows only its own term in its own colour
    up, down = np.zeros(len(per)), np.zeros(len(per))
    for v, c, lab in ((base, "tab:brown", "base  -T_b"), (wall, "tab:blue", "walls  -F_w"),
                      (flux, "tab:green", "d/dx of momentum flux"), (res, "0.6", "-residual")):
        bottom = np.where(v >= 0, up, down)
        ax.bar(i - wd / 2, v, wd, bottom=bottom, color=c, label=lab)
        up, down = up + np.maximum(v, 0), down + np.minimum(v, 0)
    ax.plot(i - wd / 2, [p["tan_alpha"] for p in per], "k_", ms=18, mew=2, label="measured tan(alpha)")
    ax.bar(i + wd / 2, lm["mu0_model"], wd, color="tab:brown", alpha=0.45, hatch="//", label="model: mu0")
    ax.bar(i + wd / 2, [p["wall_share_model"] for p in per], wd, bottom=lm["mu0_model"], color="tab:blue",
           alpha=0.45, hatch="//", label="model: 2 mu_w/B x overburden")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(i, [f"w{p['window']}" for p in per])
    ax.set_ylabel("share of the slope (per unit overburden)")
    ax.set_title("Layer momentum: DEM (solid) vs model closures (hatched)")
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    for key, lab, ref, c in (("mu_base", "basal friction -T_b / sigma_nn", lm["mu0_model"], "tab:brown"),
                             ("wall_mu_mobilised", "wall friction along the slope", lm["mu_w_model"], "tab:blue"),
                             ("wall_normal_ratio", "wall normal stress / overburden", 1.0, "tab:purple"),
                             ("r_base", "basal sigma_nn / overburden", 1.0, "tab:orange")):
        bx.plot(i, [p[key] for p in per], "o-", color=c, ms=4, label=f"{lab} (model {ref:.2f})")
        bx.axhline(ref, color=c, ls="--", lw=0.8)
    bx.set_xticks(i, [f"w{p['window']}" for p in per])
    bx.set_ylabel("measured (dashed: model)")
    bx.set_title("Each closure on its own")
    bx.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    save_figure(fig, out)


def _num(v):
    """A fit.json number: null (not measured) as NaN."""
    return float("nan") if v is None else float(v)


def fig_layer_verdict(fit, out):
    """The layer's verdict windows: for every descent window against the drawdown (in L),
    the unsteadiness ratio (the term the quasi-steady model drops over the subsidence that
    drives the layer) with its error and the threshold, and the DEM - model residuals of the
    compared windows (surface angle of each half, depth, q_max and k_max ratios) with their
    block errors. Windows without a layer (the gate) are drawn hollow and grey, verdict
    windows filled."""
    av = fit["avalanche"]
    gates = av.get("gates") or []
    per = {r["window"]: r for r in av.get("per_window") or []}
    verdict = set(av.get("verdict_window_indices") or [])
    H0 = max((g["H"] for g in gates), default=0.0)
    L = fit["L"]
    # a silo held at fixed H has no drawdown: its windows are drawn against their order
    fixed = (max((g["H"] for g in gates), default=0.0) - min((g["H"] for g in gates), default=0.0)) < 0.05 * L
    xof = (lambda g: float(g["window"])) if fixed else (lambda g: (H0 - g["H"]) / L)
    xlabel = "window (fixed H: consecutive stretches of the steady run)" if fixed else "drawdown since the opening (L)"
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), layout="constrained")
    ax = axes[0]
    for g in gates:
        u = g.get("unsteadiness") or {}
        x = xof(g)
        r, se = _num(u.get("ratio")), _num(u.get("ratio_se"))
        style = dict(color="k", mfc="k") if g["window"] in verdict else (
            dict(color="tab:blue", mfc="tab:blue") if g["has_layer"] else dict(color="0.6", mfc="none"))
        ax.errorbar([x], [r], yerr=[0 if not np.isfinite(se) else se], fmt="o", ms=5, capsize=2, **style)
    ax.axhline(layer_gate.QUASI_STEADY_MAX, color="tab:red", ls="--", lw=1,
               label=f"quasi-steady below {layer_gate.QUASI_STEADY_MAX:g}")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("rms dZs/dt / rms (W - W-bar)")
    ax.set_title("unsteadiness (hollow: no layer; blue: layer; black: verdict)", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    for key, lab, col in (("far", "far half", "tab:blue"), ("orifice", "orifice half", "tab:orange")):
        xs = [xof(r) for r in per.values()]
        ys = [_num(r[f"angle_{key}_dem_deg"]) - _num(r[f"angle_{key}_model_deg"]) for r in per.values()]
        es = [_num(r[f"angle_{key}_dem_se_deg"]) for r in per.values()]
        ax.errorbar(xs, ys, yerr=np.nan_to_num(es), fmt="o-", ms=4, capsize=2, color=col, label=lab)
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("surface angle, DEM - model (deg)")
    ax.set_title("angle residuals of the gated windows", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[2]
    for key, lab, col, num, den in (("depth", "mean depth", "tab:green", "depth_mean_dem", "depth_mean_model"),
                                    ("q", "q_max", "tab:purple", "q_max_dem", "q_max_model"),
                                    ("k", "k_max", "tab:brown", "k_max_dem", "k_max_model")):
        xs = [xof(r) for r in per.values()]
        ys = [_num(r[num]) / _num(r[den]) if _num(r[den]) > 0 else np.nan for r in per.values()]
        es = [_num(r.get(num + "_se")) / _num(r[den]) if _num(r[den]) > 0 else np.nan for r in per.values()]
        ax.errorbar(xs, ys, yerr=np.nan_to_num(es), fmt="o-", ms=4, capsize=2, color=col, label=lab + " DEM / model")
    ax.axhline(1, color="0.5", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("DEM / model")
    if not per:
        for a in axes[1:]:
            a.text(0.5, 0.5, "no window has a layer:\nno model comparison", ha="center", va="center",
                   transform=a.transAxes, fontsize=9, color="0.4")
    ax.set_title("layer ratios of the gated windows", fontsize=8)
    ax.legend(fontsize=7)
    fig.suptitle("Layer: " + (av.get("verdict_windows") or av.get("status", "")), fontsize=9)
    save_figure(fig, out)


def _momentum_rows(lm):
    if not lm:
        return []
    m = lm["mean"]

    def v(k, f=".3f"):
        return f"{m[k]['mean']:{f}} +- {m[k]['se']:{f}}"
    gaps = lm["closure_gaps"]
    names = {"base": "basal friction", "wall": "wall friction", "flux": "momentum-flux gradient (absent from the model)",
             "residual": "residual"}
    return [
        ("layer momentum balance: residual / gravity (mean +- s.e. over windows)", v("residual_over_G")),
        ("measured slope tan(alpha) = base + walls + flux - residual",
         f"{v('tan_alpha')} = {v('base_share')} + {v('wall_share')} + {v('flux_share')} "
         f"- {m['residual_share']['mean']:.3f}"),
        ("basal friction -T_b / sigma_nn (model mu0)", f"{v('mu_base')} (model {lm['mu0_model']:.3f}); "
         f"base one D deeper / shallower: {m['mu_base_deeper_by_D']['mean']:.3f} / {m['mu_base_shallower_by_D']['mean']:.3f}"),
        ("basal sigma_nn / hydrostatic overburden (model 1)", v("r_base")),
        ("walls: share of the slope (model at the measured depth)", f"{v('wall_share')} ({v('wall_share_model')})"),
        ("walls: friction mobilised along the slope (model mu_w)", f"{v('wall_mu_mobilised')} ({lm['mu_w_model']:.3f})"),
        ("walls: normal stress / hydrostatic overburden (model 1)", v("wall_normal_ratio")),
        ("inertia: kinetic momentum-flux gradient share", v("inertia_share", ".4f")),
        ("closure departing most from the model (share of the slope)",
         ("" if lm.get("closure_verdict", lm["largest_gap"]) else
          "NO VERDICT (no stationary window); largest in the windows as they are: ")
         + f"{names[lm['largest_gap']]}: {gaps[lm['largest_gap']]:+.3f}; all: "
         + ", ".join(f"{k} {g:+.3f}" for k, g in gaps.items())),
    ]


def fig_surface_angle(F, out):
    """The surface angle of every frame against the drawdown, with the minimum drawdown of
    the case, the opening of the steady window (the stationarity test) and its band."""
    import json
    ts, at = F["timeseries"], F["attrs"]
    st = json.loads(at["stationarity"])
    H = ts["H"]
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    a = np.degrees(ts["alpha"])
    draw = (H[0] - H) * 1e3
    ax.plot(draw, a, ".", ms=3, color="0.4", label="surface angle, each frame")
    i_fix, i0 = st["fixed_start_frame"], st.get("start_frame", st["fixed_start_frame"])
    ax.axvline(draw[i_fix], color="tab:orange", ls="--", lw=1, label="minimum drawdown (drain.transient_widths)")
    ax.axvline(draw[i0], color="tab:green", lw=1.2, label="steady window opens" +
               ("" if st.get("stationary") else " (angle NOT stationary)"))
    tail = a[i0:][np.isfinite(a[i0:])]
    if tail.size:
        m = np.median(tail)
        ax.axhspan(m - st["tolerance_deg"], m + st["tolerance_deg"], color="tab:green", alpha=0.12,
                   label=f"+-{st['tolerance_deg']} deg about the window's median")
    ax.set_xlabel("drawdown H(0) - H (mm)")
    ax.set_ylabel("surface angle (deg)")
    ax.set_title("When the surface stops turning")
    ax.legend(fontsize=6)
    save_figure(fig, out)


def fig_layer_rheology(fit, out):
    """mu against I inside the avalanching layer, with the calibration's mu(I)."""
    lr = fit["layer_rheology"]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    ax.plot(lr["I"], lr["mu"], ".", color="0.65", ms=2, label="layer cells (all windows)")
    b = lr["by_I"]
    Ic = [np.sqrt(x["I_range"][0] * x["I_range"][1]) for x in b]
    ax.errorbar(Ic, [x["median"] for x in b], yerr=[[x["median"] - x["q1"] for x in b],
                [x["q3"] - x["median"] for x in b]], fmt="ko", ms=4, capsize=2, label="median, quartiles")
    if lr.get("calibration"):
        c = lr["calibration"]
        ii = np.logspace(np.log10(min(lr["I"])), np.log10(max(lr["I"])), 100)
        ax.plot(ii, c["mu_s"] + (c["mu_2"] - c["mu_s"]) * ii / (c["I0"] + ii), "b-",
                label=f"calibration mu(I): mu_s = {c['mu_s']:.3f}")
    ax.set_xscale("log")
    ax.set_xlabel("inertia number I")
    ax.set_ylabel(r"$\mu = |\tau| / \sigma_n$ on planes along the surface")
    ax.set_ylim(0, 1.0)
    ax.legend(fontsize=6)
    ax.set_title("The layer's local rheology")
    save_figure(fig, out)


def fig_local_K(fit, out):
    """Is one K enough? The origin-free local K (dF^-1/dZ on non-overlapping windows of
    rows, errors keeping the rows' correlations: fit.json deep_inference), the two halves and
    the global fits; and the residuals of the global fit against Z."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(8.4, 3.6))
    lk = (fit.get("deep_inference") or {}).get("local_K")
    if lk and lk.get("K"):
        Zl, Kl, sl = (np.array(lk[k], float) for k in ("Z", "K", "K_se"))
        a.errorbar(Zl * 1e3, Kl * 1e3, yerr=sl * 1e3, fmt="ko", ms=3, capsize=2,
                   label=f"local, origin-free, {lk['rows_per_window']} rows each")
    zr = np.array(fit["Z_data"]) * 1e3
    for key, col, lab in (("K", "b", "all rows, through the origin"),
                          ("K_virtual_origin", "g", f"virtual origin Z0 = {fit['Z0'] * 1e3:.1f} mm")):
        a.axhspan((fit[key] - fit[key + ("_stderr")]) * 1e3, (fit[key] + fit[key + "_stderr"]) * 1e3,
                  color=col, alpha=0.2)
        a.axhline(fit[key] * 1e3, color=col, lw=1, label=lab)
    med = np.median(zr)
    for key, zz in (("K_lower_half", (zr.min(), med)), ("K_upper_half", (med, zr.max()))):
        if not np.isfinite(fit[key]):
            continue
        a.errorbar(np.mean(zz), fit[key] * 1e3, xerr=0.5 * (zz[1] - zz[0]), yerr=fit[key + "_stderr"] * 1e3,
                   fmt="s", color="C3", ms=5, capsize=3)
    a.plot([], [], "s", color="C3", label="lower / upper half")
    a.set_xlabel("Z (mm)")
    a.set_ylabel("K (mm)")
    a.set_title("K by height" + {True: "", False: ": halves disagree",
                                 None: " (too few rows for halves)"}[fit["halves_agree"]])
    a.legend(fontsize=7)
    b.errorbar(zr, fit["residual_data"], yerr=fit["residual_se_data"], fmt="ko", ms=3, capsize=2)
    b.axhline(0, color="k", lw=0.8)
    b.set_xlabel("Z (mm)")
    b.set_ylabel(r"$F^{-1}(J_{max}/Q) - Z K/L^2$")
    b.set_title("residuals of the fit through the origin"
                + (" (trend flagged)" if fit["residual_trend_flag"] else ""))
    save_figure(fig, out)


def fig_jmax(fit, L, K, out):
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    Z = np.array(fit["Z_data"])
    ax.errorbar(fit["Jmax_data"], Z / L, xerr=fit.get("Jmax_se_data"), fmt="ko", ms=3, capsize=2,
                label="DEM (block-bootstrap errors)")
    zz = np.linspace(max(Z.min(), 1e-4), Z.max(), 200)
    jm, _ = kinematic.max_current(zz * K / L ** 2)
    ax.plot(jm, zz / L, "b-", label=f"(4.5), K = {K * 1e3:.3f} mm")
    ax.set_xlabel(r"$J_{max}/Q$")
    ax.set_ylabel(r"$Z/L$")
    ax.set_title("Maximum horizontal current (fig. 8a)")
    ax.legend()
    save_figure(fig, out)


def _heights(Z, n=5):
    return np.unique(np.linspace(0, len(Z) - 1, n).astype(int))


def fig_profiles(F, fit, L, K, Q, out_w, out_j):
    deep = F["deep"]
    X, Z = deep["Xhalf"], deep["Z"]
    ok = np.zeros(len(Z), bool)
    ok[np.searchsorted(Z, fit["Z_data"])] = True
    idx = np.flatnonzero(ok)[_heights(np.flatnonzero(ok))]
    flow = kinematic.DeepFlow(L, K, Q)
    xf = np.linspace(-L, 0, 200)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(idx)))
    fig, ax = plt.subplots(figsize=(4.6, 3.6))
    # error bars: one bootstrap standard error per cell where fields.h5 has them
    W_se, J_se = deep.get("W_se"), deep.get("J_se")
    for c, i in zip(colors, idx):
        ax.errorbar(X / L, deep["W"][i, :len(X)] * 1e3, fmt="o", color=c, ms=3, elinewidth=0.8,
                    yerr=None if W_se is None else W_se[i, :len(X)] * 1e3)
        ax.plot(xf / L, flow.W(xf, Z[i]) * 1e3, "-", color=c, label=f"Z = {Z[i] * 1e3:.0f} mm")
    ax.set_xlabel(r"$X/L$")
    ax.set_ylabel(r"$W$ (mm/s)")
    ax.set_title("Vertical velocity, DEM (dots) and (2.8) (lines) (fig. 8b)")
    ax.legend(fontsize=7)
    save_figure(fig, out_w)
    fig, ax = plt.subplots(figsize=(4.6, 3.6))
    for c, i in zip(colors, idx):
        ax.errorbar(X / L, deep["J"][i] / Q, fmt="o", color=c, ms=3, elinewidth=0.8,
                    yerr=None if J_se is None else J_se[i, :len(X)] / Q)
        ax.plot(xf / L, flow.J(xf, Z[i]) / Q, "-", color=c, label=f"Z = {Z[i] * 1e3:.0f} mm")
    zz = np.array(fit["Z_data"])
    jm, xm = flow.max_current(zz)
    ax.plot(xm / L, jm / Q, "b--", lw=1, label=r"$X_{max}$ (theory)")
    ax.errorbar(fit["Xmax_data"], fit["Jmax_data"], yerr=fit["Jmax_se_data"], fmt="ko", mfc="none", ms=4,
                elinewidth=0.8, label=r"$X_{max}$ (DEM)")
    ax.set_xlabel(r"$X/L$")
    ax.set_ylabel(r"$J/Q$")
    ax.set_title("Horizontal current (fig. 8c)")
    ax.legend(fontsize=7)
    save_figure(fig, out_j)


def _model(fit, av):
    return avalanche.AvalancheModel(L=fit["L"], K=fit["K"], Q=fit["Q"], B=fit["B"],
                                    D=fit["D"], mu_w=av["mu_w"], mu0=av["mu0"], chi=av["chi"])


def fig_streamlines(F, fit, av, out):
    wins = [w for w in windows(F) if "k" in w]
    L, Q = fit["L"], fit["Q"]
    Xg, Zr = F["surface"]["X"], F["surface"]["Zrel"]
    n = len(wins)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n + 0.5, 6.0), squeeze=False, sharey="row",
                             layout="constrained")
    m = _model(fit, av) if av.get("status") == "ok" else None
    levels = np.linspace(-Q, 0, 9)[1:-1]   # 1/8 of the outflow per streamtube (fig. 11)
    for j, w in enumerate(wins):
        H = float(w["attrs"]["H"])
        Z = Zr + H
        psi, _, _ = afields.streamfunction(Xg, Z, w["U"], w["W"], Q)
        keep = Z > 0
        ax = axes[1, j]
        ax.contour(Xg / L, Z[keep] / L, np.where(np.nan_to_num(w["phi"]) > 0.25 * fit["c0"], psi, np.nan)[keep],
                   levels=levels, colors="k", linewidths=0.8, linestyles="solid")
        ax.set_title(f"DEM, H = {H * 1e3:.0f} mm", fontsize=8)
        ax = axes[0, j]
        if _solvable(m, H, L):
            XX, ZZ = np.meshgrid(np.linspace(-L, 0, 120), np.linspace(1e-4, Z.max(), 120))
            sol = m.solve(H)
            ax.contour(XX / L, ZZ / L, m.streamfunction(XX, ZZ, H, sol), levels=levels,
                       colors="b", linewidths=0.8, linestyles="solid")
        ax.set_title(f"model (4.6), H = {H * 1e3:.0f} mm", fontsize=8)
        for a in axes[:, j]:
            a.set_aspect("equal")
            a.set_xlim(-1, 0)
            a.set_xticks([-1, -0.5, 0])   # three ticks: neighbouring panels' labels stay apart
            a.set_xlabel(r"$X/L$")
    axes[0, 0].set_ylabel(r"$Z/L$")
    axes[1, 0].set_ylabel(r"$Z/L$")
    fig.suptitle("Streamlines at Q/8 increments, model (top) and DEM (bottom) (fig. 11)")
    save_figure(fig, out)


def fig_layer_speed(F, fit, av, out):
    wins = [w for w in windows(F) if "k" in w]
    L = fit["L"]
    Xg, Zr = F["surface"]["X"], F["surface"]["Zrel"]
    n = len(wins)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n + 0.8, 4.6), squeeze=False, sharey=True,
                             layout="constrained")
    m = _model(fit, av) if av.get("status") == "ok" else None
    vmax = max(float(np.nanmax(np.where(np.nan_to_num(w["phi"]) > 0.25 * fit["c0"], w["dspeed"], 0)))
               for w in wins) or 1.0
    for j, w in enumerate(wins):
        H = float(w["attrs"]["H"])
        data = np.where(np.nan_to_num(w["phi"]) > 0.25 * fit["c0"], w["dspeed"], np.nan)
        im = axes[1, j].pcolormesh(Xg / L, Zr / L, data, vmin=0, vmax=vmax, cmap="jet", shading="auto")
        axes[1, j].set_title(f"DEM |V - V0|, H = {H * 1e3:.0f} mm", fontsize=7)
        if _solvable(m, H, L):
            XX, ZZ = np.meshgrid(np.linspace(-L, 0, 100), H + np.linspace(Zr[0], Zr[-1], 100))
            _, _, u = m.velocity(XX, ZZ, H)
            axes[0, j].pcolormesh(XX / L, (ZZ - H) / L, u, vmin=0, vmax=vmax, cmap="jet", shading="auto")
        axes[0, j].set_title(f"model u, H = {H * 1e3:.0f} mm", fontsize=7)
        for a in axes[:, j]:
            a.set_aspect("equal")
            a.set_xticks([-1, -0.5, 0])
            a.set_xlabel(r"$X/L$")
    axes[0, 0].set_ylabel(r"$(Z - H)/L$")
    axes[1, 0].set_ylabel(r"$(Z - H)/L$")
    fig.colorbar(im, ax=axes, label="speed (m/s)", shrink=0.8)
    fig.suptitle("Avalanching-layer speed with the deep flow subtracted (fig. 12)")
    save_figure(fig, out)


def _layer_setup(F, fit, av):
    """Descent windows with layer profiles, the model (None without a comparison) and one
    colour per window."""
    wins = [w for w in windows(F) if "k" in w]
    m = _model(fit, av) if av.get("status") == "ok" else None
    return wins, m, plt.cm.plasma(np.linspace(0, 0.85, len(wins)))


def _solvable(m, H, L):
    """The model's curve is drawn where the model applies (model.avalanche.lowest_height)."""
    return m is not None and H > avalanche.lowest_height(L, m.alpha)


def _dots(ax, x, y, se, scale, color, marker="o", **kw):
    """DEM points, with one standard error (fields.h5 <name>_se: blocks of the window's
    frames) where the file holds it."""
    if se is None:
        ax.plot(x, y, marker, color=color, ms=3, ls="none", **kw)
    else:
        ax.errorbar(x, y, yerr=np.asarray(se) * scale, fmt=marker, color=color, ms=3, elinewidth=0.6,
                    capsize=0, **kw)


def fig_qk(F, fit, av, out):
    wins, m, colors = _layer_setup(F, fit, av)
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.5))
    for c, w in zip(colors, wins):
        H = float(w["attrs"]["H"])
        _dots(axes[0], w["x"] * 1e3, w["q"] * 1e6, w.get("q_se"), 1e6, c)
        if "q_flux" in w:   # the total flux over the layer, no V0 subtracted
            _dots(axes[0], w["x"] * 1e3, w["q_flux"] * 1e6, w.get("q_flux_se"), 1e6, c, "^", mfc="none")
        _dots(axes[1], w["x"] * 1e3, w["k"] * 1e6, w.get("k_se"), 1e6, c)
        if _solvable(m, H, fit["L"]):
            d = m.dimensional(m.solve(H))
            axes[0].plot(d["x"] * 1e3, d["q"] * 1e6, "-", color=c, label=f"H = {H * 1e3:.0f} mm")
            axes[1].plot(d["x"] * 1e3, d["k"] * 1e6, "-", color=c)
    axes[0].set_ylabel(r"$q$ (mm$^2$/s)")
    axes[1].set_ylabel(r"$k$ ($10^{-6}$ m$^3$/s$^2$)")   # k = int u^2/2 dz, stored in m^3/s^2
    for a in axes:
        a.set_xlabel("x downslope (mm)")
    axes[0].legend(fontsize=7)
    axes[0].set_title("Layer discharge q(x): DEM dots (V - V0) and triangles (solid flux), model lines", fontsize=8)
    axes[1].set_title("Layer kinetic energy k(x) (fig. 13b)")
    save_figure(fig, out)


def fig_depth(F, fit, av, out):
    wins, m, colors = _layer_setup(F, fit, av)
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.4))
    Xg = F["surface"]["X"]
    for c, w in zip(colors, wins):
        H = float(w["attrs"]["H"])
        _dots(axes[0], w["x"] * 1e3, w["h"] * 1e3, w.get("h_se"), 1e3, c)
        _dots(axes[1], Xg * 1e3, w["Zs"] * 1e3, w.get("Zs_se"), 1e3, c)
        if _solvable(m, H, fit["L"]):
            d = m.dimensional(m.solve(H))
            axes[0].plot(d["x"] * 1e3, d["h"] * 1e3, "-", color=c, label=f"H = {H * 1e3:.0f} mm")
            ca, sa = math.cos(m.alpha), math.sin(m.alpha)
            axes[1].plot((-fit["L"] / 2 + d["x"] * ca + d["z"] * sa) * 1e3,
                         (-d["x"] * sa + d["z"] * ca) * 1e3, "-", color=c)
    axes[0].set_xlabel("x downslope (mm)")
    axes[0].set_ylabel("h (mm)")
    axes[0].set_title("Layer depth h(x): DEM dots, model lines")
    axes[1].set_xlabel("X (mm)")
    axes[1].set_ylabel(r"$\tilde Z - H$ (mm)")
    axes[1].set_title(f"Free surface (measured angle {fit['surface_angle_deg']:.1f} deg)")
    axes[0].legend(fontsize=7)
    save_figure(fig, out)


CAPTIONS = {
    "surface_angle.png": "The free surface's angle in every frame (a line through the column tops), "
                         "against the drawdown: the steady window opens once the angle stays within "
                         "the band (analysis.coarse_grain, rule 'stationary'), never before the "
                         "case's minimum drawdown.",
    "layer_momentum.png": "The avalanching layer's downslope momentum balance from DEM terms "
                          "(stress, wall forces, momentum flux; analysis.fields.layer_momentum_balance), "
                          "per descent window: the measured slope split into what the base, the walls "
                          "and the gradient of the momentum flux carry, beside the model's closures (2.28) "
                          "at the measured depth; right, each closure measured against the model's value.",
    "layer_mu_I.png": "Local friction coefficient against the inertia number inside the avalanching "
                      "layer, from the coarse-grained stress on planes along the measured surface and "
                      "the shear rate normal to them, with the mu(I) of the chute calibration (the "
                      "closure (2.14) tested where it acts).",
    "wall_friction.png": "Mobilised friction of the front and back walls, |tau_w| / sigma_n per "
                         "cell from the wall forces on the grains, against the grains' speed at the "
                         "walls: the deep flow (grey) and the avalanching layer of each descent window; "
                         "the dashed line is the sphere-wall contact coefficient of the DEM, the "
                         "dotted one the mu_w the layer model uses (from the confined chute).",
    "plateau.png": "The run coarse-grained again at Gaussian widths D/4, D/2 and D (cell D): K "
                   "through the origin and with a virtual origin, the solid-flux Q over the meter, "
                   "and J_max/Q_row at three heights of the rows used. A result of the flow, not of "
                   "the instrument, stays flat (scripts/plateau.py).",
    "local_K.png": "Left: the origin-free local K, dF^-1(J_max/Q)/dZ on non-overlapping windows of rows "
                   "that span no gap, errors from the bootstrap keeping the rows' correlations (dots); K "
                   "through the origin on the lower and upper half of the rows (squares), and over all rows through the "
                   "origin and with a virtual origin (bands: one standard error). Right: "
                   "residuals of the fit through the origin against height; (4.5) with one K "
                   "leaves none.",
    "jmax.png": "Maximum horizontal current J_max/Q against height Z/L: DEM rows (dots) and the "
                "fitted relation (4.5) (line), from which K is calibrated (paper figure 8a).",
    "W_profiles.png": "Vertical velocity profiles W(X) at several heights: DEM (dots, with one "
                      "block-bootstrap standard error per cell where fields.h5 holds W_se) against "
                      "the kinematic model (2.8) with the fitted K (paper figure 8b).",
    "J_profiles.png": "Horizontal current profiles J(X)/Q with the locus of the maximum X_max, "
                      "theory dashed, DEM circles (with bootstrap standard errors: of J_max/Q per row, "
                      "and of J per cell where fields.h5 holds J_se) (paper figure 8c).",
    "streamlines.png": "Streamlines at equal increments of Q/8: composite model (4.6) (top) beside "
                       "the DEM streamfunction by two-way integration (bottom), at successive descent "
                       "windows (paper figure 11).",
    "layer_speed.png": "Speed of the avalanching layer with the deep flow subtracted, model u (top) and "
                       "DEM |V - V0| (bottom), in the frame descending with the surface (paper figure 12).",
    "q_k.png": "Depth-integrated discharge q(x) and kinetic energy k(x) of the layer at successive "
               "windows, DEM dots and model lines (paper figure 13); error bars, where fields.h5 holds "
               "them, are one standard error from blocks of each window's frames.",
    "layer_verdict.png": "The layer's verdict windows (fit.json avalanche.gates, per_window): each descent "
                         "window's unsteadiness ratio (the surface's rate of change in the descending frame over the "
                         "excess subsidence that drives the layer) with its error and the quasi-steady threshold; the "
                         "DEM - model residuals of the gated windows with their block errors. Hollow grey: no layer "
                         "(analysis.layer_gate); blue: a layer; black: a verdict window.",
    "depth_surface.png": "Layer depth h(x) and the free surface relative to the mean height H, "
                         "DEM dots and model lines; error bars, where fields.h5 holds them, are one "
                         "standard error from blocks of each window's frames.",
}


def fig_plateau(res: dict, path: Path):
    """K, Q and J_max/Q against the Gaussian width, from plateau.json (scripts/plateau.py)."""
    w = np.array([f["width_over_D"] for f in res["fits"]])
    # constrained layout keeps each panel's label clear of its neighbour's tick labels
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.3), layout="constrained")
    for key, st, lab in (("K", "ko-", "through the origin"), ("K_virtual_origin", "gs--", "virtual origin")):
        axes[0].errorbar(w, [f[key] * 1e3 for f in res["fits"]],
                         yerr=[f[key + "_stderr"] * 1e3 for f in res["fits"]], fmt=st, ms=4, capsize=2,
                         label=lab)
    axes[0].set_ylabel("K (mm)")
    axes[0].legend(fontsize=7)
    axes[1].plot(w, [f["Q_ratio"] for f in res["fits"]], "ko-", ms=4)
    axes[1].axhline(1, color="0.5", lw=0.8)
    axes[1].set_ylabel("Q (solid flux) / Q (meter)")
    axes[1].ticklabel_format(axis="y", useOffset=False)
    for i, z in enumerate(res["heights"]):
        axes[2].plot(w, [f["Jmax_over_Q_at"][i] for f in res["fits"]], "o-", ms=4, label=f"Z = {z * 1e3:.0f} mm")
    axes[2].set_ylabel("J_max / Q_row")
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("Gaussian width / D")
        ax.set_xscale("log", base=2)
    fig.suptitle(f"{res['case']}: results against the coarse-graining width (cell D)", fontsize=9)
    save_figure(fig, path)


def _wall_row(wf):
    if not wf:
        return "no stress output (case option output.stresses)"
    parts = []
    for k, lab in (("layer", "layer"), ("deep", "deep flow")):
        q = wf.get(k)
        if q:
            parts.append(f"{lab} {q['median']:.3f} ({q['q1']:.3f}-{q['q3']:.3f}, {q['cells']} cells)")
    return "; ".join(parts) + f"; sphere-wall contact coefficient {wf['assumed']:.3f}"


def verdict_lines(fit) -> list[str]:
    """The run's verdicts in a few plain sentences, for the top of its page."""
    e = fit.get("estimators") or {}
    up = e.get("upper") or {}
    mm = lambda v, se: f"{v * 1e3:.2f} ± {se * 1e3:.2f} mm"
    out = []
    reach = (f"The rows reach Z = {e['Z_max'] * 1e3:.0f} mm, {e['Z_max_over_Z0']:.0f} virtual-origin heights "
             f"(Z0 = {e['Z0'] * 1e3:.1f} mm) and Z K / L² = {e['Zhat_max']:.2f}: "
             + ("far enough for the estimator not to decide K." if e.get("decisive_range") else
                "not far enough above Z0 for the fit through the origin to be free of the offset.")) if e else ""
    out.append(f"Deep flow: K = {mm(fit['K'], fit['K_stderr'])} through the origin, "
               f"{mm(fit['K_virtual_origin'], fit['K_virtual_origin_stderr'])} with a virtual origin. " + reach)
    if up:
        out.append("Over the upper rows the two estimators " + ("agree" if up["agree"] else "differ")
                   + f" ({up['difference'] / up['difference_se']:+.1f} standard errors).")
    if "virtual_origin_halves_agree" in e:
        out.append("One K with a virtual origin describes the lower and upper rows: "
                   + ("yes." if e["virtual_origin_halves_agree"] else "no.")
                   + " Through the origin: " + ("yes." if fit["halves_agree"] else "no."))
    av = fit.get("avalanche") or {}
    ws = fit.get("window_stationarity")
    lm = fit.get("layer_momentum") or {}
    if av.get("gates") is not None:
        gated = av.get("gated_windows") or []
        out.append(f"Layer gate: {len(gated)} of {len(av['gates'])} descent windows have a layer"
                   + (f" (windows {', '.join(map(str, gated))})." if gated else "."))
    if av.get("status") == "ok":
        pm = av.get("prediction_matches")
        if pm is None:
            out.append(f"Layer: no verdict ({av.get('verdict_windows')}).")
        else:
            out.append(f"Layer ({av['verdict_windows']}): the no-tuning prediction "
                       + ("matches" if pm else "does not match")
                       + f" (surface angle, model - DEM, {av['angle_model_minus_dem_deg']:+.2f} ± "
                         f"{av['angle_model_minus_dem_se_deg']:.2f} deg; k_max model / DEM "
                         f"{av['k_max_model_over_dem']:.2f} ± {av['k_max_model_over_dem_se']:.2f}; within 2 s.e.)"
                       + (f"; the closure departing most is the {lm['closure_verdict']} term." if lm.get("closure_verdict") else "."))
    elif av.get("status"):
        out.append(f"Layer: {av['status']}.")
    return out


def write_index(out_dir, fit, figs):
    av = fit.get("avalanche", {})
    rows = [
        ("Q from the solid flux phi W / c0, used by the fits (mm^2/s)", f"{fit['Q'] * 1e6:.1f}"),
        ("Q from the meter (mm^2/s)", f"{fit['Q_meter'] * 1e6:.1f}"),
        ("ratio solid flux / meter", f"{fit['Q_ratio']:.3f}"),
        ("Q from the gap-averaged velocity alone (mm^2/s)", f"{fit['Q_velocities'] * 1e6:.1f}"),
        ("steady window, mean height H (mm)", f"{fit['H_steady'][0] * 1e3:.1f} to {fit['H_steady'][1] * 1e3:.1f}"),
        ("K from J_max(Z), (4.5), weighted, through the origin (mm)",
         f"{fit['K'] * 1e3:.3f} +- {fit['K_stderr'] * 1e3:.3f} (chi^2/dof {fit['K_chi2_dof']:.1f}, "
         f"{fit['rows_used']} rows, Z >= {fit['z_min'] * 1e3:.0f} mm)"),
        ("rows in the fit", f"Z >= {fit['z_min'] * 1e3:.1f} mm: {fit.get('z_min_rule', '')}"),
        ("K with a virtual origin Z0 (mm)", f"{fit['K_virtual_origin'] * 1e3:.3f} +- "
         f"{fit['K_virtual_origin_stderr'] * 1e3:.3f}, Z0 = {fit['Z0'] * 1e3:.1f} +- {fit['Z0_stderr'] * 1e3:.1f} mm"),
        ("K, lower / upper half of the rows (mm)",
         f"{fit['K_lower_half'] * 1e3:.3f} +- {fit['K_lower_half_stderr'] * 1e3:.3f} / "
         f"{fit['K_upper_half'] * 1e3:.3f} +- {fit['K_upper_half_stderr'] * 1e3:.3f}: "
         + ("agree" if fit["halves_agree"] else "no halves" if fit["halves_agree"] is None else
            f"DISAGREE by {fit['halves_differ_by'] * 1e3:.3f} +- {fit['halves_differ_stderr'] * 1e3:.3f} mm")),
        ("residuals of the J_max fit against Z", "TREND (one K does not describe the run)"
         if fit["residual_trend_flag"] else "no trend beyond 2 standard errors"),
        ("rows' solid flux / meter", (f"{fit['row_flux_over_meter_range'][0]:.3f} to "
                                      f"{fit['row_flux_over_meter_range'][1]:.3f}; "
                                      f"{fit['rows_off_meter']} of {fit['rows_used']} rows off by > 2 %"
                                      + (f"; weighted by their errors {fit['row_flux_over_meter_weighted']:.3f} +- "
                                         f"{fit['row_flux_over_meter_weighted_stderr']:.3f}, "
                                         f"{fit['rows_off_meter_2se']} of {fit['rows_with_flux_error']} rows "
                                         "off by > 2 standard errors"
                                         if "row_flux_over_meter_weighted" in fit else ""))
         if "row_flux_over_meter_range" in fit else "no meter"),
        ("K, paper's unweighted fit over every row above b/2 (mm)",
         f"{fit['K_unweighted_all_rows'] * 1e3:.3f} +- {fit['K_unweighted_all_rows_stderr'] * 1e3:.3f}"),
        ("K from W(X) profiles (mm)", f"{fit['K_profiles'] * 1e3:.3f} +- {fit['K_profiles_stderr'] * 1e3:.3f}"),
        ("lambda = K/B", f"{fit['lambda']:.3f} (paper: {calibrate.PAPER_LAMBDA})"),
        ("measured surface angle (deg)", f"{fit['surface_angle_deg']:.1f}"),
        ("mobilised wall friction |tau_w|/sigma_n, median (quartiles)",
         _wall_row(fit.get("wall_friction_mobilised"))),
        ("bulk solid fraction c0", f"{fit['c0']:.3f}"),
        ("NRMS W, J", f"{fit['nrms']['W']:.3f}, {fit['nrms']['J']:.3f}"),
    ]
    if av.get("status") == "ok":
        rows += [
            ("mu_w", f"{av['mu_w']:.4f} ({av['mu_w_source']})"),
            ("mu0", f"{av['mu0']:.4f} ({av['mu0_source']})"),
            ("chi", f"{av['chi']:.3g} ({av['chi_source']})"),
            ("Q^ (2.35), I_max (3.3)", f"{av['Qhat']:.3f}, {av['I_max']:.3f}"),
            ("chi and mu_w fitted to h(x) and the surface angle, mu0 held (a check, not used)",
             (lambda c: ", ".join(f"{n} = {c[n]:{f}} +- {c[n + '_se']:{f}}" if c[n] is not None
                                  else f"{n} at the optimiser's bound ({c[n + '_optimum']:.3g}): not determined"
                                  for n, f in (("chi", ".3g"), ("mu_w", ".3f")))
                        + f" (chi^2/dof {c['chi2_dof']:.2f})")(av["closure_fit"]) if av.get("closure_fit")
             else "-"),
            ("NRMS q, k", f"{av['nrms_q']:.3f}, {av['nrms_k']:.3f}"),
            *([("surface angle, model - DEM, per window (deg); k_max model / DEM",
                ", ".join(f"{x['angle_model_deg'] - x['angle_dem_deg']:+.1f}" for x in av["per_window"])
                + "; " + ", ".join(f"{x['k_max_model'] / x['k_max_dem']:.2f}" for x in av["per_window"])
                + ("; no verdict: no gated, quasi-steady window" if av["prediction_matches"] is None
                   else "; MATCHES (within 2 s.e.)" if av["prediction_matches"]
                   else "; does NOT match (beyond 2 s.e.): see the momentum balance for the closure that fails"))]
              if av.get("per_window") else []),
            ("NRMS q from the total flux over the layer (no V0 subtracted)", f"{av.get('nrms_q_flux', float('nan')):.3f}"),
        ]
        st = av.get("stationarity")
        if st:
            rows.append(("descent windows: surface angles (deg); the angle alone (every closure's "
                         "stationarity: the verdicts)",
                         ", ".join(f"{a:.1f}" for a in st["angles_deg"]) + "; " +
                         (f"the angle within {st['tolerance_deg']} deg of their median from window "
                          f"{st['first']}: {av['windows_used']} used for the profiles" if st["stationary"] else
                          "the surface still turns; all windows used for the profiles")))
        if "layer_depth_over_D" in av:
            rows.append(("layer depth in grains (mean h / D of the windows used)", f"{av['layer_depth_over_D']:.1f}"))
        if "chi_predicted" in av:
            se = av.get("chi_predicted_se")
            rows.append(("chi predicted by the calibration vs fitted",
                         f"{av['chi_predicted']:.3g}" + (f" +- {se:.2g}" if se else "") +
                         " vs " + (f"{av['chi_fitted']:.3g}" if av.get("chi_fitted") is not None
                                   else "undetermined (at the optimiser's bound)")
                         + " (fitted with mu_w to h and the surface angle); the "
                         "model curves use the prediction (no fitted parameter)"))
    else:
        rows.append(("avalanche comparison", html.escape(av.get("status", "not run"))))
    rows += _momentum_rows(fit.get("layer_momentum"))
    table = "\n".join(f"<tr><th>{html.escape(a)}</th><td>{b}</td></tr>" for a, b in rows)
    # every labelled quantity of the deep-flow verdict (analysis.deep_flow.DeepVerdict)
    deep_table = "\n".join(f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>"
                           for a, b in DeepVerdict.table(fit))
    # and of the layer comparison (analysis.layer.Avalanche)
    layer_table = "\n".join(f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>"
                            for a, b in Avalanche.table(av))
    body = "\n".join(f'<figure><img src="{f}" alt="{f}"><figcaption>{html.escape(CAPTIONS[f])}'
                     f"</figcaption></figure>" for f in figs)
    page = f"""<!doctype html><html><head><meta charset="utf-8">
<title>{html.escape(fit['case'])}: model vs DEM</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} th{{text-align:left;padding-right:1em}}
figure{{margin:1.5em 0}} img{{max-width:100%}} figcaption{{color:#333;font-size:90%}}</style></head><body>
<h1>Case {html.escape(fit['case'])}: kinematic-dynamic model against DEM</h1>
<p>L = {fit['L'] * 1e3:.1f} mm, B = {fit['B'] * 1e3:.1f} mm, D = {fit['D'] * 1e3:.2f} mm,
orifice b = {fit['b'] * 1e3:.1f} mm ({fit['geometry']}). Numbers also in <a href="summary.json">summary.json</a>.</p>
<h2>Verdicts</h2>
{"".join(f"<p>{html.escape(v)}</p>" for v in verdict_lines(fit))}
<h2>Figures</h2>
{body}
<h2>All numbers</h2>
<table>{table}</table>
<h2>The deep-flow fit, quantity by quantity</h2>
<table>{deep_table}</table>
<h2>The layer comparison, quantity by quantity</h2>
<table>{layer_table}</table>
</body></html>
"""
    atomic_write(out_dir / "index.html", page)


def report(run_dir):
    run_dir = Path(run_dir)
    require_writable(run_dir)
    case, F = load_run(run_dir)
    fit = load_fit(run_dir / "fit.json")
    out = run_dir / "report.tmp"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    L, K, Q = fit["L"], fit["K"], fit["Q"]
    av = fit.get("avalanche", {})
    figs = ["jmax.png", "local_K.png", "W_profiles.png", "J_profiles.png"]
    fig_jmax(fit, L, K, out / "jmax.png")
    fig_local_K(fit, out / "local_K.png")
    fig_profiles(F, fit, L, K, Q, out / "W_profiles.png", out / "J_profiles.png")
    # a recirculating drain's layer is fed from above by the re-inserted grains: not drawn
    recirculating = bool(case["params"]["drain"].get("recirculate", False))
    if fit["geometry"] == "side" and not recirculating and any("k" in w for w in windows(F)):
        fig_streamlines(F, fit, av, out / "streamlines.png")
        fig_layer_speed(F, fit, av, out / "layer_speed.png")
        fig_qk(F, fit, av, out / "q_k.png")
        fig_depth(F, fit, av, out / "depth_surface.png")
        figs += ["streamlines.png", "layer_speed.png", "q_k.png", "depth_surface.png"]
    if "alpha" in F.get("timeseries", {}) and "stationarity" in F["attrs"] \
            and np.isfinite(F["timeseries"]["alpha"]).any():
        fig_surface_angle(F, out / "surface_angle.png")
        figs.append("surface_angle.png")
    if fit.get("layer_rheology"):
        fig_layer_rheology(fit, out / "layer_mu_I.png")
        figs.append("layer_mu_I.png")
    if fit.get("wall_friction_mobilised"):
        fig_wall_friction(F, fit, out / "wall_friction.png")
        figs.append("wall_friction.png")
    if fit.get("layer_momentum"):
        fig_layer_momentum(fit, out / "layer_momentum.png")
        figs.append("layer_momentum.png")
    if (fit.get("avalanche") or {}).get("gates"):
        fig_layer_verdict(fit, out / "layer_verdict.png")
        figs.append("layer_verdict.png")
    summary = {k: v for k, v in fit.items() if not isinstance(v, list) and k != "layer_rheology"}
    if fit.get("layer_rheology"):
        summary["layer_rheology_by_I"] = fit["layer_rheology"]["by_I"]
    plateau = run_dir / "plateau.json"
    if plateau.is_file():
        pl = load_json_output(plateau)
        fig_plateau(pl, out / "plateau.png")
        figs.append("plateau.png")
        summary["plateau_K_spread"] = pl["K_spread"]
        summary["plateau"] = pl["fits"]
    atomic_json(out / "summary.json", summary)
    write_index(out, fit, figs)
    final = run_dir / "report"
    replace_dir(out, final)
    print(f"report: {final / 'index.html'}")


@command_line
def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: silo-report runs/<case>   (or python scripts/report.py runs/<case>)")
    report(argv[0])


if __name__ == "__main__":
    main()
