"""Inclined-flow (chute) cases for the mu(I) calibration of the silo material.

A calibration file ``dem_cases/calibration/<name>.toml`` names the silo case whose
[grains] and [contact] tables define the material (one source of truth: the same
validated parameters, size classes and time step as the silo runs) and the chute
geometry in grain diameters:

    [calibration]
    name = "glass"
    material_from = "demo"          # dem_cases/cases/demo.toml
    inclinations = [21.0, 22.0, 23.0, 24.0, 25.0, 26.0]   # degrees
    length = 16.0                   # periodic length along the flow, D
    width = 8.0                     # periodic width across the flow, D
    depth = 16.0                    # flowing layer depth, D (above a base of ~1.5 D)
    settle = 0.3                    # s, vertical gravity
    spinup = 1.5                    # s, tilted, not sampled
    sample = 1.0                    # s, tilted, dumped
    dump_interval = 0.02            # s

    python -m dem_cases.chute dem_cases/calibration/glass.toml runs/calibration/glass [--np 1] [--jobs 2]
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .case import C_ESTIMATE, CaseError, load_case
from .render import TEMPLATE, atomic_write, next_prime, render_template
from .run import RunError, liggghts_command

ROOT = Path(__file__).resolve().parent
CHUTE_TEMPLATE = TEMPLATE.with_name("in.chute.tmpl")
KEYS = {"name": str, "material_from": str, "inclinations": list, "length": float, "width": float,
        "depth": float, "settle": float, "spinup": float, "sample": float, "dump_interval": float}


def load_calibration(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CaseError(f"calibration file {path} does not exist")
    raw = tomllib.loads(path.read_text())
    if set(raw) != {"calibration"}:
        raise CaseError(f"{path}: expected exactly one table [calibration], got {sorted(raw)}")
    c = raw["calibration"]
    for k in c:
        if k not in KEYS:
            raise CaseError(f"unknown key calibration.{k}; allowed keys are {', '.join(KEYS)}")
    for k, t in KEYS.items():
        if k not in c:
            raise CaseError(f"missing required key calibration.{k}")
        v = c[k]
        if t is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
            raise CaseError(f"calibration.{k} = {v!r}: expected a positive number")
        if t is str and not isinstance(v, str):
            raise CaseError(f"calibration.{k} = {v!r}: expected a string")
    inc = c["inclinations"]
    if not inc or any(isinstance(a, bool) or not isinstance(a, (int, float)) or not 5 <= a <= 45 for a in inc):
        raise CaseError(f"calibration.inclinations = {inc!r}: angles in [5, 45] degrees expected")
    if c["width"] < 3 or c["length"] < 3 or c["depth"] < 4:
        raise CaseError("calibration: length and width must be >= 3 D and depth >= 4 D")
    case = load_case(ROOT / "cases" / f"{c['material_from']}.toml")
    return {"cal": c, "case": case, "path": str(path)}


def material(case) -> dict:
    """The material of a silo case: what a calibration must match to apply to it."""
    return {"grains": case.params["grains"], "contact": case.params["contact"],
            "timestep_fraction": case.params["numerics"]["timestep_fraction"]}


def _grain_templates(case, seed_offset: int) -> dict:
    """Seeds (primes) and the particle-template and size-distribution fixes of the
    case's grain-size classes, as the deck templates expect them."""
    p, classes = case.params, case.derived["size_classes"]
    seeds = [next_prime(p["numerics"]["seed"] + seed_offset)]
    for _ in range(len(classes) + 1):
        seeds.append(next_prime(seeds[-1] + 1))
    return dict(
        seed=seeds[0], seed2=seeds[1],
        template_fixes="\n".join(
            f"fix pts{i + 1} all particletemplate/sphere {seeds[2 + i]} atom_type 1 density constant "
            f"${{rho}} radius constant {k['diameter'] / 2:.9e}" for i, k in enumerate(classes)),
        n_classes=len(classes),
        pdd_list=" ".join(f"pts{i + 1} {k['mass_fraction']:.9f}" for i, k in enumerate(classes)))


