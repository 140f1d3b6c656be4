"""Campaign report over several runs: reports/campaign/ (figures, table, summary.json)

    python scripts/campaign.py runs/<case> [runs/<case> ...] -o reports/campaign

- K against B with the fitted lambda (paper figure 9) and K against D at fixed B;
- J_max and X_max against H^ = H B / L^2 for all runs over the theory curve with the
  fitted lambda and with the paper's lambda = 0.26 (figure 10);
- outflow rate against (b - k D)^(3/2) (Beverloo-type law for a side orifice), k fitted;
- a table of all runs in the form of Table 1, with the paper's runs beside.
"""
from __future__ import annotations

import argparse
import html
import itertools
import json
import math
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import curve_fit  # noqa: E402

from analysis import ladder  # noqa: E402
from analysis import verdicts as av  # noqa: E402
from scripts.silo_io import atomic_json, command_line, load_fit, replace_dir, save_figure  # noqa: E402

from dem_cases.case import SCHEMA  # noqa: E402
from dem_cases.paper import table1 as paper_table1  # noqa: E402
from analysis import table1  # noqa: E402
from model import kinematic  # noqa: E402
from model.calibrate import PAPER_LAMBDA  # noqa: E402
from model.scales import G  # noqa: E402


# ------------------------------------------------------------------ verdicts
def _fmt(v, se, scale=1.0, digits=3):
    if v is None or not math.isfinite(v):
        return "-"
    s = f"{v * scale:.{digits}f}"
    return s + (f" +- {se * scale:.{digits}f}" if se is not None and math.isfinite(se) else "")


