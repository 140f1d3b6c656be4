"""docs/results.md from the committed reference fits (reference/<case>/fit.json): every
number on the page is written here from JSON, none by hand.

    python scripts/results_page.py            (make results-page)
    python scripts/results_page.py --check    (exit 1 when docs/results.md is stale)

Sections: the deep flow of every run under both estimators, with the range of its rows in
virtual-origin heights; the decisive-range run(s); the orifice pair; the layer's closures
tested for stationarity across the descent windows; a Table 1 analogue (Q^, I_max, the
metered discharge against the paper's Beverloo fit, the camera's discharge against the gap
average and the meter).
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

from dem_cases.atomic import atomic_write
from analysis import layer_gate, stationarity
from analysis.scoring import RunData, format_params, load_theory, score
from model.calibrate import PAPER_LAMBDA, fit_rows
from model.theories import SHIPPED
from analysis import ladder
from analysis import table1
from analysis.table1 import beverloo_ratio, paper_beverloo

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "results.md"


def fits() -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(ROOT.glob("reference/*/fit.json"))]


def pm(v, se, scale=1.0, f=".3f"):
    if v is None or se is None:
        return "-"
    return f"{v * scale:{f}} ± {se * scale:{f}}"


def yes(v):
    return "-" if v is None else ("yes" if v else "no")


def deep_table(fs) -> list[str]:
    rows = ["| run | L/D | B/D | b/D | rows Z (mm) | Z_max / Z0 | Z_max K / L² | K origin (mm) | "
            "K virtual origin (mm) | Z0 (mm) | λ origin | λ virtual origin | upper rows: estimators agree | "
            "GLS: K virtual origin (mm) | GLS: Z0 (mm) | GLS fit p | dK/dZ | out of sample p |",
            "| --- | " + "--- | " * 17]
    for f in fs:
        e = f.get("estimators") or {}
        up = e.get("upper") or {}
        D = f["D"]
        rows.append(
            f"| {f['case']} | {f['L'] / D:.0f} | {f['B'] / D:.0f} | {f['b'] / D:.0f} | "
            f"{f['Z_range'][0] * 1e3:.0f}-{f['Z_range'][1] * 1e3:.0f} | {e.get('Z_max_over_Z0', float('nan')):.1f} | "
            f"{e.get('Zhat_max', float('nan')):.3f} | {pm(f['K'], f['K_stderr'], 1e3)} | "
            f"{pm(f['K_virtual_origin'], f['K_virtual_origin_stderr'], 1e3)} | {pm(f['Z0'], f['Z0_stderr'], 1e3, '.1f')} | "
            f"{pm(f['lambda'], f['lambda_stderr'])} | "
            f"{pm(f['K_virtual_origin'] / f['B'], f['K_virtual_origin_stderr'] / f['B'])} | "
            f"{yes(up.get('agree'))} | {gls_cells(f)} |")
    return rows


def _p(v):
    return "-" if v is None else (f"{v:.2g}" if v >= 0.01 else f"{v:.0e}")


def gls_cells(f) -> str:
    """The covariance-aware fit's cells (fit.json ``deep_inference``, model.inference)."""
    g = f.get("deep_inference") or {}
    if "virtual_origin" not in g:
        return " | ".join(["-"] * 5)
    v, c, o = g["virtual_origin"], g["curvature"], g["out_of_sample"]
    return (f"{pm(v['K'], v['K_se'], 1e3)} | {pm(v['Z0'], v['Z0_se'], 1e3, '.1f')} | {_p(v['p_value'])} | "
            f"{pm(c['dK_dZ'], c['dK_dZ_se'], 1, '.3f')} | {_p(o.get('p_value'))}")


def theory_scores(f) -> list[str]:
    """The shipped theories scored on one committed run (what `silo-score` prints)."""
    run = RunData.from_run_dir(ROOT / "reference" / f["case"])
    out = ["| theory | chi²/dof | NRMS of J | pull trend per 10 mm | parameters |", "| --- | --- | --- | --- | --- |"]
    for spec in SHIPPED.values():
        s = score(load_theory(spec), run)
        par = format_params(s.params)
        out.append(f"| {s.theory} | {s.chi2_dof:.2f} | {s.nrms_J:.3f} | "
                   f"{s.pull_trend_per_10mm:+.2f} ± {s.pull_trend_per_10mm_se:.2f} | {par} |")
    return out + [""]


