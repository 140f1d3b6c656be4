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
import sys
import time
from pathlib import Path

import numpy as np

from dem_cases.case import (bulk_solid_fraction, deep_rows_top, deep_rows_top_needed,
                            recirculated_drawdown, steady_rows, surface_height,
                            surface_height_from_count)

from . import dumps as dmp
from . import fields as fl
from .fields_io import STRESS_FIELDS, WINDOW_PROFILE_ERRORS, write_h5
from .grid import Accumulator, Grid
from dem_cases.atomic import require_writable
from dem_cases.provenance import harness_version, verify_dumps
from model.scales import G, sphere_volume

def load_case_info(path) -> dict:
    """case.json written by dem_cases.render, or a case TOML (validated)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"case = {str(path)!r}: file does not exist")
    if path.suffix == ".toml":
        from dem_cases.case import load_case
        c = load_case(path)
        return {"params": c.params, "derived": c.derived, "toml": c.source}
    try:
        info = json.loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"case = {str(path)!r}: not valid JSON ({exc})") from None
    missing = [k for k in ("params", "derived", "toml") if not isinstance(info, dict) or k not in info]
    if missing:
        raise ValueError(f"case = {str(path)!r}: not a case.json written by dem_cases.render "
                         f"(missing {', '.join(missing)})")
    from dem_cases.case import CaseError, parse_case
    try:
        case = parse_case(info["toml"])
    except CaseError as exc:
        raise ValueError(f"case = {str(path)!r}: its case TOML is not valid: {exc}") from None
    if json.loads(json.dumps(case.params)) != info["params"]:
        raise ValueError(f"case = {str(path)!r}: its params do not match its own case TOML "
                         "(edited by hand?); render the case again")
    for k in ("timestep", "dump_every"):
        if k not in info["derived"]:
            raise ValueError(f"case = {str(path)!r}: derived.{k} missing; render the case again")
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


def check_provenance(case_info, files) -> str:
    """The dumps must be this case's: a run directory (the parent of the dumps' folder)
    holds the case.json it was rendered from; every parameter must match. Returns what
    was checked, for the output's attributes."""
    run_dirs = sorted({Path(f).resolve().parent.parent for f in files})
    checked = []
    for rd in run_dirs:
        cj = rd / "case.json"
        if not cj.is_file():
            continue
        try:
            theirs = json.loads(cj.read_text())["params"]
        except (ValueError, KeyError):
            raise ValueError(f"{cj}: not a case.json written by dem_cases.render") from None
        ours = case_info["params"]
        diff = [f"{sec}.{k} = {theirs.get(sec, {}).get(k)!r} there, {v!r} here"
                for sec, keys in ours.items() for k, v in keys.items()
                if theirs.get(sec, {}).get(k) != v]
        if diff:
            raise ValueError(f"the dumps in {rd} belong to another case: " + "; ".join(diff[:6])
                             + (f" (and {len(diff) - 6} more)" if len(diff) > 6 else ""))
        if (rd / "in.silo").is_file():
            # a harness run directory: the dumps must be the ones its drain wrote
            mine = [f for f in files if Path(f).resolve().parent.parent == rd]
            man = verify_dumps(rd, mine)
            checked.append(f"case.json beside the dumps matches; {len(mine)} dumps match the "
                           f"manifest of physics {man['physics_hash']}")
        else:   # dumps made outside a rendered run directory: no checksums to compare
            checked.append("case.json beside the dumps matches")
    return "; ".join(checked) if checked else "no case.json beside the dumps (unchecked)"


def check_grain_counts(heads):
    """Grains only leave a draining silo: a frame with more grains than the one before it
    belongs to another run (or the dumps were mixed)."""
    n = heads[:, 1]
    up = np.flatnonzero(np.diff(n) > 0)
    if len(up):
        i = int(up[0])
        raise ValueError(f"grain count rises between drain frames, from {int(n[i])} at step "
                         f"{int(heads[i, 0])} to {int(n[i + 1])} at step {int(heads[i + 1, 0])}: "
                         "frames of different runs are mixed")


