"""Publish a finished run's compact outputs under reference/<case>/, with their provenance.

    silo-publish runs/<case>            (make publish CASE=<case>)

Copies case.json, fields.h5, fit.json, run.json, fill.json, outflow.txt and the report
folder (figures, summary.json, index.html), never dumps or restarts, and writes
PROVENANCE.md: the harness commit that coarse-grained and fitted the run, the LIGGGHTS
version and rank count, the wall times and the commands that rebuild each file. A run
that is not complete (no dumps.done, fit.json or report) is refused.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from dem_cases.atomic import atomic_write
from scripts.silo_io import ROOT, load_fields

FILES = ("case.json", "fields.h5", "fit.json", "run.json", "fill.json", "outflow.txt")
OPTIONAL = ("plateau.json", "plateau.png")   # the kernel-width plateau, when made


def publish(run_dir, ref_root=ROOT / "reference") -> Path:
    run_dir = Path(run_dir)
    need = [f for f in ("dumps.done", "report/index.html", *FILES) if not (run_dir / f).exists()]
    if need:
        raise SystemExit(f"error: {run_dir} is not complete (missing {', '.join(need)}): "
                         "run `make report CASE=...` first")
    case = json.loads((run_dir / "case.json").read_text())["params"]["case"]["name"]
    out = Path(ref_root) / case
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in FILES + OPTIONAL:
        if (run_dir / f).exists():
            shutil.copy2(run_dir / f, tmp / f)
    shutil.copytree(run_dir / "report", tmp / "report")
    at = load_fields(run_dir / "fields.h5")["attrs"]
    run = json.loads((run_dir / "run.json").read_text())
    fill = json.loads((run_dir / "fill.json").read_text())
    atomic_write(tmp / "PROVENANCE.md", f"""# {case}: provenance

- Case: `dem_cases/cases/{case}.toml` (its text is in `case.json`, key `toml`).
- DEM: LIGGGHTS {run.get('liggghts_version')}, {run.get('np')} rank(s); fill {fill.get('wall_time', float('nan')):.0f} s,
  drain {run.get('drain_wall_time', float('nan')):.0f} s of wall time on this project's 2-core machine
  ({fill.get('atoms')} grains; outflow R^2 {run.get('outflow_linearity_R2', float('nan')):.4f}).
- Coarse-graining: harness {at.get('harness_version')}, kernel {at.get('kernel')} of width
  {float(at.get('kernel_width', float('nan'))) * 1e3:.2f} mm, cell {float(at.get('cell', float('nan'))) * 1e3:.2f} mm,
  {at.get('frames_steady')} steady frames, {at.get('bootstrap_blocks')} bootstrap blocks; provenance check:
  {at.get('provenance')}; notes: {at.get('notes')}.
- Rebuild: `make run CASE={case}` (DEM), then `make report CASE={case}`, then
  `make publish CASE={case}`. `make reference` rebuilds the campaign report from this
  folder alone.
""")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: silo-publish runs/<case>")
    print(f"published {publish(argv[0])}")


if __name__ == "__main__":
    main()
