"""Run a rendered silo case through LIGGGHTS: fill, then drain, resumable.

    python -m dem_cases.run runs/<case> --np 2

Stages and the files that mark them done (each written atomically, last):
- fill: ``restart/filled.restart`` and ``fill.json`` (grain count, measured fill height,
  settled solid fraction, largest overlap).
- drain: ``dumps/dump.<step>.bin`` frames, ``restart/drain.<step>.restart`` checkpoints,
  ``thermo.txt`` (one row per thermo output), ``outflow.txt`` and finally ``run.json``
  and ``dumps.done``.

After an interruption the same command resumes from the newest drain restart: frames
written after that restart are deleted first and rewritten by the resumed run, so no
frame is lost or duplicated. A LIGGGHTS error, grains lost other than through the
orifice, or a jam (no outflow for ``numerics.jam_window`` seconds) stops the run with a
message and leaves no ``dumps.done``.
"""
from __future__ import annotations

import argparse
import ctypes
import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .case import (CaseError, bulk_solid_fraction, processor_grid, recirculated_drawdown,
                   steady_rows, surface_height, surface_height_from_count)
from .atomic import atomic_path, atomic_write, strict_json
from .provenance import MANIFEST, PHYSICS_STAMP, extends, physics_hash, run_controls, write_manifest

THERMO_COLS = ["step", "time", "atoms", "ke", "rke", "meter_mass", "meter_count",
               "catch_mass", "catch_count", "zmax", "cpu"]
# a recirculating drain (drain.recirculate) adds the re-insertion's totals
RECIRC_COLS = ["inserted_count", "inserted_mass"]
# a run the estimate prices above this many hours on its ranks, or whose dumps (times the
# margin) exceed the free disk, needs a yes (silo-run --yes, make CONFIRM=1)
MAX_WALL_HOURS = 24.0
DISK_MARGIN = 1.2
# the columns whose totals LIGGGHTS does not carry over a restart (continued by the runner)
TOTAL_COLS = (5, 6, 7, 8, 11, 12)


def thermo_cols(params) -> list[str]:
    return THERMO_COLS + (RECIRC_COLS if params["drain"].get("recirculate") else [])


class RunError(RuntimeError):
    pass


class Interrupted(RunError):
    """The runner was asked to stop (Ctrl-C, SIGTERM): LIGGGHTS has been stopped too."""


def liggghts_command(np_: int, deck: str, variables: dict, log: str) -> list[str]:
    exe = shutil.which("liggghts")
    if exe is None:
        raise RunError("liggghts not found on PATH: run `make deps` (installs the Debian package)")
    # LIGGGHTS's screen output to a pipe is block-buffered with one rank: the runner reads
    # thermo rows as they come, so force line buffering (the decks also flush thermo)
    stdbuf = shutil.which("stdbuf")
    args = ([stdbuf, "-oL", "-eL"] if stdbuf else []) + [exe, "-in", deck, "-log", log]
    for k, v in variables.items():
        args += ["-var", k, str(v)]
    launcher = os.environ.get("SILO_MPIRUN")
    if launcher:   # e.g. "srun -n {np}" on a cluster
        return launcher.format(np=np_).split() + args
    if np_ == 1:
        return args
    mpirun = ["mpirun", "--bind-to", "none", "-np", str(np_)]
    if np_ > (os.cpu_count() or 1):
        mpirun.insert(1, "--oversubscribe")   # more ranks than cores: slow, but correct
    if os.geteuid() == 0:
        mpirun.insert(1, "--allow-run-as-root")
    return mpirun + args


def _die_with_parent():
    """In the child before exec: SIGKILL when the runner dies, however it dies (Linux
    prctl PR_SET_PDEATHSIG), so that LIGGGHTS never outlives the runner."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def spawn(cmd, cwd, pass_fds=()) -> subprocess.Popen:
    """LIGGGHTS (or mpirun) in a session of its own, so that the whole process group can
    be stopped, tied to the runner's life by the parent-death signal."""
    return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, errors="replace", bufsize=1, start_new_session=True,
                            preexec_fn=_die_with_parent, pass_fds=tuple(pass_fds))