def verdicts(run_dirs, fits, tmp):
    """The size ladder, the K-B-D question and the side-wall control (analysis.verdicts),
    each where the runs allow it: figures, HTML paragraphs and the numbers for summary.json."""
    params = [ladder.case_params(d) if (Path(d) / "case.json").is_file() else None for d in run_dirs]
    figs, parts, out = [], [], {}
    t = av.RunTable(fits, params)
    LD, BD, B, D, K, Kse, swf = t.LD, t.BD, t.B, t.D, t.K, t.K_se, t.side_wall

    # 1. size ladder: one B/D, two widths or more, of the runs ladder.width_ladder_member admits
    lad = av.size_ladder(t)
    if lad is not None:
        sel = np.array(lad.members)
        res = lad.to_json()
        fig, ax = plt.subplots(figsize=(5, 3.6))
        xx = np.linspace(LD[sel].min() * 0.8, 130, 100)
        for name, st in zip(K, ("ko", "gs")):
            lam, lam_se = np.array(res[name]["lambda"]), np.array(res[name]["lambda_stderr"])
            ok = np.isfinite(lam) & np.isfinite(lam_se) & (lam_se > 0)
            ax.errorbar(LD[sel][ok] + (0.6 if st == "gs" else 0), lam[ok], yerr=lam_se[ok], fmt=st,
                        ms=4, capsize=2, label=f"DEM, K {name}")
            ex = res[name].get("extrapolation")
            if ex:
                ax.plot(xx, ex["lambda_inf"] + ex["a"] / xx, st[0] + "-", lw=0.8,
                        label=f"{ex['lambda_inf']:.3f} {'-' if ex['a'] < 0 else '+'} {abs(ex['a']):.2f} D/L")
        # the other gaps with two widths or more: the same fit, drawn beside the ladder
        others = res.get("other_gaps") or {}
        other_colours = itertools.cycle(("tab:red", "tab:purple", "tab:orange", "tab:brown", "tab:pink"))
        for bd, o in others.items():
            g = np.array(lad.other_members[bd])
            ex = o["extrapolation"]
            c = next(other_colours)
            ax.errorbar(LD[g] - 0.6, o["lambda"], yerr=o["lambda_stderr"], fmt="^", color=c, ms=4, capsize=2,
                        label=f"DEM, B/D = {float(bd):g}, K origin")
            ax.plot(xx, ex["lambda_inf"] + ex["a"] / xx, ":", color=c, lw=0.8,
                    label=f"{ex['lambda_inf']:.3f} {'-' if ex['a'] < 0 else '+'} {abs(ex['a']):.2f} D/L")
        ax.axhline(PAPER_LAMBDA, color="b", ls="--", lw=0.8, label=f"paper, {PAPER_LAMBDA} (L/D = 79-120)")
        ax.axvspan(79, 120, color="b", alpha=0.07)
        ax.set_xlabel("L / D")
        ax.set_ylabel(r"$\lambda = K/B$")
        ax.set_title(f"Size ladder at B/D = {BD[sel[0]]:.1f}" + (" (triangles: other gaps)" if others else ""))
        ax.legend(fontsize=6)
        save_figure(fig, tmp / "ladder.png")
        figs.append(("ladder.png", "lambda = K/B against L/D at one B/D with default side walls: K "
                     "through the origin (as in the paper) and with a virtual origin, each extrapolated "
                     "as lambda_inf + a D/L; any other B/D run at two widths or more as triangles (K "
                     "through the origin); the band is the paper's L/D range."))
        txt = []
        for name in K:
            ex = res[name].get("extrapolation")
            if ex:
                dev = (ex["lambda_inf"] - PAPER_LAMBDA) / ex["lambda_inf_stderr"]
                txt.append(f"K {name}: lambda_inf = {_fmt(ex['lambda_inf'], ex['lambda_inf_stderr'])} "
                           f"({dev:+.1f} standard errors from the paper's {PAPER_LAMBDA}; chi^2/dof "
                           f"{ex['chi2_dof']:.1f}); "
                           + (f"runs within 2 standard errors of {PAPER_LAMBDA} at L/D = "
                              + ", ".join(f"{x:.0f}" for x in res[name]["L_over_D_within_paper_2se"])
                              if res[name]["L_over_D_within_paper_2se"] else
                              f"no run within 2 standard errors of {PAPER_LAMBDA}"))
        for bd, o in others.items():
            ex = o["extrapolation"]
            txt.append(f"B/D = {bd} ({', '.join(o['cases'])}): lambda = "
                       + ", ".join(f"{_fmt(v, e)} (L/D = {x:.0f})" for v, e, x in
                                   zip(o["lambda"], o["lambda_stderr"], o["L_over_D"]))
                       + f"; lambda_inf = {_fmt(ex['lambda_inf'], ex['lambda_inf_stderr'])} "
                       f"from {ex['points']} widths")
        parts.append("<h2>Size ladder</h2><p>" + html.escape(
            f"Runs {', '.join(res['cases'])} (B/D = {res['B_over_D']:.1f}). ") +
            "<br>".join(html.escape(t) for t in txt) + "</p>")
        out["size_ladder"] = res
        # model-vs-DEM errors along the ladder
        keys = sorted({k for i in sel for k in (fits[i].get("nrms") or {})})
        if keys:
            fig, ax = plt.subplots(figsize=(5, 3.6))
            for k in keys:
                v = np.array([(fits[i].get("nrms") or {}).get(k, np.nan) for i in sel], float)
                ax.plot(LD[sel], v, "o-", ms=4, label=f"NRMS {k}")
            ax.set_xlabel("L / D")
            ax.set_ylabel("normalised RMS error, model vs DEM")
            ax.set_yscale("log")
            ax.set_title("Model against DEM along the ladder")
            ax.legend(fontsize=6)
            save_figure(fig, tmp / "nrms_vs_LD.png")
            figs.append(("nrms_vs_LD.png", "Normalised RMS differences between the model (fitted K, "
                         "calibrated rheology) and the DEM fields of each ladder run, against L/D: J "
                         "and W of the deep flow, q and k of the avalanching layer."))
            out["size_ladder"]["nrms"] = {k: [(fits[i].get("nrms") or {}).get(k) for i in sel] for k in keys}

    # 2. K against B and D: the paper's question (section 4.1). The verdict comes from the
    # largest width with two gaps and two grain sizes (B and D apart; the smallest
    # finite-size effects); every other width with two gaps or more is fitted and drawn
    # beside it (at one grain size a gap series: K = lambda B against K = kappa D, i.e. K
    # growing with B or not)
    kb = av.k_b_d(t)
    series = {ld: np.array(g) for ld, g in kb.series.items()} if kb else {}
    fits_by_ld = kb.by_L_over_D if kb else {}
    kbd = kb.verdict_L_over_D if kb else None
    if kb is not None:
        out["K_B_D"] = kb.to_json()
    if fits_by_ld:
        fig, axes = plt.subplots(1, 2, figsize=(8.6, 3.6), gridspec_kw={"wspace": 0.32})
        # colour: the width; marker: the grain size; filled: K through the origin, open:
        # with a virtual origin (drawn 0.08 to the right)
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        sizes = sorted({float(D[i]) for g in series.values() for i in g})
        marker = dict(zip(sizes, itertools.cycle(("o", "D", "^", "v", "s"))))
        drew_law = False
        for c, (ld, g) in zip(itertools.cycle(colours), series.items()):
            for d in sizes:
                gd = g[D[g] == d]
                if not gd.size:
                    continue
                for name, dx in zip(K, (0.0, 0.08)):
                    kw = dict(fmt=marker[d], ms=4, capsize=2, color=c, mfc=c if name == "origin" else "none")
                    axes[0].errorbar(BD[gd] + dx, K[name][gd] / B[gd], yerr=Kse[name][gd] / B[gd], **kw)
                    axes[1].errorbar(BD[gd] + dx, K[name][gd] / D[gd], yerr=Kse[name][gd] / D[gd], **kw)
            law = fits_by_ld[ld].get("origin", {})
            if law.get("preferred") == "K = alpha D + lambda B":
                # K = alpha D + lambda B is one curve in each panel whatever D:
                # K/B = alpha / (B/D) + lambda, K/D = alpha + lambda B/D
                pa = law["models"]["K = alpha D + lambda B"]["params"]
                drew_law = True
                x = np.linspace(BD[g].min() * 0.9, BD[g].max() * 1.1, 50)
                axes[0].plot(x, pa["alpha"] / x + pa["lambda"], "--", color=c, lw=0.8)
                axes[1].plot(x, pa["alpha"] + pa["lambda"] * x, "--", color=c, lw=0.8)
            axes[0].plot([], [], "o", ms=4, color=c, label=f"L/D = {ld}")
        if len(sizes) > 1:
            for d in sizes:
                axes[0].plot([], [], marker[d], ms=4, color="0.4", label=f"D = {d * 1e3:.2f} mm")
        if drew_law:
            axes[0].plot([], [], "--", color="0.4", lw=0.8, label="K = alpha D + lambda B, fitted")
        axes[0].set_xlabel("B / D")
        axes[0].set_ylabel("K / B (constant if K scales with B)")
        axes[1].set_xlabel("B / D")
        axes[1].set_ylabel("K / D (a function of B/D if K = D f(B/D))")
        axes[0].axhline(PAPER_LAMBDA, color="b", ls=":", lw=0.8, label=f"paper: lambda = {PAPER_LAMBDA}")
        axes[0].legend(fontsize=6)
        fig.suptitle("Does K scale with B or with D? (filled: K through the origin; open: with a "
                     "virtual origin)", fontsize=9)
        save_figure(fig, tmp / "K_B_D.png")
        figs.append(("K_B_D.png", "K/B and K/D against B/D, one colour per width, one marker per "
                     "grain size: K = lambda B makes the left panel flat; K = kappa D makes the right "
                     "one flat; runs at one B and two D separate the two. Dashed: K = alpha D + lambda "
                     "B where it is the preferred law, one curve for every D."))
        for ld, res in fits_by_ld.items():
            rows = []
            for name in K:
                mods = res.get(name, {}).get("models", {})
                for m, v in mods.items():
                    ps = ", ".join(f"{p} = {_fmt(v['params'][p], v['stderr'][p], 1e3 if p in ('K0', ) else 1.0)}"
                                   + (" mm" if p == "K0" else "") for p in v["params"])
                    chi = "-" if not math.isfinite(v["chi2_dof"]) else f"{v['chi2_dof']:.2f}"
                    rows.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(m)}</td><td>{html.escape(ps)}</td>"
                                f"<td>{chi}</td><td>{res[name]['delta_aic'][m]:.1f}</td></tr>")
            pref = "; ".join(f"K {name}: {res[name]['preferred']}" for name in K if res.get(name))
            role = ("the verdict: the largest width with gaps and grain sizes" if ld == kbd else
                    "gaps and grain sizes at a smaller width" if res["grain_sizes"] >= 2 else
                    "gap series at one grain size: K = lambda B against K = kappa D tells whether K grows with B")
            parts.append(f"<h2>K against B and D (L/D = {ld}; {html.escape(role)})</h2><p>"
                         + html.escape("Runs " + ", ".join(res["cases"]) + ". Preferred (lowest Akaike "
                                       "criterion): " + (pref or "none fitted") + ".") + "</p>"
                         "<table><tr><th>K</th><th>model</th><th>parameters</th><th>chi^2/dof</th><th>delta AIC</th></tr>"
                         + "\n".join(rows) + "</table>")

    # 3. side-wall control: pairs differing only in contact.side_wall_friction
    pairs = av.side_wall_pairs(t)
    if pairs:
        res = av.side_wall_control(t, run_dirs, pairs)
        fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
        import h5py
        for (i, j), row in zip(pairs, res):
            for k, lab in ((i, "rough"), (j, "smooth")):
                f = fits[k]
                st = "o-" if lab == "rough" else "s--"
                axes[0].plot(np.array(f["Z_data"]) * 1e3, f["Xmax_data"], st, ms=3,
                             label=f"{f['case']} (side walls mu = {swf[k]:g})")
                with h5py.File(Path(run_dirs[k]) / "fields.h5") as h:
                    Z, X, W = h["deep/Z"][:], h["deep/X"][:], h["deep/W"][:]
                zi = int(np.argmin(np.abs(Z - np.median(f["Z_data"]))))
                axes[1].plot(X * 1e3, -W[zi] * 1e3, st, ms=3, label=f"mu = {swf[k]:g}, Z = {Z[zi] * 1e3:.0f} mm")
        axes[0].set_xlabel("Z (mm)")
        axes[0].set_ylabel("X_max / L")
        axes[0].legend(fontsize=6)
        axes[0].set_title("Location of the maximum current")
        axes[1].set_xlabel("X (mm; orifice wall at 0)")
        axes[1].set_ylabel("downward speed -W (mm/s)")
        axes[1].legend(fontsize=6)
        axes[1].set_title("Speed across the silo")
        save_figure(fig, tmp / "side_walls.png")
        figs.append(("side_walls.png", "Side-wall control: X_max(Z) and the speed profile across the "
                     "silo with rough (mu = 0.5) and frictionless side walls and floor."))
        out["side_wall_control"] = res
        txt = []
        for r in res:
            a, b = r["rough"], r["smooth"]
            wa, wb = a["wall_layer"], b["wall_layer"]
            txt.append(f"{a['case']} (mu = {a['side_wall_friction']:g}) against {b['case']} (mu = 0): "
                       f"K = {_fmt(a['K'], a['K_stderr'], 1e3)} against {_fmt(b['K'], b['K_stderr'], 1e3)} mm; "
                       f"mean X_max/L {a['Xmax_mean']:.3f} against {b['Xmax_mean']:.3f}; speed peak "
                       f"{_fmt(wa.get('peak_distance', np.nan), wa.get('peak_distance_stderr'), 1e3, 1)} against "
                       f"{_fmt(wb.get('peak_distance', np.nan), wb.get('peak_distance_stderr'), 1e3, 1)} mm from "
                       f"the orifice wall (half a cell is the resolution), wall speed over peak speed "
                       f"{_fmt(wa.get('wall_over_peak_speed', np.nan), wa.get('wall_over_peak_speed_stderr'), 1, 2)} "
                       f"against {_fmt(wb.get('wall_over_peak_speed', np.nan), wb.get('wall_over_peak_speed_stderr'), 1, 2)}")
        parts.append("<h2>Side-wall control</h2><p>" + "<br>".join(html.escape(t) for t in txt) + "</p>")
    return figs, parts, out


