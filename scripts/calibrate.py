"""mu(I) calibration of a silo material from its own inclined-flow DEM runs.

    python scripts/calibrate.py dem_cases/calibration/glass.toml [-o runs/calibration/glass] [--write]

Runs the chute family (dem_cases.chute), measures depth profiles (solid fraction,
velocity, shear rate, pressure and shear stress with kinetic and contact parts, inertia
number), fits (3.1) for mu_s, mu_2, I0 with uncertainties, measures c0, and derives the
linearised mu0 = mu_s and chi = (mu_2 - mu_s) / (I0 c0^1/2) of section 3. The angle of
repose is atan(mu_s) (the arrest angle of thick layers); the effective grain-wall
friction of the smooth front/back walls is measured on a layer sliding down a plane of
the wall material. Writes calibration.json and
figures in the output folder; with --write also dem_cases/calibration/<name>.json, the
committed values that the reports use for every case of the same material.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scripts.silo_io import ROOT, atomic_json, save_figure  # noqa: E402

from analysis import rheology  # noqa: E402
from dem_cases import chute  # noqa: E402
from model import scales  # noqa: E402




def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration")
    ap.add_argument("-o", "--out", default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write dem_cases/calibration/<name>.json")
    a = ap.parse_args(argv)
    info = chute.load_calibration(a.calibration)
    name = info["cal"]["name"]
    out = Path(a.out or ROOT / "runs" / "calibration" / name)
    dirs = chute.run_family(a.calibration, out, jobs=a.jobs)
    profiles, points = [], []
    for d in dirs:
        p = rheology.chute_profiles(d, dz=info["case"].params["grains"]["diameter"])
        profiles.append(p)
        try:
            points.append(rheology.bulk(p))
        except ValueError as exc:
            print(f"warning: {exc}")
    unsteady = [p["theta_deg"] for p in points if p["flowing"] and not p.get("steady", True)]
    try:
        fit = rheology.fit_mu_i(points)
        fit["fit_points"] = "flowing, steady inclinations"
    except ValueError as exc:
        # too few steady flows: the fit over every flowing one is written, and says so
        print(f"warning: {exc}; fitting every flowing inclination, {len(unsteady)} of them "
              f"not steady ({', '.join(f'{t:g}' for t in unsteady)} deg): lengthen calibration.spinup")
        fit = rheology.fit_mu_i(points, require_steady=False)
        fit["fit_points"] = (f"every flowing inclination; NOT STEADY at {', '.join(f'{t:g}' for t in unsteady)} deg "
                             f"(mean speed still changing by more than {rheology.STEADY_TOLERANCE:.0%} "
                             "over the sample): lengthen calibration.spinup")
    fit["unsteady_inclinations_deg"] = unsteady
    c0 = float(np.mean([p["phi"] for p in points if p["flowing"]]))
    chi = scales.chi_from_mu_i(fit["mu_s"], fit["mu_2"], fit["I0"], c0)
    # uncertainty of chi = (mu_2 - mu_s) / (I0 c0^1/2) from the fit's full covariance (mu_2
    # and I0 are strongly correlated when the inclinations stay in the near-linear range)
    grad = np.array([-1.0, 1.0, -(fit["mu_2"] - fit["mu_s"]) / fit["I0"]]) / (fit["I0"] * math.sqrt(c0))
    dchi = float(math.sqrt(max(grad @ np.array(fit["covariance"]) @ grad, 0.0)))
    mat = chute.material(info["case"])
    chute.render_wallslide(info, out / "wallslide")
    wall = chute.wall_friction(out / "wallslide")
    result = {
        "material": name, "material_from": info["cal"]["material_from"], "material_parameters": mat,
        "command": f"python scripts/calibrate.py {a.calibration} --write   (make calibrate)",
        "inclinations": points, **fit, "c0": c0, "mu0": fit["mu_s"], "chi": chi, "chi_se": dchi,
        "angle_of_repose_deg": math.degrees(math.atan(fit["mu_s"])),
        "mu_w": wall["mu_w_effective"], "mu_w_se": wall["mu_w_effective_se"],
        "mu_w_contact": mat["contact"]["wall_friction"],
        "mu_w_note": "effective grain-wall friction of the front/back wall material: tangential over "
                     "normal wall force on a layer sliding down a plane of it at 20 deg",
        "wall_times_s": [(chute.chute_done(d) or {}).get("wall_time") for d in dirs],
    }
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
    fig, ax = plt.subplots(figsize=(4.5, 3.6))
    I = np.array([p["I"] for p in points])
    ax.errorbar(I, [p["mu"] for p in points], xerr=[p["I_se"] for p in points],
                yerr=[p["mu_se"] for p in points], fmt="ko", ms=4, label="DEM (bulk)")
    ii = np.linspace(0, max(I.max() * 1.3, 0.05), 200)
    ax.plot(ii, rheology.mu_i(ii, fit["mu_s"], fit["mu_2"], fit["I0"]), "b-",
            label=rf"(3.1): $\mu_s$={fit['mu_s']:.3f}, $\mu_2$={fit['mu_2']:.3f}, $I_0$={fit['I0']:.3f}")
    ax.plot(ii, fit["mu_s"] + chi * math.sqrt(c0) * ii, "b--", lw=0.8, label=rf"linearised, $\chi$ = {chi:.2f}")
    ax.set_xlabel("inertia number I")
    ax.set_ylabel(r"$\mu$")
    ax.set_title("mu(I) of the silo material")
    ax.legend(fontsize=7)
    save_figure(fig, out / "mu_I.png")
    if a.write:
        atomic_json(ROOT / "dem_cases" / "calibration" / f"{name}.json", result)
    print(f"calibration {name}: mu_s = {fit['mu_s']:.3f} +- {fit['mu_s_se']:.3f}, mu_2 = {fit['mu_2']:.3f} "
          f"+- {fit['mu_2_se']:.3f}, I0 = {fit['I0']:.3f} +- {fit['I0_se']:.3f}, c0 = {c0:.3f}, "
          f"chi = {chi:.2f} +- {dchi:.2f}; within uncertainty at every inclination: {fit['within_uncertainty']}; "
          f"effective wall friction {wall['mu_w_effective']:.4f} (contact {mat['contact']['wall_friction']:.4f})")


if __name__ == "__main__":
    main()
