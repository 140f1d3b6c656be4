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

from scripts.silo_io import atomic_json, command_line, load_run, require_writable

from analysis import layer
from analysis.deep_flow import deep_rows, deep_verdict, row_flux_balance
from analysis.scoring import nrms
from model import calibrate, kinematic, scales


def fit_run(run_dir, z_min=None) -> dict:
    run_dir = Path(run_dir)
    case, F = load_run(run_dir)
    p = case["params"]
    g, gr, c = p["geometry"], p["grains"], p["contact"]
    L, B, D, b = g["width"], g["gap"], gr["diameter"], g["orifice_opening"]
    at, deep = F["attrs"], F["deep"]
    Q = float(at["Q"])
    c0 = float(at["c0"])
    try:
        verdict = deep_verdict(deep, Q, L, b, D, z_min, n_blocks=at.get("bootstrap_blocks"))
    except ValueError as exc:
        raise ValueError(f"{run_dir}: {exc}") from None
    Z, X = deep["Z"], deep["Xhalf"]
    ok = np.zeros(len(Z), bool)
    ok[np.searchsorted(Z, verdict.Z_data)] = True
    K, K_se = verdict.K, verdict.K_se
    # the paper's unweighted fit over every complete row above b/2, for comparison
    old = deep_rows(deep, Q, b)
    K_all, K_all_se = calibrate.fit_kinematic_constant(Z[old], deep["Jmax"][old] / Q, L)
    Kp, Kp_se = calibrate.fit_kinematic_constant_profiles(X, Z[ok], deep["W"][ok][:, :len(X)], L, Q, K0=K)
    wall = layer.wall_friction_summary(F, c["wall_friction"], c0)
    flow = kinematic.DeepFlow(L, K, Q)
    XX, ZZ = np.meshgrid(X, Z[ok])
    W_model = flow.W(np.clip(XX, -L, 0.0), ZZ)
    J_model = flow.J(np.clip(XX, -L, 0.0), ZZ)
    out = {
        "case": p["case"]["name"], "geometry": g["orifice"], "L": L, "B": B, "D": D, "b": b,
        "wall_friction_mobilised": wall.to_json() if wall is not None else None,
        "Q": Q, "Q_flux": Q, "Q_velocities": float(at.get("Q_velocity", float("nan"))),
        "Q_meter": float(at["Q_meter"]), "Q_ratio": float(at["Q_ratio"]),
        "H_steady": [float(v) for v in at.get("H_steady", [float("nan")] * 2)],
        "c0": c0, "Hdot": float(at["Hdot"]),
        **verdict.to_json(),
        **(row_flux_balance(deep["Q_row_over_meter"][ok], deep["Q_row_se"][ok] / float(at["Q_meter"]))
           if "Q_row_over_meter" in deep and "Q_row_se" in deep else {}),
        "K_unweighted_all_rows": K_all, "K_unweighted_all_rows_stderr": K_all_se,
        "K_profiles": Kp, "K_profiles_stderr": Kp_se,
        "lambda": calibrate.gap_ratio(K, B), "lambda_stderr": K_se / B,
        "Z_range": [float(Z[ok].min()), float(Z[ok].max())],
        "Hhat_range": [float(scales.submergence(Z[ok].min(), B, L)),
                       float(scales.submergence(Z[ok].max(), B, L))],
        "nrms": {"W": nrms(W_model, deep["W"][ok][:, :len(X)]),
                 "J": nrms(J_model, deep["J"][ok])},
    }
    out.update(layer.layer_verdict(case, F, K, Q, B, D, L, c0))
    av = out["avalanche"]
    if av.get("status") == "ok":
        out["nrms"].update(q=av["nrms_q"], k=av["nrms_k"])
    return out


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