def stop_group(proc: subprocess.Popen, grace: float = 10.0):
    """SIGTERM to the process group, SIGKILL after `grace` seconds."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait)
            break
        except subprocess.TimeoutExpired:
            continue


class RunLock:
    """An exclusive lock on runs/<case>/run.lock for the life of a run. LIGGGHTS inherits
    the lock's descriptor, so the lock is held while any process of the run lives, even
    one orphaned by a killed runner: a second runner in the same directory is refused."""

    def __init__(self, run_dir: Path, grace: float = 15.0):
        self.path = run_dir / "run.lock"
        self.file = None
        self.grace = grace

    def __enter__(self):
        self.file = open(self.path, "a+")
        deadline = time.time() + self.grace
        while True:
            try:
                fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                # the processes of a run that has just been killed (LIGGGHTS, Open MPI's
                # orted) release the lock within a second or two
                if time.time() < deadline:
                    time.sleep(0.25)
                    continue
                self.file.seek(0)
                who = self.file.read().strip() or "unknown pid"
                self.file.close()
                raise RunError(f"another run is live in {self.path.parent} ({who}); wait for it to "
                               "end or stop it before starting this one") from None
        self.file.seek(0)
        self.file.truncate()
        self.file.write(f"runner pid {os.getpid()}\n")
        self.file.flush()
        return self

    def fileno(self) -> int:
        return self.file.fileno()

    def __exit__(self, *exc):
        self.file.close()


def _fmt_time(s: float) -> str:
    s = max(int(s), 0)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def step_of(path: Path) -> int:
    return int(path.name.split(".")[1])


def resume_point(restarts, recorded_steps):
    """The newest drain restart whose step has a recorded thermo row (the meter's totals
    there), and how many newer restarts lack one; (None, n) when none has."""
    recorded = {int(round(s)) for s in recorded_steps}
    usable = [r for r in sorted(restarts, key=step_of) if step_of(r) in recorded]
    if not usable:
        return None, len(restarts)
    return usable[-1], sum(step_of(r) > step_of(usable[-1]) for r in restarts)


def max_overlap(pos, r):
    """Largest grain-grain overlap (m), by a k-d tree over all pairs closer than 2 r_max."""
    from scipy.spatial import cKDTree
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2 * r.max(), output_type="ndarray")
    if len(pairs) == 0:
        return 0.0
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return float(max((r[pairs[:, 0]] + r[pairs[:, 1]] - d).max(), 0.0))


def recirculation_summary(params, rows) -> dict:
    """What a recirculating drain re-inserted against what it metered (thermo rows with
    RECIRC_COLS): the two totals, their ratio, and the set rate."""
    metered = float(rows[-1, 5] + rows[-1, 7])
    inserted = float(rows[-1, 12])
    return {"rate_set_kg_s": params["drain"]["recirculate_rate"], "inserted_mass_kg": inserted,
            "metered_mass_kg": metered, "inserted_count": int(rows[-1, 11]),
            "inserted_over_metered": inserted / metered if metered > 0 else float("nan")}


def steady_window(params, derived, fill, atoms, metered_count=None):
    """steady_rows with H from the grain count at the fill's measured packing (and, for a
    recirculating drain, the drawdown of the metered grains, recirculated_drawdown)."""
    g = params["geometry"]
    H = lambda n: surface_height_from_count(n, derived["grain_volume_mean"], derived["span"], g["gap"],
                                            fill["solid_fraction"], -g["orifice_height"])
    drawdown = None
    if params["drain"].get("recirculate"):
        drawdown = recirculated_drawdown(metered_count, derived["grain_volume_mean"], derived["span"],
                                         g["gap"], fill["solid_fraction"])
    return steady_rows(params, H(atoms), H(fill["atoms"]), drawdown)


def outflow_checks(params, derived, fill, outflow):
    """Outflow rate (kg/s) and R^2 of the metered mass against time over the steady window,
    and the window (s); outflow rows as in outflow.txt."""
    t_, m_ = outflow[:, 0], outflow[:, 2]
    sel = steady_window(params, derived, fill, outflow[:, 4], outflow[:, 3])
    r2 = mdot = float("nan")
    if sel.sum() >= 3 and np.ptp(m_[sel]) > 0:
        coef = np.polyfit(t_[sel], m_[sel], 1)
        mdot = float(coef[0])
        r2 = float(1 - np.var(m_[sel] - np.polyval(coef, t_[sel])) / np.var(m_[sel]))
    win = [float(t_[sel][0]), float(t_[sel][-1])] if sel.any() else None
    return mdot, r2, win


class Runner:
    def __init__(self, run_dir, np_: int = 1, quiet: bool = False, confirmed: bool = True):
        self.dir = Path(run_dir).resolve()
        self.np = np_
        self.quiet = quiet
        # the command line asks before an expensive run (check_cost); the library, whose
        # callers chose the case, does not
        self.confirmed = confirmed
        info = json.loads((self.dir / "case.json").read_text())
        self.params, self.derived = info["params"], info["derived"]
        if np_ < 1 or np_ > 256:
            raise RunError(f"np = {np_}: allowed range is [1, 256]")
        dr = self.params["drain"]
        self.gentle = bool(dr.get("recirculate")) and dr.get("reinsert", "rain") == "gentle"
        try:
            self.grid = processor_grid(self.params, np_)
        except CaseError as exc:
            raise RunError(str(exc)) from None

    def say(self, msg: str):
        if not self.quiet:
            print(msg, flush=True)

    # ------------------------------------------------------------------ stages
    def fill(self):
        if (self.dir / "fill.json").exists() and (self.dir / "restart/filled.restart").exists():
            return json.loads((self.dir / "fill.json").read_text())
        self.say(f"[fill] {self.dir.name}: inserting ~{self.derived['grain_count_estimate']} grains "
                 "and settling")
        (self.dir / "restart/filled.restart").unlink(missing_ok=True)
        t0 = time.time()
        # beyond two ranks the fill's box is cut in Z only: the insertion keeps clear of the
        # sub-domain borders, and Z borders across the narrow silo exclude far less of the
        # tall insertion region than X borders along it
        fill_grid = {} if self.np <= 2 else {"px": 1, "pz": self.np}
        out = self._liggghts({"stage": 1, **fill_grid}, "log.fill", total_steps=self.derived["settle_steps_max"],
                             stage="fill")
        m = re.search(r"SILO-FILLED step (\d+) time (\S+) atoms (\d+)", out)
        if not m or not (self.dir / "restart/filled.restart").exists():
            raise RunError(f"fill stage of {self.dir.name} did not finish; see {self.dir}/log.fill")
        step, t, atoms = int(m.group(1)), float(m.group(2)), int(m.group(3))
        if atoms < 0.95 * self.derived["grain_count_estimate"]:
            raise RunError(f"fill inserted only {atoms} of {self.derived['grain_count_estimate']} "
                           "grains: the insertion region is too small for this case")
        from analysis.dumps import read_frames
        fr = next(read_frames(self.dir / "dumps/filled.txt"))
        g = self.params["geometry"]
        D = self.params["grains"]["diameter"]
        x, z, r = fr["x"], fr["z"], fr["radius"]
        xmin = -g["width"]
        xmax = 0.0 if g["orifice"] == "side" else g["width"]
        H = surface_height(x, z, r, xmin, xmax, D)
        phi = bulk_solid_fraction(x, z, r, xmin, xmax, -g["orifice_height"], H, g["gap"], D)
        pos = np.column_stack([x, fr["y"], z])
        info = {"step": step, "time": t, "atoms": atoms, "fill_height": H, "solid_fraction": phi,
                "max_overlap_over_D": max_overlap(pos, r) / D, "wall_time": time.time() - t0}
        atomic_write(self.dir / "fill.json", strict_json(info, indent=2))
        self.say(f"[fill] done: {atoms} grains, H = {H * 1e3:.1f} mm, solid fraction {phi:.3f}, "
                 f"largest overlap {info['max_overlap_over_D'] * 100:.2f} % of D, "
                 f"{info['wall_time']:.0f} s")
        return info

    def drain(self, fill: dict):
        d, g = self.derived, self.params["geometry"]
        end_step = fill["step"] + d["drain_steps"]
        n_stop = 0
        fh = self.params["drain"]["final_height"]
        if fh is not None:
            # grains left when the mean surface reaches final_height, at the fill's packing
            zf = -g["orifice_height"]
            n_stop = int(fill["atoms"] * (fh - zf) / (fill["fill_height"] - zf))
            end_step = fill["step"] + 20 * d["drain_steps"]  # generous cap, the height stops it
        restarts = sorted((self.dir / "restart").glob("drain.*.restart"), key=step_of)
        thermo_path = self.dir / "thermo.txt"
        prev = np.loadtxt(thermo_path, ndmin=2) if thermo_path.exists() and restarts else np.empty((0, 1))
        # a restart can be resumed only with the meter's totals at its step, i.e. its
        # thermo row; a restart written just before a kill may have none (the row follows it)
        start, skipped = resume_point(restarts, prev[:, 0] if prev.size else [])
        usable = start is not None
        if usable:
            s0 = step_of(start)
            self.say(f"[drain] resuming {self.dir.name} from step {s0}"
                     + (f" ({skipped} later restart(s) without a thermo row discarded)" if skipped else ""))
        else:
            if restarts:
                self.say(f"[drain] none of the {len(restarts)} drain restarts of {self.dir.name} has "
                         "its thermo row: the drain starts again from the filled silo")
            start = self.dir / "restart/filled.restart"
            s0 = fill["step"]
        # frames and restarts after the starting point are rewritten by this run
        for f in (self.dir / "dumps").glob("dump.*.bin"):
            if step_of(f) > s0:
                f.unlink()
        for f in restarts:
            if step_of(f) > s0:
                f.unlink()
        rows = [list(r) for r in prev if r[0] <= s0] if usable else []
        # the thermo history is appended as it arrives, so that a killed run keeps it
        cols = thermo_cols(self.params)
        np.savetxt(thermo_path, np.array(rows).reshape(-1, len(cols)),
                   header=" ".join(cols), fmt="%.10g")
        self._thermo_file = open(thermo_path, "a")
        self._rows = rows
        self._fill = fill
        self._n_stop = n_stop
        self._meter_offset = None
        self._resumed = bool(usable)
        t0 = time.time()
        px, pz = self.grid
        if pz > 1:
            self.say(f"[drain] {self.np} ranks as a {px} x {pz} X x Z grid (numerics.grid = "
                     f"{self.params['numerics'].get('grid', 'auto')!r})")
        variables = {"stage": 2, "restart_file": str(start.relative_to(self.dir)),
                     "end_step": end_step, "n_stop": n_stop, "px": px, "pz": pz}
        if self.gentle:
            variables["n_target"] = fill["atoms"]   # the count the gentle re-insertion holds
        out = self._liggghts(variables,
                             f"log.drain.{s0}", total_steps=end_step, stage="drain", first_step=s0)
        self._thermo_file.close()
        if "SILO-DRAINED" not in out:
            raise RunError(f"drain stage of {self.dir.name} did not finish; see log.drain.{s0}")
        wall = time.time() - t0
        rows = np.array(self._rows)
        header = " ".join(cols)
        with atomic_path(thermo_path) as tmp:
            np.savetxt(tmp, rows, header=header, fmt="%.10g")
        rho = self.params["grains"]["density"]
        outflow = np.column_stack([rows[:, 1], rows[:, 1] - fill["time"], rows[:, 5] + rows[:, 7],
                                   rows[:, 6] + rows[:, 8], rows[:, 2]])
        with atomic_path(self.dir / "outflow.txt") as tmp:
            np.savetxt(tmp, outflow, fmt="%.10g",
                       header="time_s time_since_open_s metered_mass_kg metered_count atoms")
        mdot, r2, win = outflow_checks(self.params, self.derived, fill, outflow)
        version = re.search(r"LIGGGHTS \(Version ([^,]+)", out)
        steps_run = int(rows[-1, 0]) - s0
        info = {"liggghts_version": version.group(1) if version else "unknown", "np": self.np,
                "grid": list(self.grid),
                "grid_changes": len(re.findall(r"^SILO-GRID ", out, re.M)),
                "drain_wall_time": wall, "drain_steps_this_segment": steps_run,
                "fill_wall_time": fill.get("wall_time"),
                "particle_steps_per_s": float(np.mean(rows[rows[:, 0] > s0, 2]) * steps_run / wall)
                if steps_run else None,
                "end_step": int(rows[-1, 0]), "grains_left": int(rows[-1, 2]),
                "resumed_from": s0 if usable else None, "density": rho,
                "controls": run_controls(self.params, self.derived),
                "outflow_rate_kg_s": mdot, "outflow_linearity_R2": r2,
                "steady_window_s": win,
                "settled_solid_fraction": fill["solid_fraction"],
                "max_overlap_over_D_settled": fill["max_overlap_over_D"]}
        if self.params["drain"].get("recirculate"):
            info["recirculation"] = recirculation_summary(self.params, rows)
        atomic_write(self.dir / "run.json", strict_json(info, indent=2))
        write_manifest(self.dir, (self.dir / "dumps").glob("dump.*.bin"))
        atomic_write(self.dir / "dumps.done", "complete\n")
        self.say(f"[drain] done: {int(rows[-1, 6] + rows[-1, 8])} grains metered, "
                 f"{int(rows[-1, 2])} left, {wall:.0f} s wall; outflow {mdot * 1e3:.2f} g/s, "
                 f"R^2 of the metered mass {r2:.4f}")

    # ----------------------------------------------------------------- process
    def _check_row(self, row):
        """Physics guards on one thermo row of the drain stage."""
        step, t, atoms = row[0], row[1], row[2]
        counted = row[6] + row[8]
        inserted = row[11] if len(row) > 11 else 0.0   # a recirculating drain's re-inserted grains
        lost = self._fill["atoms"] + inserted - atoms - counted
        if lost > 0:
            raise RunError(f"{int(lost)} grains left the silo other than through the orifice "
                           f"(step {int(step)}, t = {t:.4f} s)")
        window = self.params["numerics"]["jam_window"]
        past = [r for r in self._rows if r[1] <= t - window]
        if past and t - self._fill["time"] > window and past[-1][6] + past[-1][8] == counted \
                and atoms > 0:
            raise RunError(f"jam: no grain left through the orifice between t = {past[-1][1]:.3f} s "
                           f"and t = {t:.3f} s (window numerics.jam_window = {window} s)")

    def _liggghts(self, variables, log, total_steps, stage, first_step=0):
        cmd = liggghts_command(self.np, "in.silo", variables, log)
        proc = spawn(cmd, self.dir, pass_fds=[self._lock.fileno()])
        lines, t0, last, done0 = [], time.time(), 0.0, None
        dt = self.derived["timestep"]
        ncols = len(thermo_cols(self.params))
        totals = [k for k in TOTAL_COLS if k < ncols]
        num_re = re.compile(r"^\s*\d+(\s+[-+0-9.eE]+){%d}\s*$" % (ncols - 1))
        try:
            for line in proc.stdout:
                lines.append(line)
                if "ERROR" in line:
                    raise RunError(f"LIGGGHTS {stage} stage: {line.strip()} (see {self.dir / log})")
                if "SILO-ERROR" in line:
                    raise RunError(line.strip().replace("SILO-ERROR: ", ""))
                parts = line.split()
                if stage == "drain" and num_re.match(line):
                    row = [float(v) for v in parts]
                    # LIGGGHTS 3.8 restarts neither the clock nor the meter's totals from a
                    # restart file: time is step x dt, and the meter continues from the
                    # totals recorded at the restart step
                    row[1] = row[0] * dt
                    if self._meter_offset is None:
                        base = [r for r in self._rows if r[0] == row[0]]
                        if base:
                            self._meter_offset = [base[0][k] - row[k] for k in totals]
                        elif not self._resumed:
                            self._meter_offset = [0.0] * len(totals)   # a fresh meter at the gate's opening
                        else:
                            raise RunError(f"resumed run of {self.dir.name}: no recorded thermo row "
                                           f"at step {int(row[0])}, so the meter's totals cannot be "
                                           "continued; delete its newest restart/drain.*.restart "
                                           "to resume from an earlier one")
                    for k, off in zip(totals, self._meter_offset):
                        row[k] += off
                    if self._rows and row[0] <= self._rows[-1][0]:
                        continue  # first row of a chunk repeats the last of the previous one
                    if self.gentle and row[0] % self.derived["thermo_every"] and row[0] not in (first_step, total_steps):
                        continue  # the one-step run of a gentle insertion: off the thermo grid
                    self._check_row(row)
                    self._rows.append(row)
                    self._thermo_file.write(" ".join(f"{v:.10g}" for v in row) + "\n")
                    self._thermo_file.flush()
                    step = row[0]
                elif stage == "fill" and len(parts) == 6 and parts[0].isdigit():
                    step = float(parts[0])
                else:
                    continue
                now = time.time()
                if now - last > 5.0:
                    last = now
                    done = (step - first_step) / max(total_steps - first_step, 1)
                    if stage == "drain" and self._n_stop > 0:
                        # stopping at a final height: progress is the share of grains gone
                        n0 = self._rows[0][2] if self._rows else self._fill["atoms"]
                        done = (n0 - row[2]) / max(n0 - self._n_stop, 1)
                    if done0 is None:
                        done0 = done   # a resumed run: what was done before it
                    # wall time per unit of progress, from this process's own progress
                    per_done = (now - t0) / max(done - done0, 1e-9)
                    extra = ""
                    if stage == "drain":
                        extra = f", {int(row[2])} grains, {int(row[6] + row[8])} out"
                        eta = f", ETA {_fmt_time((1 - done) * per_done)}" if done - done0 > 0.02 else ""
                    else:
                        eta = ""
                    of = "" if stage == "drain" and self._n_stop > 0 else f"/{int(total_steps)}"
                    self.say(f"[{stage}] step {int(step)}{of} ({100 * done:.0f} %), "
                             f"t = {step * dt:.3f} s{extra}, wall {_fmt_time(now - t0)}{eta}")
            proc.wait()
        except BaseException:
            stop_group(proc)
            raise
        if proc.returncode != 0:
            tail = "".join(lines[-5:])
            raise RunError(f"LIGGGHTS exited with code {proc.returncode} in the {stage} stage:\n{tail}")
        return "".join(lines)

    # what a run directory holds besides its rendered inputs; moved aside together when the
    # physics changes, so that no finished output is ever deleted by a rerun
    OUTPUTS = ("dumps", "restart", "post", "log.*", "fill.json", "thermo.txt", "outflow.txt",
               "run.json", "dumps.done", "fields.h5", "fit.json", "plateau.json", "plateau.png",
               "crossings.json", "crossings.png", "report", "deck.sha", PHYSICS_STAMP)

    def legacy_deck_hash(self) -> str:
        """The stamp of older harness versions: the whole deck's bytes (comments included)."""
        import hashlib
        h = hashlib.sha256((self.dir / "in.silo").read_bytes())
        for m in sorted((self.dir / "meshes").glob("*.stl")):
            h.update(m.read_bytes())
        return h.hexdigest()[:16]

    def recorded_physics(self):
        """The physics hash the outputs in the directory were made with, or None."""
        stamp = self.dir / PHYSICS_STAMP
        if stamp.is_file():
            return stamp.read_text().strip()
        legacy = self.dir / "deck.sha"
        if legacy.is_file() and legacy.read_text().strip() == self.legacy_deck_hash():
            return physics_hash(self.dir)    # same deck byte for byte: same physics
        return "unknown" if legacy.is_file() else None

    def supersede(self, old: str) -> Path | None:
        """Move every output of another physics into superseded-<UTC time>/; None when
        there was nothing to move."""
        found = [f for pat in self.OUTPUTS for f in self.dir.glob(pat)
                 if not (f.is_dir() and not any(f.iterdir()))]
        if not found:
            return None
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        dest = self.dir / f"superseded-{stamp}"
        n = 1
        while dest.exists():
            n += 1
            dest = self.dir / f"superseded-{stamp}-{n}"
        dest.mkdir()
        for f in found:
            f.rename(dest / f.name)
        for sub in ("dumps", "restart", "post"):
            (self.dir / sub).mkdir(exist_ok=True)
        self.say(f"{self.dir.name}: the deck's physics changed ({old} -> {physics_hash(self.dir)}); "
                 f"the earlier outputs were moved to {dest.name}/ (delete it yourself when no "
                 "longer needed)")
        return dest

    def check_cost(self):
        """Refuse, before the DEM starts, a run the estimate prices above MAX_WALL_HOURS on
        the ranks asked for, or whose dumps (with DISK_MARGIN) exceed the free disk, unless
        the runner was told yes (--yes, CONFIRM=1). The line names the estimate and how to
        go ahead."""
        from .case import cost_estimate
        c = cost_estimate(self.derived, self.np)
        hours = c["wall_time_s"] / 3600
        need = c["dump_bytes"] * DISK_MARGIN
        free = shutil.disk_usage(self.dir).free
        problems = []
        if hours > MAX_WALL_HOURS:
            problems.append(f"the estimate is {hours:,.1f} h on {self.np} rank(s), above {MAX_WALL_HOURS:g} h")
        if need > free:
            problems.append(f"its dumps need {need / 1e9:,.2f} GB (with a {DISK_MARGIN - 1:.0%} margin) and "
                            f"{self.dir} has {free / 1e9:,.2f} GB free")
        if problems and not self.confirmed:
            raise RunError(f"{self.dir.name}: not started: " + "; ".join(problems)
                           + ". Run it anyway with CONFIRM=1 (make) or --yes (silo-run), or ask for more ranks (NP)")
        for p_ in problems:
            self.say(f"[estimate] warning: {p_}; going ahead (confirmed)")

    def run(self):
        try:
            with RunLock(self.dir) as self._lock:
                self._run()
        except PermissionError as exc:
            raise RunError(f"cannot write in the run directory {self.dir}: {exc.strerror} "
                           f"({exc.filename})") from None
        finally:
            self._lock = None

    def _run(self):
        for f in self.dir.glob("restart_forced_liggghts_*.data"):
            f.unlink()   # written by LIGGGHTS decks of older versions on SIGTERM; never used
        # only what LIGGGHTS executes decides whether the outputs are current: a new
        # description or comment keeps them; a physics change moves them aside
        now, old = physics_hash(self.dir), self.recorded_physics()
        if old != now:
            if old is not None:
                self.supersede(old)
            atomic_write(self.dir / PHYSICS_STAMP, now + "\n")
            (self.dir / "deck.sha").unlink(missing_ok=True)
        controls = run_controls(self.params, self.derived)
        if (self.dir / "dumps.done").exists():
            done = json.loads((self.dir / "run.json").read_text()).get("controls", controls)
            if done != controls and extends(done, controls):
                # drain further: resume the finished run from its newest restart
                self.say(f"{self.dir.name}: drains further than the finished run ({done} -> {controls}); "
                         "resuming it from its newest restart")
                (self.dir / "dumps.done").unlink()
            elif done != controls:
                raise RunError(f"{self.dir.name} finished with drain controls {done}; the case now asks "
                               f"for {controls}, which stops earlier. The finished run is kept; to redo "
                               f"it, move it aside first: mv {self.dir} {self.dir}-old")
        if (self.dir / "dumps.done").exists():
            # same deck as the complete run: nothing to redo; refresh the outflow checks
            # (cheap, from outflow.txt) and mark the run current for make
            info = json.loads((self.dir / "run.json").read_text())
            fill = json.loads((self.dir / "fill.json").read_text())
            mdot, r2, win = outflow_checks(self.params, self.derived, fill, np.loadtxt(self.dir / "outflow.txt", ndmin=2))
            info.update(outflow_rate_kg_s=mdot, outflow_linearity_R2=r2, steady_window_s=win)
            atomic_write(self.dir / "run.json", strict_json(info, indent=2))
            if not (self.dir / MANIFEST).is_file():   # a run of an older harness version
                write_manifest(self.dir, (self.dir / "dumps").glob("dump.*.bin"))
            os.utime(self.dir / "dumps.done")
            self.say(f"{self.dir.name}: already complete for this deck (dumps.done)")
            return
        from .case import cost_line, deep_rows_warning
        self.say(cost_line(self.dir.name, self.derived, self.np))
        warning = deep_rows_warning(self.derived)
        if warning:
            self.say(f"[estimate] {warning}")
        self.check_cost()
        fill = self.fill()
        self.drain(fill)


