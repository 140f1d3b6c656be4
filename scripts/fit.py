"""Fit the paper's model to one run's coarse-grained fields and compare: runs/<case>/fit.json

    python scripts/fit.py runs/<case>

- K from J_max(Z) through (4.5) with its standard error, K from the W(X) profiles, and
  lambda = K / B (section 4.1).
- The avalanche model (sections 2.2-2.3) needs mu0, chi and mu_w. With a committed
  calibration (dem_cases/calibration/<material>.json) they come from it, and chi and mu_w
  are also fitted together to h(x) and the surface angle (mu0 held) as a check;
  otherwise mu0 = tan(measured surface angle) and chi and mu_w are fitted that way, and
  fit.json says so.
- The layer's momentum balance from DEM terms, closure by closure (layer_momentum), the
  mobilised wall friction and the layer's local mu(I).
- Normalised RMS differences model vs DEM for W, J (deep flow), q and k (layer).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from scripts.silo_io import atomic_json, command_line, require_writable

from analysis.fitting import fit_run as _fit_run
from analysis.run import Run


def fit_run(run_dir, z_min=None) -> dict:
    """fit.json's content for a run directory (analysis.fitting.fit_run, as JSON)."""
    return _fit_run(Run(run_dir), z_min).to_json()


@command_line
def main(argv=None):
    argv = argv if argv is not None else sys.argv[1:]
    import argparse
    ap = argparse.ArgumentParser(description="Fit the paper's model to one run (writes fit.json)")
    ap.add_argument("run_dir")
    ap.add_argument("--z-min", type=float, default=None,
                    help="lowest row height (m) in the K fit; default max(2 b, 10 D)")
    a = ap.parse_args(argv)
    run_dir = Path(a.run_dir)
    require_writable(run_dir)
    res = fit_run(run_dir, a.z_min)
    run_json = run_dir / "run.json"
    if run_json.is_file():
        import json
        res["run"] = json.loads(run_json.read_text())
    fill_json = run_dir / "fill.json"
    if fill_json.is_file():
        import json
        res["fill"] = json.loads(fill_json.read_text())
    from dem_cases.provenance import harness_version
    res["fit_harness_version"] = harness_version()
    atomic_json(run_dir / "fit.json", res)
    av = res["avalanche"]
    print(f"{res['case']}: K = {res['K'] * 1e3:.3f} +- {res['K_stderr'] * 1e3:.3f} mm "
          f"(profiles {res['K_profiles'] * 1e3:.3f} mm), lambda = {res['lambda']:.3f}, "
          f"surface angle {res['surface_angle_deg']:.1f} deg, chi = {av.get('chi', float('nan')):.3g}")


if __name__ == "__main__":
    main()
