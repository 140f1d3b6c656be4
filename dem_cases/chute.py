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
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from .case import C_ESTIMATE, DUMP_COLUMNS, CaseError, load_case
from .atomic import strict_json
from .render import TEMPLATE, WALL_FORCE_VARIABLES, atomic_write, next_prime, render_template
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
    if "calibration" not in raw or not set(raw) <= {"calibration", "shear", "confined", "search"}:
        raise CaseError(f"{path}: expected a table [calibration] and the optional tables [shear], "
                        f"[confined] and [search], got {sorted(raw)}")
    c = _checked_table(raw["calibration"], "calibration", KEYS)
    inc = c["inclinations"]
    if not inc or any(isinstance(a, bool) or not isinstance(a, (int, float)) or not 5 <= a <= 45 for a in inc):
        raise CaseError(f"calibration.inclinations = {inc!r}: angles in [5, 45] degrees expected")
    if c["width"] < 3 or c["length"] < 3 or c["depth"] < 4:
        raise CaseError("calibration: length and width must be >= 3 D and depth >= 4 D")
    case = load_case(ROOT / "cases" / f"{c['material_from']}.toml")
    shear = _checked_table(raw.get("shear"), "shear", SHEAR_KEYS) if "shear" in raw else None
    if shear is not None:
        bad = [i for i in shear["inertia"] if isinstance(i, bool) or not isinstance(i, (int, float))
               or not 1e-3 <= i <= 2.0]
        if not shear["inertia"] or bad:
            raise CaseError(f"shear.inertia = {shear['inertia']!r}: inertia numbers in [0.001, 2] expected")
        if shear["length"] < 4 or shear["width"] < 4 or shear["gap"] < 6:
            raise CaseError(f"shear: length = {shear['length']}, width = {shear['width']}, gap = {shear['gap']}: "
                            "length and width >= 4 D and gap >= 6 D expected")
    confined = _checked_table(raw.get("confined"), "confined", CONFINED_KEYS) if "confined" in raw else None
    if confined is not None:
        bad = [g for g in confined["gaps"] if isinstance(g, bool) or not isinstance(g, (int, float))
               or not 2 <= g <= 30]
        if not confined["gaps"] or bad:
            raise CaseError(f"confined.gaps = {confined['gaps']!r}: gaps in [2, 30] grain diameters expected")
        if not 5 <= confined["inclination"] <= 60:
            raise CaseError(f"confined.inclination = {confined['inclination']}: allowed range [5, 60] degrees")
    search = None
    if "search" in raw:
        if shear is None:
            raise CaseError(f"{path}: a [search] needs the [shear] table (its cells measure each point)")
        search = check_search(raw["search"])
    return {"cal": c, "case": case, "path": str(path), "shear": shear, "confined": confined, "search": search}


# [search]: the material search (analysis.material_search), see its docstring
SEARCH_KEYS = {"parameters": list, "lower": list, "upper": list, "start": list, "inertia": list,
               "tolerance": float, "max_points": int}
SEARCHABLE = ("friction", "rolling_friction", "restitution", "poisson_ratio")


