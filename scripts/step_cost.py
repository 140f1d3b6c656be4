"""What a drain step costs, and where: a case run at its Young's modulus and at a fraction of
it, with LIGGGHTS's own timing breakdown summed over the drain's chunks.

    python scripts/step_cost.py [--case dem_cases/cases/ci-tiny.toml] [--softer 4] [--np 1]

A softer material takes longer steps (dt follows the Rayleigh time, so E / 4 doubles it),
but each step may cost more: the grains move further per step, so the neighbour lists are
rebuilt more often, and the contacts overlap more. The script runs both materials one after
the other in a temporary folder (so that they share the machine's load) and prints, per
step: the wall time, the pair, neighbour, communication, output and other parts, the steps
between neighbour-list rebuilds and the neighbours per grain; then the ratio of the drain
wall times. Writes the numbers to ``bench/out/step_cost.json``.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

from scripts.silo_io import ROOT, atomic_json, command_line

PARTS = ("Pair", "Neigh", "Comm", "Outpt", "Other")


def log_breakdown(text: str) -> dict:
    """LIGGGHTS's timing of every run of a log summed: steps, wall time, the parts' times
    (s), neighbour-list builds, and the mean neighbours per grain and grains per step."""
    loops = re.findall(r"^Loop time of (\S+) on \d+ procs for (\d+) steps with (\d+) atoms", text, re.M)
    if not loops:
        raise ValueError("no 'Loop time' line in the log: not a finished LIGGGHTS run")
    steps = sum(int(s) for _, s, _ in loops)
    out = {"steps": steps, "wall_s": sum(float(t) for t, _, _ in loops),
           "grains_mean": sum(int(s) * int(n) for _, s, n in loops) / max(steps, 1)}
    for p in PARTS:
        out[f"{p.lower()}_s"] = sum(float(x) for x in re.findall(rf"^{p}\s+time \(%\) = (\S+)", text, re.M))
    out["neighbour_builds"] = sum(int(x) for x in re.findall(r"^Neighbor list builds = (\d+)", text, re.M))
    nb = [float(x) for x in re.findall(r"^Ave neighs/atom = (\S+)", text, re.M)]
    out["neighbours_per_grain"] = sum(nb) / len(nb) if nb else float("nan")
    return out


def _run(case_text: str, folder: Path, np_: int) -> dict:
    from dem_cases.case import parse_case
    from dem_cases.render import render
    from dem_cases.run import Runner
    case = parse_case(case_text)
    render(case, folder)
    Runner(folder, np_=np_, quiet=True).run()
    text = "".join(p.read_text(errors="replace") for p in sorted(folder.glob("log.drain.*")))
    b = log_breakdown(text)
    b["timestep_s"] = case.derived["timestep"]
    b["youngs_modulus"] = case.params["contact"]["youngs_modulus"]
    return b


def with_modulus(text: str, E: float) -> str:
    """A case's TOML text with its Young's modulus set (a [contact] table added if needed)."""
    if re.search(r"^youngs_modulus\s*=", text, re.M):
        return re.sub(r"^youngs_modulus\s*=.*$", f"youngs_modulus = {E!r}", text, flags=re.M)
    if re.search(r"^\[contact\]", text, re.M):
        return re.sub(r"^\[contact\]\s*$", f"[contact]\nyoungs_modulus = {E!r}", text, count=1, flags=re.M)
    return text.rstrip() + f"\n\n[contact]\nyoungs_modulus = {E!r}\n"


@command_line
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=str(ROOT / "dem_cases" / "cases" / "ci-tiny.toml"))
    ap.add_argument("--softer", type=float, default=4.0, help="E is divided by this (> 1)")
    ap.add_argument("--np", type=int, default=1)
    a = ap.parse_args(argv)
    if not 1.0 < a.softer <= 100.0:
        raise SystemExit(f"error: softer = {a.softer}: allowed range is (1, 100]")
    from dem_cases.case import load_case
    base = load_case(a.case)
    text = Path(a.case).read_text()
    E = base.params["contact"]["youngs_modulus"]
    res = {"case": base.name, "np": a.np, "softer": a.softer}
    with tempfile.TemporaryDirectory() as tmp:
        for name, e in (("stiff", E), ("soft", E / a.softer)):
            res[name] = _run(with_modulus(text, e), Path(tmp) / name, a.np)
    for name in ("stiff", "soft"):
        r = res[name]
        per = {p: 1e6 * r[f"{p.lower()}_s"] / r["steps"] for p in PARTS}
        print(f"{name}: E = {r['youngs_modulus']:.3g} Pa, dt = {r['timestep_s']:.3g} s, {r['steps']} steps, "
              f"{1e6 * r['wall_s'] / r['steps']:.0f} us/step (" + ", ".join(f"{p} {v:.1f}" for p, v in per.items())
              + f"), {r['steps'] / max(r['neighbour_builds'], 1):.0f} steps per neighbour build, "
              f"{r['neighbours_per_grain']:.2f} neighbours per grain")
    s, f = res["stiff"], res["soft"]
    res["cost_per_step_soft_over_stiff"] = (f["wall_s"] / f["steps"]) / (s["wall_s"] / s["steps"])
    res["drain_wall_stiff_over_soft"] = s["wall_s"] / f["wall_s"]
    print(f"soft / stiff per step: {res['cost_per_step_soft_over_stiff']:.2f}; drain wall time stiff / soft: "
          f"{res['drain_wall_stiff_over_soft']:.2f} (steps {s['steps'] / f['steps']:.2f} x fewer)")
    out = ROOT / "bench" / "out" / "step_cost.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_json(out, res)
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