def render_chute(info: dict, theta: float, run_dir) -> Path:
    c, case = info["cal"], info["case"]
    p, d = case.params, case.derived
    D = p["grains"]["diameter"]
    dmax = max(k["diameter"] for k in d["size_classes"])
    Lx, Ly = c["length"] * D, c["width"] * D
    zbase = 1.5 * D
    depth = c["depth"] * D + zbase
    n = int(C_ESTIMATE * Lx * Ly * depth / d["grain_volume_mean"])
    ins_h = n * d["grain_volume_mean"] / (0.22 * Lx * Ly)
    dt = d["timestep"]
    steps = lambda t: max(int(round(t / dt)), 1)
    dump_every = steps(c["dump_interval"])
    rolling = p["contact"]["rolling_friction"] > 0
    values = dict(
        Lx=Lx, Ly=Ly, Hbox=0.5 * D + ins_h + 2 * D, zbase=zbase, ins_top=0.5 * D + ins_h + D,
        ins_bottom=f"{0.6 * dmax:.8g}", n_grains=n, theta=theta,
        gx=math.sin(math.radians(theta)), gz=-math.cos(math.radians(theta)),
        density=p["grains"]["density"], youngs_modulus=p["contact"]["youngs_modulus"],
        poisson_ratio=p["contact"]["poisson_ratio"], restitution=p["contact"]["restitution"],
        friction=p["contact"]["friction"], timestep=dt,
        timestep_fraction=p["numerics"]["timestep_fraction"], skin=0.4 * D,
        settle_steps=steps(c["settle"]), spinup_steps=steps(c["spinup"]),
        sample_steps=dump_every * max(int(round(c["sample"] / c["dump_interval"])), 1),
        dump_every=dump_every, thermo_every=dump_every,
        rolling_model=" rolling_friction cdt" if rolling else "",
        rolling_property=("fix m5 all property/global coefficientRollingFriction peratomtypepair 1 "
                          f"{p['contact']['rolling_friction']}") if rolling else "# (no rolling friction)",
        **_grain_templates(case, 7919),
    )
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    run_dir = Path(run_dir)
    (run_dir / "dumps").mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / "in.chute", render_template(CHUTE_TEMPLATE.read_text(), values))
    meta = {"theta_deg": theta, "D": D, "Lx": Lx, "Ly": Ly, "zbase": zbase, "n_grains": n,
            "timestep": dt, "density": p["grains"]["density"], "material": material(case),
            "material_from": c["material_from"], "columns": ["id", "type", "x", "y", "z", "vx", "vy", "vz",
                                                              "radius", "ske_xx", "ske_zz", "ske_xz",
                                                              "sc_xx", "sc_zz", "sc_xz"]}
    atomic_write(run_dir / "chute.json", json.dumps(meta, indent=2))
    return run_dir / "in.chute"


def render_wallslide(info: dict, run_dir, theta: float = 20.0) -> Path:
    """The wall-friction run: a layer of 6 D of grains on a plane of the wall material."""
    case = info["case"]
    p, d = case.params, case.derived
    D = p["grains"]["diameter"]
    dmax = max(k["diameter"] for k in d["size_classes"])
    Lx, Ly, depth = 16 * D, 8 * D, 6 * D
    n = int(C_ESTIMATE * Lx * Ly * depth / d["grain_volume_mean"])
    ins_h = n * d["grain_volume_mean"] / (0.22 * Lx * Ly)
    dt = d["timestep"]
    steps = lambda t: max(int(round(t / dt)), 1)
    rolling = p["contact"]["rolling_friction"] > 0
    values = dict(
        Lx=Lx, Ly=Ly, Hbox=0.5 * D + ins_h + 2 * D, ins_top=0.5 * D + ins_h + D,
        ins_bottom=f"{0.6 * dmax:.8g}", n_grains=n, theta=theta,
        gx=math.sin(math.radians(theta)), gz=-math.cos(math.radians(theta)),
        density=p["grains"]["density"], youngs_modulus=p["contact"]["youngs_modulus"],
        poisson_ratio=p["contact"]["poisson_ratio"], restitution=p["contact"]["restitution"],
        friction=p["contact"]["friction"], wall_friction=p["contact"]["wall_friction"], timestep=dt,
        skin=0.4 * D, settle_steps=steps(0.25), slide_steps=steps(0.3), thermo_every=steps(0.005),
        rolling_model=" rolling_friction cdt" if rolling else "",
        rolling_property=("fix m5 all property/global coefficientRollingFriction peratomtypepair 2 "
                          + " ".join([str(p["contact"]["rolling_friction"])] * 4)) if rolling
        else "# (no rolling friction)",
        **_grain_templates(case, 104729),
    )
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / "in.wallslide",
                 render_template(CHUTE_TEMPLATE.with_name("in.wallslide.tmpl").read_text(), values))
    atomic_write(run_dir / "wallslide.json", json.dumps({"theta_deg": theta}))
    return run_dir / "in.wallslide"