def check_search(t: dict) -> dict:
    """The [search] table, checked: the parameters searchable and distinct, the bounds
    ordered, each start point inside them, inertia numbers in [0.001, 1], the tolerance
    in (0, 0.2] and max_points at least the start points and at most 50."""
    for k in t:
        if k not in SEARCH_KEYS:
            raise CaseError(f"unknown key search.{k}; allowed keys are {', '.join(SEARCH_KEYS)}")
    for k in SEARCH_KEYS:
        if k not in t:
            raise CaseError(f"missing required key search.{k}")
    names = t["parameters"]
    if not names or len(set(names)) != len(names) or any(n not in SEARCHABLE for n in names):
        raise CaseError(f"search.parameters = {names!r}: distinct names among {', '.join(SEARCHABLE)}")
    n = len(names)
    lo, hi = (np.asarray(t[k], float) for k in ("lower", "upper"))
    if lo.shape != (n,) or hi.shape != (n,) or not np.all(lo < hi):
        raise CaseError(f"search.lower = {t['lower']!r}, search.upper = {t['upper']!r}: one bound per "
                        f"parameter ({n}), each lower below its upper")
    for s in t["start"]:
        s = np.asarray(s, float)
        if s.shape != (n,) or np.any(s < lo) or np.any(s > hi):
            raise CaseError(f"search.start point {s.tolist()}: {n} values within [{t['lower']}, {t['upper']}]")
    if not t["inertia"] or any(isinstance(i, bool) or not isinstance(i, (int, float)) or not 1e-3 <= i <= 1.0
                               for i in t["inertia"]):
        raise CaseError(f"search.inertia = {t['inertia']!r}: inertia numbers in [0.001, 1] expected")
    if not (isinstance(t["tolerance"], (int, float)) and 0 < t["tolerance"] <= 0.2):
        raise CaseError(f"search.tolerance = {t['tolerance']!r}: allowed range is (0, 0.2]")
    if not (isinstance(t["max_points"], int) and len(t["start"]) <= t["max_points"] <= 50):
        raise CaseError(f"search.max_points = {t['max_points']!r}: allowed range is "
                        f"[{len(t['start'])} (the start points), 50]")
    return dict(t)


def with_contact(case, overrides: dict):
    """The case with some [contact] values replaced (each checked against the schema's
    range), its derived values recomputed: a point of a material search."""
    import copy

    from .case import SCHEMA, Case, _check_value, derive
    p = copy.deepcopy(case.params)
    for k, v in overrides.items():
        if k not in SCHEMA["contact"]:
            raise CaseError(f"unknown key contact.{k}; allowed keys are {', '.join(SCHEMA['contact'])}")
        p["contact"][k] = _check_value("contact", k, float(v), SCHEMA["contact"][k][0])
    lines = "\n".join(f"# contact.{k} = {p['contact'][k]!r}" for k in sorted(overrides))
    return Case(params=p, derived=derive(p), source=case.source + "\n" + lines + "\n", path=None)


# [shear]: the pressure-imposed plane shear cell (dem_cases/template/in.shear.tmpl)
SHEAR_KEYS = {"inertia": list, "pressure": float, "length": float, "width": float, "gap": float,
              "spinup_strain": float, "sample_strain": float, "min_spinup_time": float,
              "min_sample_time": float, "frames": float}
# [confined]: the chute between two plane walls of the front/back wall material
CONFINED_KEYS = {"gaps": list, "inclination": float, "depth": float, "length": float, "spinup": float,
                 "sample": float}


def _checked_table(t: dict, name: str, keys: dict) -> dict:
    """The table [name] with exactly the keys of ``keys`` (name -> float, str or list), each
    of its type; a float must be positive."""
    for k in t:
        if k not in keys:
            raise CaseError(f"unknown key {name}.{k}; allowed keys are {', '.join(keys)}")
    for k, typ in keys.items():
        if k not in t:
            raise CaseError(f"missing required key {name}.{k}")
        v = t[k]
        if typ is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
            raise CaseError(f"{name}.{k} = {v!r}: expected a positive number")
        if typ is list and not isinstance(v, list):
            raise CaseError(f"{name}.{k} = {v!r}: expected a list")
        if typ is str and not isinstance(v, str):
            raise CaseError(f"{name}.{k} = {v!r}: expected a string")
    return dict(t)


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


CHUTE_COLUMNS = [*DUMP_COLUMNS, "ske_xx", "ske_zz", "ske_xz",
                 "sc_xx", "sc_zz", "sc_xz"]
WALL_COLUMNS = ["omegax", "omegay", "omegaz", "wf_x", "wf_z", "wf_n"]


