"""The discharge counted without an instrument: grains crossing horizontal planes of one
run, runs/<case>/crossings.json and crossings.png

    python scripts/crossings.py runs/<case> [--planes 12 18 24]    (Z in mm)

Between consecutive steady frames every grain that is in both is followed by its id: its
mass counts once for each plane it passed downwards (and against for one it passed
upwards), and the grains gone between the frames are the outflow of that interval. A
plane counts only in the frame pairs in which it lies in the deep region of the
coarse-graining (more than the deep margin below the surface in both frames), the frames
over which fields.h5 averaged the same row. The result, per plane, is the crossing mass
over the outflow of the same pairs (1 where the deep region below the plane stores no
mass), the crossing discharge over the metered one of the whole steady window (as
Q_row_over_meter is), and the coarse-grained row's Q_row_over_meter at that height: any
difference between the last two that the first does not carry is the instrument's
(instantaneous velocities, kernel) or the frames'. Planes default to five heights spread
over the rows of the deep-flow fit. Dump positions are relative to the orifice's lower
edge, as Z is.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402

from analysis import coarse_grain as cg  # noqa: E402
from analysis import dumps as dmp  # noqa: E402
from model.scales import sphere_volume  # noqa: E402
from scripts.silo_io import atomic_json, load_fields, save_figure  # noqa: E402


def plane_crossings(frames, planes, deep):
    """Mass crossing each plane downwards between consecutive frames, and the mass gone
    between them. ``frames`` yields (t, ids, z, mass); ``deep(k)`` gives, for the k-th
    frame, a boolean per plane (the plane is counted in a pair only if both frames say
    True). Returns per plane the crossing mass, the outflow mass and the time of the
    counted pairs."""
    planes = np.asarray(planes, float)
    cross, out, time = (np.zeros(len(planes)) for _ in range(3))
    prev = None
    for k, (t, ids, z, m) in enumerate(frames):
        o = np.argsort(ids)
        ids, z, m = np.asarray(ids)[o], np.asarray(z, float)[o], np.asarray(m, float)[o]
        dk = np.asarray(deep(k), bool)
        if prev is not None:
            pids, pz, pm, pt, pdk = prev
            _, ia, ib = np.intersect1d(pids, ids, assume_unique=True, return_indices=True)
            gone = np.ones(len(pids), bool)
            gone[ia] = False
            za, zb, ma = pz[ia], z[ib], pm[ia]
            use = pdk & dk
            for j in np.flatnonzero(use):
                p = planes[j]
                cross[j] += ma[(za > p) & (zb <= p)].sum() - ma[(za <= p) & (zb > p)].sum()
            out[use] += pm[gone].sum()
            time[use] += t - pt
        prev = (ids, z, m, t, dk)
    return cross, out, time


def run_crossings(run_dir, planes_mm=None) -> dict:
    run_dir = Path(run_dir)
    info = cg.load_case_info(run_dir / "case.json")
    p = info["params"]
    F = load_fields(run_dir / "fields.h5")
    at, deep_f, ts = F["attrs"], F["deep"], F["timeseries"]
    fit = json.loads((run_dir / "fit.json").read_text())
    if planes_mm is None:
        planes = np.linspace(*fit["Z_range"], 5)
    else:
        planes = np.asarray(planes_mm, float) * 1e-3
    hi = float(ts["H"].max())
    if np.any(planes <= 0) or np.any(planes >= hi):
        raise SystemExit(f"error: --planes {', '.join(f'{v * 1e3:g}' for v in planes)} mm: each must lie "
                         f"between 0 and the highest surface of the run, {hi * 1e3:.1f} mm")
    pattern = str(run_dir / "dumps" / "dump.*.bin")
    try:
        dmp.expand(pattern)
    except dmp.DumpError as exc:
        raise SystemExit(f"error: {exc}: the count needs the run's dumps (published runs keep none)") from None
    t0, t1, margin = float(at["t_steady"]), float(at["t_end"]), float(at["deep_margin"])
    rho, B = p["grains"]["density"], p["geometry"]["gap"]
    steps = {int(s): (float(t), float(h)) for s, t, h in zip(ts["step"], ts["t"], ts["H"])}
    cols = tuple(info["derived"].get("dump_columns", dmp.HARNESS_COLUMNS))
    heights = []

    def frames():
        for fr in dmp.read_frames(pattern, cols):
            t, H = steps.get(int(fr.step), (None, None))
            if t is None or not t0 - 1e-9 <= t <= t1 + 1e-9:
                continue
            heights.append(H)
            yield t, fr["id"].astype(np.int64), fr["z"], rho * sphere_volume(fr["radius"])

    cross, out, time = plane_crossings(frames(), planes, lambda k: planes < heights[k] - margin)
    q_meter_mass = float(at["Q_meter"]) * float(at["c0"]) * rho * B    # kg/s, as metered
    with np.errstate(invalid="ignore", divide="ignore"):
        res = {"case": p["case"]["name"], "Z": planes.tolist(), "pair_time_s": time.tolist(),
               "crossing_over_outflow": (cross / out).tolist(),
               "crossing_over_meter": (cross / time / q_meter_mass).tolist(),
               "coarse_grained_row_over_meter": np.interp(planes, deep_f["Z"], deep_f["Q_row_over_meter"]).tolist()}
    atomic_json(run_dir / "crossings.json", res)
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    zmm = planes * 1e3
    ax.plot(zmm, res["crossing_over_meter"], "o-", ms=4, label="grains crossing / meter")
    ax.plot(zmm, res["crossing_over_outflow"], "^:", ms=4, label="grains crossing / outflow of the same frames")
    ax.plot(zmm, res["coarse_grained_row_over_meter"], "s--", ms=4, mfc="none", label="coarse-grained row / meter")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("Z (mm above the orifice's lower edge)")
    ax.set_ylabel("discharge ratio")
    ax.set_title(f"{res['case']}: solid-flux balance", fontsize=9)
    ax.legend(fontsize=6)
    save_figure(fig, run_dir / "crossings.png")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--planes", type=float, nargs="+", help="plane heights Z in mm")
    a = ap.parse_args(argv)
    r = run_crossings(a.run_dir, a.planes)
    for i, z in enumerate(r["Z"]):
        print(f"[crossings] {r['case']}: Z = {z * 1e3:.1f} mm over {r['pair_time_s'][i]:.2f} s: "
              f"crossing / outflow {r['crossing_over_outflow'][i]:.4f}, crossing / meter "
              f"{r['crossing_over_meter'][i]:.4f}, coarse-grained row / meter "
              f"{r['coarse_grained_row_over_meter'][i]:.4f}")


if __name__ == "__main__":
    sys.exit(main())