def _span(v) -> list[float]:
    """[min, max] of the finite values (a plane with no counted frame pairs is NaN)."""
    return [float(np.nanmin(v)), float(np.nanmax(v))]


def flux_balance(run_dirs, fits, tmp):
    """The solid-flux balance of each run that carries crossings.json (scripts/crossings.py):
    the grains counted across planes against the metered discharge and the coarse-grained
    rows at the same heights, against Z/L, and the fitted rows' error-weighted balance."""
    sel = [(f, json.loads((Path(d) / "crossings.json").read_text())) for d, f in zip(run_dirs, fits)
           if (Path(d) / "crossings.json").is_file()]
    if not sel:
        return [], [], {}
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    colours = itertools.cycle(plt.rcParams["axes.prop_cycle"].by_key()["color"])
    out, rows = {}, []
    for (f, c), col in zip(sel, colours):
        z = np.array(c["Z"]) / f["L"]
        cm, cg_row = np.array(c["crossing_over_meter"]), np.array(c["coarse_grained_row_over_meter"])
        ax.plot(z, cm, "o-", ms=4, color=col, label=f"{f['case']}: grains crossing")
        ax.plot(z, cg_row, "s--", ms=4, mfc="none", color=col)
        out[f["case"]] = {"crossing_over_outflow_range": _span(c["crossing_over_outflow"]),
                          "crossing_over_meter_range": _span(cm),
                          "coarse_grained_minus_crossing_range": _span(cg_row - cm),
                          "rows_weighted": f.get("row_flux_over_meter_weighted"),
                          "rows_weighted_stderr": f.get("row_flux_over_meter_weighted_stderr")}
        o = out[f["case"]]
        rows.append(f"<tr><td>{html.escape(f['case'])}</td>"
                    + "".join(f"<td>{a:.3f} to {b:.3f}</td>" for a, b in (
                        o["crossing_over_outflow_range"], o["crossing_over_meter_range"],
                        o["coarse_grained_minus_crossing_range"]))
                    + f"<td>{_fmt(o['rows_weighted'], o['rows_weighted_stderr'], 1.0, 3)}</td></tr>")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.plot([], [], "s--", mfc="none", color="0.4", label="coarse-grained row")
    ax.set_xlabel("Z / L (plane height over the width)")
    ax.set_ylabel("discharge / metered discharge")
    ax.set_title("Solid-flux balance: grains counted across planes against the coarse-graining", fontsize=9)
    ax.legend(fontsize=6)
    save_figure(fig, tmp / "flux_balance.png")
    figs = [("flux_balance.png", "Filled: the discharge of the grains crossing each plane (followed by id "
             "between consecutive steady frames in which the plane lies deep) over the metered one; open: "
             "the coarse-grained row at the same height. The gap between them is the instrument's.")]
    parts = ["<h2>Solid-flux balance</h2><table><tr><th>run</th><th>crossing / outflow of the same frames</th>"
             "<th>crossing / meter</th><th>coarse-grained row - crossing</th><th>fitted rows / meter, "
             "weighted by their errors</th></tr>" + "\n".join(rows) + "</table>"]
    return figs, parts, {"flux_balance": out}


