"""Kernel-width plateau of one run: runs/<case>/plateau.json and plateau.png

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

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis import coarse_grain as cg  # noqa: E402
from analysis import dumps as dmp  # noqa: E402
from scripts.fit import deep_verdict, row_current  # noqa: E402
from scripts.silo_io import atomic_json, save_figure  # noqa: E402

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
                zs = np.array(v["Z_data"])
                heights = [float(zs[0]), float(np.median(zs)), float(zs[-1])]
            jz = [float(np.interp(z, deep["Z"][np.isfinite(j)], j[np.isfinite(j)])) for z in heights]
            out["fits"].append({"width_over_D": w, "K": v["K"], "K_stderr": v["K_stderr"],
                                "K_virtual_origin": v["K_virtual_origin"],
                                "K_virtual_origin_stderr": v["K_virtual_origin_stderr"],
                                "Q": float(at["Q"]), "Q_meter": float(at["Q_meter"]),
                                "Q_ratio": float(at["Q_ratio"]), "rows_used": v["rows_used"],
                                "z_min_rule": v["z_min_rule"], "Jmax_over_Q_at": jz})
    out["heights"] = heights
    Ks = np.array([f["K"] for f in out["fits"]])
    out["K_spread"] = float((Ks.max() - Ks.min()) / np.median(Ks))
    return out


def figure(res: dict, path: Path):
    w = np.array([f["width_over_D"] for f in res["fits"]])
    # constrained layout keeps each panel's label clear of its neighbour's tick labels
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.3), layout="constrained")
    for key, st, lab in (("K", "ko-", "through the origin"), ("K_virtual_origin", "gs--", "virtual origin")):
        axes[0].errorbar(w, [f[key] * 1e3 for f in res["fits"]],
                         yerr=[f[key + "_stderr"] * 1e3 for f in res["fits"]], fmt=st, ms=4, capsize=2,
                         label=lab)
    axes[0].set_ylabel("K (mm)")
    axes[0].legend(fontsize=7)
    axes[1].plot(w, [f["Q_ratio"] for f in res["fits"]], "ko-", ms=4)
    axes[1].axhline(1, color="0.5", lw=0.8)
    axes[1].set_ylabel("Q (solid flux) / Q (meter)")
    axes[1].ticklabel_format(axis="y", useOffset=False)
    for i, z in enumerate(res["heights"]):
        axes[2].plot(w, [f["Jmax_over_Q_at"][i] for f in res["fits"]], "o-", ms=4, label=f"Z = {z * 1e3:.0f} mm")
    axes[2].set_ylabel("J_max / Q_row")
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("Gaussian width / D")
        ax.set_xscale("log", base=2)
    fig.suptitle(f"{res['case']}: results against the coarse-graining width (cell D)", fontsize=9)
    save_figure(fig, path)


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
    figure(res, run_dir / "plateau.png")
    atomic_json(run_dir / "plateau.json", res)
    print(f"[plateau] {res['case']}: K = " + ", ".join(
        f"{f['K'] * 1e3:.3f} +- {f['K_stderr'] * 1e3:.3f} mm (w = {f['width_over_D']:g} D)" for f in res["fits"])
        + f"; spread {100 * res['K_spread']:.1f} %")


if __name__ == "__main__":
    main()