def _contact_values(case, n_types: int) -> dict:
    """The deck values of the case's material shared by the chute, shear-cell and
    wall-slide decks: grain density, contact law, time step and skin, and the rolling
    friction over ``n_types`` material types (every pair the same coefficient)."""
    p, d = case.params, case.derived
    c = p["contact"]
    rolling = c["rolling_friction"] > 0
    return dict(
        density=p["grains"]["density"], youngs_modulus=c["youngs_modulus"], poisson_ratio=c["poisson_ratio"],
        restitution=c["restitution"], friction=c["friction"], wall_friction=c["wall_friction"],
        timestep=d["timestep"], timestep_fraction=p["numerics"]["timestep_fraction"],
        skin=0.4 * p["grains"]["diameter"],
        rolling_model=" rolling_friction cdt" if rolling else "",
        rolling_property=(f"fix m5 all property/global coefficientRollingFriction peratomtypepair {n_types} "
                          + " ".join([str(c["rolling_friction"])] * n_types ** 2)) if rolling
        else "# (no rolling friction)",
        grain_columns=" ".join(DUMP_COLUMNS))


def render_chute(info: dict, theta: float, run_dir, gap: float | None = None) -> Path:
    """One chute run: periodic across the flow, or with ``gap`` (in grain diameters)
    confined between two plane walls of the front/back wall material, with the per-grain
    wall forces in the dumps; the [confined] table then sets the depth, length and times."""
    c, case = info["cal"], info["case"]
    if gap is not None:
        k = info["confined"]
        c = {**c, "width": float(gap), "depth": k["depth"], "length": k["length"], "spinup": k["spinup"],
             "sample": k["sample"]}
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
    mat = _contact_values(case, 2)
    values = dict(
        Lx=Lx, Ly=Ly, Hbox=0.5 * D + ins_h + 2 * D, zbase=zbase, ins_top=0.5 * D + ins_h + D,
        ins_bottom=f"{0.6 * dmax:.8g}", n_grains=n, theta=theta,
        gx=math.sin(math.radians(theta)), gz=-math.cos(math.radians(theta)),
        settle_steps=steps(c["settle"]), spinup_steps=steps(c["spinup"]),
        sample_steps=dump_every * max(int(round(c["sample"] / c["dump_interval"])), 1),
        dump_every=dump_every, thermo_every=dump_every,
        **mat,
        y_boundary="f" if gap else "p",
        **_wall_lines(gap is not None, mat["rolling_model"]),
        **_grain_templates(case, 7919),
    )
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    run_dir = Path(run_dir)
    (run_dir / "dumps").mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / "in.chute", render_template(CHUTE_TEMPLATE.read_text(), values))
    meta = {"theta_deg": theta, "D": D, "Lx": Lx, "Ly": Ly, "zbase": zbase, "n_grains": n,
            "timestep": dt, "density": p["grains"]["density"], "material": material(case),
            "material_from": c["material_from"], "gap_D": gap,
            "columns": CHUTE_COLUMNS + (WALL_COLUMNS if gap else [])}
    atomic_write(run_dir / "chute.json", strict_json(meta, indent=2))
    return run_dir / "in.chute"


SHEAR_TEMPLATE = TEMPLATE.with_name("in.shear.tmpl")
SHEAR_COLUMNS = list(DUMP_COLUMNS)


def shear_rate(inertia: float, pressure: float, density: float, D: float) -> float:
    """The shear rate of inertia number I = gdot D / (P / rho_s)^1/2 (GDR MiDi 2004)."""
    return inertia * math.sqrt(pressure / density) / D