def layer_closures(fits, tmp):
    """The avalanching layer's momentum balance of each run with stress output
    (fit.json layer_momentum): the slope split into base, walls and momentum flux, and each
    closure of (2.28) measured, in a table and against L/D."""
    sel = [f for f in fits if f.get("layer_momentum")]
    if not sel:
        return [], [], {}
    cols = (("tan_alpha", "tan(alpha)"), ("base_share", "base"), ("wall_share", "walls"),
            ("flux_share", "flux"), ("residual_over_G", "residual / G"), ("mu_base", "mu_base"),
            ("r_base", "sigma_nn,b / overburden"), ("wall_mu_mobilised", "wall mu along slope"),
            ("wall_normal_ratio", "wall sigma_n / overburden"), ("wall_share_model", "walls, model"))
    rows, out = [], {}
    for f in sel:
        lm = f["layer_momentum"]
        m = lm["mean"]
        out[f["case"]] = {k: m[k] for k, _ in cols} | {"mu0_model": lm["mu0_model"], "mu_w_model": lm["mu_w_model"],
                                                      "largest_gap": lm["largest_gap"],
                                                      "windows": len(lm["windows"])}
        rows.append("<tr><td>" + html.escape(f["case"]) + f"</td><td>{f['L'] / f['D']:.0f}</td><td>{f['B'] / f['D']:.1f}</td>"
                    + "".join(f"<td>{m[k]['mean']:.3f} &plusmn; {m[k]['se']:.3f}</td>" for k, _ in cols)
                    + f"<td>{lm['mu0_model']:.3f}</td><td>{lm['mu_w_model']:.3f}</td></tr>")
    head = "".join(f"<th>{html.escape(h)}</th>" for h in ("run", "L/D", "B/D", *[c for _, c in cols], "model mu0", "model mu_w"))
    fig, ax = plt.subplots(figsize=(7.5, 4.0), layout="constrained")
    # one column per run (sorted by L/D, then B/D), so that runs at one L/D stay apart; each
    # run's own model values as short dashes beside its points (materials may differ)
    order = sorted(range(len(sel)), key=lambda i: (sel[i]["L"] / sel[i]["D"], sel[i]["B"] / sel[i]["D"]))
    sel = [sel[i] for i in order]
    i = np.arange(len(sel))
    for k, lab, c, dx, model in (("mu_base", "basal friction (its model mu0: dash)", "tab:brown", -0.24, "mu0_model"),
                                 ("wall_mu_mobilised", "wall friction along the slope (its model mu_w: dash)", "tab:blue", -0.08, "mu_w_model"),
                                 ("wall_normal_ratio", "wall normal stress / overburden (model 1)", "tab:purple", 0.08, None),
                                 ("residual_over_G", "momentum residual / gravity (0 if closed)", "0.4", 0.24, None)):
        v = np.array([f["layer_momentum"]["mean"][k]["mean"] for f in sel])
        e = np.array([f["layer_momentum"]["mean"][k]["se"] for f in sel])
        ax.errorbar(i + dx, v, yerr=np.nan_to_num(e), fmt="o", color=c, ms=4, capsize=2, label=lab)
        ref = [f["layer_momentum"][model] for f in sel] if model else [1.0 if k == "wall_normal_ratio" else 0.0] * len(sel)
        ax.hlines(ref, i + dx - 0.07, i + dx + 0.07, color=c, lw=1.5)
    ax.set_xticks(i, [f"{f['case']}\nL/D {f['L'] / f['D']:.0f}, B/D {f['B'] / f['D']:.0f}" for f in sel],
                  rotation=60, fontsize=6, ha="right")
    ax.set_ylabel("measured in the layer")
    ax.set_title("Closures of the layer model, measured")
    ax.legend(fontsize=6)
    save_figure(fig, tmp / "layer_closures.png")
    figs = [("layer_closures.png", "The avalanching layer's closures measured from its momentum balance "
             "(means over the descent windows, standard errors across them): basal friction, wall friction "
             "along the slope and the wall normal stress against the hydrostatic overburden, with the model's "
             "values dashed; the residual shows the balance closes.")]
    part = ("<h2>Layer closures from the momentum balance</h2><p>The measured slope tan(alpha) is split "
            "into what the base, the walls and the gradient of the momentum flux carry "
            "(scripts/fit.py layer_momentum). Model: base mu0 on a hydrostatic base, walls 2 mu_w / B "
            "times the overburden.</p><table><tr>" + head + "</tr>" + "".join(rows) + "</table>")
    return figs, [part], {"layer_closures": out}


