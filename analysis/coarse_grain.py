"""Coarse-grain the particle dumps of a silo run into continuum fields, streamed into HDF5.

    python -m analysis.coarse_grain --case runs/<case>/case.json \
        --dumps 'runs/<case>/dumps/dump.*.bin' -o runs/<case>/fields.h5

Two passes over the frames, memory independent of their number:
1. headers only: grain count per frame gives the mean free-surface height
   H(t) = Z_floor + N(t) v_grain / (span B c0) (c0: bulk solid fraction of the first
   frame); the steady window starts once the surface has drawn down by
   ``drain.transient_widths`` x L (paper section 3: the transient lasts a drawdown ~ L),
   and Hdot is fitted over it.
2. all grains: the deep flow in the silo frame (a cell counts only while it lies more
   than ``deep_margin`` below the current surface, clear of the avalanching layer), and
   the flow in the frame descending with the surface, Z - H(t), in successive descent
   windows. See the README for the HDF5 layout.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dem_cases.case import steady_rows

from . import dumps as dmp
from . import fields as fl
from .grid import Accumulator, Grid

VERSION_FALLBACK = "unknown"


def harness_version() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5)
        sha = out.stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, cwd=Path(__file__).parent,
                               timeout=5).stdout.strip()
        return (sha + ("-dirty" if dirty else "")) if sha else VERSION_FALLBACK
    except (OSError, subprocess.SubprocessError):
        return VERSION_FALLBACK


def load_case_info(path) -> dict:
    """case.json written by dem_cases.render, or a case TOML (validated)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"case = {str(path)!r}: file does not exist")
    if path.suffix == ".toml":
        from dem_cases.case import load_case
        c = load_case(path)
        return {"params": c.params, "derived": c.derived, "toml": c.source}
    info = json.loads(path.read_text())
    if "params" not in info or "derived" not in info:
        raise ValueError(f"case = {str(path)!r}: not a case.json written by dem_cases.render")
    return info


class Progress:
    def __init__(self, label, total, quiet=False):
        self.label, self.total, self.quiet = label, total, quiet
        self.t0 = self.last = time.time()

    def update(self, done, extra=""):
        now = time.time()
        if self.quiet or (now - self.last < 2.0 and done < self.total):
            return
        self.last = now
        frac = done / max(self.total, 1)
        eta = (now - self.t0) * (1 - frac) / max(frac, 1e-9)
        print(f"[{self.label}] {done}/{self.total} frames ({100 * frac:.0f} %){extra}, "
              f"ETA {eta:.0f} s", flush=True)


