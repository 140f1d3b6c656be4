"""Kernel-width plateau of one run: runs/<case>/plateau.json (the report draws its figure)

    python scripts/plateau.py runs/<case> [--widths 0.25 0.5 1.0]

The run's dumps are coarse-grained again with Gaussian kernels of several widths (in D;
the cell stays D) and the deep-flow fit of scripts/fit.py is repeated on each: K through
the origin and with a virtual origin, Q from the solid flux against the meter, and J_max/Q
at three heights of the default fit's rows. A result that holds is flat across widths;
the synthetic instrument (tests/analysis/test_instrument.py) gives the bias expected from
the kernel alone.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from analysis import coarse_grain as cg
from analysis import dumps as dmp
from analysis.deep_flow import deep_verdict, row_current
from scripts.silo_io import atomic_json

WIDTHS = (0.25, 0.5, 1.0)


def plateau(run_dir: Path, widths=WIDTHS, quiet=True) -> dict:
    run_dir = Path(run_dir)
    info = cg.load_case_info(run_dir / "case.json")
    p = info["params"]
    L, D, b = p["geometry"]["width"], p["grains"]["diameter"], p["geometry"]["orifice_opening"]
    run_json = run_dir / "run.json"
    run_info = json.loads(run_json.read_text()) if run_json.is_file() else None
    out = {"case": p["case"]["name"], "widths_over_D": list(widths), "cell_over_D": 1.0, "fits": []}
    heights = None
    with tempfile.TemporaryDirectory() as tmp:
        for w in widths:
            if not quiet:
                print(f"[plateau] width {w:g} D", flush=True)
            h5 = Path(tmp) / f"w{w:g}.h5"
            res = cg.coarse_grain(info, str(run_dir / "dumps" / "dump.*.bin"), h5, width=w * D,
                                  quiet=quiet, outflow=str(run_dir / "outflow.txt"), run_info=run_info)
            at, deep = res["attrs"], res["deep"]
            v = deep_verdict(deep, at["Q"], L, b, D)
            j = row_current(deep, at["Q"])
            if heights is None:   # three heights of the first width's rows: low, middle, top
                zs = np.array(v.Z_data)
                heights = [float(zs[0]), float(np.median(zs)), float(zs[-1])]
            jz = [float(np.interp(z, deep["Z"][np.isfinite(j)], j[np.isfinite(j)])) for z in heights]
            out["fits"].append({"width_over_D": w, "K": v.K, "K_stderr": v.K_se,
                                "K_virtual_origin": v.K_virtual_origin,
                                "K_virtual_origin_stderr": v.K_virtual_origin_se,
                                "Q": float(at["Q"]), "Q_meter": float(at["Q_meter"]),
                                "Q_ratio": float(at["Q_ratio"]), "rows_used": v.rows_used,
                                "z_min_rule": v.z_min_rule, "Jmax_over_Q_at": jz})
    out["heights"] = heights
    Ks = np.array([f["K"] for f in out["fits"]])
    out["K_spread"] = float((Ks.max() - Ks.min()) / np.median(Ks))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--widths", type=float, nargs="+", default=list(WIDTHS), help="Gaussian widths in D")
    a = ap.parse_args(argv)
    bad = [w for w in a.widths if not 0.1 <= w <= 3.0]
    if bad:
        sys.exit(f"error: widths = {bad[0]}: allowed range is [0.1, 3] grain diameters")
    run_dir = Path(a.run_dir)
    if not (run_dir / "dumps.done").is_file():
        sys.exit(f"error: {run_dir}/dumps.done missing: the run is not complete")
    try:
        res = plateau(run_dir, a.widths, quiet=False)
    except (ValueError, dmp.DumpError) as exc:
        sys.exit(f"error: {exc}")
    atomic_json(run_dir / "plateau.json", res)
    print(f"[plateau] {res['case']}: K = " + ", ".join(
        f"{f['K'] * 1e3:.3f} +- {f['K_stderr'] * 1e3:.3f} mm (w = {f['width_over_D']:g} D)" for f in res["fits"])
        + f"; spread {100 * res['K_spread']:.1f} %")


if __name__ == "__main__":
    main()