def check_steps(heads, derived) -> list[int]:
    """Steps must increase and be spaced by multiples of the case's dump interval (in
    steps); returns the steps of missing frames (reported, not fatal)."""
    steps = heads[:, 0]
    ds = np.diff(steps)
    if (ds <= 0).any():
        i = int(np.flatnonzero(ds <= 0)[0])
        raise ValueError(f"dump steps do not increase: step {steps[i + 1]} follows {steps[i]}")
    every = derived.get("dump_every")
    if not every:
        return []
    if (ds % every).any():
        bad = int(ds[np.flatnonzero(ds % every)[0]])
        raise ValueError(f"dump steps {bad} apart, not a multiple of the case's dump interval of "
                         f"{every} steps (numerics.dump_interval at dt = {derived['timestep']:.4g} s): "
                         "the dumps were written with another time step or dump interval")
    missing = []
    for s0, gap in zip(steps[:-1], ds):
        missing += [int(s0 + k * every) for k in range(1, int(gap // every))]
    return missing


class FrameBounds:
    """Plausibility of every frame: grains inside the silo's box (with the margin the deck
    gives past the orifice), speeds below ten times free fall from the top of the box, and
    radii within the case's size classes."""

    def __init__(self, p, d, xlo, xhi):
        g, D = p["geometry"], p["grains"]["diameter"]
        self.x = (xlo - 5 * D, xhi + 5 * D)
        self.y = (-0.5 * D, g["gap"] + 0.5 * D)
        self.z = (-g["orifice_height"] - 10 * D, g.get("height", 1e3) + 1e3 * D)
        self.vmax = 10 * np.sqrt(2 * G * (g.get("height", 1.0) + g["orifice_height"] + 10 * D))
        diam = [c["diameter"] for c in d.get("size_classes", [])] or [D]
        self.r = (0.5 * min(diam) * 0.99, 0.5 * max(diam) * 1.01)

    def check(self, fr):
        def bad(name, v, lo, hi):
            out = (v < lo) | (v > hi)
            if out.any():
                raise ValueError(f"{fr.source}: frame at step {fr.step}: {int(out.sum())} grains with "
                                 f"{name} outside [{lo:.4g}, {hi:.4g}] (e.g. {v[out][0]:.4g}): a "
                                 "corrupt dump or another case's")
        for name in ("id", "type"):
            if fr.has(name):
                v = fr[name]
                frac = v != np.round(v)
                if frac.any():
                    raise ValueError(f"{fr.source}: frame at step {fr.step}: {int(frac.sum())} grains "
                                     f"with a non-integer {name} (e.g. {v[frac][0]!r}): a corrupt dump")
        if fr.has("type"):
            bad("type", fr["type"], 1, 1)   # the decks give every grain atom type 1
        if fr.has("id") and len(np.unique(fr["id"])) != fr.natoms:
            raise ValueError(f"{fr.source}: frame at step {fr.step}: repeated grain ids: a corrupt dump")
        bad("x", fr["x"], *self.x)
        bad("z", fr["z"], *self.z)
        if fr.has("y"):
            bad("y", fr["y"], *self.y)
        if fr.has("radius"):
            bad("radius", fr["radius"], *self.r)
        speed = np.hypot(fr["vx"], fr["vz"])
        if fr.has("vy"):
            speed = np.hypot(speed, fr["vy"])
        bad("speed", speed, 0.0, self.vmax)


class SiloCoarseGraining:
    """Coarse-graining of one run, one owner of the loop over frames (after MDAnalysis's
    AnalysisBase): ``_prepare`` reads the headers, checks the dumps against the case and
    fixes the steady window and the grids; ``_single_frame`` adds one frame; ``_conclude``
    normalises once and derives the deep fields, the discharges and the descent windows.
    ``run`` returns the result dictionary that ``write_h5`` stores."""

    def __init__(self, case_info, dumps, kernel="gaussian", width=None, cell=None, n_windows=None,
                 deep_margin=None, columns=None, allow_partial_last=False, quiet=False,
                 outflow=None, run_info=None, transient=None):
        self.info, self.p, self.d = case_info, case_info["params"], case_info["derived"]
        # unset: the case's own choices (drain.steady_start, drain.windows)
        if transient is None:
            transient = self.p["drain"].get("steady_start", "stationary")
        if n_windows is None:
            n_windows = self.p["drain"].get("windows", 4)
        if transient not in ("stationary", "fixed"):
            raise ValueError(f"transient = {transient!r}: allowed values are stationary, fixed")
        self.transient = transient
        g = self.p["geometry"]
        self.D = D = self.p["grains"]["diameter"]
        self.L, self.B = g["width"], g["gap"]
        self.side = g["orifice"] == "side"
        self.zf = -g["orifice_height"]
        self.xlo, self.xhi = (-self.L, 0.0) if self.side else (-self.L, self.L)
        self.span = self.xhi - self.xlo
        self.cell = cell or D
        self.width = width if width is not None else 0.5 * D
        if kernel not in ("bins", "gaussian"):
            raise ValueError(f"kernel = {kernel!r}: allowed values are bins, gaussian")
        if not (0.2 * D <= self.cell <= 0.25 * self.L):
            raise ValueError(f"cell = {self.cell!r} m: allowed range is [0.2 D, L/4] = "
                             f"[{0.2 * D:g}, {0.25 * self.L:g}] m")
        if not (1 <= n_windows <= 50):
            raise ValueError(f"n_windows = {n_windows!r}: allowed range is [1, 50]")
        if outflow is not None and not Path(outflow).is_file():
            raise ValueError(f"outflow = {str(outflow)!r}: file does not exist (omit --outflow "
                             "to coarse-grain without the meter)")
        self.kernel, self.n_windows, self.deep_margin = kernel, n_windows, deep_margin
        self.columns = tuple(columns) if columns is not None else tuple(
            self.d.get("dump_columns", dmp.HARNESS_COLUMNS))
        self.dumps, self.allow_partial, self.quiet = dumps, allow_partial_last, quiet
        self.outflow, self.run_info = outflow, run_info
        self.notes = []   # what the output must say about itself (reported in the attributes)

    # ------------------------------------------------------------------ steps
    def _prepare(self):
        p, D, L, B, zf = self.p, self.D, self.L, self.B, self.zf
        self.files = dmp.expand(self.dumps)
        self.provenance = check_provenance(self.info, self.files)
        heads = dmp.frame_headers(self.files, self.columns, self.allow_partial)
        if len(heads) < 3:
            raise ValueError(f"dumps = {self.dumps!r}: {len(heads)} frames; at least 3 are needed")
        self.recirculating = bool(p["drain"].get("recirculate", False))
        if not self.recirculating:   # a recirculating drain re-inserts grains
            check_grain_counts(heads)
        self.missing = check_steps(heads, self.d)
        if self.missing:
            self.notes.append(f"{len(self.missing)} missing frames (steps {self.missing[:5]}...)")
            if not self.quiet:
                print(f"warning: {len(self.missing)} frames missing from the dumps, first at "
                      f"step {self.missing[0]}", flush=True)
        self.heads = heads
        self.bounds = FrameBounds(p, self.d, self.xlo, self.xhi)
        first = next(dmp.read_frames(self.files[:1], self.columns, False))
        for name in dmp.REQUIRED:
            first[name]  # raises DumpError naming the column
        self.bounds.check(first)
        rad = first["radius"] if first.has("radius") else np.full(first.natoms, 0.5 * D)
        self.v_mean = float(np.mean(sphere_volume(rad)))
        x0, z0 = first["x"], first["z"]
        top = surface_height(x0, z0, rad, self.xlo, self.xhi, D)
        self.c0 = c0 = bulk_solid_fraction(x0, z0, rad, self.xlo, self.xhi, zf, top, B, D)
        if not 0.3 < c0 < 0.75:
            raise ValueError(f"bulk solid fraction of the first frame is {c0:.3f}: expected a settled "
                             "bed (0.3-0.75); the first dump must be a packed silo")
        self.t = heads[:, 0] * self.d["timestep"]
        self.H = H = surface_height_from_count(heads[:, 1], self.v_mean, self.span, B, c0, zf)
        tw = p["drain"].get("transient_widths", 1.0)
        drawdown = self._recirculated_drawdown() if self.recirculating else None
        steady = np.flatnonzero(steady_rows(p, H, H[0], drawdown))
        if len(steady) < 3 and self.recirculating:
            raise ValueError(f"the metered outflow reached a drawdown of {np.max(drawdown) * 1e3:.1f} mm "
                             f"of the recirculating silo, less than drain.transient_widths x L = "
                             f"{tw * L * 1e3:.1f} mm plus 3 frames: no steady window; drain longer")
        if len(steady) < 3:
            raise ValueError(f"the surface drew down only {(H[0] - H).max() * 1e3:.1f} mm, less than "
                             f"drain.transient_widths x L = {tw * L * 1e3:.1f} mm plus 3 frames: "
                             "no steady window; drain longer or lower drain.transient_widths")
        i0, i1 = steady[0], steady[-1]
        self.alpha_t = np.full(len(heads), np.nan)
        self.stationarity = {"rule": self.transient, "tolerance_deg": fl.ANGLE_TOLERANCE_DEG,
                             "fixed_start_frame": int(i0)}
        if self.transient == "stationary":
            i0 = self._stationary_start(i0, i1)
        self.i0, self.i1 = i0, i1
        self.hdot = float(np.polyfit(self.t[i0:i1 + 1], H[i0:i1 + 1], 1)[0])
        if self.deep_margin is None:
            self.deep_margin = 0.5 * L + 3 * D
        top = float(H[i0]) - self.deep_margin
        cell, kern, wid = self.cell, self.kernel, self.width
        self.deep_grid = Grid.regular(self.xlo, self.xhi, 0.0, max(top, 2 * cell), cell, cell, B)
        self.win_grid = Grid.regular(self.xlo, self.xhi, -0.6 * L, 0.4 * L, cell, cell, B)
        # the deep flow is summed in blocks of consecutive frames, for the block bootstrap
        # of its errors (blocks of >= 3 frames, much longer than the flow's correlation
        # time at these dump intervals); the whole is the sum of the blocks
        nsteady = i1 + 1 - i0
        self.n_blocks = int(np.clip(nsteady // 3, 2, N_BLOCKS))
        # stress and wall-force columns (case option output.stresses): their sums ride on
        # the deep and window accumulators
        cols = set(self.columns or ())
        self.stresses = all(c in cols for c in STRESS_INPUTS)
        ex = STRESS_EXTRAS if self.stresses else ()
        self.blocks = [Accumulator(self.deep_grid, kern, wid, extras=ex) for _ in range(self.n_blocks)]
        self.front = Accumulator(self.deep_grid, kern, wid)
        self.edges = np.linspace(self.t[i0], self.t[i1] + 1e-12, self.n_windows + 1)
        # each descent window is summed in blocks of consecutive frames (the window is their
        # sum), so that its profiles carry a block standard error (WINDOW_BLOCKS blocks of
        # >= 3 frames; one block, no error, when the window is shorter)
        js = np.arange(i0, i1 + 1)
        wof = np.minimum(np.searchsorted(self.edges, self.t[js], side="right") - 1, self.n_windows - 1)
        self.win_block_of, nbs = {}, []
        for w in range(self.n_windows):
            jw = js[wof == w]
            nb = int(np.clip(len(jw) // 3, 1, WINDOW_BLOCKS))
            nbs.append(nb)
            self.win_block_of.update({int(j): (w, pos * nb // len(jw)) for pos, j in enumerate(jw)})
        self.wins = [[Accumulator(self.win_grid, kern, wid, extras=ex) for _ in range(nb)] for nb in nbs]
        self.win_frames = [[] for _ in range(self.n_windows)]
        self.zc = np.repeat(self.deep_grid.z[:, None], self.deep_grid.shape[1], axis=1).ravel()
        self.nsteady = 0
        self._window_volume = 0.0

    def _recirculated_drawdown(self):
        """A recirculating drain's drawdown per frame: the grains metered by then (outflow.txt,
        interpolated to the frame times) at the bulk packing over the cross-section."""
        if self.outflow is None:
            raise ValueError("outflow = None: a recirculating drain (drain.recirculate) needs the "
                             "run's outflow.txt (--outflow) to open its steady window")
        o = np.loadtxt(self.outflow, ndmin=2)
        count = np.interp(self.t, o[:, 0], o[:, 3])
        return recirculated_drawdown(count, self.v_mean, self.span, self.B, self.c0)

    def _stationary_start(self, i_fix, i1):
        """The steady window opens once the surface angle has stopped changing
        (fields.stationary_from on the per-frame angle, smoothed over STAT_SMOOTH frames),
        and not before the case's minimum drawdown drain.transient_widths x L (frame
        i_fix); the window must keep STAT_MIN_TAIL_FRACTION of the frames after i_fix (and
        10 or more), else it opens at i_fix and the notes say the surface never settled.
        Where the height does not allow the stationary start (the deep rows would fall
        into the orifice's near field), it opens at the latest frame that does."""
        prog = Progress("surface angle", i1 + 1, self.quiet)
        for j, fr in enumerate(dmp.read_frames(self.files, self.columns, self.allow_partial)):
            if j > i1:
                break
            r = fr["radius"] if fr.has("radius") else np.full(fr.natoms, 0.5 * self.D)
            x, z = fr["x"], fr["z"]
            ins = (x >= self.xlo) & (x <= self.xhi) & (z >= self.zf)
            self.alpha_t[j] = fl.grain_surface_angle(x[ins], z[ins], r[ins], self.xlo, self.xhi,
                                                     self.D, self.side)
            prog.update(j + 1)
        tail = max(10, int(np.ceil(STAT_MIN_TAIL_FRACTION * (i1 + 1 - i_fix))))
        deg = np.degrees(self.alpha_t[i_fix:i1 + 1])
        k = fl.stationary_from(deg, smooth=STAT_SMOOTH, min_tail=tail)
        st = self.stationarity
        st.update(smooth_frames=STAT_SMOOTH, min_tail_frames=tail,
                  angle_at_fixed_start_deg=float(deg[0]) if len(deg) else float("nan"),
                  angle_at_end_deg=float(deg[-1]) if len(deg) else float("nan"))
        if k is None:
            st.update(stationary=False, start_frame=int(i_fix))
            self.notes.append(
                f"surface angle not stationary within {fl.ANGLE_TOLERANCE_DEG} deg over the steady "
                f"window ({deg[0]:.1f} to {deg[-1]:.1f} deg): window opened at the minimum drawdown "
                f"drain.transient_widths x L")
            return i_fix
        i_stat = i_fix + k
        # where the height allows: the deep rows seen in a quarter of the window (the
        # planning rule dem_cases.case.deep_rows_top) must still clear the orifice's near
        # field, else the window opens at the latest frame that keeps them (never before
        # the minimum drawdown)
        need = self.d.get("deep_rows_top_needed")
        if need is None:
            need = deep_rows_top_needed(self.p["geometry"]["orifice_opening"], self.D)
        H = self.H
        ok = [i for i in range(i_fix, i_stat + 1) if deep_rows_top(H[i], H[i1], self.L) >= need]
        i_allow = ok[-1] if ok else i_fix
        st.update(stationary=True, stationary_frame=int(i_stat), start_frame=int(min(i_stat, i_allow)),
                  limited_by_height=bool(i_allow < i_stat))
        if i_allow < i_stat:
            self.notes.append(
                f"surface angle stationary from frame {i_stat} (H = {H[i_stat] * 1e3:.1f} mm), but the "
                f"deep rows would then fall into the orifice's near field (below {need * 1e3:.1f} mm): "
                f"window opened at frame {i_allow} (H = {H[i_allow] * 1e3:.1f} mm)")
        return int(min(i_stat, i_allow))

    def _single_frame(self, j, fr):
        self.bounds.check(fr)
        x, z, u, w = fr["x"], fr["z"], fr["vx"], fr["vz"]
        r = fr["radius"] if fr.has("radius") else np.full(fr.natoms, 0.5 * self.D)
        vol = sphere_volume(r)
        ins = (x >= self.xlo) & (x <= self.xhi) & (z >= self.zf)  # grains already outside are not in the silo
        x, z, u, w, vol = x[ins], z[ins], u[ins], w[ins], vol[ins]
        ex = None
        if self.stresses:
            v = fr["vy"][ins]
            ex = {"vuu": vol * u * u, "vvv": vol * v * v, "vww": vol * w * w, "vuw": vol * u * w}
            ex.update({c: fr[c][ins] for c in STRESS_INPUTS})
        mask = self.zc < self.H[j] - self.deep_margin
        blk = (j - self.i0) * self.n_blocks // (self.i1 + 1 - self.i0)
        self.blocks[blk].add(x, z, u, w, vol, mask, extra=ex)
        if fr.has("y"):
            fm = fr["y"][ins] < self.D
            self.front.add(x[fm], z[fm], u[fm], w[fm], vol[fm], mask)
        wi, bi = self.win_block_of[j]
        self.wins[wi][bi].add(x, z - self.H[j], u, w, vol, extra=ex)
        self.win_frames[wi].append(j)
        zr = z - self.H[j]
        self._window_volume += float(vol[(zr >= self.win_grid.z_edges[0]) & (zr < self.win_grid.z_edges[-1])].sum())
        self.nsteady += 1

    def run(self) -> dict:
        self._prepare()
        prog = Progress("coarse-grain", self.i1 + 1 - self.i0, self.quiet)
        for j, fr in enumerate(dmp.read_frames(self.files, self.columns, self.allow_partial)):
            if j > self.i1:
                break
            if j < self.i0:
                self.bounds.check(fr)
                continue
            self._single_frame(j, fr)
            prog.update(self.nsteady, f", t = {self.t[j]:.3f} s, H = {self.H[j] * 1e3:.1f} mm")
        return self._conclude()

    def _conclude(self) -> dict:
        self.deep = Accumulator.merged(self.blocks)
        F = self.deep.fields(min_count=3)
        Ff = self.front.fields(min_count=3)
        deep = deep_fields(F, self.deep_grid, self.c0, self.side, self.p["geometry"]["orifice_opening"])
        if self.stresses:
            deep.update(stress_fields(F, self.p["grains"]["density"], self.B))
        deep.update(bootstrap_rows(self.blocks, self.deep_grid, self.c0, self.side, deep))
        deep["row_frames"] = np.nanmax(F["frames"], axis=1) / max(self.nsteady, 1)
        boot = deep.pop("bootstrap")
        q_meter = self._metered_discharge()
        self.hdot_measured = self.hdot
        dr = self.p["drain"]
        if self.recirculating and dr.get("reinsert", "rain") == "gentle" and q_meter:
            # a silo held at fixed H by a gentle, uniform re-insertion: the grains put back at
            # the metered rate per unit width, Q / L, feed the layer from above as the
            # descent Hdot = -Q / L does in a draining silo, so the layer's frame quantities
            # (the deep flow filled above its grid, q_flux, the momentum balance's moving
            # base) use that equivalent descent; the measured rate of H is kept too
            self.hdot = -q_meter / self.L
            self.notes.append(f"fixed H (gentle re-insertion): the layer uses the equivalent descent "
                              f"-Q/L = {self.hdot:.4g} m/s; H itself moves at {self.hdot_measured:.3g} m/s")
        surf = self._windows(F)
        at = {"Q": deep["Q"], "Q_velocity": deep["Q_velocity"],
              "Q_meter": q_meter if q_meter is not None else float("nan"),
              "Q_ratio": deep["Q"] / q_meter if q_meter else float("nan"),
              "Q_velocity_ratio": deep["Q_velocity"] / q_meter if q_meter else float("nan"),
              "L": self.L, "B": self.B, "D": self.D, "c0": self.c0, "Hdot": self.hdot,
              "Hdot_measured": self.hdot_measured,
              "t_steady": float(self.t[self.i0]), "t_end": float(self.t[self.i1]),
              "H_steady": [float(self.H[self.i0]), float(self.H[self.i1])], "kernel": self.kernel,
              "kernel_width": self.width if self.kernel == "gaussian" else 0.0,
              "cell": self.cell, "deep_margin": self.deep_margin, "n_windows": self.n_windows,
              "geometry": self.p["geometry"]["orifice"], "case": self.p["case"]["name"],
              "case_toml": self.info.get("toml", ""), "params": json.dumps(self.p),
              "harness_version": harness_version(),
              "stationarity": json.dumps(self.stationarity),
              "liggghts_version": (self.run_info or {}).get("liggghts_version", "unknown"),
              "reader": "analysis.dumps (binary .bin)" if self.files[0].endswith(".bin") else "analysis.dumps (text)",
              "frames": int(len(self.heads)), "frames_steady": int(self.nsteady),
              "frames_missing": len(self.missing), "provenance": self.provenance,
              "meter": "outflow.txt over the steady window" if q_meter is not None else "none given",
              "mass_check": self._mass_check(),
              "bootstrap_blocks": boot["blocks"], "bootstrap_resamples": boot["resamples"],
              "recirculating": int(self.recirculating),
              "notes": "; ".join(self.notes) or "none"}
        if q_meter:
            deep["Q_row_over_meter"] = deep.pop("Q_row") / q_meter
            deep["Q_row_velocity_over_meter"] = deep.pop("Q_row_velocity") / q_meter
        front = {k_: Ff[k_] for k_ in ("phi", "U", "W", "count")}
        return {"deep": {"X": self.deep_grid.x, "Z": self.deep_grid.z,
                         **{k_: F[k_] for k_ in ("phi", "U", "W", "speed", "ke", "count", "frames")},
                         **{k_: v for k_, v in deep.items() if k_ not in ("Q", "Q_velocity")},
                         "front": front},
                "timeseries": {"t": self.t, "H": self.H, "alpha": self.alpha_t,
                               "natoms": self.heads[:, 1].astype(float),
                               "step": self.heads[:, 0]},
                "surface": surf,
                "surface_grid": {"X": self.win_grid.x, "Zrel": self.win_grid.z},
                "attrs": at}

    def _mass_check(self) -> float:
        """Solid volume of the descent windows over the grains' volume in them: 1 for the
        bins; the Gaussian loses only the part of grains near the windows' open ends."""
        got = sum(acc.total_volume() for blocks in self.wins for acc in blocks)
        return float(got / self._window_volume) if self._window_volume > 0 else float("nan")

    def _metered_discharge(self):
        if self.outflow is None:
            self.notes.append("no meter: Q_meter and the per-row flux checks are NaN")
            return None
        # outflow.txt (dem_cases.run): simulation time, time since opening, metered mass, ...
        o = np.loadtxt(self.outflow, ndmin=2)
        sel = (o[:, 0] >= self.t[self.i0]) & (o[:, 0] <= self.t[self.i1])
        if sel.sum() < 3:
            raise ValueError(f"outflow = {str(self.outflow)!r}: fewer than 3 rows in the steady "
                             f"window t = {self.t[self.i0]:.3f}-{self.t[self.i1]:.3f} s (another run's file?)")
        mdot = np.polyfit(o[sel, 0], o[sel, 2], 1)[0]
        q = float(mdot / (self.c0 * self.p["grains"]["density"] * self.B))
        return 0.5 * q if not self.side else q

    def _windows(self, F):
        c0, L, D = self.c0, self.L, self.D
        Z = self.deep_grid.z
        surf = []
        # the deep flow V0 with each deep block left out in turn (its jackknife), for the
        # part of the profiles' errors that V0 carries: V0 is common to a window's blocks
        nbk = len(self.blocks)
        jack = ([Accumulator.merged([b for i, b in enumerate(self.blocks) if i != k]).fields(min_count=3)
                 for k in range(nbk)] if nbk >= 3 and self.side else [])

        def deep_on_window(G, Hw):
            # the silo-frame field at Z' + H on the window grid; cells above the deep
            # grid's top row or without data filled (U0 = 0, W0 = the descent rate) and
            # counted
            iz = np.clip(np.searchsorted(Z, self.win_grid.z + Hw) - 1, 0, len(Z) - 1)
            U0, W0 = G["U"][iz], G["W"][iz]
            return (np.where(np.isfinite(U0), U0, 0.0), np.where(np.isfinite(W0), W0, self.hdot),
                    int((~np.isfinite(W0)).sum()))
        for wi, blocks in enumerate(self.wins):
            if not self.win_frames[wi]:
                continue
            Fw = Accumulator.merged(blocks).fields(min_count=3)
            if self.stresses:
                Fw.update(stress_fields(Fw, self.p["grains"]["density"], self.B))
            Hw = float(np.mean(self.H[self.win_frames[wi]]))
            Zs = fl.free_surface(self.win_grid.z, Fw["phi"], fl.SURFACE_PHI_SHARE * c0)
            alpha, _ = fl.surface_angle(self.win_grid.x, Zs, 2 * D)
            U0w, W0w, filled = deep_on_window(F, Hw)
            above = float(np.clip(self.win_grid.z.max() + Hw - Z[-1], 0, None))
            prof = None
            Zs_se = None
            if self.side and np.isfinite(alpha):
                def profiles(G, U0=U0w, W0=W0w):
                    return fl.layer_profiles(self.win_grid.x, self.win_grid.z, G["phi"], G["U"], G["W"], U0, W0,
                                             alpha, -L / 2, 0.0, c0, fl.SURFACE_PHI_SHARE * c0, hdot=self.hdot)
                prof = profiles(Fw)
                if len(blocks) >= 3:
                    # the window's own frames: each block's profiles in the window's tilted
                    # frame (its alpha), and their scatter, the standard error of a mean of
                    # blocks; V0's part: the jackknife over the deep blocks. The two come from
                    # different frames (V0 at a height from the frames that buried it) and
                    # add in quadrature
                    Fb = [b.fields(min_count=3) for b in blocks]
                    pb = [profiles(G) for G in Fb]
                    pj = [profiles(Fw, *deep_on_window(G, Hw)[:2]) for G in jack]
                    for name in WINDOW_PROFILE_ERRORS:
                        k2 = name[:-3]
                        se = block_se([p[k2] for p in pb])
                        if pj:
                            se = np.hypot(se, jackknife_se([p[k2] for p in pj]))
                        prof[name] = se
                    Zs_se = block_se([fl.free_surface(self.win_grid.z, G["phi"], fl.SURFACE_PHI_SHARE * c0)
                                      for G in Fb])
            elif self.side:
                self.notes.append(f"window {wi}: surface angle not measurable (too few surface "
                                  "columns); no layer profiles")
            surf.append({"window": wi, "t0": float(self.edges[wi]), "t1": float(self.edges[wi + 1]),
                         "H": Hw, "alpha": alpha, "fields": Fw, "Zs": Zs,
                         "dspeed": np.hypot(Fw["U"] - U0w, Fw["W"] - W0w), "prof": prof,
                         "nframes": len(self.win_frames[wi]), "blocks": len(blocks), "Zs_se": Zs_se,
                         "deep_cells_filled": filled,
                         "deep_extrapolated_by": above})
        return surf


N_BLOCKS = 12
WINDOW_BLOCKS = 4              # blocks of consecutive frames per descent window (profile errors)
STAT_SMOOTH = 7                # frames in the running median of the surface angle
STAT_MIN_TAIL_FRACTION = 0.4   # the stationary window keeps at least this share of the frames
N_BOOTSTRAP = 300


def _spread(values):
    """Point by point over the first axis: the number of finite values and the sum of their
    squared deviations from their mean."""
    a = np.asarray(values, float)
    ok = np.isfinite(a)
    n = ok.sum(axis=0)
    mean = np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1)
    return n, (np.where(ok, a - mean, 0.0) ** 2).sum(axis=0)


def block_se(values) -> np.ndarray:
    """The standard error of the mean of blocks, point by point: the blocks' sample
    standard deviation over sqrt(blocks), from the finite values (NaN where fewer than two
    blocks have one)."""
    n, ss = _spread(values)
    return np.where(n >= 2, np.sqrt(ss / np.maximum(n - 1, 1) / np.maximum(n, 1)), np.nan)


def jackknife_se(values) -> np.ndarray:
    """The delete-one jackknife standard error, point by point, of an estimate whose n
    leave-one-block-out values are ``values``: sqrt((n - 1) / n sum (v_i - mean)^2)
    (Efron & Tibshirani, An Introduction to the Bootstrap, 1993, chapter 11), over the
    finite values (NaN where fewer than two are)."""
    n, ss = _spread(values)
    return np.where(n >= 2, np.sqrt((n - 1) / np.maximum(n, 1) * ss), np.nan)

# per-grain inputs of the stress and wall fields (dem_cases.case.STRESS_COLUMNS): the pair
# (contact) part of LIGGGHTS's compute stress/atom, stress times volume in the LAMMPS
# convention (the negative of the pressure tensor: tensile positive), and the force of the
# front plus back walls on the grain (x, z and the normal component into the gap)
STRESS_INPUTS = ("sc_xx", "sc_yy", "sc_zz", "sc_xz", "wf_x", "wf_z", "wf_n")
STRESS_EXTRAS = ("vuu", "vvv", "vww", "vuw") + STRESS_INPUTS


def stress_fields(F, rho_s, B) -> dict:
    """Gap-averaged stress and wall tractions from the accumulated sums (Pa), with ONE
    sign convention: compressive positive (pressure > 0 in a packing at rest).

    sigma = sigma^c + sigma^k: the contact part is minus the kernel-weighted sum of the
    grains' stress/atom pair virials per unit volume; the kinetic part is the mass-weighted
    velocity fluctuation about the local mean, rho_s (<phi v_a v_b> - phi V_a V_b) (the
    ke part of stress/atom is not used: it holds the full velocity, mean flow included).
    Pressure = trace / 3. Wall tractions: the force of both walls on the grains per unit
    area of one wall, sum f / (2 A) = (sum f / V) B / 2; wall_sn the normal stress on the
    walls, wall_tx, wall_tz the shear traction on the grains (opposing their slip), and
    wall_mu = |(wall_tx, wall_tz)| / wall_sn the mobilised wall friction."""
    phi = F["phi"]
    U = np.where(np.isfinite(F["U"]), F["U"], 0.0)
    W = np.where(np.isfinite(F["W"]), F["W"], 0.0)
    out = {"sigma_xx": -F["sc_xx"] + rho_s * (F["vuu"] - phi * U * U),
           "sigma_yy": -F["sc_yy"] + rho_s * F["vvv"],
           "sigma_zz": -F["sc_zz"] + rho_s * (F["vww"] - phi * W * W),
           "sigma_xz": -F["sc_xz"] + rho_s * (F["vuw"] - phi * U * W),
           "sigma_k_xz": rho_s * (F["vuw"] - phi * U * W)}
    out["pressure"] = (out["sigma_xx"] + out["sigma_yy"] + out["sigma_zz"]) / 3
    out["wall_tx"], out["wall_tz"] = F["wf_x"] * B / 2, F["wf_z"] * B / 2
    out["wall_sn"] = F["wf_n"] * B / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        out["wall_mu"] = np.where(out["wall_sn"] > 0,
                                  np.hypot(out["wall_tx"], out["wall_tz"]) / out["wall_sn"], np.nan)
    return out


def row_discharge_and_current(W, X, span, side):
    """Per row of a vertical-velocity (or solid-flux) field W (nz, nx): the discharge
    -span <W> (half of it for a bottom orifice, (2.5); NaN unless the row is complete),
    the current (4.2) on the half silo and its maximum and location."""
    nh = len(X) if side else int((X <= 0).sum())
    q_row = -(1.0 if side else 0.5) * span * np.mean(W, axis=1)
    J = fl.horizontal_current(X[:nh], W[:, :nh], 0.0)
    jmax, xmax = fl.current_maximum(X[:nh], J)
    return q_row, J, jmax, xmax


def _row_flux_current(acc, grid, c0, side):
    """Solid-flux Q_row and J_max per row of an accumulator, without the full field set
    (the bootstrap calls it N_BOOTSTRAP times), with the grains' mean W and the current J
    of every cell (for their errors)."""
    cellv = grid.cell_volume
    with np.errstate(divide="ignore", invalid="ignore"):
        frames = acc.frames.reshape(grid.shape)
        enough = acc.sums["count"].reshape(grid.shape) >= 3
        wf = acc.sums["vol_w"].reshape(grid.shape) / (cellv * frames) / c0
        wf = np.where(enough, wf, np.nan)
        W = np.where(enough, acc.sums["vol_w"].reshape(grid.shape) / acc.sums["vol"].reshape(grid.shape), np.nan)
    q_row, J, jmax, _ = row_discharge_and_current(wf, grid.x, grid.x_edges[-1] - grid.x_edges[0], side)
    return q_row, np.where(np.isfinite(q_row), jmax, np.nan), W, J


def grid_dz(grid) -> float:
    return float(np.median(np.diff(grid.z_edges)))


def bootstrap_rows(blocks, grid, c0, side, deep, n=N_BOOTSTRAP, seed=20261213) -> dict:
    """Standard errors per row of the solid-flux discharge Q_row and of J_max / Q_row from a
    block bootstrap over the frames: ``n`` resamples of the blocks with replacement
    (multiplicities from a multinomial), each summed into one accumulator. Rows seen in
    few blocks (the top of the silo frame, sampled only while the surface was high) get
    large errors or none (NaN when a row is missing from more than a tenth of the
    resamples)."""
    rng = np.random.default_rng(seed)
    nb = len(blocks)
    qs, js = [], []
    # per-cell moments of W and J over the resamples (for the profiles' error bars)
    mom = {k: [0, 0.0, 0.0] for k in ("W", "J")}
    for _ in range(n):
        w = rng.multinomial(nb, np.full(nb, 1.0 / nb))
        acc = Accumulator.merged(blocks, w)
        q_row, jmax, W, J = _row_flux_current(acc, grid, c0, side)
        for k, v in (("W", W), ("J", J)):
            ok = np.isfinite(v)
            m = mom[k]
            m[0] = m[0] + ok
            m[1] = m[1] + np.where(ok, v, 0.0)
            m[2] = m[2] + np.where(ok, v * v, 0.0)
        qs.append(q_row)
        with np.errstate(invalid="ignore", divide="ignore"):
            js.append(np.where(q_row > 0, jmax / q_row, np.nan))
    qs, js = np.array(qs), np.array(js)
    seen = np.isfinite(js).mean(axis=0) >= 0.9
    with np.errstate(invalid="ignore"):
        q_se = np.where(seen, np.nanstd(qs, axis=0, ddof=1), np.nan)
        j_se = np.where(seen, np.nanstd(js, axis=0, ddof=1), np.nan)
    cell_se = {}
    for k, (c, s1, s2) in mom.items():
        with np.errstate(invalid="ignore", divide="ignore"):
            var = (s2 - s1 * s1 / c) / (c - 1)
        # a cell missing from more than a tenth of the resamples gets no error
        cell_se[f"{k}_se"] = np.where(c >= 0.9 * n, np.sqrt(np.maximum(var, 0.0)), np.nan)
    return {"Q_row_se": q_se, "jmax_over_Q_se": j_se, **cell_se,
            # the resamples themselves (rows x resamples): the rows' errors are correlated
            # (shared frames, one normalising Q), and a fit repeated on each resample
            # carries that into K (model.calibrate.fit_rows)
            "jmax_over_Q_boot": js.T.astype(np.float32), "resample": np.arange(n),
            "bootstrap": {"blocks": nb, "resamples": n}}


def deep_fields(F, grid, c0, side, b) -> dict:
    """Current, streamfunction and discharge of the steady deep flow. The primary ones
    are built on the solid flux phi V / c0, which obeys continuity; the velocity-based
    ones (suffix _velocity) are kept beside them. Per-row discharges Q_row (solid flux)
    and Q_row_velocity over the complete rows above b/2 (NaN elsewhere); Q is their mean
    over up to 12 rows spread over the height (half the outflow per gap for a bottom
    orifice, (2.5))."""
    X, Z = grid.x, grid.z
    span = grid.x_edges[-1] - grid.x_edges[0]
    flux = {"U": F["phi"] * F["U"] / c0, "W": F["phi"] * F["W"] / c0}
    full = np.isfinite(F["W"]).all(axis=1) & (Z > 0.5 * b)
    rows = np.flatnonzero(full)
    if len(rows) < 3:
        raise ValueError("fewer than 3 complete cross-sections of the deep flow: the silo is too "
                         "shallow for this deep_margin or cell size")
    # Q from rows clear of the orifice: a side orifice spans 0 < Z < b of the wall, and
    # the rows there lose part of the outflow sideways (their flux is below Q)
    clear = rows[Z[rows] >= (b + grid_dz(grid) if side else 0.5 * b)]
    rows_q = clear if len(clear) >= 3 else rows
    pick = rows_q[np.linspace(0, len(rows_q) - 1, min(len(rows_q), 12)).astype(int)]
    Xh = X if side else X[X <= 0]
    nh = len(Xh)
    out = {"Xhalf": Xh}
    for tag, V in (("", flux), ("_velocity", {"U": F["U"], "W": F["W"]})):
        q_row, J, jmax, xmax = row_discharge_and_current(V["W"], X, span, side)
        q_row = np.where(full, q_row, np.nan)
        Q = float(np.mean(q_row[pick]))
        psi, _, _ = fl.streamfunction(Xh, Z, V["U"][:, :nh], V["W"][:, :nh], Q)
        with np.errstate(invalid="ignore", divide="ignore"):
            # each row's maximum current over its own discharge: the rows' flux noise
            # and their current's share one integral and cancel in the ratio, and no
            # common normalisation ties the rows' errors together
            jq = np.where(np.isfinite(q_row) & (q_row > 0), jmax / q_row, np.nan)
        out.update({f"J{tag}": J, f"Jmax{tag}": jmax, f"Xmax{tag}": xmax, f"psi{tag}": psi,
                    f"Q_row{tag}": q_row, f"Q{tag}": Q, f"Jmax_over_Q_row{tag}": jq})
    return out


def coarse_grain(case_info, dumps, out, kernel="gaussian", width=None, cell=None,
                 n_windows=None, deep_margin=None, columns=None,
                 allow_partial_last=False, quiet=False, outflow=None, run_info=None,
                 transient=None):
    """Coarse-grain a run's dumps (SiloCoarseGraining) and write the fields to ``out``."""
    result = SiloCoarseGraining(case_info, dumps, kernel, width, cell, n_windows, deep_margin,
                                columns, allow_partial_last, quiet, outflow, run_info,
                                transient).run()
    write_h5(result, out)
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", required=True, help="case.json of the run (or the case TOML)")
    ap.add_argument("--dumps", required=True, help="glob of dump files (quote it)")
    ap.add_argument("-o", "--output", required=True, help="HDF5 file to write")
    ap.add_argument("--kernel", default="gaussian", help="bins or gaussian")
    ap.add_argument("--width", type=float, default=None, help="Gaussian width (m), default D/2")
    ap.add_argument("--cell", type=float, default=None, help="cell size (m), default D")
    ap.add_argument("--windows", type=int, default=None,
                    help="descent windows (default: the case's drain.windows)")
    ap.add_argument("--outflow", default=None, help="outflow.txt of the run (metered mass)")
    ap.add_argument("--transient", default=None, choices=("stationary", "fixed"),
                    help="open the steady window once the surface angle is stationary (never "
                         "before drain.transient_widths x L), or at that drawdown (default: the "
                         "case's drain.steady_start)")
    ap.add_argument("--allow-partial-last", action="store_true",
                    help="skip an incomplete last frame (a run still writing)")
    a = ap.parse_args(argv)
    try:
        require_writable(Path(a.output).resolve().parent)   # before the work, not after it
        info = load_case_info(a.case)
        run_json = Path(a.case).with_name("run.json")   # written by dem_cases.run
        run_info = json.loads(run_json.read_text()) if run_json.is_file() else None
        res = coarse_grain(info, a.dumps, a.output, a.kernel, a.width, a.cell, a.windows,
                           allow_partial_last=a.allow_partial_last, outflow=a.outflow,
                           run_info=run_info, transient=a.transient)
    except (ValueError, dmp.DumpError) as exc:   # ProvenanceError is a ValueError
        sys.exit(f"error: {exc}")
    except OSError as exc:   # a read-only run directory, a full disk: nothing was replaced
        sys.exit(f"error: {exc.filename or a.output}: {exc.strerror or exc}; {a.output} not written")
    except KeyboardInterrupt:
        sys.exit(f"\ninterrupted: {a.output} not written (outputs appear only when complete)")
    at = res["attrs"]
    print(f"wrote {a.output}: Q = {at['Q'] * 1e6:.1f} mm^2/s from the solid flux "
          f"({at['Q_velocity'] * 1e6:.1f} from velocities), "
          f"Q_meter = {at['Q_meter'] * 1e6:.1f} mm^2/s, c0 = {at['c0']:.3f}, "
          f"Hdot = {at['Hdot'] * 1e3:.2f} mm/s, {at['frames_steady']} steady frames")


if __name__ == "__main__":
    main()