def coarse_grain(case_info, dumps, out, kernel="gaussian", width=None, cell=None,
                 n_windows=4, deep_margin=None, columns=None,
                 allow_partial_last=False, quiet=False, outflow=None, run_info=None):
    p, d = case_info["params"], case_info["derived"]
    g = p["geometry"]
    D = p["grains"]["diameter"]
    L, B = g["width"], g["gap"]
    side = g["orifice"] == "side"
    zf = -g["orifice_height"]
    xlo, xhi = (-L, 0.0) if side else (-L, L)
    span = xhi - xlo
    dt = d["timestep"]
    cell = cell or D
    width = width if width is not None else 0.5 * D
    if kernel not in ("bins", "gaussian"):
        raise ValueError(f"kernel = {kernel!r}: allowed values are bins, gaussian")
    if not (0.2 * D <= cell <= 0.25 * L):
        raise ValueError(f"cell = {cell!r} m: allowed range is [0.2 D, L/4] = [{0.2 * D:g}, {0.25 * L:g}] m")
    if not (1 <= n_windows <= 50):
        raise ValueError(f"n_windows = {n_windows!r}: allowed range is [1, 50]")
    if columns is None:   # the run's own dump columns (case.json), else the plain set
        columns = tuple(d.get("dump_columns", dmp.HARNESS_COLUMNS))
    files = dmp.expand(dumps)
    heads = dmp.frame_headers(files, columns, allow_partial_last)
    if len(heads) < 3:
        raise ValueError(f"dumps = {dumps!r}: {len(heads)} frames; at least 3 are needed")
    first = next(dmp.read_frames(files[:1], columns, False))
    for name in dmp.REQUIRED:
        first[name]  # raises DumpError naming the column
    r_case = 0.5 * D
    rad = first["radius"] if first.has("radius") else np.full(first.natoms, r_case)
    v_mean = float(np.mean(4 / 3 * np.pi * rad ** 3))
    # the frames must belong to this case: grains inside the silo's box
    x0, z0 = first["x"], first["z"]
    if first.has("y"):
        y0 = first["y"]
        if (y0 < -0.5 * D).any() or (y0 > B + 0.5 * D).any():
            raise ValueError(f"dumps: grains at y outside the gap [0, {B}] m: the dumps do not "
                             f"match case {p['case']['name']!r}")
    if (x0 < xlo - 5 * D).any() or (x0 > xhi + 5 * D).any() or (z0 < zf - 10 * D).any():
        raise ValueError(f"dumps: grains outside the silo X in [{xlo}, {xhi}] m, Z >= {zf} m: "
                         f"the dumps do not match case {p['case']['name']!r}")
    # bulk solid fraction of the first frame (interior, 3 D from floor and surface)
    Hfirst = np.percentile(z0 + rad, 99.5)
    inner = (z0 > zf + 3 * D) & (z0 < Hfirst - 4 * D) & (x0 > xlo + D) & (x0 < xhi - D)
    c0 = float(np.sum(4 / 3 * np.pi * rad[inner] ** 3) /
               ((Hfirst - 4 * D - zf - 3 * D) * (span - 2 * D) * B))
    if not 0.3 < c0 < 0.75:
        raise ValueError(f"bulk solid fraction of the first frame is {c0:.3f}: expected a settled "
                         "bed (0.3-0.75); the first dump must be a packed silo")
    t = heads[:, 0] * dt
    H = zf + heads[:, 1] * v_mean / (span * B * c0)
    drawdown = H[0] - H
    tw = p["drain"].get("transient_widths", 1.0)
    # the steady window: after the transient and while the surface is clear of the orifice
    # (the runner's rule, here with H from the grain count at the measured c0)
    steady = np.flatnonzero(steady_rows(p, H, H[0]))
    if len(steady) < 3:
        raise ValueError(f"the surface drew down only {drawdown.max() * 1e3:.1f} mm, less than "
                         f"drain.transient_widths x L = {tw * L * 1e3:.1f} mm plus 3 frames: "
                         "no steady window; drain longer or lower drain.transient_widths")
    i0, i1 = steady[0], steady[-1]
    hdot, h_icpt = np.polyfit(t[i0:i1 + 1], H[i0:i1 + 1], 1)
    # grids
    deep_margin = deep_margin if deep_margin is not None else 0.5 * L + 3 * D
    top = float(H[i0]) - deep_margin
    deep_grid = Grid.regular(xlo, xhi, 0.0, max(top, 2 * cell), cell, cell, B)
    win_grid = Grid.regular(xlo, xhi, -0.6 * L, 0.4 * L, cell, cell, B)
    deep = Accumulator(deep_grid, kernel, width)
    front = Accumulator(deep_grid, kernel, width)
    edges = np.linspace(t[i0], t[i1] + 1e-12, n_windows + 1)
    wins = [Accumulator(win_grid, kernel, width) for _ in range(n_windows)]
    win_frames = [[] for _ in range(n_windows)]
    zc = np.repeat(deep_grid.z[:, None], deep_grid.shape[1], axis=1).ravel()
    prog = Progress("coarse-grain", i1 + 1 - i0, quiet)
    total_in_frames = 0.0
    k = 0
    for j, fr in enumerate(dmp.read_frames(files, columns, allow_partial_last)):
        if j > i1:
            break
        if j < i0:
            continue
        x, z, u, w = fr["x"], fr["z"], fr["vx"], fr["vz"]
        if not (np.isfinite(x).all() and np.isfinite(z).all() and np.isfinite(u).all()
                and np.isfinite(w).all()):
            raise ValueError(f"{fr.source}: frame at step {fr.step} contains NaN or inf")
        r = fr["radius"] if fr.has("radius") else np.full(fr.natoms, r_case)
        vol = 4 / 3 * np.pi * r ** 3
        ins = (x >= xlo) & (x <= xhi) & (z >= zf)   # grains already outside are not in the silo
        x, z, u, w, vol = x[ins], z[ins], u[ins], w[ins], vol[ins]
        total_in_frames += vol.sum()
        mask = zc < H[j] - deep_margin
        deep.add(x, z, u, w, vol, mask)
        if fr.has("y"):
            fm = fr["y"][ins] < D
            front.add(x[fm], z[fm], u[fm], w[fm], vol[fm], mask)
        wi = min(int(np.searchsorted(edges, t[j], side="right") - 1), n_windows - 1)
        wins[wi].add(x, z - H[j], u, w, vol)
        win_frames[wi].append(j)
        k += 1
        prog.update(k, f", t = {t[j]:.3f} s, H = {H[j] * 1e3:.1f} mm")
    # deep fields
    F = deep.fields(min_count=3)
    Ff = front.fields(min_count=3)
    X, Z = deep_grid.x, deep_grid.z
    full = np.isfinite(F["W"]).all(axis=1) & (Z > 0.5 * g["orifice_opening"])
    rows = np.flatnonzero(full)
    if len(rows) < 3:
        raise ValueError("fewer than 3 complete cross-sections of the deep flow: the silo is too "
                         "shallow for this deep_margin or cell size")
    pick = rows[np.linspace(0, len(rows) - 1, min(len(rows), 12)).astype(int)]
    Qv = float(-span * np.mean([np.mean(F["W"][i]) for i in pick]))
    # the grains' volume flux through the same rows, in units of the bulk packing c0:
    # what the meter measures (Q_meter) if the flowing grains were at c0
    Qf = float(-span * np.mean([np.mean(F["phi"][i] * F["W"][i]) for i in pick]) / c0)
    if not side:
        Qv *= 0.5   # Q is half the outflow per gap for the symmetric silo (2.5)
        Qf *= 0.5
    J = fl.horizontal_current(X if side else X[X <= 0], F["W"] if side else F["W"][:, X <= 0], 0.0)
    Xh = X if side else X[X <= 0]
    jmax, xmax = fl.current_maximum(Xh, J)
    psi, _, _ = fl.streamfunction(Xh, Z, F["U"][:, :len(Xh)], F["W"][:, :len(Xh)], Qv)
    # metered discharge over the steady window
    q_meter = None
    if outflow is not None and Path(outflow).is_file():
        # outflow.txt (dem_cases.run): simulation time, time since opening, metered mass, ...
        o = np.loadtxt(outflow, ndmin=2)
        sel = (o[:, 0] >= t[i0]) & (o[:, 0] <= t[i1])
        if sel.sum() >= 3:
            mdot = np.polyfit(o[sel, 0], o[sel, 2], 1)[0]
            q_meter = float(mdot / (c0 * p["grains"]["density"] * B))
            if not side:
                q_meter *= 0.5
    # descending windows
    surf = []
    for wi, acc in enumerate(wins):
        if not win_frames[wi]:
            continue
        Fw = acc.fields(min_count=3)
        Hw = float(np.mean(H[win_frames[wi]]))
        Zs = fl.free_surface(win_grid.z, Fw["phi"], 0.5 * c0)
        alpha, icpt = fl.surface_angle(win_grid.x, Zs, 2 * D)
        # deep flow on the window grid: the silo-frame field at Z' + H, its top row above
        zabs = win_grid.z + Hw
        iz = np.clip(np.searchsorted(Z, zabs) - 1, 0, len(Z) - 1)
        U0w, W0w = F["U"][iz], F["W"][iz]
        U0w = np.where(np.isfinite(U0w), U0w, 0.0)
        W0w = np.where(np.isfinite(W0w), W0w, hdot)
        prof = fl.layer_profiles(win_grid.x, win_grid.z, Fw["phi"], Fw["U"], Fw["W"], U0w, W0w,
                                 alpha if np.isfinite(alpha) else 0.0, -L / 2 if side else 0.0,
                                 0.0, c0, 0.5 * c0) if side else None
        dsp = np.hypot(Fw["U"] - U0w, Fw["W"] - W0w)
        surf.append({"window": wi, "t0": float(edges[wi]), "t1": float(edges[wi + 1]), "H": Hw,
                     "alpha": alpha, "fields": Fw, "Zs": Zs, "dspeed": dsp, "prof": prof,
                     "nframes": len(win_frames[wi])})
    result = {
        "deep": {"X": X, "Z": Z, **{k_: F[k_] for k_ in ("phi", "U", "W", "speed", "ke", "count", "frames")},
                 "J": J, "Jmax": jmax, "Xmax": xmax, "psi": psi, "Xhalf": Xh,
                 "front": {k_: Ff[k_] for k_ in ("phi", "U", "W", "count")}},
        "timeseries": {"t": t, "H": H, "natoms": heads[:, 1].astype(float), "step": heads[:, 0]},
        "surface": surf,
        "surface_grid": {"X": win_grid.x, "Zrel": win_grid.z},
        "attrs": {"Q": Qv, "Q_flux": Qf, "Q_meter": q_meter if q_meter is not None else float("nan"),
                  "Q_ratio": Qv / q_meter if q_meter else float("nan"),
                  "L": L, "B": B, "D": D, "c0": c0, "Hdot": float(hdot), "t_steady": float(t[i0]),
                  "t_end": float(t[i1]), "H_steady": [float(H[i0]), float(H[i1])], "kernel": kernel, "kernel_width": width if kernel == "gaussian" else 0.0,
                  "cell": cell, "deep_margin": deep_margin, "n_windows": n_windows,
                  "geometry": g["orifice"], "case": p["case"]["name"],
                  "case_toml": case_info.get("toml", ""), "params": json.dumps(p),
                  "harness_version": harness_version(),
                  "liggghts_version": (run_info or {}).get("liggghts_version", "unknown"),
                  "reader": "analysis.dumps (binary .bin)" if files[0].endswith(".bin") else "analysis.dumps (text)",
                  "frames": int(len(heads)), "frames_steady": int(k),
                  "volume_check": total_in_frames},
    }
    write_h5(result, out)
    return result