def main(argv=None):
    ap = argparse.ArgumentParser(description="Fill and drain a rendered silo case (resumable).")
    ap.add_argument("run_dir")
    ap.add_argument("--np", type=int, default=int(os.environ.get("NP", "1")), help="MPI ranks")
    ap.add_argument("--yes", action="store_true",
                    help=f"start even when the estimate exceeds {MAX_WALL_HOURS:g} h or the free disk")
    a = ap.parse_args(argv)

    def _terminate(signum, frame):
        raise Interrupted(f"stopped by signal {signal.Signals(signum).name}")

    signal.signal(signal.SIGTERM, _terminate)   # scancel, kill: stop LIGGGHTS, then exit
    try:
        Runner(a.run_dir, a.np, confirmed=a.yes or os.environ.get("CONFIRM") == "1").run()
    except KeyboardInterrupt:
        print(f"\ninterrupted: LIGGGHTS stopped; `make run` (or the same command) resumes from "
              f"the newest restart in {a.run_dir}/restart", file=sys.stderr)
        sys.exit(130)
    except Interrupted as exc:
        print(f"{exc}: LIGGGHTS stopped; the same command resumes from the newest restart",
              file=sys.stderr)
        sys.exit(143)
    except (RunError, ValueError, FileNotFoundError) as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