def wall_friction(run_dir, np_=1) -> dict:
    """Run the wall-slide deck and return the effective grain-wall friction: the ratio of
    the summed tangential to normal wall force over the second half of the slide."""
    run_dir = Path(run_dir)
    cmd = liggghts_command(np_, "in.wallslide", {}, "log.wallslide")
    p = subprocess.run(cmd, cwd=run_dir, capture_output=True, text=True, errors="replace")
    if p.returncode != 0 or "WALLSLIDE-DONE" not in p.stdout:
        raise RunError(f"wall-slide run in {run_dir} failed: {p.stdout[-500:]}")
    text = p.stdout.split("WALLSLIDE-TILT", 1)[1]
    rows = []
    for ln in text.splitlines():
        parts = ln.split()
        if len(parts) == 6 and parts[0].isdigit():
            rows.append([float(v) for v in parts])
    import numpy as np
    r = np.array(rows)
    half = r[len(r) // 2:]
    ratio = np.abs(half[:, 4]) / np.abs(half[:, 5])
    return {"mu_w_effective": float(np.mean(ratio)),
            "mu_w_effective_se": float(np.std(ratio, ddof=1) / np.sqrt(len(ratio))),
            "theta_deg": json.loads((run_dir / "wallslide.json").read_text())["theta_deg"],
            "samples": int(len(ratio))}


def deck_sha(path) -> str:
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def chute_done(run_dir) -> dict | None:
    """The record of a finished chute run whose deck is the current one, else None (a run
    of another material or geometry is never reused)."""
    run_dir = Path(run_dir)
    try:
        rec = json.loads((run_dir / "chute.done").read_text())
    except (OSError, ValueError):
        return None
    return rec if rec.get("deck_sha") == deck_sha(run_dir / "in.chute") else None


def run_chute(run_dir, np_=1, quiet=False) -> Path:
    run_dir = Path(run_dir)
    done = run_dir / "chute.done"
    if chute_done(run_dir):
        return done
    done.unlink(missing_ok=True)
    for f in (run_dir / "dumps").glob("chute.*.bin"):
        f.unlink()
    cmd = liggghts_command(np_, "in.chute", {}, "log.chute")
    t0 = time.time()
    p = subprocess.run(cmd, cwd=run_dir, capture_output=True, text=True, errors="replace")
    if p.returncode != 0 or "CHUTE-DONE" not in p.stdout or "ERROR" in p.stdout:
        err = [ln for ln in p.stdout.splitlines() if "ERROR" in ln]
        raise RunError(f"chute run in {run_dir} failed: {err[:1] or p.stdout[-500:]}")
    meta = json.loads((run_dir / "chute.json").read_text())
    # the wall time lives with the completion record (re-rendering rewrites chute.json)
    rec = {"deck_sha": deck_sha(run_dir / "in.chute"), "wall_time": time.time() - t0}
    atomic_write(done, json.dumps(rec, indent=2))
    if not quiet:
        print(f"[chute] theta = {meta['theta_deg']:.1f} deg done in {rec['wall_time']:.0f} s", flush=True)
    return done


def run_family(cal_path, out_dir, np_=1, jobs=2, quiet=False) -> list[Path]:
    info = load_calibration(cal_path)
    out_dir = Path(out_dir)
    dirs = []
    for theta in info["cal"]["inclinations"]:
        d = out_dir / f"theta_{theta:05.2f}"
        render_chute(info, float(theta), d)
        dirs.append(d)
    pending = [d for d in dirs if not chute_done(d)]
    if not quiet:
        print(f"[chute] {len(pending)} of {len(dirs)} inclinations to run, {jobs} at a time", flush=True)
    with ThreadPoolExecutor(max_workers=jobs) as ex:
        for fut in [ex.submit(run_chute, d, np_, quiet) for d in pending]:
            fut.result()
    return dirs


def main(argv=None):
    ap = argparse.ArgumentParser(description="Run the inclined-flow calibration family")
    ap.add_argument("calibration")
    ap.add_argument("out_dir")
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    try:
        run_family(a.calibration, a.out_dir, a.np, a.jobs)
    except (CaseError, RunError) as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