def render_shear(info: dict, inertia: float, run_dir) -> Path:
    """One run of the pressure-imposed plane shear cell at the target inertia number."""
    c, sh, case = info["cal"], info["shear"], info["case"]
    p, d = case.params, case.derived
    D = p["grains"]["diameter"]
    dmax = max(k["diameter"] for k in d["size_classes"])
    Lx, Ly = sh["length"] * D, sh["width"] * D
    zbase, plate = 1.5 * D, 1.5 * D
    packed = zbase + sh["gap"] * D + plate
    n = int(C_ESTIMATE * Lx * Ly * packed / d["grain_volume_mean"])
    ins_h = n * d["grain_volume_mean"] / (0.22 * Lx * Ly)
    dt = d["timestep"]
    rho = p["grains"]["density"]
    gdot = shear_rate(inertia, sh["pressure"], rho, D)
    steps = lambda t: max(int(round(t / dt)), 1)
    # strain units, but no shorter than the minimum times (fast shear is cheap, and the
    # lid needs time to dilate the layer to its steady gap)
    spinup_t = max(sh["spinup_strain"] / gdot, sh["min_spinup_time"])
    sample_t = max(sh["sample_strain"] / gdot, sh["min_sample_time"])
    sample = steps(sample_t)
    m_grain = rho * d["grain_volume_mean"]
    dump_every = max(sample // int(sh["frames"]), 1)
    values = dict(
        Lx=Lx, Ly=Ly, Hbox=max(0.5 * D + ins_h + 2 * D, 1.6 * packed + 2 * D), zbase=zbase, plate=plate,
        ins_top=0.5 * D + ins_h + D, ins_bottom=f"{0.6 * dmax:.8g}", n_grains=n,
        pressure=float(sh["pressure"]), shear_rate=gdot,
        settle_steps=steps(c["settle"]), spinup_steps=steps(spinup_t),
        spinup_strain=gdot * spinup_t, sample_strain=gdot * sample_t,
        lid_relaxation=1.0 / gdot, lid_damping=m_grain * gdot,
        sample_steps=dump_every * int(sh["frames"]), dump_every=dump_every,
        thermo_every=max(dump_every // 4, 1),
        **_contact_values(case, 1),
        **_grain_templates(case, 15485863),
    )
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    run_dir = Path(run_dir)
    (run_dir / "dumps").mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / "in.shear", render_template(SHEAR_TEMPLATE.read_text(), values))
    meta = {"inertia_target": inertia, "pressure": float(sh["pressure"]), "shear_rate": gdot, "D": D,
            "Lx": Lx, "Ly": Ly, "zbase": zbase, "n_grains": n, "timestep": dt, "density": rho,
            "material": material(case), "material_from": c["material_from"], "columns": SHEAR_COLUMNS}
    atomic_write(run_dir / "shear.json", strict_json(meta, indent=2))
    return run_dir / "in.shear"


def _wall_lines(confined: bool, rolling_model: str) -> dict:
    """The deck lines of the confining walls (comments when the chute is periodic across)."""
    if not confined:
        return dict(wall_front="# (periodic across the flow: no walls)", wall_back="#",
                    wall_variables="# (no wall forces)", wall_columns="")
    wall = f"all wall/gran model hertz tangential history{rolling_model} primitive type 2"
    return dict(wall_front=f"fix wall_front {wall} yplane 0.0 store_force yes",
                wall_back=f"fix wall_back  {wall} yplane ${{Ly}} store_force yes",
                wall_variables="\n".join(WALL_FORCE_VARIABLES),
                wall_columns=" " + " ".join(c if c.startswith("omega") else f"v_{c}" for c in WALL_COLUMNS))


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
    values = dict(
        Lx=Lx, Ly=Ly, Hbox=0.5 * D + ins_h + 2 * D, ins_top=0.5 * D + ins_h + D,
        ins_bottom=f"{0.6 * dmax:.8g}", n_grains=n, theta=theta,
        gx=math.sin(math.radians(theta)), gz=-math.cos(math.radians(theta)),
        settle_steps=steps(0.25), slide_steps=steps(0.3), thermo_every=steps(0.005),
        **_contact_values(case, 2),
        **_grain_templates(case, 104729),
    )
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / "in.wallslide",
                 render_template(CHUTE_TEMPLATE.with_name("in.wallslide.tmpl").read_text(), values))
    atomic_write(run_dir / "wallslide.json", strict_json({"theta_deg": theta}))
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


def _kind(run_dir) -> str:
    """'shear' for a shear-cell run directory, 'chute' for a chute (periodic or confined)."""
    return "shear" if (Path(run_dir) / "in.shear").is_file() else "chute"


def chute_done(run_dir) -> dict | None:
    """The record of a finished chute or shear-cell run whose deck is the current one, else
    None (a run of another material or geometry is never reused)."""
    run_dir = Path(run_dir)
    kind = _kind(run_dir)
    try:
        rec = json.loads((run_dir / f"{kind}.done").read_text())
    except (OSError, ValueError):
        return None
    return rec if rec.get("deck_sha") == deck_sha(run_dir / f"in.{kind}") else None


