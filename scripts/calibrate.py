"""mu(I) calibration of a silo material from its own inclined-flow DEM runs.

    python scripts/calibrate.py dem_cases/calibration/glass.toml [-o runs/calibration/glass] [--write]
    make calibrate MATERIAL=glass-jop


Runs the chute family (dem_cases.chute), measures depth profiles (solid fraction,
velocity, shear rate, pressure and shear stress with kinetic and contact parts, inertia
number), fits (3.1) for mu_s, mu_2, I0 with uncertainties, measures c0, and derives the
linearised mu0 = mu_s and chi = (mu_2 - mu_s) / (I0 c0^1/2) of section 3. The angle of
repose is atan(mu_s) (the arrest angle of thick layers); the effective grain-wall
friction of the smooth front/back walls is measured on a layer sliding down a plane of
the wall material. Writes calibration.json and
figures in the output folder; with --write also dem_cases/calibration/<name>.json, the
committed values that the reports use for every case of the same material.

A calibration with a [search] table (analysis.material_search) first searches the contact
parameters for the target mu(I) with shear cells only, keeping every evaluated point in
dem_cases/calibration/<name>-search.json as it is measured (a rerun reuses them), then
runs the whole family at the best point; its calibration JSON carries the search.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scripts.silo_io import ROOT, atomic_json, save_figure  # noqa: E402

from analysis import material_search as ms  # noqa: E402
from analysis import rheology  # noqa: E402
from dem_cases import chute  # noqa: E402
from dem_cases.paper import JOP_MU_I  # noqa: E402
from model import scales  # noqa: E402




def run_search(info, out: Path, jobs: int, write: bool) -> dict:
    """The material search of a calibration's [search] table: start points, then the
    linear model's proposals, each point's shear cells run and measured; the record is
    written after every point, to dem_cases/calibration/<name>-search.json with ``write``
    (the committed record a rerun continues), else to <out>/search.json."""
    s, name = info["search"], info["cal"]["name"]
    names = s["parameters"]
    path = ROOT / "dem_cases" / "calibration" / f"{name}-search.json" if write else out / "search.json"
    out.mkdir(parents=True, exist_ok=True)
    spec = {"material_from": info["cal"]["material_from"],
            **{k: s[k] for k in ("parameters", "lower", "upper", "inertia")}}
    rec = json.loads(path.read_text()) if path.is_file() else {}
    if rec and rec.get("spec") != spec:
        raise SystemExit(f"error: {path} was made by another [search] ({rec.get('spec')}); move it aside "
                         "to search again")
    rec.update(spec=spec, target={"law": "(3.1)", **JOP_MU_I, "source": "Jop et al. (2005), as quoted in "
                                  "section 3 of the paper"}, tolerance=s["tolerance"])
    points = rec.setdefault("points", [])
    starts = [[float(v) for v in p] for p in s["start"]]
    status = "max_points reached"
    while len(points) < s["max_points"]:
        todo = [p for p in starts if ms.is_new(p, points, s["lower"], s["upper"])]
        if todo:
            nxt, why = todo[0], "start point"
        else:
            nxt, why = ms.propose(points, s["lower"], s["upper"], s["inertia"]), "linear model's minimum"
            if not ms.is_new(nxt, points, s["lower"], s["upper"]):
                status = ("converged: the linear model's minimum is a point already evaluated"
                          + ("" if ms.best(points)["max_abs_departure"] <= s["tolerance"] else
                             "; the target is not met within the tolerance anywhere in reach"))
                break
        contact = dict(zip(names, nxt))
        case_p = chute.with_contact(info["case"], contact)
        info_p = {**info, "case": case_p}
        d0 = out / "search" / ("p_" + "_".join(f"{n}{v:.4f}" for n, v in contact.items()))
        dirs = []
        for i in sorted(s["inertia"]):
            chute.render_shear(info_p, float(i), d0 / f"shear_I{i:.4f}")
            dirs.append(d0 / f"shear_I{i:.4f}")
        print(f"[search] point {len(points) + 1} of at most {s['max_points']} ({why}): "
              + ", ".join(f"{n} = {v:.4f}" for n, v in contact.items()), flush=True)
        t0 = time.time()
        chute.run_all(dirs, 1, jobs)
        sp = [rheology.shear_cell_point(d) for d in dirs]
        pt = {"params": nxt, "contact": contact, "proposed_by": why, "wall_time_s": time.time() - t0,
              "shear_cell": sp, **ms.departures(sp)}
        points.append(pt)
        rec["best"] = ms.best(points)["contact"]
        atomic_json(path, rec)
        print(f"[search] point {len(points)}: mu - target = "
              + ", ".join(f"{d:+.3f} (I = {i:.3f})" for d, i in zip(pt["departure"], pt["I"]))
              + f"; largest {pt['max_abs_departure']:.3f} (tolerance {s['tolerance']}), "
              f"{pt['wall_time_s'] / 60:.1f} min", flush=True)
    rec["status"] = status
    rec["best"] = ms.best(points)["contact"]
    atomic_json(path, rec)
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration")
    ap.add_argument("-o", "--out", default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write dem_cases/calibration/<name>.json")
    ap.add_argument("--search-only", action="store_true", help="stop after the [search] (its record written)")
    a = ap.parse_args(argv)
    info = chute.load_calibration(a.calibration)
    name = info["cal"]["name"]
    out = Path(a.out or ROOT / "runs" / "calibration" / name)
    search = None
    if info["search"]:
        search = run_search(info, out, a.jobs, a.write)
        info["case"] = chute.with_contact(info["case"], search["best"])
        print(f"[search] {search['status']}; best point " +
              ", ".join(f"{k} = {v:.4f}" for k, v in search["best"].items()), flush=True)
        if a.search_only:
            return
    runs = chute.run_family(a.calibration, out, jobs=a.jobs, info=info)
    dirs = runs["chute"]
    profiles, points = [], []
    for d in dirs:
        p = rheology.chute_profiles(d, dz=info["case"].params["grains"]["diameter"])
        profiles.append(p)
        try:
            points.append(rheology.bulk(p))
        except ValueError as exc:
            print(f"warning: {exc}")
    unsteady = [p["theta_deg"] for p in points if p["flowing"] and not p.get("steady", True)]
    shear = [rheology.shear_cell_point(d) for d in runs["shear"]]
    # the shear cell sets I and measures mu from the plates' forces: the fit of (3.1) uses
    # its steady points and the chutes are then an independent check of the law; without
    # enough of them, the steady chutes; without those, every flowing run, said so
    candidates = [("steady shear-cell points (pressure-imposed plane shear)", shear, True),
                  ("flowing, steady inclinations", points, True),
                  ("every flowing run (shear cell and chutes); NOT ALL STEADY: lengthen the spin-up",
                   shear + points, False)]
    for label, pts, steady_only in candidates:
        try:
            fit = rheology.fit_mu_i(pts, require_steady=steady_only)
        except ValueError as exc:
            if pts:
                print(f"warning: {label}: {exc}")
            continue
        fit["fit_points"] = label
        break
    else:
        raise SystemExit("error: fewer than 3 flowing runs: no fit of (3.1)")
    fit["shear_unsteady_inertia"] = [p["inertia_target"] for p in shear if not p["steady"]]
    if fit["fit_points"].startswith("steady shear"):
        for p in points:
            if p["flowing"]:
                law = float(rheology.mu_i(p["I"], fit["mu_s"], fit["mu_2"], fit["I0"]))
                p["mu_law"] = law
                p["chute_minus_law_over_se"] = (p["mu"] - law) / max(p["mu_se"], 1e-4)
    fit["unsteady_inclinations_deg"] = unsteady
    flowing = [p for p in (shear or points) if p["flowing"] and p.get("steady", True)] or \
        [p for p in points if p["flowing"]]
    # c0: the solid fraction of the flows in the linearised range of the law (I <= 0.3),
    # as in section 3 of the paper
    low = [p["phi"] for p in flowing if p["I"] <= 0.3] or [p["phi"] for p in flowing]
    c0 = float(np.mean(low))
    chi = scales.chi_from_mu_i(fit["mu_s"], fit["mu_2"], fit["I0"], c0)
    # uncertainty of chi = (mu_2 - mu_s) / (I0 c0^1/2) from the fit's full covariance (mu_2
    # and I0 are strongly correlated when the inclinations stay in the near-linear range)
    grad = np.array([-1.0, 1.0, -(fit["mu_2"] - fit["mu_s"]) / fit["I0"]]) / (fit["I0"] * math.sqrt(c0))
    dchi = float(math.sqrt(max(grad @ np.array(fit["covariance"]) @ grad, 0.0)))
    confined = [rheology.confined_wall_friction(d) for d in runs["confined"]]
    mat = chute.material(info["case"])
    chute.render_wallslide(info, out / "wallslide")
    wall = chute.wall_friction(out / "wallslide")
    result = {
        "material": name, "material_from": info["cal"]["material_from"], "material_parameters": mat,
        "command": f"python scripts/calibrate.py {a.calibration} --write   (make calibrate)",
        "inclinations": points, **fit, "c0": c0, "mu0": fit["mu_s"], "chi": chi, "chi_se": dchi,
        "angle_of_repose_deg": math.degrees(math.atan(fit["mu_s"])),
        "shear_cell": shear,
        "mu_w_sliding": wall["mu_w_effective"], "mu_w_sliding_se": wall["mu_w_effective_se"],
        "mu_w_contact": mat["contact"]["wall_friction"],
        "mu_w_sliding_note": "grain-wall friction of the front/back wall material on a layer sliding "
                             "down a plane of it at 20 deg: tangential over normal wall force",
        "mu_w_confined": confined,
        "wall_times_s": {k: [(chute.chute_done(d) or {}).get("wall_time") for d in v] for k, v in runs.items()},
    }
    if search:
        # the target, each evaluated point and the departures of the final fit from the
        # target over I = 0.005-0.5 (the range the match is asked for)
        ii = np.geomspace(0.005, 0.5, 41)
        dep = rheology.mu_i(ii, fit["mu_s"], fit["mu_2"], fit["I0"]) - ms.target_mu(ii)
        result["search"] = {**search, "fit_minus_target_max_abs": float(np.max(np.abs(dep))),
                            "fit_minus_target_at_I": {"I": ii.tolist(), "departure": dep.tolist()}}
    if confined:
        # the wall friction the layer model uses: what the walls mobilise along the flow
        # in the confined chutes (mean over the gaps; per gap in mu_w_confined)
        vals = np.array([c["mu_along"] for c in confined])
        result.update(mu_w=float(vals.mean()), mu_w_se=float(max(np.std(vals, ddof=1) / math.sqrt(len(vals))
                                                                    if len(vals) > 1 else 0.0,
                                                                    max(c["mu_along_se"] for c in confined))),
                      mu_w_note="mobilised wall friction along the flow in chutes confined between walls "
                                "of the wall material (mean over the gaps of mu_w_confined)")
    else:
        result.update(mu_w=wall["mu_w_effective"], mu_w_se=wall["mu_w_effective_se"],
                      mu_w_note=result["mu_w_sliding_note"])
    atomic_json(out / "calibration.json", result)
    # figures: profiles and mu(I)
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.6), sharey=True)
    cols = plt.cm.viridis(np.linspace(0, 0.9, len(profiles)))
    for c, p in zip(cols, profiles):
        zD = (p["z"] - p["zbase"]) / p["D"]
        lab = f"{p['theta_deg']:.1f} deg"
        axes[0].plot(p["phi"], zD, color=c, label=lab)
        axes[1].plot(p["u"] * 1e3, zD, color=c)
        axes[2].plot(p["P"], zD, color=c)
        axes[2].plot(p["P_weight"], zD, "--", color=c, lw=0.8)
        axes[3].plot(p["mu"], zD, color=c)
        axes[3].axvline(math.tan(math.radians(p["theta_deg"])), color=c, ls=":", lw=0.8)
    axes[0].set_xlabel("solid fraction")
    axes[0].set_ylabel("height above the base / D")
    axes[1].set_xlabel("velocity u (mm/s)")
    axes[2].set_xlabel("pressure P (Pa); dashed: weight")
    axes[3].set_xlabel(r"$\mu = \tau / P$; dotted: tan $\theta$")
    axes[3].set_xlim(0, 1)
    axes[0].legend(fontsize=7)
    fig.suptitle("Depth profiles of the steady inclined flows")
    save_figure(fig, out / "profiles.png")
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    fl = [p for p in points if p["flowing"]]
    ax.errorbar([p["I"] for p in fl], [p["mu"] for p in fl], xerr=[p["I_se"] for p in fl],
                yerr=[p["mu_se"] for p in fl], fmt="ko", ms=4, mfc="w",
                label="chutes (bulk stress)" + ("; the check" if shear else ""))
    for steady, mk in ((True, "s"), (False, "x")):
        sp = [p for p in shear if p["steady"] == steady]
        if sp:
            ax.errorbar([p["I"] for p in sp], [p["mu"] for p in sp], xerr=[p["I_se"] for p in sp],
                        yerr=[p["mu_se"] for p in sp], fmt="r" + mk, ms=5,
                        label="shear cell (plate forces)" + ("; fitted" if steady else ", not steady"))
    I_all = np.array([p["I"] for p in fl + shear] or [0.05])
    ii = np.linspace(0, max(I_all.max() * 1.2, 0.05), 300)
    ax.plot(ii, rheology.mu_i(ii, fit["mu_s"], fit["mu_2"], fit["I0"]), "b-",
            label=rf"(3.1): $\mu_s$={fit['mu_s']:.3f}, $\mu_2$={fit['mu_2']:.3f}, $I_0$={fit['I0']:.3f}")
    ax.plot(ii, fit["mu_s"] + chi * math.sqrt(c0) * ii, "b--", lw=0.8, label=rf"linearised, $\chi$ = {chi:.2f}")
    if shear:
        ax.set_xscale("log")
        ax.set_xlim(min(I_all.min() * 0.7, 0.01), I_all.max() * 1.4)
    ax.set_xlabel("inertia number I")
    ax.set_ylabel(r"$\mu$")
    ax.set_title("mu(I) of the silo material")
    ax.legend(fontsize=6.5)
    save_figure(fig, out / "mu_I.png")
    if confined:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
        cols = plt.cm.plasma(np.linspace(0, 0.8, len(confined)))
        for c, w in zip(cols, confined):
            b = w["speed_bins"]
            lab = f"B = {w['gap_D']:g} D"
            axes[0].plot([x["speed"] * 1e3 for x in b], [x["mu_along"] for x in b], "o-", color=c, label=lab)
            axes[0].plot([x["speed"] * 1e3 for x in b], [x["mu_tangential"] for x in b], "^:", color=c, ms=4)
            axes[1].plot([x["speed"] * 1e3 for x in b], [x["slip_over_speed"] for x in b], "o-", color=c, label=lab)
        axes[0].axhline(mat["contact"]["wall_friction"], color="k", ls="--", lw=0.8, label="contact coefficient")
        axes[0].set_xlabel("grain speed along the flow at the wall (mm/s)")
        axes[0].set_ylabel("wall force ratio")
        axes[0].set_title("o: along the flow, -F_x/F_n; ^: |F_t|/F_n", fontsize=9)
        axes[0].legend(fontsize=7)
        axes[1].axhline(1.0, color="k", ls="--", lw=0.8)
        axes[1].set_xlabel("grain speed along the flow at the wall (mm/s)")
        axes[1].set_ylabel("contact-point slip / centre speed (median)")
        axes[1].set_title("1: sliding without spin; 0: rolling on the wall", fontsize=9)
        fig.suptitle(f"Wall friction mobilised in the confined chutes ({confined[0]['theta_deg']:g} deg)")
        save_figure(fig, out / "wall_friction.png")
    if a.write:
        atomic_json(ROOT / "dem_cases" / "calibration" / f"{name}.json", result)
    print(f"calibration {name}: mu_s = {fit['mu_s']:.3f} +- {fit['mu_s_se']:.3f}, mu_2 = {fit['mu_2']:.3f} "
          f"+- {fit['mu_2_se']:.3f}, I0 = {fit['I0']:.3f} +- {fit['I0_se']:.3f}, c0 = {c0:.3f}, "
          f"chi = {chi:.2f} +- {dchi:.2f}; within uncertainty at every inclination: {fit['within_uncertainty']}; "
          f"wall friction: sliding layer {wall['mu_w_effective']:.4f}, contact {mat['contact']['wall_friction']:.4f}, "
          f"used {result['mu_w']:.4f} +- {result['mu_w_se']:.4f} ({result['mu_w_note']})")
    for w in confined:
        print(f"  confined B = {w['gap_D']:g} D: mobilised along the flow {w['mu_along']:.3f} +- {w['mu_along_se']:.3f}, "
              f"|F_t|/F_n {w['mu_tangential']:.3f}, sliding share {w['sliding_fraction']:.2f}, "
              f"slip/speed {w['slip_over_speed_median']:.2f}")
    for p in shear:
        print(f"  shear I = {p['I']:.4f} +- {p['I_se']:.4f}: mu = {p['mu']:.3f} +- {p['mu_se']:.3f}, "
              f"phi = {p['phi']:.3f}, steady {p['steady']}")


if __name__ == "__main__":
    main()