def decisive(fs) -> list[str]:
    out = []
    chosen = [f for f in fs if (f.get("estimators") or {}).get("decisive_range")]
    if not chosen:
        reach = [f for f in fs if (f.get("estimators") or {}).get("Z_max_over_Z0")]
        far = max(reach, key=lambda f: f["estimators"]["Z_max_over_Z0"] * f["estimators"]["Zhat_max"])
        e = far["estimators"]
        out += ["No committed run reaches Z_max >= 30 Z0 and Z_max K / L² >= 0.1 together, over rows whose "
                f"current is measured (J_max >= 3 s.e.). The one that reaches furthest is {far['case']}: "
                f"{e['Z_max_over_Z0']:.1f} Z0 and Z K / L² = {e['Zhat_max']:.2f}.", ""]
        chosen = [far]
    for f in chosen:
        e = f["estimators"]
        up, lo = e["upper"], e["lower"]
        out += [f"### {f['case']}", "",
                f"Rows from Z = {f['Z_range'][0] * 1e3:.0f} to {f['Z_range'][1] * 1e3:.0f} mm, with a measured "
                f"current up to {e['Z_max'] * 1e3:.0f} mm, reach {e['Z_max_over_Z0']:.1f} virtual-origin heights (Z0 = {pm(e['Z0'], e['Z0_se'], 1e3, '.1f')} mm) "
                f"and Z K / L² = {e['Zhat_max']:.2f}.", "",
                "| rows | Z (mm) | K origin (mm) | K virtual origin (mm) | Z0 (mm) | difference / its s.e. | "
                "origin / virtual expected from Z0 |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for name, h in (("lower half", lo), ("upper half", up)):
            out.append(f"| {name} | {h['Z_range'][0] * 1e3:.0f}-{h['Z_range'][1] * 1e3:.0f} | "
                       f"{pm(h['K_origin'], h['K_origin_se'], 1e3)} | "
                       f"{pm(h['K_virtual_origin'], h['K_virtual_origin_se'], 1e3)} | "
                       f"{pm(h['Z0'], h['Z0_se'], 1e3, '.1f')} | {h['difference'] / h['difference_se']:+.1f} | "
                       f"{h['origin_over_virtual_expected']:.3f} |")
        out += ["", f"- The virtual-origin K of the two halves differ by "
                    f"{pm(e['virtual_origin_halves_differ_by'], e['virtual_origin_halves_differ_se'], 1e3)} mm "
                    f"(agree within 2 s.e.: {yes(e['virtual_origin_halves_agree'])}); through the origin the halves "
                    f"differ by {pm(f['halves_differ_by'], f['halves_differ_stderr'], 1e3)} mm.",
                f"- Over the upper rows the fit through the origin is "
                f"{up['K_origin'] / up['K_virtual_origin']:.3f} of the virtual-origin K (the offset alone "
                f"gives {up['origin_over_virtual_expected']:.3f}, Z0 Σ w Z / Σ w Z²; that the two fits obey "
                f"this ratio is an identity of weighted least squares, not a test).",
                f"- chi²/dof over all rows: {f['K_chi2_dof']:.2f} through the origin, "
                f"{f['K_virtual_origin_chi2_dof']:.2f} with a virtual origin.", "",
                "The shipped theories on these rows (`silo-score reference/" + f["case"] + "`; chi² of "
                "J_max/Q itself rather than of its inverse F^-1 as in the fits above, errors from the rows alone, "
                "without the instrument factor):", "", *theory_scores(f)]
    return out


def local_k_text(fs) -> list[str]:
    fam = local_k_family(fs)
    if not fam:
        return []
    return ["### K against height", "",
            "K fitted through the origin on sliding windows of rows (each run's `local_K`), for the runs of "
            "the silo and material whose rows reach furthest (" + ", ".join(f["case"] for f in fam) + "): a "
            "constant K would put every window on one level. Drawn by `make results-page`.", "",
            f"![local K against height](figures/{LOCAL_K_FIGURE.name})", ""]


def _same_but_orifice(f) -> tuple:
    """What must match for two runs to differ in the orifice only: L, B, D, the grains'
    material and the contact parameters (the walls' friction among them). The fill and the
    final height may differ: the K of each is then also compared over the rows both have."""
    case = _params(f)
    return (round(f["L"], 6), round(f["B"], 6), round(f["D"], 6),
            json.dumps(case.get("grains", {}), sort_keys=True),
            json.dumps(case.get("contact", {}), sort_keys=True), case.get("material"),
            _recirculating(f))


def _params(f) -> dict:
    return json.loads((ROOT / "reference" / f["case"] / "case.json").read_text())["params"]


def _recirculating(f) -> bool:
    return bool(_params(f).get("drain", {}).get("recirculate", False))


def recirculation_check(fs) -> list[str]:
    """Each recirculating run beside the draining runs of its geometry, orifice and
    material: K over the rows they share, under both estimators. Re-insertion changes the
    top boundary (grains rain onto the surface) and holds H; the deep flow below should
    not notice."""
    out = []
    for r in (f for f in fs if _recirculating(f)):
        key = _same_but_orifice(r)[:-1] + (round(r["b"], 6),)
        peers = [f for f in fs if not _recirculating(f)
                 and _same_but_orifice(f)[:-1] + (round(f["b"], 6),) == key]
        if not peers:
            continue
        g = [r] + sorted(peers, key=lambda f: f["case"])
        lo = max(min(f["Z_data"]) for f in g)
        hi = min(max(f["Z_data"]) for f in g)
        out += [f"`{r['case']}` holds H at {_params(r)['geometry']['fill_height'] * 1e3:.0f} mm by "
                "re-inserting the metered grains; the draining runs of the same geometry, orifice and "
                f"material over the rows all share (Z = {lo * 1e3:.0f}-{hi * 1e3:.0f} mm):", "",
                "| run | drain | Q meter (mm²/s) | rows (mm) | K origin, shared rows (mm) | "
                "K virtual origin, shared rows (mm) |", "| --- | --- | --- | --- | --- | --- |"]
        for f in g:
            ko = _common_rows_K(f, lo, hi, False)
            kv = _common_rows_K(f, lo, hi, True)
            out.append(f"| {f['case']} | {'recirculating' if f is r else 'draining'} | "
                       f"{f['Q_meter'] * 1e6:.0f} | {min(f['Z_data']) * 1e3:.0f}-{max(f['Z_data']) * 1e3:.0f} | "
                       f"{pm(*ko, 1e3)} | {pm(*kv, 1e3)} |")
        out.append("")
    return out or ["No committed recirculating run has a draining run of the same geometry, "
                   "orifice and material.", ""]


def _common_rows_K(f, lo, hi, virtual_origin):
    Z = np.asarray(f["Z_data"])
    m = (Z >= lo) & (Z <= hi)
    if m.sum() < 4:
        return None, None
    r = fit_rows(Z[m], np.asarray(f["Jmax_data"])[m], np.asarray(f["Jmax_se_data"])[m], f["L"],
                 virtual_origin=virtual_origin)
    return r["K"], r["K_se"] * f.get("K_stderr_factor", 1.0)


def orifice_pairs(fs) -> list[str]:
    """Runs that differ in b only (same L, B, D, material and contacts)."""
    out = []
    groups = {}
    for f in fs:
        groups.setdefault(_same_but_orifice(f), []).append(f)
    for g in groups.values():
        bs = sorted({round(f["b"], 6) for f in g})
        if len(bs) < 2:
            continue
        lo = max(min(f["Z_data"]) for f in g)
        hi = min(max(f["Z_data"]) for f in g)
        out += [f"Over each run's own rows, and over the rows they share (Z = {lo * 1e3:.0f}-{hi * 1e3:.0f} mm), "
                "with the same instrument factor on the errors:", "",
                "| run | b/D | b/L | Q meter (mm²/s) | rows (mm) | K origin (mm) | K virtual origin (mm) "
                "| K origin, shared rows | K virtual origin, shared rows |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for f in sorted(g, key=lambda f: (f["b"], f["case"])):
            ko = _common_rows_K(f, lo, hi, False)
            kv = _common_rows_K(f, lo, hi, True)
            out.append(f"| {f['case']} | {f['b'] / f['D']:.0f} | {f['b'] / f['L']:.2f} | {f['Q_meter'] * 1e6:.0f} | "
                       f"{min(f['Z_data']) * 1e3:.0f}-{max(f['Z_data']) * 1e3:.0f} | "
                       f"{pm(f['K'], f['K_stderr'], 1e3)} | {pm(f['K_virtual_origin'], f['K_virtual_origin_stderr'], 1e3)} | "
                       f"{pm(*ko, 1e3)} | {pm(*kv, 1e3)} |")
        out.append("")
    return out or ["No committed pair of runs differs in the orifice only.", ""]


def _seed_values(f) -> dict:
    """The quantities compared across realisations: (value, quoted standard error or None)."""
    q = (f.get("window_stationarity") or {}).get("quantities", {})
    def win(name, scale=1.0):
        t = (q.get(name) or {}).get("trend") or {}
        m, se = t.get("mean"), t.get("mean_se")
        return (None, None) if m is None else (m * scale, se * scale)
    return {"K origin (mm)": (f["K"] * 1e3, f["K_stderr"] * 1e3),
            "K origin, error without the instrument factor (mm)":
                (f["K"] * 1e3, f["K_stderr"] / f["K_stderr_factor"] * 1e3),
            "K virtual origin (mm)": (f["K_virtual_origin"] * 1e3, f["K_virtual_origin_stderr"] * 1e3),
            "K virtual origin, error without the instrument factor (mm)":
                (f["K_virtual_origin"] * 1e3, f["K_virtual_origin_stderr"] / f["K_stderr_factor"] * 1e3),
            "lambda (origin)": (f["lambda"], f["lambda_stderr"]),
            "Q meter (mm²/s)": (f["Q_meter"] * 1e6, None),
            "surface angle, windows' mean (deg)": win("surface_angle_deg"),
            "mu_base, windows' mean": win("mu_base"),
            "k_max, windows' mean (10⁻⁶ m³/s²)": win("k_max", 1e6)}


def _seed_base(case: str) -> str:
    """A case's name without its -s<n> seed suffix: realisations share it."""
    import re
    return re.sub(r"-s\d+$", "", case)


def seeds(fs) -> list[str]:
    """Realisations: runs whose case names differ only by a -s<n> suffix (the seed)."""
    groups = {}
    for f in fs:
        groups.setdefault(_seed_base(f["case"]), []).append(f)
    out = []
    for base, g in sorted(groups.items()):
        if len(g) < 2:
            continue
        g = sorted(g, key=lambda f: f["case"])
        vals = [_seed_values(f) for f in g]
        n = len(g)
        # the 95 % interval of a standard deviation estimated from n values (n - 1 dof)
        from scipy.stats import chi2
        lo, hi = np.sqrt((n - 1) / chi2.ppf(0.975, n - 1)), np.sqrt((n - 1) / chi2.ppf(0.025, n - 1))
        out += [f"### {base}: {n} realisations", "",
                f"Everything but the seed identical ({', '.join(f['case'] for f in g)}). The scatter is the "
                f"sample standard deviation over the {n} runs; from {n} values the true one lies within "
                f"{lo:.2f}-{hi:.1f} times it (95 %).", "",
                "| quantity | " + " | ".join(f["case"] for f in g) + " | scatter | mean quoted s.e. | scatter / s.e. |",
                "| --- |" + " --- |" * (n + 3)]
        for name in vals[0]:
            v = [x[name][0] for x in vals]
            se = [x[name][1] for x in vals]
            if any(x is None for x in v):
                continue
            sd = float(np.std(v, ddof=1))
            cells = [f"{a:.3f}" + (f" ± {b:.3f}" if b is not None else "") for a, b in zip(v, se)]
            mse = float(np.mean(se)) if all(x is not None for x in se) else None
            out.append(f"| {name} | " + " | ".join(cells) + f" | {sd:.3f} | "
                       + ("-" if mse is None else f"{mse:.3f}") + " | "
                       + ("-" if not mse else f"{sd / mse:.2f}") + " |")
        out.append("")
        # the instrument factor measured: the realisations' scatter of K over the bootstrap
        # error before the factor is applied (the factor the fit multiplies in)
        fac = g[0]["K_stderr_factor"]
        for label, key in (("through the origin", "K origin, error without the instrument factor (mm)"),
                           ("with a virtual origin", "K virtual origin, error without the instrument factor (mm)")):
            v = [x[key][0] for x in vals]
            r = float(np.std(v, ddof=1)) / float(np.mean([x[key][1] for x in vals]))
            out.append(f"- Error factor measured from the realisations, K {label}: scatter / unfactored "
                       f"standard error = {r:.2f} (95 %: {r * lo:.2f}-{r * hi:.2f}); the fit applies "
                       f"{fac:g}: " + ("consistent." if r * lo <= fac <= r * hi else
                                       ("the applied factor is too large." if fac > r * hi else
                                        "the applied factor is too small.")))
        out.append("")
    return out or ["No committed realisations (cases `<name>-s<n>` beside `<name>`).", ""]


def layer_table(fs) -> list[str]:
    rows = ["| run | windows | drawdown (L) | verdict windows (gate) | never settle (raw trends) | prediction matches | "
            "closure departing most |", "| --- | --- | --- | --- | --- | --- | --- |"]
    gaps = ["| run | layer depth, DEM / model | surface angle, model - DEM (deg) | k_max, model / DEM |",
            "| --- | --- | --- | --- |"]
    for f in fs:
        ws = f.get("window_stationarity")
        if not ws:
            continue
        av = f.get("avalanche") or {}
        lm = f.get("layer_momentum") or {}
        dd = ws["drawdown_L"]
        verdict = lm.get("closure_verdict")
        rows.append(f"| {f['case']} | {len(dd)} | {dd[0]:.2f}-{dd[-1]:.2f} | "
                    f"{', '.join(map(str, av.get('verdict_window_indices') or [])) or '-'} | "
                    f"{stationarity.quantity_names(ws['never_settle']) or '-'} | {yes(av.get('prediction_matches'))} | "
                    f"{verdict if verdict else 'no verdict'} |")
        per = av.get("per_window") or []
        if per and "depth_mean_dem" in per[0]:
            def span(v, fmt):
                v = [x for x in v if np.isfinite(x)]
                return "-" if not v else f"{min(v):{fmt}} to {max(v):{fmt}}"
            gaps.append(f"| {f['case']} | "
                        + span([x["depth_mean_dem"] / x["depth_mean_model"] if x["depth_mean_model"] > 0 else np.nan
                                for x in per], ".2f") + " | "
                        + span([x["angle_model_deg"] - x["angle_dem_deg"] for x in per], "+.1f") + " | "
                        + span([x["k_max_model"] / x["k_max_dem"] for x in per], ".2f") + " |")
    # the drawdown at which each quantity settles (analysis.stationarity.settles_from)
    keys = list(stationarity.WINDOW_QUANTITY_NAMES)
    settle = ["| run | drawdown reached (L) | " + " | ".join(stationarity.WINDOW_QUANTITY_NAMES[k] for k in keys) + " |",
              "| --- | --- | " + " | ".join("---" for _ in keys) + " |"]
    for f in fs:
        ws = f.get("window_stationarity")
        if not ws:
            continue
        qs = ws["quantities"]

        def cell(k):
            if k not in qs:
                return "-"
            x = qs[k]["settles_at_drawdown_L"]
            return "does not settle" if x is None else f"{x:.2f}"
        settle.append(f"| {f['case']} | {ws['drawdown_L'][0]:.2f}-{ws['drawdown_L'][-1]:.2f} | "
                      + " | ".join(cell(k) for k in keys) + " |")
    rows += ["", "The drawdown (in L, from the window's mean height) at which each quantity settles: the "
             "first window from which the remaining ones (at least "
             f"{stationarity.MIN_TAIL}) show no trend beyond {stationarity.TREND_SIGMAS:g} standard errors and "
             "that window lies within the later ones' scatter (each run's `window_stationarity.png` draws it):",
             "", *settle]
    if len(gaps) > 2:
        rows += ["", "The layer model (the calibrated rheology, no tuning) against the DEM, window by window "
                 "(the range over the windows; none is a verdict where the table above says the windows "
                 "are not stationary):", "", *gaps]
    return rows


LONG_DRAWDOWN_L = 3.0   # a run whose windows span this many L of drawdown gets its own table
NEAR_SURFACE_DEPTH_L = 0.3   # where the descent's contrast across the width is read


def _near_surface_slopes(f, H) -> list[tuple]:
    """Per descent window: the least-squares slope across the width (two D from the walls)
    of the DEM's W in the frame descending with the surface, NEAR_SURFACE_DEPTH_L x L below
    the mean surface, with the line fit's standard error; and the kinematic model's slope
    at the same height with the run's K through the origin and with its virtual origin."""
    import h5py

    from model.kinematic import DeepFlow
    L, D = f["L"], f["D"]
    depth = NEAR_SURFACE_DEPTH_L * L
    with h5py.File(ROOT / "reference" / f["case"] / "fields.h5", "r") as F:
        X, Zr = F["surface/X"][()], F["surface/Zrel"][()]
        rows = [F["surface"][k]["W"][()][np.argmin(np.abs(Zr + depth))]
                for k in sorted(F["surface"]) if k.startswith("window_")]
    m = (X > -L + 2 * D) & (X < -2 * D)
    fo, fv = DeepFlow(L, f["K"], f["Q"]), DeepFlow(L, f["K_virtual_origin"], f["Q"])
    out = []
    for h, row in zip(H, rows):
        ok = m & np.isfinite(row)
        (sd, _), cov = np.polyfit(X[ok], row[ok], 1, cov=True)
        z = np.full(ok.sum(), h - depth)
        so = np.polyfit(X[ok], fo.W(X[ok], z), 1)[0]
        sv = np.polyfit(X[ok], fv.W(X[ok], z - f["Z0"]), 1)[0]
        out.append((float(sd), float(np.sqrt(cov[0, 0])), float(so), float(sv)))
    return out


def long_drawdown(fs) -> list[str]:
    """For each run whose descent windows span LONG_DRAWDOWN_L or more: window by window, the
    surface angle the DEM measures, the one the layer model predicts (the calibrated
    rheology, no tuning), and the tilt a flat fill would have gained by then descending with
    the kinematic deep flow alone (model.kinematic.surface_tilt, from the fill height, with
    the run's K through the origin and with its virtual origin)."""
    from model.kinematic import surface_tilt
    out = []
    for f in fs:
        ws = f.get("window_stationarity") or {}
        dd = ws.get("drawdown_L") or []
        per = (f.get("avalanche") or {}).get("windows_model") or []
        if not dd or dd[-1] - dd[0] < LONG_DRAWDOWN_L or len(per) != len(dd):
            continue
        H0 = f["fill"]["fill_height"]
        H = np.array([w["H"] for w in per])
        margin = 2 * f["D"]   # the surface angle's own fit stays two D from the walls
        t_o = np.degrees(np.arctan(surface_tilt(f["L"], f["K"], f["Q"], H0, H, margin)))
        t_v = np.degrees(np.arctan(surface_tilt(f["L"], f["K_virtual_origin"], f["Q"], H0, H, margin, z0=f["Z0"])))
        q = ws["quantities"]
        slopes = _near_surface_slopes(f, H)
        out += [f"`{f['case']}`: {len(dd)} descent windows from {dd[0]:.2f} to {dd[-1]:.2f} L of drawdown "
                f"(H = {H[0] * 1e3:.0f} to {H[-1] * 1e3:.0f} mm, H B / L² = {H[0] * f['B'] / f['L'] ** 2:.2f} to "
                f"{H[-1] * f['B'] / f['L'] ** 2:.2f}). The surface angle trends by "
                f"{pm(q['surface_angle_deg']['trend']['slope'], q['surface_angle_deg']['trend']['slope_se'], f='.1f')} "
                "deg per L; "
                + ("no window is one from which every quantity has settled, so no closure is called failed "
                   "and no prediction matched; never settling: "
                   + stationarity.quantity_names(ws["never_settle"]) + "."
                   if ws["verdict_from"] is None else
                   f"every quantity has settled from window {ws['verdict_from']}."), "",
                "| window | H (mm) | drawdown (L) | surface angle, DEM (deg) | layer model (deg) | "
                "flat fill tilted by the deep flow alone, K origin (deg) | the same, virtual origin (deg) | "
                f"dW/dX {NEAR_SURFACE_DEPTH_L:g} L below the surface, DEM (1/s) | kinematic, K origin | "
                "kinematic, virtual origin |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for i, (w, x) in enumerate(zip(per, dd)):
            sd, sd_se, so, sv = slopes[i]
            out.append(f"| {i} | {w['H'] * 1e3:.0f} | {x:.2f} | {w['angle_dem_deg']:.1f} | {w['angle_model_deg']:.1f} | "
                       f"{t_o[i]:.1f} | {t_v[i]:.1f} | {pm(sd, sd_se, f='.3f')} | {so:.3f} | {sv:.3f} |")
        dem = np.array([w["angle_dem_deg"] for w in per])
        model = np.array([w["angle_model_deg"] for w in per])
        settled = q["surface_angle_deg"]["settles_at_window"] is not None
        faster = int(np.sum((t_o > dem) & (t_v > dem)))
        sl = np.array(slopes)
        even = (np.abs(sl[:, 0]) < np.abs(sl[:, 2])) & (np.abs(sl[:, 0]) < np.abs(sl[:, 3]))
        uneven = int(even.sum())
        h_even = (H[even].min(), H[even].max()) if uneven else (np.nan, np.nan)
        zero = np.abs(sl[:, 0]) < 2 * sl[:, 1]
        flat = int(zero.sum())
        h_flat = (H[zero].min(), H[zero].max()) if flat else (np.nan, np.nan)
        out += ["", f"The layer model puts the surface at {model.min():.1f}-{model.max():.1f} deg in every window; "
                f"the DEM surface goes from {dem[0]:.1f} to {dem[-1]:.1f} deg, and its angle "
                + ("has settled" if settled else "is still rising in the last window") + ". "
                f"In {faster} of {len(dem)} windows the kinematic deep flow with either fitted K would have tilted "
                "a flat fill further than the DEM surface is tilted (the two tilt columns: to first order, every "
                "point of the surface descending with W at the mean height, and no avalanche below the angle "
                "of repose)"
                + (f"; and in {uneven} of {len(dem)} windows (H = {h_even[0] * 1e3:.0f}-{h_even[1] * 1e3:.0f} mm) "
                   f"the DEM's descent {NEAR_SURFACE_DEPTH_L:g} L below the surface varies across the width less "
                   "than the kinematic model's with either K (the last three columns; dW/dX < 0: faster towards "
                   "the orifice)" + (f", and is zero within two standard errors in {flat} (H = {h_flat[0] * 1e3:.0f}-"
                   f"{h_flat[1] * 1e3:.0f} mm)" if flat else "") + ". There the DEM descends more "
                   "evenly near the free surface than the kinematic model with the K of the deep rows, as if K "
                   "went on growing with height up to the surface ('K against height')."
                   if faster == len(dem) and not settled and uneven else "."),
                f"Of these windows, {sum(bool(w['has_layer']) for w in per)} have a layer by the gate "
                "(\"The layer gate and the verdict windows\").", ""]
    return out or ["No committed run has descent windows spanning "
                   f"{LONG_DRAWDOWN_L:g} L of drawdown or more.", ""]


def table1_row(f, pb) -> dict:
    """analysis.table1.row of a committed reference case."""
    return table1.row(ROOT / "reference" / f["case"], f, pb)


def table1_analogue(fs) -> list[str]:
    pb = paper_beverloo()
    lo, hi = pb["camera_over_scale"]
    rows = [f"The paper's Table 1 (`dem_cases/paper/table1.csv`) fitted as Q = C g^1/2 (b - k D)^3/2 gives "
            f"C = {pb['C']:.3f} ± {pb['C_se']:.3f} and k = {pb['k']:.2f} ± {pb['k_se']:.2f}. Its camera "
            f"discharge Q was {lo:.2f}-{hi:.2f} of the scale's mdot / (c0 rho_s B) (c0 = 0.6). Q^ and I_max are "
            "the paper's (2.35) and (3.3) with each run's calibrated mu0, chi and mu_w.", "",
            "| run | B/D | b/D | Q^ | I_max | Q meter / paper's Beverloo fit (± the fit's error there) | camera / gap average | "
            "camera / meter |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for f in fs:
        r = table1_row(f, pb)
        cam = "-" if r["camera_over_gap"] is None else f"{r['camera_over_gap']:.3f} ± {r['camera_over_gap_se']:.3f}"
        # the camera analogue of the paper's Q / (mdot / (c0 rho_s B)): the front layer's
        # velocity discharge over the metered one
        cam_m = "-" if r["camera_over_meter"] is None else f"{r['camera_over_meter']:.3f}"
        qh, im = r["Qhat"], r["I_max"]
        rows.append(f"| {f['case']} | {f['B'] / f['D']:.0f} | {f['b'] / f['D']:.0f} | "
                    f"{'-' if qh is None else f'{qh:.2f}'} | {'-' if im is None else f'{im:.3f}'} | "
                    f"{r['Q_meter_over_beverloo']:.2f} ± {r['Q_meter_over_beverloo_se']:.2f} | {cam} | {cam_m} |")
    return rows


def cluster_table() -> list[str]:
    """paper-run5 at 64, 256 and 1024 ranks from the committed load-balance measurement
    (analysis.decomposition, the same rule as `make estimate`)."""
    from analysis import decomposition as dc
    from dem_cases.case import THROUGHPUT_PER_RANK, load_case
    meas = dc.measured(ROOT)
    if meas is None:
        return ["No committed decomposition measurement (`make decomposition CASE=...` on a run's dumps).", ""]
    case = load_case(ROOT / "dem_cases" / "cases" / "paper-run5.toml")
    p, d = case.params, case.derived
    g, D = p["geometry"], p["grains"]["diameter"]
    h_mean = 0.5 * (g["fill_height"] + d["H_end_estimate"]) + g["orifice_height"]
    rows = [f"`paper-run5` (Table 1 run 5 at the paper's size: {d['grain_count_estimate']:,} grains, "
            f"{d['particle_steps_estimate']:.2e} particle-steps) from the load balance measured on "
            f"`{meas['case']}` ({meas['frames']} frames; `reference/{meas['case']}/decomposition.json`), "
            f"{THROUGHPUT_PER_RANK:.1e} particle-steps/s per rank and a ghost costing "
            f"{meas['ghost_cost_beta']:.2f} of an owned grain's step (calibrated on one node's two-rank "
            "speed-up). Not measured: communication between nodes.", "",
            "| ranks | X slabs: efficiency | X slabs: wall time (h) | X x Z grid: efficiency | X x Z grid: wall time (h) |",
            "| --- | --- | --- | --- | --- |"]
    for n in (64, 256, 1024):
        e = dc.parallel_estimate(meas, n, g["width"], h_mean, D, d["grain_count_estimate"], 1.5 * D)
        t = {k: d["particle_steps_estimate"] / (THROUGHPUT_PER_RANK * n * v["efficiency"]) / 3600 for k, v in e.items()}
        rows.append(f"| {n} | {e['x-slabs']['efficiency']:.2f} | {t['x-slabs']:.1f} | "
                    f"{e['grid']['efficiency']:.2f} | {t['grid']:.1f} |")
    return rows + [""]


FIGURES = ROOT / "docs" / "figures"
LOCAL_K_FIGURE = FIGURES / "local_K_heights.png"


def _family(f) -> tuple:
    """Runs of one silo and material: L, B, D, the grains and the contacts."""
    return _same_but_orifice(f)[:-1]


def local_k_family(fs) -> list[dict]:
    """The runs sharing L, B, D and material with the run whose rows reach furthest
    (Z_max K / L^2), for the figure of K against height."""
    reach = [f for f in fs if (f.get("estimators") or {}).get("Zhat_max") and f.get("local_K")]
    if not reach:
        return []
    top = max(reach, key=lambda f: f["estimators"]["Zhat_max"])
    return sorted((f for f in reach if _family(f) == _family(top)), key=lambda f: (f["b"], f["case"]))


def fig_local_k(fs, path=LOCAL_K_FIGURE):
    """K through the origin on sliding windows of rows (fit.json local_K) against height,
    for local_k_family: whether one K describes a column, run by run."""
    import matplotlib
    matplotlib.use("agg")
    import matplotlib.pyplot as plt
    fam = local_k_family(fs)
    if not fam:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
    markers = iter("osD^v<>ph*")
    for f, c in zip(fam, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 3):
        lk = f["local_K"]
        drain = "recirculating" if _recirculating(f) else "draining"
        ax.errorbar(np.array(lk["Z"]) * 1e3, np.array(lk["K"]) * 1e3, yerr=np.array(lk["K_se"]) * 1e3,
                    fmt=next(markers), ms=3, capsize=1.5, lw=0.7, color=c,
                    label=f"{f['case']} (b = {f['b'] / f['D']:.0f} D, {drain})")
    f0 = fam[0]
    ax.set_xlabel("Z (mm), the middle of each window of rows")
    ax.set_ylabel("local K through the origin (mm)")
    ax.set_title(f"K against height: L = {f0['L'] / f0['D']:.0f} D, B = {f0['B'] / f0['D']:.0f} D", fontsize=9)
    ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


README = ROOT / "README.md"
README_BLOCK = ("<!-- cluster table: generated by scripts/results_page.py -->",
                "<!-- end of cluster table -->")
MUTANTS_BLOCK = ("<!-- mutation run: generated by scripts/results_page.py -->",
                 "<!-- end of mutation run -->")
# the committed record of the last complete mutation run (scripts/mutants.py writes
# bench/out/mutants.json; the record is that file, copied once the run is complete)
MUTANTS = ROOT / "docs" / "mutants.json"


def mutation_text() -> list[str]:
    """The mutation run's kill rate, cost and survivors, from docs/mutants.json."""
    if not MUTANTS.is_file():
        return ["No complete mutation run is committed (`make mutants`)."]
    m = json.loads(MUTANTS.read_text())
    by = {}
    for r in m["results"]:
        k = by.setdefault(r["module"], [0, 0])
        k[0] += 1
        k[1] += r["outcome"] in ("killed", "timeout")
    surv = [r for r in m["results"] if r["outcome"] == "survived"]
    return [f"`make mutants` (seed {m['seed']}, {m['per_module']} mutants drawn per module, {m.get('jobs', 1)} at "
            f"a time): {m['killed']} of {m['mutants']} mutants killed ({100 * m['kill_rate']:.0f} %) in "
            f"{m['wall_time_s'] / 60:.0f} min on this machine's two cores. Per module: "
            + ", ".join(f"`{mod}` {k}/{n}" for mod, (n, k) in by.items()) + ". Survivors (module:line:column, "
            "the change): " + "; ".join(f"{r['module']}:{r['line']}:{r.get('col', '?')} {r['change']}" for r in surv)
            + ". Each is classified in [docs/testing.md](docs/testing.md): the gaps among them have tests now, "
            "the rest are equivalent mutants, and one gap (in a sensitivity figure, not a verdict) is left open."]


TABLE1_BLOCK = ("<!-- table 1: generated by scripts/results_page.py -->", "<!-- end of table 1 -->")


def table1_summary(fs) -> list[str]:
    """One sentence for the README: the metered discharge over the paper's Beverloo fit,
    with that fit's error at the DEM geometries, and the camera over the gap average."""
    pb = paper_beverloo()
    t1 = [table1_row(f, pb) for f in fs]
    r = [(t["Q_meter_over_beverloo"], t["Q_meter_over_beverloo_se"]) for t in t1]
    cams = [(t["camera_over_gap"], f["B"] / f["D"]) for f, t in zip(fs, t1) if t["camera_over_gap"] is not None]
    cam = [c for c, _ in cams]
    low_bd = sorted({round(bd) for c, bd in cams if c < 0.93})
    lo, hi = pb["camera_over_scale"]
    beyond = [f["case"] for f, (v, e) in zip(fs, r) if abs(v - 1) > 2 * e]
    return [f"The metered discharge is {min(v for v, _ in r):.2f}-{max(v for v, _ in r):.2f} times the paper's own "
            f"Beverloo fit of its Table 1 over the {len(fs)} runs. The paper's orifices leave k = {pb['k']:.1f} ± "
            f"{pb['k_se']:.1f}, so the fit itself is uncertain by ± {min(e for _, e in r):.2f}-{max(e for _, e in r):.2f} "
            f"at the runs' b and D; {len(fs) - len(beyond)} runs lie within two of those errors of it, "
            + (f"and {len(beyond)} lie beyond ({', '.join(beyond)}; b = "
               + ", ".join(f"{b * 1e3:g}" for b in sorted({f['b'] for f in fs if f['case'] in beyond})) + " mm)"
               if beyond else "and none beyond")
            + f". The camera (front-wall) discharge is {min(cam):.2f}-{max(cam):.2f} of the gap average (below 0.93 "
            f"only at B/D = {', '.join(str(v) for v in low_bd) or 'none'}), beside the paper's camera-to-scale "
            f"{lo:.2f}-{hi:.2f}."]


def _replace_block(text: str, block, lines) -> str:
    start, end = block
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"{README}: no block between {start!r} and {end!r}")
    return text[:i + len(start)] + "\n" + "\n".join(lines) + "\n" + text[j:]


def readme_text(readme: str) -> str:
    """README.md with its generated blocks replaced: the cluster table (cluster_table())
    and the mutation run (mutation_text())."""
    readme = _replace_block(readme, README_BLOCK, [ln for ln in cluster_table() if ln.startswith("|")])
    readme = _replace_block(readme, TABLE1_BLOCK, table1_summary(fits()))
    readme = _replace_block(readme, MATERIAL_BLOCK, material_summary(fits()))
    readme = _replace_block(readme, DEEP_BLOCK, deep_inference_summary(fits()))
    readme = _replace_block(readme, LAYER_BLOCK, layer_summary(fits()))
    return _replace_block(readme, MUTANTS_BLOCK, mutation_text())


def _lam(f, est):
    if est == "origin":
        return f["lambda"], f["lambda_stderr"]
    return f["K_virtual_origin"] / f["B"], f["K_virtual_origin_stderr"] / f["B"]


def headlines(fs) -> list[str]:
    """The campaign's headline statements evaluated under both estimators, each marked when
    the two disagree."""
    import re
    by = {f["case"]: f for f in fs}
    rows = []
    ests = ("origin", "virtual origin")
    # 1. lambda's trend with the width at B/D = 5 (the width ladder ref-l<L/D>-b5)
    widths = sorted((f for f in fs if round(f["B"] / f["D"]) == 5 and ladder.width_ladder_member(f, _params(f))),
                    key=lambda f: (f["L"], f["case"]))
    if len(widths) >= 3:
        cells = []
        for est in ests:
            lam = [_lam(f, est) for f in widths]
            # the campaign's own extrapolation lambda_inf + a D/L (errors scaled by
            # sqrt(chi^2/dof) when it exceeds 1, as every weighted fit here)
            ex = ladder.lambda_extrapolation([f["L"] / f["D"] for f in widths], [l[0] for l in lam], [l[1] for l in lam])
            a, a_se, b, b_se, c2 = ex["lambda_inf"], ex["lambda_inf_stderr"], ex["a"], ex["a_stderr"], ex["chi2_dof"]
            trend = abs(b) > 2 * b_se
            cells.append((trend, f"{'yes' if trend else 'no'}: lambda_inf = {a:.3f} ± {a_se:.3f}, "
                                 f"slope in D/L {b:+.2f} ± {b_se:.2f} (chi²/dof {c2:.1f})"))
        rows.append(("lambda changes with L/D at B/D = 5 (" + ", ".join(f["case"] for f in widths) + ")", cells))
    # 2. the paper's lambda reached, run by run
    for f in fs:
        if f["case"] not in ("ref-l30-b8", "ref-l60-b8", "ref-l30-b10"):
            continue
        cells = []
        for est in ests:
            l, se = _lam(f, est)
            ok = abs(l - PAPER_LAMBDA) <= 2 * se
            cells.append((ok, f"{'yes' if ok else 'no'}: {l:.3f} ± {se:.3f}"))
        rows.append((f"lambda = {PAPER_LAMBDA} within 2 s.e. in {f['case']} (B/D = {f['B'] / f['D']:.0f}, "
                     f"inside the paper's range)", cells))
    # 3. the side-wall control
    if "ref-l30-b5" in by and "ref-l30-b5-sw0" in by:
        cells = []
        for est in ests:
            l, se = _lam(by["ref-l30-b5-sw0"], est)
            l0, se0 = _lam(by["ref-l30-b5"], est)
            ok = abs(l - PAPER_LAMBDA) <= 2 * se
            cells.append((ok, f"{'yes' if ok else 'no'}: {l:.3f} ± {se:.3f} against {l0:.3f} ± {se0:.3f} "
                              "with friction"))
        rows.append(("frictionless side walls bring lambda to the paper's (ref-l30-b5-sw0)", cells))
    # 4. one K over all rows (the halves agree)
    n_agree = {est: [] for est in ests}
    for f in fs:
        e = f.get("estimators") or {}
        n_agree["origin"].append(bool(f.get("halves_agree")))
        n_agree["virtual origin"].append(bool(e.get("virtual_origin_halves_agree")))
    cells = [(sum(v) == len(v), f"halves agree in {sum(v)} of {len(v)} runs") for v in n_agree.values()]
    rows.append(("one K describes all of a run's rows (lower and upper halves agree within 2 s.e.)", cells))
    out = ["| statement | through the origin | with a virtual origin | changes with the estimator |",
           "| --- | --- | --- | --- |"]
    for name, (c0, c1) in rows:
        out.append(f"| {name} | {c0[1]} | {c1[1]} | {'**yes**' if c0[0] != c1[0] else 'no'} |")
    return out + [""]


def material_search() -> list[str]:
    """The glass-matched material's search (dem_cases/calibration/glass-jop-search.json):
    every evaluated point with its shear cells' mu against the paper's law, as measured."""
    path = ROOT / "dem_cases" / "calibration" / "glass-jop-search.json"
    if not path.is_file():
        return ["No point of the search (`make calibrate MATERIAL=glass-jop`) is committed yet.", ""]
    rec = json.loads(path.read_text())
    names = rec["spec"]["parameters"]
    pts = rec["points"]
    I = pts[0]["I"] if pts else []
    head = ("| # | proposed by | " + " | ".join(names) + " | "
            + " | ".join(f"mu - target at I ~ {i:.2g}" for i in rec["spec"]["inertia"]) + " | largest | min |")
    rows = [head, "|" + "---|" * (4 + len(names) + len(rec["spec"]["inertia"]))]
    for k, p in enumerate(pts, 1):
        rows.append(f"| {k} | {p['proposed_by']} | " + " | ".join(f"{p['contact'][n]:.4f}" for n in names) + " | "
                    + " | ".join(f"{d:+.3f} ± {e:.3f}" for d, e in zip(p["departure"], p["mu_se"]))
                    + f" | {p['max_abs_departure']:.3f} | {p['wall_time_s'] / 60:.1f} |")
    t = rec["target"]
    best = rec.get("best") or {}
    return [f"Target: (3.1) with mu_s = {t['mu_s']}, mu_2 = {t['mu_2']}, I0 = {t['I0']} ({t['source']}), "
            f"within {rec['tolerance']} at every shear-cell point (I = "
            + ", ".join(f"{i:g}" for i in rec["spec"]["inertia"]) + "). Searched: "
            + ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in zip(names, rec["spec"]["lower"], rec["spec"]["upper"]))
            + f"; the sphere-wall friction stays at the paper's tan 13.1 deg. {len(pts)} point"
            + ("s" if len(pts) != 1 else "") + " evaluated"
            + (f"; {rec['status']}" if rec.get("status") else " (the search is under way)")
            + ("; best so far " + ", ".join(f"{n} = {best[n]:.4f}" for n in names) if best else "") + ".", "",
            *rows, "", f"(I measured per point: {', '.join(f'{i:.3f}' for i in I)} at the first.)", ""]


def matched_material() -> list[str]:
    """The two materials side by side against the paper's law: each calibration's mu(I)
    constants with their errors, the largest departure of its fitted law from Jop's over
    I = 0.005-0.5, the sliding-block wall friction and the confined chute's at B = 5 D."""
    from analysis.material_search import target_mu
    from model.scales import mu_of_inertia as mu_i
    rows = ["| material | mu_s | mu_2 | I0 | largest mu - target, I = 0.005-0.5 | sliding block mu_w "
            "(tan 13.1 deg = 0.2327) | confined chute at B = 5 D, mobilised |", "|---|---|---|---|---|---|---|"]
    ii = np.geomspace(0.005, 0.5, 41)
    for name in ("glass", "glass-jop"):
        path = ROOT / "dem_cases" / "calibration" / f"{name}.json"
        if not path.is_file():
            rows.append(f"| {name} | not calibrated yet (`make calibrate MATERIAL={name}`) | | | | | |")
            continue
        c = json.loads(path.read_text())
        dep = mu_i(ii, c["mu_s"], c["mu_2"], c["I0"]) - target_mu(ii)
        k = int(np.argmax(np.abs(dep)))
        conf = {w["gap_D"]: w for w in c.get("mu_w_confined", [])}
        w5 = conf.get(5.0)
        rows.append(f"| {name} | {pm(c['mu_s'], c['mu_s_se'])} | {pm(c['mu_2'], c['mu_2_se'])} | "
                    f"{pm(c['I0'], c['I0_se'])} | {dep[k]:+.3f} at I = {ii[k]:.3g} | "
                    f"{pm(c['mu_w_sliding'], c['mu_w_sliding_se'], f='.4f')} | "
                    + (pm(w5['mu_along'], w5['mu_along_se']) if w5 else "-") + " |")
    return rows + [""]


def _material_peer(f, fs):
    """The run in the shipped material that differs from ``f`` only in contact values, with
    those values' names; (None, []) when there is none."""
    p = _params(f)
    for g in fs:
        q = _params(g)
        if g is f or not ladder.shipped_material(q):
            continue
        diff = ladder.differing_parameters(p, q)
        if diff and all(d.startswith("contact.") for d in diff):
            return g, diff
    return None, []


def _seed_sd(base, fs, est):
    """The standard deviation of lambda over the realisations of ``base`` (its -s<n> seeds
    and itself), or None with fewer than three."""
    lam = [_lam(g, est)[0] for g in fs if _seed_base(g["case"]) == base]
    return float(np.std(lam, ddof=1)) if len(lam) >= 3 else None


def _material_share(ship, matched):
    """How much of the shipped material's gap to the paper's lambda the matched material
    closes: 1 - (lambda_matched - 0.26) / (lambda_shipped - 0.26), with its error from the
    two runs' independent errors; None when the shipped run is within 2 errors of 0.26
    (no gap to share)."""
    (ls, es), (lm, em) = ship, matched
    gs, gm = ls - PAPER_LAMBDA, lm - PAPER_LAMBDA
    if abs(gs) <= 2 * es:
        return None
    r = gm / gs
    return 1 - r, float(np.hypot(em / gs, r * es / gs))


def material_pairs(fs) -> list[str]:
    """Each run in another material beside its peer in the shipped material (the same case
    but for contact values): K under both estimators, lambda, the layer verdict and the
    no-tuning prediction with each material's own calibration, and how much of the gap to
    the paper's lambda the material accounts for."""
    out = []
    pb = paper_beverloo()
    for f in fs:
        if ladder.shipped_material(_params(f)):
            continue
        g, diff = _material_peer(f, fs)
        if g is None:
            out += [f"`{f['case']}` has no peer in the shipped material (the same case but for its contact values).", ""]
            continue
        pf, pg = _params(f)["contact"], _params(g)["contact"]
        out += [f"`{f['case']}` against `{g['case']}`: " + ", ".join(
            f"{d.split('.', 1)[1]} {pg[d.split('.', 1)[1]]:g} -> {pf[d.split('.', 1)[1]]:g}" for d in diff) + ".", "",
            f"| quantity | `{g['case']}` (shipped) | `{f['case']}` (matched) | matched - shipped |", "|---|---|---|---|"]

        def row(name, a, b, scale=1.0, fmt=".3f"):
            (va, ea), (vb, eb) = a, b
            d = f"{(vb - va) * scale:+{fmt}} ± {np.hypot(ea, eb) * scale:{fmt}}"
            out.append(f"| {name} | {pm(va, ea, scale, fmt)} | {pm(vb, eb, scale, fmt)} | {d} |")
        for est in ("origin", "virtual origin"):
            key = "K" if est == "origin" else "K_virtual_origin"
            row(f"K, {est} (mm)", (g[key], g[key + "_stderr"]), (f[key], f[key + "_stderr"]), 1e3)
            row(f"lambda, {est}", _lam(g, est), _lam(f, est))
        row("Z0 (mm)", (g["Z0"], g["Z0_stderr"]), (f["Z0"], f["Z0_stderr"]), 1e3, ".1f")
        out.append(f"| rows (mm) | {g['Z_range'][0] * 1e3:.0f}-{g['Z_range'][1] * 1e3:.0f} | "
                   f"{f['Z_range'][0] * 1e3:.0f}-{f['Z_range'][1] * 1e3:.0f} | |")
        out.append(f"| Q meter (mm²/s) | {g['Q_meter'] * 1e6:.1f} | {f['Q_meter'] * 1e6:.1f} | "
                   f"{(f['Q_meter'] / g['Q_meter'] - 1) * 100:+.1f} % |")
        # the matched material's third target: the metered discharge within 10 % of the
        # paper's Beverloo fit to its Table 1 at the run's b and D (one law for both runs,
        # so their difference is the Q meter row's)
        rg, rf = (beverloo_ratio(pb, x["Q_meter"], x["b"], x["D"]) for x in (g, f))
        out.append(f"| Q meter / paper's Beverloo fit | {pm(*rg)} | {pm(*rf)} | matched: "
                   f"{(rf[0] - 1) * 100:+.1f} % from the fit, within 10 %: {'yes' if abs(rf[0] - 1) <= 0.1 else 'no'} |")
        out.append(f"| surface angle, windows' mean (deg) | {g['surface_angle_deg']:.1f} | {f['surface_angle_deg']:.1f} | "
                   f"{f['surface_angle_deg'] - g['surface_angle_deg']:+.1f} |")
        for name, fn in (("calibration the layer model used", lambda x: (x.get("avalanche") or {}).get("mu0_source", "-")),
                         ("surface angle, model - DEM (deg)",
                          lambda x: _fmt_opt((x.get("avalanche") or {}).get("angle_model_minus_dem_deg"), "+.1f")),
                         ("k_max, model / DEM", lambda x: _fmt_opt((x.get("avalanche") or {}).get("k_max_model_over_dem"), ".2f")),
                         ("prediction matches", lambda x: _verdict((x.get("avalanche") or {}).get("prediction_matches"))),
                         ("closure that departs most", lambda x: _closure(x))):
            out.append(f"| {name} | {fn(g)} | {fn(f)} | |")
        out.append("")
        for est in ("origin", "virtual origin"):
            sh = _material_share(_lam(g, est), _lam(f, est))
            lm, em = _lam(f, est)
            sd = _seed_sd(g["case"], fs, est)
            out.append(f"- {est}: " + (f"the material accounts for {sh[0]:.2f} ± {sh[1]:.2f} of the shipped run's gap "
                                       f"to the paper's lambda = {PAPER_LAMBDA}" if sh else
                                       f"the shipped run is within 2 errors of the paper's {PAPER_LAMBDA}: no gap to share")
                       + f"; at fixed (matched) material lambda - {PAPER_LAMBDA} = {lm - PAPER_LAMBDA:+.3f} ± {em:.3f} remains"
                       + (f" (the seeds of `{g['case']}` scatter by {sd:.3f} in lambda)" if sd is not None else "") + ".")
        out.append("")
    return out or ["No reference run in another material is committed yet.", ""]


def _fmt_opt(v, fmt):
    return "-" if v is None or not np.isfinite(v) else format(v, fmt)


def _verdict(v):
    return "no verdict (no stationary window)" if v is None else ("yes" if v else "no")


def _closure(f):
    lm = f.get("layer_momentum") or {}
    if not lm:
        return "-"
    v = lm.get("closure_verdict")
    gap = (lm.get("closure_gaps") or {}).get(lm.get("largest_gap"))
    return (f"{lm.get('largest_gap')} ({gap:+.3f} of the slope)" if gap is not None else str(lm.get("largest_gap"))) \
        + ("" if v else "; no verdict (no stationary window)")


MATERIAL_BLOCK = ("<!-- matched material: generated by scripts/results_page.py -->", "<!-- end of matched material -->")


def material_summary(fs) -> list[str]:
    """The README's lines on the matched material: lambda of each pair under both
    estimators and the share of the gap to the paper's lambda that is material."""
    lines = []
    pb = paper_beverloo()
    for f in fs:
        if ladder.shipped_material(_params(f)):
            continue
        g, _ = _material_peer(f, fs)
        if g is None:
            continue
        parts = []
        for est in ("origin", "virtual origin"):
            (ls, es), (lm, em) = _lam(g, est), _lam(f, est)
            sh = _material_share((ls, es), (lm, em))
            parts.append(f"{est}: lambda {ls:.3f} ± {es:.3f} -> {lm:.3f} ± {em:.3f}"
                         + (f", {sh[0]:.2f} ± {sh[1]:.2f} of the gap to {PAPER_LAMBDA} is material" if sh else
                            f" (the shipped run is within 2 errors of {PAPER_LAMBDA})")
                         + f", {lm - PAPER_LAMBDA:+.3f} ± {em:.3f} remains at fixed material")
        rg, rf = (beverloo_ratio(pb, x["Q_meter"], x["b"], x["D"]) for x in (g, f))
        parts.append(f"metered discharge over the paper's Beverloo fit {pm(*rg, f='.2f')} -> {pm(*rf, f='.2f')}")
        lines.append(f"`{f['case']}` against `{g['case']}`: " + "; ".join(parts) + ".")
    return lines or ["No reference run in the glass-matched material is committed yet "
                     "(`dem_cases/cases/ref-l30-b5-jop.toml`, `ref-l60-b5-jop.toml`)."]


def page() -> str:
    fs = fits()
    lines = ["# Results of the reference campaign", "",
             "Generated by `python scripts/results_page.py` from `reference/*/fit.json`; "
             "`tests/test_docs.py` fails when this page and the JSON disagree.", "",
             "## The deep flow under both estimators", "",
             "K from J_max(Z) through (4.5), fitted through the origin (as in the paper) and with a "
             "virtual origin Z0 (Z - Z0 in place of Z). The two agree only where the rows reach far "
             "above Z0; the columns say how far each run's rows reach. The GLS columns fit the same "
             "rows with their bootstrap covariance (adjacent rows correlate at about 0.97; "
             "`model.inference`): K and Z0 with a virtual origin, the p-value of that fit on the "
             "covariance's leading modes (Hotelling's law for a covariance from 12 blocks of frames; "
             "below 0.01 the line does not describe the rows), the curvature dK/dZ, and the p-value "
             "of the upper half of the rows as predicted by the lower half.",
             "", *deep_table(fs), "",
             "## The headlines under both estimators", "", *headlines(fs),
             *layer_gate_section(fs), *fixed_hhat_section(),
             "## The decisive range", "", *decisive(fs), *local_k_text(fs),
             "## Realisations (seeds)", "", *seeds(fs),
             "## K against the discharge (orifice pairs)", "", *orifice_pairs(fs),
             "## Recirculating against draining", "", *recirculation_check(fs),
             "## The layer's closures across the descent windows", "",
             "Each closure (basal friction, the walls' share and mobilised friction, the momentum-flux "
             "share), the layer depth, k_max and the surface angle is tested for a trend against the "
             "drawdown (`analysis.stationarity`); the verdicts use the windows from which all of them "
             "have settled, and none when some never settles within the drawdown reached.", "",
             *layer_table(fs), "",
             "### The layer after a long drawdown", "", *long_drawdown(fs),
             "## Table 1 side by side", "", *table1_analogue(fs), "",
             "## A material matched to the paper's glass beads", "", *matched_material(), *material_search(),
             "### The reference in the matched material", "", *material_pairs(fs),
             "## The paper's scale on a cluster", "", *cluster_table()]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when docs/results.md is stale")
    a = ap.parse_args(argv)
    text = page()
    readme = readme_text(README.read_text())
    if a.check:
        if not PAGE.is_file() or PAGE.read_text() != text:
            sys.exit(f"error: {PAGE} differs from the committed fits: run `make results-page`")
        if README.read_text() != readme:
            sys.exit(f"error: {README}'s generated blocks (cluster table, mutation run) differ from the committed data: run `make results-page`")
        print(f"{PAGE} and {README} are current")
        return
    PAGE.parent.mkdir(exist_ok=True)
    atomic_write(PAGE, text)
    fig_local_k(fits())
    fig_fixed_hhat()
    atomic_write(README, readme)
    print(f"wrote {PAGE} and the cluster table of {README}")



# ------------------------------------------------------------ covariance-aware deep flow
DEEP_BLOCK = ("<!-- deep flow: generated by scripts/results_page.py -->", "<!-- end of deep flow -->")


def deep_inference_summary(fs) -> list[str]:
    """The README's deep-flow headline from each run's ``deep_inference`` (model.inference)."""
    di = [(f["case"], f["deep_inference"]) for f in fs if "virtual_origin" in (f.get("deep_inference") or {})]
    if not di:
        return ["No committed fit.json holds the covariance-aware fits yet."]
    n = len(di)
    o_fit = [c for c, d in di if d["origin"]["fits"]]
    v_fit = [c for c, d in di if d["virtual_origin"]["fits"]]
    curved = [c for c, d in di if d["curvature"]["significant"]]
    oos_fail = [c for c, d in di if d["out_of_sample"].get("passes") is False]
    modes = sorted({d["modes_of_rows"] for _, d in di})
    name = lambda xs: ", ".join(xs) if xs else "none"
    return [f"Fitted with the rows' bootstrap covariance (adjacent rows correlate at about 0.97; "
            f"{modes[0]}-{modes[-1]} modes carry 99.9 % of the rows' variance; `model.inference`), "
            f"(4.5) through the origin describes the rows to their errors in {len(o_fit)} of {n} runs "
            f"and with a virtual origin in {len(v_fit)} of {n} (p >= 0.01 on the covariance's leading modes). "
            f"K curves with height (dK/dZ beyond 2 s.e.) in {len(curved)} runs ({name(curved)}), and the "
            f"upper half of the rows, predicted by the virtual-origin line of the lower half, misses beyond "
            f"its errors in {len(oos_fail)} ({name(oos_fail)}). " + shape_summary(fs) + " Each run's numbers: the "
            f"GLS columns of \"The deep flow under both estimators\" in [docs/results.md](docs/results.md)."]


def shape_summary(fs) -> str:
    """Where the flow's shape leaves every K(Z) diffusion (fit.json ``diffusion_bound``)."""
    rs = [(f["case"], f["diffusion_bound"]) for f in fs if f.get("diffusion_bound")]
    bad = [(c, r) for c, r in rs if r["shape_fails"]]
    if not rs:
        return ""
    if not bad:
        return (f"In every run the current peaks where a diffusion with some K(Z) can put it "
                f"(-1/2 < X_max/L < 0).")
    parts = [f"{c} ({r['rows_beyond']} of {r['rows']} rows, from Z = {r['beyond_from_Z'] * 1e3:.0f} mm, "
             f"down to X_max/L = {r['Xmax_min_over_L']:.2f})" if r["beyond_from_Z"] is not None else
             f"{c} ({r['rows_beyond']} of {r['rows']} rows)" for c, r in bad]
    return (f"The flow's shape leaves every diffusion with any K(Z), which keeps the current's peak at "
            f"-1/2 < X_max/L < 0, in {len(bad)} of {len(rs)} runs: " + "; ".join(parts)
            + ": there the upper flow is not a K(Z) diffusion, and no K fitted to it is the kinematic model's.")


# ------------------------------------------------------------------ the layer's gate
LAYER_BLOCK = ("<!-- layer: generated by scripts/results_page.py -->", "<!-- end of layer -->")


def _layer_runs(fs):
    return [f for f in fs if (f.get("avalanche") or {}).get("gates") is not None]


def layer_gate_table(fs) -> list[str]:
    rows = ["| run | windows | with a layer (gate) | quasi-steady among them | verdict windows | prediction (2 s.e.) | "
            "why no layer (windows) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for f in _layer_runs(fs):
        av = f["avalanche"]
        g = av["gates"]
        per = av.get("per_window") or []
        qs = [r["window"] for r in per if r.get("quasi_steady")]
        why = {}
        for x in g:
            if not x["has_layer"]:
                for part in x["reason"].split("; "):
                    key = part.split(" at ")[0].split(" (")[0]
                    why[key] = why.get(key, 0) + 1
        vw = av.get("verdict_window_indices") or []
        rows.append(f"| {f['case']} | {len(g)} | {', '.join(map(str, av.get('gated_windows') or [])) or '-'} | "
                    f"{', '.join(map(str, qs)) or '-'} | {', '.join(map(str, vw)) or '-'} | "
                    f"{yes(av.get('prediction_matches'))} | "
                    + ("; ".join(f"{k}: {v}" for k, v in sorted(why.items())) or "-") + " |")
    return rows


def layer_windows_table(fs) -> list[str]:
    rows = ["| run | window | H^ | unsteadiness (ratio ± s.e.) | angle far half DEM / model (deg) | "
            "angle orifice half DEM / model (deg) | depth DEM / model / model on the DEM's q (mm) | "
            "k_max DEM / model / model on the DEM's q (10^-6 m^3/s^2) | far half below repose | q share of the far half | "
            "model angle (deg) with mu_w: chute / mobilised / tan 13.1 deg | h / L, h / B |",
            "| --- | " + "--- | " * 11]
    f6 = lambda v, s=1.0, fmt=".1f": "-" if v is None else f"{v * s:{fmt}}"
    for f in _layer_runs(fs):
        for r in (f["avalanche"].get("per_window") or []):
            rows.append(f"| {f['case']} | {r['window']} | {r['Hhat']:.3f} | "
                        f"{f6(r.get('unsteadiness_ratio'), 1, '.3f')} ± {f6(r.get('unsteadiness_ratio_se'), 1, '.3f')} | "
                        f"{f6(r['angle_far_dem_deg'])} ± {f6(r['angle_far_dem_se_deg'])} / {f6(r['angle_far_model_deg'])} | "
                        f"{f6(r['angle_orifice_dem_deg'])} ± {f6(r['angle_orifice_dem_se_deg'])} / {f6(r['angle_orifice_model_deg'])} | "
                        f"{f6(r['depth_mean_dem'], 1e3)} / {f6(r['depth_mean_model'], 1e3)} / {f6(r.get('depth_mean_model_dem_q'), 1e3)} | "
                        f"{f6(r['k_max_dem'], 1e6, '.2f')} / {f6(r['k_max_model'], 1e6, '.2f')} / "
                        f"{f6(r.get('k_max_model_dem_q'), 1e6, '.2f')} | {yes(r.get('far_half_below_repose'))} | "
                        f"{f6(r.get('q_far_share'), 1, '.2f')} | "
                        + " / ".join(f6((r.get("mu_w_variants") or {}).get(k, {}).get("angle_model_deg"))
                                     + (f" (mu_w {(r.get('mu_w_variants') or {})[k]['mu_w']:.3f})"
                                        if k in (r.get("mu_w_variants") or {}) else "")
                                     for k in ("model", "mobilised_in_window", "paper_tan_13.1deg"))
                        + f" | {f6(r.get('h_over_L'), 1, '.2f')}, {f6(r.get('h_over_B'), 1, '.2f')} |")
    return rows


def layer_summary(fs) -> list[str]:
    """The README's layer headline from the gate and the verdict windows."""
    runs = _layer_runs(fs)
    if not runs:
        return ["No committed fit.json holds the layer gate yet."]
    nw = sum(len(f["avalanche"]["gates"]) for f in runs)
    ng = sum(len(f["avalanche"].get("gated_windows") or []) for f in runs)
    per = [r for f in runs for r in (f["avalanche"].get("per_window") or [])]
    nq = sum(bool(r.get("quasi_steady")) for r in per)
    vr = [f["case"] for f in runs if f["avalanche"].get("verdict_window_indices")]
    noerr = [f["case"] for f in runs if any("noise is unknown" in x["reason"] for x in f["avalanche"]["gates"])]
    below = [r for r in per if r.get("far_half_below_repose")]
    share = [r["q_far_share"] for r in below if r.get("q_far_share") is not None]
    out = [f"The layer is judged only where it exists (`analysis.layer_gate`: its base inside the sampled "
           f"domain, the deep flow measured at the base, a lateral flux above its noise): {ng} of the {nw} "
           f"descent windows of {len(runs)} runs have a layer, {nq} of those are quasi-steady (the surface's "
           f"own rate of change below {100 * layer_gate.QUASI_STEADY_MAX:g} % of the subsidence that drives "
           f"it), and " + (f"{len(vr)} runs have verdict windows ({', '.join(vr)})." if vr else
                           "no run has a verdict window, so no closure is called failed and no prediction matched.")]
    if noerr:
        out.append(f" {len(noerr)} runs were coarse-grained before the windows carried block errors, so their "
                   f"layer's flux cannot be told from its noise ({', '.join(noerr)}); they need their dumps "
                   "coarse-grained again.")
    if per:
        out.append(f" In {len(below)} of the {len(per)} windows with a layer the far half lies below the "
                   "material's repose angle beyond 2 s.e."
                   + (f", and carries {min(share):.2f}-{max(share):.2f} of the layer's discharge there: transport "
                      "below repose, which the model's rigid deposit does not contain." if share else "."))
    out.append(" " + " ".join(fixed_hhat_verdict()) + " (\"The layer at fixed H^\").")
    out.append(" Per window: \"The layer gate and the verdict windows\" in [docs/results.md](docs/results.md).")
    return ["".join(out)]


def layer_gate_section(fs) -> list[str]:
    return ["## The layer gate and the verdict windows", "",
            "Each descent window is gated (`analysis.layer_gate.window_gate`): a layer exists where its base lies "
            "inside the window's sampling domain (at most "
            f"{100 * layer_gate.GATE_FLOOR_SHARE:g} % of its stations on the floor), the deep flow V0 is measured at "
            f"the base (at {100 * layer_gate.GATE_V0_SHARE:g} % of the stations or more, and at the peak of "
            f"|V - V0|), and the peak lateral flux is {layer_gate.GATE_FLUX_SIGMAS:g} of its block errors or more. "
            "Gated windows are tested for the model's own assumption: the unsteadiness ratio, the rms of the "
            "surface's rate of change in the descending frame over the rms of the excess subsidence 2 D below the "
            f"surface, must lie below {layer_gate.QUASI_STEADY_MAX:g}; verdict windows are those whose DEM - model "
            "residuals (each half's angle, depth, q_max, k_max) show no trend with the drawdown beyond 2 s.e.", "",
            *layer_gate_table(fs), "",
            "### The gated windows", "",
            "Each gated window: the model driven by the kinematic deep flow and, beside it, by the DEM's own "
            "measured q across the base (`analysis.layer.forced_prediction`), so a failure is located in the "
            "forcing or in the layer's dynamics and closures; the far half's angle against the material's repose "
            "angle atan(mu_s).", "", *layer_windows_table(fs), ""]


# ------------------------------------------------------------------ fixed H^
FIXED_FIGURE = FIGURES / "fixed_hhat.png"


@functools.lru_cache(maxsize=1)
def _fixed_and_draining():
    from analysis import fixed_hhat
    from analysis.fields_io import load_fields
    fixed, draining = {}, {}
    for d in sorted((ROOT / "reference").iterdir()):
        cj = d / "case.json"
        if not (d / "fields.h5").is_file() or not cj.is_file():
            continue
        dr = json.loads(cj.read_text())["params"]["drain"]
        if dr.get("recirculate") and dr.get("reinsert", "rain") == "gentle":
            fixed[d.name] = load_fields(d / "fields.h5")
        elif not dr.get("recirculate"):
            draining[d.name] = load_fields(d / "fields.h5")
    return fixed, draining, fixed_hhat


def fixed_hhat_section() -> list[str]:
    fixed, draining, fh = _fixed_and_draining()
    head = ["## The layer at fixed H^", "",
            "Runs held at one H^ = H B / L² by the gentle re-insertion (`drain.reinsert = \"gentle\"`: the metered "
            "grains put back every 0.02 s just above each column's surface, at rest), beside the draining runs' "
            "descent windows of the same L and B within 25 % of that H^ (`analysis.fixed_hhat`). A fixed run's "
            "value is the mean over its windows with the standard error of that mean.", ""]
    if not fixed:
        return head + ["No fixed-H^ run is committed yet.", ""]
    rows = ["| run | H^ | angle far half (deg) | angle orifice half (deg) | angle (deg) | q_flux max / Q |",
            "| --- | --- | --- | --- | --- | --- |"]
    def pm_(v, s, f=".1f"):
        return "-" if not np.isfinite(v) else (f"{v:{f}}" if not np.isfinite(s) else f"{v:{f}} ± {s:{f}}")
    for name, F in fixed.items():
        st = fh.steady_state(F)
        rows.append(f"| **{name}** (fixed) | {st['Hhat']:.3f} | {pm_(st['angle_far_deg'], st['angle_far_se_deg'])} | "
                    f"{pm_(st['angle_orifice_deg'], st['angle_orifice_se_deg'])} | {pm_(st['angle_deg'], st['angle_se_deg'])} | "
                    f"{pm_(st['q_flux_max_over_Q'], st['q_flux_max_over_Q_se'], '.3f')} |")
        for w in fh.matching_windows({**F["attrs"], "Hhat": st["Hhat"]}, draining):
            rows.append(f"| {w['case']} window {w['window']} (b = {w['b_over_D']:.0f} D, draining) | {w['Hhat']:.3f} | "
                        f"{pm_(w['angle_far_deg'], w['angle_far_se_deg'])} | "
                        f"{pm_(w['angle_orifice_deg'], w['angle_orifice_se_deg'])} | {pm_(w['angle_deg'], w['angle_se_deg'])} | "
                        f"{pm_(w['q_flux_max_over_Q'], w['q_flux_max_over_Q_se'], '.3f')} |")
    return head + rows + ["", *fixed_hhat_verdict(), "",
                          f"![surface angles at fixed H^ and draining](figures/{FIXED_FIGURE.name})", ""]


def fixed_hhat_verdict() -> list[str]:
    """How often each half's angle of a fixed-H^ run lies within 2 combined s.e. of a
    draining window's at the same H^ (model.stats.consistent), and the starts compared."""
    from model import stats
    fixed, draining, fh = _fixed_and_draining()
    if not fixed:
        return []
    n = agree = 0
    states = {}
    for name, F in fixed.items():
        st = fh.steady_state(F)
        states[name] = st
        for w in fh.matching_windows({**F["attrs"], "Hhat": st["Hhat"]}, draining):
            for k in ("angle_far", "angle_orifice"):
                n += 1
                agree += stats.consistent(st[k + "_deg"], w[k + "_deg"], float(np.hypot(st[k + "_se_deg"], w[k + "_se_deg"])))
    out = [f"Each half's surface angle of a fixed-H^ run lies within 2 combined standard errors of the draining "
           f"window's at that H^ in {agree} of {n} comparisons."]
    names = sorted(states)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]
             if fh.same_material(fh._params(fixed[a]["attrs"]), fh._params(fixed[b]["attrs"]))
             and abs(states[a]["Hhat"] - states[b]["Hhat"]) <= fh.HHAT_MATCH * states[a]["Hhat"]]
    for a, b in pairs:
        same = [stats.consistent(states[a][k + "_deg"], states[b][k + "_deg"],
                                 float(np.hypot(states[a][k + "_se_deg"], states[b][k + "_se_deg"])))
                for k in ("angle_far", "angle_orifice")]
        out.append(f"`{a}` and `{b}` (the same silo and H^, other starts or insertion): far half "
                   f"{'within' if same[0] else 'beyond'} 2 s.e., orifice half {'within' if same[1] else 'beyond'} 2 s.e.")
    return [" ".join(out)]


def fig_fixed_hhat(path=FIXED_FIGURE):
    """Each half's surface angle against H^: every draining window of the runs with the
    fixed runs' L and B (small symbols), and each fixed-H^ run (large, with errors)."""
    import matplotlib
    matplotlib.use("agg")
    import matplotlib.pyplot as plt
    fixed, draining, fh = _fixed_and_draining()
    if not fixed:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True, sharey=True)
    shapes = {}
    for ax, key, title in ((axes[0], "angle_far", "far half"), (axes[1], "angle_orifice", "orifice half")):
        for name, F in draining.items():
            LB = (round(float(F["attrs"]["L"]), 4), round(float(F["attrs"]["B"]), 4))
            if not any(LB == (round(float(G["attrs"]["L"]), 4), round(float(G["attrs"]["B"]), 4))
                       and fh.same_material(fh._params(F["attrs"]), fh._params(G["attrs"])) for G in fixed.values()):
                continue
            obs = [fh.window_observables(F, F["surface"][k]) for k in sorted(F["surface"]) if k.startswith("window_")]
            ax.errorbar([o["Hhat"] for o in obs], [o[key + "_deg"] for o in obs],
                        yerr=np.nan_to_num([o[key + "_se_deg"] for o in obs]), fmt=shapes.setdefault(name, "o"),
                        ms=3, lw=0.6, capsize=1, color="0.55", alpha=0.8)
        for (name, F), c in zip(fixed.items(), ("tab:red", "tab:blue", "tab:green", "tab:purple")):
            st = fh.steady_state(F)
            ax.errorbar([st["Hhat"]], [st[key + "_deg"]], yerr=[st[key + "_se_deg"]], fmt="s", ms=7, capsize=3,
                        color=c, label=f"{name} (fixed H^)")
        ax.set_xscale("log")
        ax.set_xlabel("H^ = H B / L²")
        ax.set_title(f"surface angle, {title} (grey: draining windows)", fontsize=9)
    axes[0].set_ylabel("angle (deg)")
    axes[1].legend(fontsize=7, loc="lower left")
    path.parent.mkdir(exist_ok=True)
    from dem_cases.atomic import atomic_path
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