def run_chute(run_dir, np_=1, quiet=False) -> Path:
    """Run the deck of a chute or shear-cell directory unless its finished record is
    current; the record (deck hash, wall time) is written only after the deck's end marker."""
    run_dir = Path(run_dir)
    kind = _kind(run_dir)
    done = run_dir / f"{kind}.done"
    if chute_done(run_dir):
        return done
    done.unlink(missing_ok=True)
    for f in (run_dir / "dumps").glob(f"{kind}.*.bin"):
        f.unlink()
    cmd = liggghts_command(np_, f"in.{kind}", {}, f"log.{kind}")
    t0 = time.time()
    p = subprocess.run(cmd, cwd=run_dir, capture_output=True, text=True, errors="replace")
    marker = f"{kind.upper()}-DONE"
    if p.returncode != 0 or marker not in p.stdout or "ERROR" in p.stdout:
        err = [ln for ln in p.stdout.splitlines() if "ERROR" in ln]
        raise RunError(f"{kind} run in {run_dir} failed: {err[:1] or p.stdout[-500:]}")
    meta = json.loads((run_dir / f"{kind}.json").read_text())
    # the wall time lives with the completion record (re-rendering rewrites <kind>.json)
    rec = {"deck_sha": deck_sha(run_dir / f"in.{kind}"), "wall_time": time.time() - t0}
    atomic_write(done, strict_json(rec, indent=2))
    if not quiet:
        what = (f"I = {meta['inertia_target']:g}" if kind == "shear" else
                f"theta = {meta['theta_deg']:.1f} deg" + (f", gap {meta['gap_D']:g} D" if meta.get("gap_D") else ""))
        print(f"[{kind}] {what} done in {rec['wall_time']:.0f} s", flush=True)
    return done


def run_family(cal_path, out_dir, np_=1, jobs=2, quiet=False, info=None) -> dict:
    """Render and run every run of a calibration: the periodic chutes, the confined
    chutes ([confined]) and the shear cells ([shear]), ``jobs`` at a time, the longest
    (slowest shear) first. Returns their directories by kind. ``info`` (load_calibration's,
    its case possibly changed by with_contact) replaces reading ``cal_path``."""
    info = info or load_calibration(cal_path)
    out_dir = Path(out_dir)
    dirs = {"chute": [], "confined": [], "shear": []}
    for theta in info["cal"]["inclinations"]:
        d = out_dir / f"theta_{theta:05.2f}"
        render_chute(info, float(theta), d)
        dirs["chute"].append(d)
    if info["confined"]:
        for g in info["confined"]["gaps"]:
            d = out_dir / f"confined_B{g:04.1f}D"
            render_chute(info, float(info["confined"]["inclination"]), d, gap=float(g))
            dirs["confined"].append(d)
    if info["shear"]:
        for i in sorted(info["shear"]["inertia"]):
            d = out_dir / f"shear_I{i:.4f}"
            render_shear(info, float(i), d)
            dirs["shear"].append(d)
    every = dirs["shear"] + dirs["chute"] + dirs["confined"]
    if not quiet:
        print(f"[calibration] {sum(not chute_done(d) for d in every)} of {len(every)} runs to do "
              f"({len(dirs['chute'])} chutes, {len(dirs['confined'])} confined chutes, "
              f"{len(dirs['shear'])} shear cells), {jobs} at a time", flush=True)
    run_all(every, np_, jobs, quiet)
    return dirs


def run_all(dirs, np_=1, jobs=2, quiet=False):
    """Run every rendered chute, shear-cell or slide in ``dirs`` not already done, ``jobs``
    at a time in the order given (put the slowest first), with progress and wall time."""
    pending = [d for d in dirs if not chute_done(d)]
    t0 = time.time()
    with ThreadPoolExecutor(max_workers=jobs) as ex:
        futs = [ex.submit(run_chute, d, np_, quiet) for d in pending]
        for k, fut in enumerate(as_completed(futs), 1):
            fut.result()
            if not quiet:
                el = time.time() - t0
                print(f"[calibration] {k} of {len(pending)} runs done, wall {el / 60:.1f} min", flush=True)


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
