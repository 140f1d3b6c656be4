"""Publish a finished run's compact outputs under reference/<case>/, with their provenance.

    silo-publish runs/<case>            (make publish CASE=<case>)

Copies case.json, fields.h5, fit.json, run.json, fill.json, outflow.txt and the report
folder (figures, summary.json, index.html), never dumps or restarts, and writes
PROVENANCE.md: the harness commit that coarse-grained and fitted the run, the LIGGGHTS
version and rank count, the wall times and the commands that rebuild each file. A run
that is not complete (no dumps.done, fit.json or report) is refused, and so is one whose
fields.h5 or fit.json was made by uncommitted code. A case published before is moved
aside to runs/.replaced/, never deleted.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from dem_cases.atomic import atomic_write
from dem_cases.provenance import VERSION_FALLBACK, harness_version
from scripts.silo_io import ROOT, command_line, load_fields

FILES = ("case.json", "fields.h5", "fit.json", "run.json", "fill.json", "outflow.txt")
OPTIONAL = ("plateau.json",   # the kernel-width plateau, when made (the report draws its figure)
            "crossings.json", "crossings.png",   # the instrument-free discharge, when made
            "decomposition.json", "decomposition.png")   # the load balance of processor grids


def committed_version(version, what) -> str:
    """``version`` when it names a commit; an error naming ``what`` when it was made from
    uncommitted code ("-dirty") or outside a git checkout ("unknown"), since then no commit
    says which code made it (reference/VERSIONS.md lists each published file's commit)."""
    v = str(version)
    if v.endswith("-dirty") or v == VERSION_FALLBACK or not v:
        raise SystemExit(f"error: {what} was made by harness version {v!r}, not by a commit: "
                         "commit the code, move the file aside and make it again "
                         "(`make report CASE=...` remakes fields.h5, fit.json and the report)")
    return v


def publish(run_dir, ref_root=ROOT / "reference", aside_root=ROOT / "runs" / ".replaced") -> Path:
    """Copy a finished run to ``ref_root``/<case>. A case published before is moved to
    ``aside_root``/<case>-<UTC time> first, never deleted."""
    run_dir = Path(run_dir)
    need = [f for f in ("dumps.done", "report/index.html", *FILES) if not (run_dir / f).exists()]
    if need:
        raise SystemExit(f"error: {run_dir} is not complete (missing {', '.join(need)}): "
                         "run `make report CASE=...` first")
    committed_version(load_fields(run_dir / "fields.h5")["attrs"].get("harness_version"),
                      f"{run_dir / 'fields.h5'}")
    committed_version(json.loads((run_dir / "fit.json").read_text()).get("fit_harness_version"),
                      f"{run_dir / 'fit.json'}")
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
- Fit and report: harness {json.loads((run_dir / "fit.json").read_text()).get('fit_harness_version', at.get('harness_version'))}
  (`silo-fit` and `silo-report` on this folder redo them from fields.h5 alone).
- Rebuild: `make run CASE={case}` (DEM), then `make report CASE={case}`, then
  `make publish CASE={case}`. `make reference` rebuilds the campaign report from this
  folder alone.
""")
    if out.exists():
        aside = Path(aside_root) / f"{case}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
        aside.parent.mkdir(parents=True, exist_ok=True)
        out.rename(aside)
        print(f"the case published before is now {aside}")
    tmp.rename(out)
    return out


def refit(ref_dir) -> Path:
    """Redo the fit and the report of a published case from its fields.h5 alone (after a
    change to scripts/fit.py or scripts/report.py), and its provenance line."""
    import re
    import subprocess
    ref_dir = Path(ref_dir)
    if not (ref_dir / "fields.h5").is_file() or not (ref_dir / "PROVENANCE.md").is_file():
        raise SystemExit(f"error: {ref_dir} is not a published reference case (no fields.h5 or PROVENANCE.md)")
    committed_version(harness_version(), f"a refit of {ref_dir} (the fit and report code in this checkout)")
    # the fit's and the report's own command lines, as make runs them
    for module in ("fit", "report"):
        done = subprocess.run([sys.executable, "-m", f"scripts.{module}", str(ref_dir)], cwd=ROOT)
        if done.returncode != 0:
            raise SystemExit(f"error: scripts/{module}.py {ref_dir} failed (exit {done.returncode})")
    ver = json.loads((ref_dir / "fit.json").read_text())["fit_harness_version"]
    prov = (ref_dir / "PROVENANCE.md").read_text()
    line = (f"- Fit and report: harness {ver}\n"
            "  (`silo-fit` and `silo-report` on this folder redo them from fields.h5 alone).\n")
    prov, n = re.subn(r"- Fit and report: .*?\n  \(`silo-fit`.*?\n", line, prov, flags=re.S)
    if n == 0:
        prov = prov.replace("- Rebuild:", line + "- Rebuild:")
    atomic_write(ref_dir / "PROVENANCE.md", prov)
    return ref_dir


@command_line
def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--refit":
        print(f"refitted {refit(argv[1])}")
        return
    if len(argv) != 1:
        raise SystemExit("usage: silo-publish runs/<case>  |  silo-publish --refit reference/<case>")
    print(f"published {publish(argv[0])}")


if __name__ == "__main__":
    main()