def campaign_verdicts(fits) -> list[str]:
    """The campaign's verdicts in a few plain sentences, for the top of its page."""
    est = [f.get("estimators") or {} for f in fits]
    decisive = [f["case"] for f, e in zip(fits, est) if e.get("decisive_range")]
    out = [f"Deep flow: {len(decisive)} of {len(fits)} runs take their rows far enough above the "
           "virtual origin (30 Z0 and Z K / L^2 = 0.1) for the estimator not to decide K"
           + (f" ({', '.join(decisive)})." if decisive else "; in the others the fit through the origin "
              "and the fit with a virtual origin differ, and verdicts are given under both.")]
    for f, e in zip(fits, est):
        if f["case"] in decisive and e.get("upper"):
            u = e["upper"]
            out.append(f"{f['case']}: over its upper rows K = {u['K_origin'] * 1e3:.2f} ± {u['K_origin_se'] * 1e3:.2f} mm "
                       f"through the origin and {u['K_virtual_origin'] * 1e3:.2f} ± {u['K_virtual_origin_se'] * 1e3:.2f} mm "
                       f"with a virtual origin (lambda {u['K_virtual_origin'] / f['B']:.3f}).")
    gated = [f for f in fits if (f.get("avalanche") or {}).get("gates") is not None]
    verdict = [f for f in gated if f["avalanche"].get("verdict_window_indices")]
    out.append(f"Layer: {len(gated) - len(verdict)} of {len(gated)} runs with descent windows have no verdict "
               "window (gated by analysis.layer_gate, quasi-steady, trend-free residuals), so no closure is "
               "called failed there.")
    for f in verdict:
        lm, av = f.get("layer_momentum") or {}, f["avalanche"]
        pm = av.get("prediction_matches")
        out.append(f"{f['case']}: verdict {av['verdict_windows']}: the closure departing most is "
                   f"{lm.get('closure_verdict') or 'none'}; the no-tuning prediction "
                   + ("matches" if pm else "does not match") + " within 2 s.e. in those windows.")
    return out


def beverloo(b_minus, C, k, D):
    return C * np.sqrt(G) * np.clip(b_minus - k * D, 0, None) ** 1.5


