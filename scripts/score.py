"""Score a continuum theory of the deep flow on DEM runs (analysis.scoring).

    silo-score reference/ref-l60-b5 --model model.theories:VirtualOrigin
    silo-score --reference                      (every shipped theory on every reference case)
    silo-score --reference --model mypkg.mymod:MyTheory

A theory is any object following the protocol of model.theories; examples/my_theory.py is
one to copy. Prints a table; --json writes the scores.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from analysis.scoring import RunData, format_params, load_theory, score
from model.theories import SHIPPED
from scripts.silo_io import ROOT, atomic_json, command_line


def table(scores) -> str:
    head = f"{'case':18s} {'theory':58s} {'rows':>4s} {'chi2/dof':>8s} {'NRMS J':>7s} {'NRMS W':>7s} {'pull trend /10mm':>17s}  parameters"
    lines = [head, "-" * len(head)]
    for s in scores:
        w = f"{s.nrms_W:.3f}" if s.nrms_W is not None else "-"
        lines.append(f"{s.case:18s} {s.theory[:58]:58s} {s.rows:4d} {s.chi2_dof:8.2f} {s.nrms_J:7.4f} {w:>7s} "
                     f"{s.pull_trend_per_10mm:+7.2f} ± {s.pull_trend_per_10mm_se:5.2f}  {format_params(s.params)}")
    return "\n".join(lines)


def leaderboard(scores) -> str:
    """Per theory: the median chi^2/dof over the runs, and in how many runs it has the
    smallest chi^2/dof."""
    by = {}
    for s in scores:
        by.setdefault(s.theory, []).append(s)
    best = {}
    for case in {s.case for s in scores}:
        cs = [s for s in scores if s.case == case]
        w = min(cs, key=lambda s: s.chi2_dof)
        best[w.theory] = best.get(w.theory, 0) + 1
    import numpy as np
    rows = sorted(by.items(), key=lambda kv: np.median([s.chi2_dof for s in kv[1]]))
    lines = [f"{'theory':58s} {'runs':>4s} {'median chi2/dof':>15s} {'best in':>7s}"]
    for name, ss in rows:
        lines.append(f"{name[:58]:58s} {len(ss):4d} {np.median([s.chi2_dof for s in ss]):15.2f} {best.get(name, 0):7d}")
    return "\n".join(lines)


@command_line
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="run or reference folders (with fit.json)")
    ap.add_argument("--model", action="append", default=None,
                    help="package.module:object (repeatable); default: the shipped theories "
                         + ", ".join(SHIPPED.values()))
    ap.add_argument("--reference", action="store_true", help="every committed reference case")
    ap.add_argument("--json", default=None, help="write the scores here")
    a = ap.parse_args(argv)
    # a theory in the user's own folder imports as it would with python -m
    if str(Path.cwd()) not in sys.path:
        sys.path.insert(0, str(Path.cwd()))
    dirs = [Path(r) for r in a.runs]
    if a.reference:
        dirs += sorted(p.parent for p in (ROOT / "reference").glob("*/fit.json"))
    if not dirs:
        raise ValueError("runs: give run folders or --reference")
    specs = a.model or list(SHIPPED.values())
    theories = [(spec, load_theory(spec)) for spec in specs]   # refused before any work
    scores = []
    for d in dirs:
        if not (d / "fit.json").is_file():
            raise ValueError(f"run = {str(d)!r}: no fit.json (run `make report CASE=...` first)")
        run = RunData.from_run_dir(d)
        for spec, _ in theories:
            scores.append(score(load_theory(spec), run))
    print(table(scores))
    if len(dirs) > 1:
        print()
        print(leaderboard(scores))
    if a.json:
        atomic_json(Path(a.json), [s.to_dict() for s in scores])


if __name__ == "__main__":
    main()
