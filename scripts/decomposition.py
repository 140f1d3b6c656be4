"""The load balance of processor grids on a run's own frames: runs/<case>/decomposition.json
and decomposition.png.

    python scripts/decomposition.py runs/<case>      (make decomposition CASE=<case>)

For P = 2 ... 1024 sub-domains, X slabs (the decks' layout) against an X x Z grid whose box
top follows the free surface (analysis.decomposition): per frame the grains each sub-domain
owns and its ghosts, averaged over the drain; the geometric imbalance of the bed's shape
(the large-N limit); and the efficiency at the scale of the run and of the paper's run 5
(`dem_cases/cases/paper-run5.toml`) with a ghost cost calibrated on the measured two-rank
speed-up (dem_cases.case.SPEEDUP_TWO_RANKS). Not measured here: communication between
nodes.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from analysis import decomposition as dc
from analysis import dumps as dmp
from dem_cases.case import SPEEDUP_TWO_RANKS
from scripts.silo_io import atomic_json, command_line, require_writable, save_figure

PS = (2, 4, 8, 16, 32, 64, 128, 256, 512, 1024)
EVERY = 4   # every fourth frame: frames 4 apart are independent enough for a mean over the drain


def cut_off(D):
    """The neighbour cut-off of the decks: the largest grain's diameter (1.1 D) plus the
    skin (0.4 D)."""
    return 1.5 * D


@command_line
def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: python scripts/decomposition.py runs/<case>")
    run = Path(argv[0])
    require_writable(run)
    info = json.loads((run / "case.json").read_text())
    p, d = info["params"], info["derived"]
    g, D = p["geometry"], p["grains"]["diameter"]
    if g["orifice"] != "side":
        raise ValueError(f"geometry.orifice = {g['orifice']!r}: the measurement is made for side-orifice silos")
    files = sorted((run / "dumps").glob("dump.*.bin"), key=lambda f: int(f.name.split(".")[1]))
    if len(files) < 2:
        raise ValueError(f"{run}/dumps: {len(files)} dumps; the measurement needs a run's dumps")
    files = files[::EVERY]
    cols = tuple(d["dump_columns"])
    zf = -g["orifice_height"]

    def frames():
        for fr in dmp.read_frames(files, cols):
            keep = fr["z"] >= zf                  # grains in the silo, not below the orifice
            yield fr["x"][keep], fr["z"][keep], fr["radius"][keep]
    res = dc.drain_balance(frames(), -g["width"], 0.0, zf, PS, cut_off(D), D)
    res["case"] = p["case"]["name"]
    beta = dc.beta_from_two_ranks(SPEEDUP_TWO_RANKS, 0.03, cut_off(1e-3))   # the demo's slabs
    res["ghost_cost_beta"] = beta
    res["ghost_cost_rule"] = (f"a ghost costs beta = {beta:.2f} of an owned grain's step: the value that gives "
                              f"two balanced X slabs of the demo (L = 30 D) the measured two-rank speed-up "
                              f"{SPEEDUP_TWO_RANKS}; communication between nodes is not measured")
    for lay, rows in res["layouts"].items():
        for r in rows:
            r["efficiency_this_run"] = dc.efficiency(r["counted"], r["ghost_over_owned_max"], beta)
    atomic_json(run / "decomposition.json", res)
    figure(res, run / "decomposition.png")
    for lay, rows in res["layouts"].items():
        print(lay + ": " + ", ".join(f"P={r['P']} max/mean {r['counted']:.2f} (bed {r['geometric']:.2f}), "
                                     f"ghosts {r['ghost_over_owned_max']:.2f}" for r in rows))


def figure(res, path):
    import matplotlib
    matplotlib.use("agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.5, 3.6), layout="constrained")
    for lay, c in (("x-slabs", "tab:red"), ("grid", "tab:blue")):
        rows = res["layouts"][lay]
        P = [r["P"] for r in rows]
        ax.plot(P, [r["counted"] for r in rows], "o-", color=c, label=f"{lay}: grains counted")
        ax.plot(P, [r["geometric"] for r in rows], "s--", color=c, ms=3, label=f"{lay}: bed area (large N)")
        bx.plot(P, [r["ghost_over_owned_max"] for r in rows], "o-", color=c, label=lay)
    for a in (ax, bx):
        a.set_xscale("log", base=2)
        a.set_xlabel("sub-domains P")
    ax.set_yscale("log")
    bx.set_yscale("log")
    ax.set_ylabel("max / mean per sub-domain (mean over the drain)")
    bx.set_ylabel("largest ghosts / owned grains")
    ax.legend(fontsize=6)
    bx.legend(fontsize=7)
    fig.suptitle(f"{res['case']}: load balance of X slabs and of an X x Z grid following the surface "
                 f"({res['frames']} frames)", fontsize=9)
    save_figure(fig, path)


if __name__ == "__main__":
    main()