@command_line
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("-o", "--out", default="reports/campaign")
    a = ap.parse_args(argv)
    every_run = list(a.runs)   # the Table 1 analogue lists them all
    # the campaign is of draining silos; a recirculating run (drain.recirculate) holds H and
    # its rows reach far higher, so it is set beside its draining peers on the results page
    recirculating = [r for r in a.runs if (Path(r) / "case.json").is_file()
                     and ladder.case_params(r).get("drain", {}).get("recirculate", False)]
    a.runs = [r for r in a.runs if r not in recirculating]
    # and of one material: a run in another (the glass-matched one) is set beside its peer
    # in the shipped material on the results page
    other = [r for r in a.runs if (Path(r) / "case.json").is_file() and not ladder.shipped_material(ladder.case_params(r))]
    if other:
        print("campaign: runs in another material left out (compared on the results page): "
              + ", ".join(Path(r).name for r in other))
    a.runs = [r for r in a.runs if r not in other]
    fits = [load_fit(Path(r) / "fit.json") for r in a.runs]
    out = Path(a.out)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    B = np.array([f["B"] for f in fits])
    D = np.array([f["D"] for f in fits])
    K = np.array([f["K"] for f in fits])
    Kse = np.array([f["K_stderr"] for f in fits])
    # lambda by weighted least squares through the origin: K = lambda B
    w = 1 / np.maximum(Kse, 1e-12) ** 2
    lam = float(np.sum(w * B * K) / np.sum(w * B * B))
    lam_se = float(np.sqrt(1 / np.sum(w * B * B)))
    summary = {"runs": [f["case"] for f in fits], "lambda": lam, "lambda_stderr": lam_se,
               "paper_lambda": PAPER_LAMBDA}
    # K = K0 + lambda' B, weighted, when the runs span two gaps or more (errors scaled by
    # sqrt(chi^2/dof) when that exceeds 1)
    affine = None
    if len(np.unique(B)) >= 2 and len(fits) >= 3:
        f = ladder.weighted_linear_fit(np.column_stack([np.ones_like(B), B]), K, Kse)
        affine = {"K0": f["p"][0], "K0_stderr": f["se"][0], "lambda": f["p"][1],
                  "lambda_stderr": f["se"][1], "chi2_dof": f["chi2_dof"]}
        summary["affine_K0_plus_lambda_B"] = affine
    figs = []
    # figure 9: K against B; and K against D at fixed B
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    axes[0].errorbar(B * 1e3, K * 1e3, yerr=Kse * 1e3, fmt="ko", ms=4, label="DEM runs")
    bb = np.linspace(0, B.max() * 1.1, 10)
    axes[0].plot(bb * 1e3, lam * bb * 1e3, "b-", label=f"K = {lam:.3f} B (fit)")
    axes[0].plot(bb * 1e3, PAPER_LAMBDA * bb * 1e3, "b--", lw=0.8, label=f"K = {PAPER_LAMBDA} B (paper)")
    if affine:
        axes[0].plot(bb * 1e3, (affine["K0"] + affine["lambda"] * bb) * 1e3, "g-",
                     label=f"K = {affine['K0'] * 1e3:.2f} mm + {affine['lambda']:.3f} B")
    axes[0].set_xlabel("gap B (mm)")
    axes[0].set_ylabel("kinematic constant K (mm)")
    axes[0].set_title("K against B (fig. 9)")
    axes[0].legend(fontsize=7)
    # pairs at one B joined only within one width in grains (L/D) and with the default side
    # walls (a frictionless-wall control is another experiment)
    default_contact = np.array([ladder.default_contact(ladder.case_params(r) if (Path(r) / "case.json").is_file()
                                                            else None) for r in a.runs], bool)
    LDr = np.round(np.array([f["L"] / f["D"] for f in fits]))
    for Bv in np.unique(B):
        for ld in np.unique(LDr):
            sel = (B == Bv) & (LDr == ld) & default_contact
            if len(np.unique(D[sel])) > 1:
                o = np.argsort(D[sel])
                axes[1].errorbar(D[sel][o] * 1e3, K[sel][o] * 1e3, yerr=Kse[sel][o] * 1e3, fmt="o-", ms=4,
                                 label=f"B = {Bv * 1e3:.1f} mm, L/D = {ld:.0f}")
    axes[1].set_xlabel("grain diameter D (mm)")
    axes[1].set_ylabel("K (mm)")
    axes[1].set_title("K against D at fixed B")
    if axes[1].lines:
        axes[1].legend(fontsize=7)
    else:
        axes[1].text(0.5, 0.5, "no pair of runs with one B and two D", ha="center",
                     transform=axes[1].transAxes)
    save_figure(fig, tmp / "K_vs_B_D.png")
    figs.append(("K_vs_B_D.png", "Kinematic constant K fitted per run against the gap B, with "
                 "K = lambda B (paper figure 9), and against the grain size D at fixed B."))
    # finite size: lambda = K/B against the silo's width in grains
    LD = np.array([f["L"] / f["D"] for f in fits])
    if len(np.unique(np.round(LD))) >= 2:
        fig, ax = plt.subplots(figsize=(5.4, 3.8), layout="constrained")
        Kv = np.array([f.get("K_virtual_origin", np.nan) for f in fits])
        Kvs = np.array([f.get("K_virtual_origin_stderr", np.nan) for f in fits])
        BDr = np.round(np.array([f["B"] / f["D"] for f in fits]), 1)
        # one colour per gap B/D; filled circles through the origin, open squares with a
        # virtual origin
        for bd, c in zip(sorted(set(BDr)), itertools.cycle(plt.rcParams["axes.prop_cycle"].by_key()["color"])):
            m = BDr == bd
            ax.errorbar(LD[m], (K / B)[m], yerr=(Kse / B)[m], fmt="o", color=c, ms=4, capsize=2,
                        label=f"B/D = {bd:g}, through the origin")
            if np.isfinite(Kv[m]).any():
                ax.errorbar(LD[m] + 0.8, (Kv / B)[m], yerr=(Kvs / B)[m], fmt="s", color=c, mfc="none",
                            ms=4, capsize=2, label=f"B/D = {bd:g}, virtual origin")
        ax.axhline(PAPER_LAMBDA, color="b", ls="--", lw=0.8, label=f"paper, {PAPER_LAMBDA} (L/D = 79-120)")
        ax.set_xlabel("L / D")
        ax.set_ylabel(r"$\lambda = K/B$")
        ax.set_title("Size ladder")
        ax.legend(fontsize=6, ncol=2)
        save_figure(fig, tmp / "lambda_vs_LD.png")
        figs.append(("lambda_vs_LD.png", "lambda = K/B of each run against the silo width in grain "
                     "diameters, with the paper's value (measured at L/D = 79-120)."))
    # figure 10: collapse with H^
    fig, grid = plt.subplots(2, 2, figsize=(8, 6.4), layout="constrained")
    axes = grid[0]
    # one colour and marker per run (ten colours repeat beyond ten runs; markers tell them apart)
    styles = [(plt.cm.tab10(i % 10), "os^D"[(i // 10) % 4]) for i in range(len(fits))]
    for f, (col, mk) in zip(fits, styles):
        Hh = np.array(f["Z_data"]) * f["B"] / f["L"] ** 2
        axes[0].plot(Hh, f["Jmax_data"], mk, color=col, ms=2.5, label=f["case"])
        axes[1].plot(Hh, f["Xmax_data"], mk, color=col, ms=2.5)
        # against each run's own Z^ = (Z - Z0) K / L^2 (virtual origin): H^ assumes K = lambda B
        # for every run, so runs of other K / B (other B/D) form strands above
        zh = (np.array(f["Z_data"]) - f["Z0"]) * f["K_virtual_origin"] / f["L"] ** 2
        grid[1][0].plot(zh, f["Jmax_data"], mk, color=col, ms=2.5)
        grid[1][1].plot(zh, f["Xmax_data"], mk, color=col, ms=2.5)
    zz = np.linspace(1e-3, 0.35, 200)
    jz, xz = kinematic.max_current(zz)
    for ax, v in ((grid[1][0], jz), (grid[1][1], xz)):
        ax.plot(zz, v, "k-", lw=1, label="theory (4.5)")
        ax.set_xlabel(r"each run's $\hat Z = (Z - Z_0) K / L^2$ (virtual origin)")
    grid[1][0].set_ylabel(r"$J_{max}/Q$")
    grid[1][1].set_ylabel(r"$X_{max}/L$")
    grid[1][0].legend(fontsize=6)
    grid[1][0].set_title("The same rows, each at its own K and Z0")
    hh = np.linspace(1e-3, max(np.max(np.array(f["Z_data"]) * f["B"] / f["L"] ** 2) for f in fits) * 1.05, 200)
    for lm, st, lab in ((lam, "b-", f"theory, lambda = {lam:.3f}"), (PAPER_LAMBDA, "b--", f"theory, lambda = {PAPER_LAMBDA}")):
        j, x = kinematic.max_current(lm * hh)
        axes[0].plot(hh, j, st, lw=1, label=lab)
        axes[1].plot(hh, x, st, lw=1)
    axes[0].set_xlabel(r"$\hat H = H B / L^2$")
    axes[0].set_ylabel(r"$J_{max}/Q$")
    axes[1].set_xlabel(r"$\hat H = H B / L^2$")
    axes[1].set_ylabel(r"$X_{max}/L$")
    axes[0].set_title("Maximum current (fig. 10a)")
    axes[1].set_title("Its location (fig. 10b)")
    axes[0].legend(fontsize=6)
    save_figure(fig, tmp / "collapse.png")
    figs.append(("collapse.png", "J_max/Q and X_max/L of all runs against H^ = H B / L^2, over the "
                 f"theory with the fitted lambda and with the paper's {PAPER_LAMBDA} (paper figure 10); below, "
                 "the same rows against each run's own Z^ = (Z - Z0) K / L^2. The strands of the top "
                 "row are runs of different K / B: H^ assumes K = lambda B with one lambda, which the "
                 "K-B-D fits reject; each run's rows lie on (4.5) at its own K and Z0."))
    # Beverloo-type law over the side-orifice runs
    side = [f for f in fits if f["geometry"] == "side"]
    bvals = np.array([f["b"] for f in side])
    Dv = np.array([f["D"] for f in side])
    Qm = np.array([f["Q_meter"] for f in side])
    if len(side) >= 3 and np.isfinite(Qm).all():
        def law(X, C, k):
            return beverloo(X[0], C, k, X[1])
        try:
            (C, k), cov = curve_fit(law, np.vstack([bvals, Dv]), Qm, p0=(0.4, 2.0), maxfev=20000)
            summary.update(beverloo_C=float(C), beverloo_k=float(k),
                           beverloo_k_stderr=float(np.sqrt(cov[1, 1])) if np.isfinite(cov[1, 1]) else None)
        except RuntimeError:
            C = k = float("nan")
        fig, ax = plt.subplots(figsize=(4.4, 3.4))
        xx = np.clip(bvals - k * Dv, 0, None) ** 1.5 if np.isfinite(k) else bvals ** 1.5
        Bs = np.array([f["B"] for f in side])
        for Bv in np.unique(Bs):
            sel = Bs == Bv
            ax.plot(xx[sel] * 1e3 ** 1.5, Qm[sel] * 1e6, "o", label=f"DEM, B = {Bv * 1e3:.0f} mm")
        if np.isfinite(k):
            s = np.linspace(0, xx.max() * 1.1, 10)
            ax.plot(s * 1e3 ** 1.5, C * np.sqrt(G) * s * 1e6, "k-",
                    label=f"C g^1/2 (b - kD)^3/2: C = {C:.3f}, k = {k:.2f}")
        ax.set_xlabel(r"$(b - kD)^{3/2}$ (mm$^{3/2}$)")
        ax.set_ylabel(r"$Q$ (mm$^2$/s)")
        ax.set_title("Outflow against the Beverloo-type law")
        ax.legend(fontsize=7)
        save_figure(fig, tmp / "beverloo.png")
        figs.append(("beverloo.png", "Metered outflow per unit gap against (b - k D)^(3/2) with C and "
                     "k fitted: a Beverloo-type law for the side orifice. At one opening the discharge "
                     "per unit gap still grows with the gap B (wall friction), which this law does not "
                     "carry."))
    vfigs, vparts, vout = verdicts(a.runs, fits, tmp)
    figs += vfigs
    summary.update(vout)
    lfigs, lparts, lout = layer_closures(fits, tmp)
    figs += lfigs
    vparts += lparts
    summary.update(lout)
    ffigs, fparts, fout = flux_balance(a.runs, fits, tmp)
    figs += ffigs
    vparts += fparts
    summary.update(fout)
    # table
    rows = []
    pb = table1.paper_beverloo()
    for run in every_run:
        f = load_fit(Path(run) / "fit.json")
        rho_s = ladder.case_params(run)["grains"]["density"]
        mark = (" (recirculating)" if run in recirculating else " (other material)" if run in other else "")
        rows.append({"case": f["case"] + mark, "B_mm": f["B"] * 1e3, "D_mm": f["D"] * 1e3, "b_mm": f["b"] * 1e3,
                     "mdot_g_s": f["Q_meter"] * f["c0"] * f["B"] * rho_s * 1e3,
                     "Q_mm2_s": f["Q"] * 1e6, "Q_meter_mm2_s": f["Q_meter"] * 1e6,
                     **table1.row(run, f, pb), "K_mm": f["K"] * 1e3,
                     "lambda": f["lambda"], "surface_angle_deg": f["surface_angle_deg"]})
    summary["table"] = rows
    summary["paper_beverloo"] = {k: pb[k] for k in ("C", "C_se", "k", "k_se", "camera_over_scale")}
    def cell(v, fmt):
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)
    def pm_cell(v, se, fmt):
        return "-" if v is None else f"{format(v, fmt)} +- {format(se, fmt)}" if se is not None else format(v, fmt)
    head = ("run", "B (mm)", "D (mm)", "b (mm)", "mdot (g/s)", "Q (mm^2/s)", "Q meter", "Q^", "I_max",
            "Q meter / paper's Beverloo fit", "camera / gap average", "camera / meter",
            "K (mm)", "lambda", "angle (deg)")
    trs = "\n".join("<tr>" + "".join(f"<td>{x}</td>" for x in (
        html.escape(r["case"]), cell(r["B_mm"], ".1f"), cell(r["D_mm"], ".2f"), cell(r["b_mm"], ".1f"),
        cell(r["mdot_g_s"], ".2f"), cell(r["Q_mm2_s"], ".0f"), cell(r["Q_meter_mm2_s"], ".0f"),
        cell(r["Qhat"], ".2f"), cell(r["I_max"], ".3f"),
        pm_cell(r["Q_meter_over_beverloo"], r["Q_meter_over_beverloo_se"], ".2f"),
        pm_cell(r["camera_over_gap"], r["camera_over_gap_se"], ".3f"), cell(r["camera_over_meter"], ".3f"),
        cell(r["K_mm"], ".3f"), cell(r["lambda"], ".3f"),
        cell(r["surface_angle_deg"], ".1f"))) + "</tr>" for r in rows)
    # the paper's rows: its camera discharge Q over the scale's mdot / (c0 rho_s B) is its
    # "camera / meter"
    ptrs = "\n".join("<tr>" + "".join(f"<td>{x}</td>" for x in (
        f"paper {r['run']}", r["B_mm"], r["D_mm"], r["b_mm"], r["mdot_g_s"], r["Q_mm2_s"], "-", r["Qhat"],
        r["I_max"], "-", "-", f"{table1.paper_camera_over_scale(r):.3f}", "-", "-", "-")) + "</tr>"
        for r in paper_table1())
    th = "".join(f"<th>{h}</th>" for h in head)
    body = "\n".join(f'<figure><img src="{n}"><figcaption>{html.escape(c)}</figcaption></figure>'
                     for n, c in figs)
    verdicts_top = "".join(f"<li>{html.escape(v)}</li>" for v in campaign_verdicts(fits))
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>Campaign</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} td,th{{padding:2px 8px;text-align:right;white-space:nowrap}}
table{{display:block;overflow-x:auto;max-width:100%}}
img{{max-width:100%}}</style></head><body>
<h1>Campaign: {len(fits)} DEM runs against the kinematic model</h1>
<h2>Verdicts</h2><ul>{verdicts_top}</ul>
<h2>Details</h2>
<p>Fitted lambda = K/B = {lam:.3f} +- {lam_se:.3f} (paper: {PAPER_LAMBDA} for glass beads).
{(f"K = K0 + lambda B: K0 = {affine['K0'] * 1e3:.2f} +- {affine['K0_stderr'] * 1e3:.2f} mm, "
  f"lambda = {affine['lambda']:.3f} +- {affine['lambda_stderr']:.3f} (chi^2/dof {affine['chi2_dof']:.1f}).")
 if affine else "K = K0 + lambda B needs runs at two gaps or more."}
Numbers in <a href="summary.json">summary.json</a>.{(" Not in this campaign's fits (recirculating drains, compared "
 "with their draining peers in docs/results.md): " + html.escape(", ".join(Path(r).name for r in recirculating)) + ".")
 if recirculating else ""}{(" Nor are the runs in another material (compared with their peers in the shipped "
 "material in docs/results.md): " + html.escape(", ".join(Path(r).name for r in other)) + ".")
 if other else ""} All of them are in the Table 1 analogue at the end.</p>
{"".join(vparts)}
{body}
<h2>Runs in the form of Table 1 (DEM above, the paper's experiments below)</h2>
<table><tr>{th}</tr>
{trs}
{ptrs}
</table></body></html>"""
    (tmp / "index.html").write_text(page)
    atomic_json(tmp / "summary.json", summary)
    replace_dir(tmp, out)
    print(f"campaign report: {out / 'index.html'} (lambda = {lam:.3f} +- {lam_se:.3f})")


if __name__ == "__main__":
    main()