def write_h5(res, out):
    import h5py
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    units = {"X": "m", "Z": "m", "phi": "1", "U": "m/s", "W": "m/s", "speed": "m/s", "ke": "m^2/s^2",
             "count": "grains (summed over frames)", "frames": "frames", "J": "m^2/s",
             "Jmax": "m^2/s", "Xmax": "m", "psi": "m^2/s", "Xhalf": "m", "t": "s", "H": "m",
             "natoms": "grains", "step": "steps", "x": "m", "h": "m", "q": "m^2/s", "k": "m^3/s^2",
             "zsurf": "m", "Zs": "m", "dspeed": "m/s", "Zrel": "m"}

    def put(grp, name, val):
        ds = grp.create_dataset(name, data=np.asarray(val))
        if name in units:
            ds.attrs["units"] = units[name]
    with h5py.File(tmp, "w") as f:
        for k, v in res["attrs"].items():
            f.attrs[k] = v if v is not None else float("nan")
        f.attrs["layout"] = "narrow-silo harness fields v1 (see README)"
        gd = f.create_group("deep")
        for k, v in res["deep"].items():
            if k == "front":
                gf = gd.create_group("front")
                gf.attrs["selection"] = "grains with centre within one D of the front wall y = 0"
                for k2, v2 in v.items():
                    put(gf, k2, v2)
            else:
                put(gd, k, v)
        gt = f.create_group("timeseries")
        for k, v in res["timeseries"].items():
            put(gt, k, v)
        gs = f.create_group("surface")
        for s in res["surface"]:
            gw = gs.create_group(f"window_{s['window']:02d}")
            for a in ("t0", "t1", "H", "alpha", "nframes"):
                gw.attrs[a] = s[a]
            put(gw, "H", s["H"])
            for k2 in ("phi", "U", "W", "speed", "count"):
                put(gw, k2, s["fields"][k2])
            put(gw, "Zs", s["Zs"])
            put(gw, "dspeed", s["dspeed"])
            if s["prof"] is not None:
                for k2 in ("x", "h", "q", "k", "zsurf"):
                    put(gw, k2, s["prof"][k2])
                gw.attrs["peak_speed"] = s["prof"]["peak_speed"]
        put(gs, "X", res["surface_grid"]["X"])
        put(gs, "Zrel", res["surface_grid"]["Zrel"])
        gs.attrs["frame"] = "descending with the mean surface: Zrel = Z - H(t)"
    os.replace(tmp, out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", required=True, help="case.json of the run (or the case TOML)")
    ap.add_argument("--dumps", required=True, help="glob of dump files (quote it)")
    ap.add_argument("-o", "--output", required=True, help="HDF5 file to write")
    ap.add_argument("--kernel", default="gaussian", help="bins or gaussian")
    ap.add_argument("--width", type=float, default=None, help="Gaussian width (m), default D/2")
    ap.add_argument("--cell", type=float, default=None, help="cell size (m), default D")
    ap.add_argument("--windows", type=int, default=4, help="descent windows")
    ap.add_argument("--outflow", default=None, help="outflow.txt of the run (metered mass)")
    ap.add_argument("--allow-partial-last", action="store_true",
                    help="skip an incomplete last frame (a run still writing)")
    a = ap.parse_args(argv)
    try:
        info = load_case_info(a.case)
        run_json = Path(a.case).with_name("run.json")   # written by dem_cases.run
        run_info = json.loads(run_json.read_text()) if run_json.is_file() else None
        res = coarse_grain(info, a.dumps, a.output, a.kernel, a.width, a.cell, a.windows,
                           allow_partial_last=a.allow_partial_last, outflow=a.outflow,
                           run_info=run_info)
    except (ValueError, dmp.DumpError) as exc:
        sys.exit(f"error: {exc}")
    at = res["attrs"]
    print(f"wrote {a.output}: Q = {at['Q'] * 1e6:.1f} mm^2/s from velocities, "
          f"Q_meter = {at['Q_meter'] * 1e6:.1f} mm^2/s, c0 = {at['c0']:.3f}, "
          f"Hdot = {at['Hdot'] * 1e3:.2f} mm/s, {at['frames_steady']} steady frames")


if __name__ == "__main__":
    main()
