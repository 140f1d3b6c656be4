"""Real LIGGGHTS runs of the ci-tiny case: the deck runs, the physics checks hold, the
meter agrees with the grain count, a killed run resumes without losing or duplicating a
frame, and the whole pipeline (coarse-graining, fit, report) runs on the result."""
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dem_cases.case import load_case
from dem_cases.render import render
from dem_cases.run import Runner, step_of

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "dem_cases" / "cases" / "ci-tiny.toml"
pytestmark = [pytest.mark.dem, pytest.mark.skipif(shutil.which("liggghts") is None,
                                                  reason="liggghts not installed (make deps)")]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("ci-tiny")
    render(load_case(CASE), d)
    Runner(d, np_=2, quiet=True).run()
    return d


def test_run_completes_with_physics_checks(tiny_run):
    d = tiny_run
    assert (d / "dumps.done").is_file()
    fill = json.loads((d / "fill.json").read_text())
    # settled bed of slightly polydisperse spheres between smooth walls 4 D apart
    assert 0.55 <= fill["solid_fraction"] <= 0.64
    assert fill["max_overlap_over_D"] < 0.01
    out = np.loadtxt(d / "outflow.txt")
    t, m = out[:, 0], out[:, 2]
    # steady outflow after the transient: metered mass linear in time, R^2 >= 0.99 over
    # the second half of the drain
    sel = t >= t[0] + 0.5 * (t[-1] - t[0])
    coef = np.polyfit(t[sel], m[sel], 1)
    res = m[sel] - np.polyval(coef, t[sel])
    r2 = 1 - res.var() / m[sel].var()
    assert r2 >= 0.99
    assert coef[0] > 0


def test_grains_leave_only_through_orifice(tiny_run):
    d = tiny_run
    fill = json.loads((d / "fill.json").read_text())
    th = np.loadtxt(d / "thermo.txt")
    atoms, counted = th[:, 2], th[:, 6] + th[:, 8]
    # every grain missing from the silo was counted by the meter; counted grains are
    # deleted at the next re-neighbouring, so at most a few are counted but still present
    missing = fill["atoms"] - atoms
    assert (missing <= counted).all()
    assert (counted - missing).max() <= 20
    assert counted[-1] > 0.2 * fill["atoms"]
    # and the last frame has no grain outside the silo box beyond the meter plane
    import analysis.dumps as dm
    last = list(dm.read_frames(sorted((d / "dumps").glob("dump.*.bin"), key=step_of)[-1:]))[-1]
    assert (last["x"] <= 0.0015 + 1e-9).all()
    assert (last["y"] >= -1e-4).all() and (last["y"] <= 0.004 + 1e-4).all()
    # the ranks were rebalanced before each drain chunk after the first, by widening the
    # box (never shrinking it below the rendered one), and every grain stayed inside it
    log = "".join(f.read_text(errors="replace") for f in d.glob("log.drain.*"))
    chunks = log.count("Loop time of")
    num = r"[-+0-9.eE]+"
    boxes = re.findall(rf"^change_box +all x final ({num}) ({num}) units box$", log, re.M)
    assert len(boxes) >= chunks - 2 > 0
    deck = (d / "in.silo").read_text()
    lo0, hi0 = (float(re.search(rf"^variable {v} +equal (\S+)", deck, re.M).group(1)) for v in ("bx_lo", "bx_hi"))
    assert all(float(lo) <= lo0 + 1e-12 and float(hi) >= hi0 - 1e-12 for lo, hi in boxes)
    assert (last["x"] >= last.box[0, 0]).all() and (last["x"] <= last.box[0, 1]).all()


def live_liggghts_in(d: Path) -> list[int]:
    """Pids of LIGGGHTS, mpirun or orted processes (not zombies) working in directory d."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            cwd = os.readlink(proc / "cwd")
        except OSError:
            continue
        if state != "Z" and any(k in cmd for k in ("liggghts", "mpirun", "orted")) and cwd == str(d):
            pids.append(int(proc.name))
    return pids


# (ranks, signal to the runner alone): a SIGKILL of the runner must take LIGGGHTS with it
# (parent-death signal), Ctrl-C must stop it cleanly; with one rank LIGGGHTS writes to a
# block-buffered pipe unless forced to line-buffer, which broke resuming
# (np1-kill repeats np2-kill's path and np1-ctrl-c's rank count: make test-all runs it)
@pytest.mark.parametrize("np_,sig", [(2, signal.SIGKILL),
                                     pytest.param(1, signal.SIGKILL, marks=pytest.mark.exhaustive),
                                     (1, signal.SIGINT)],
                         ids=["np2-kill", "np1-kill", "np1-ctrl-c"])
def test_resume_after_kill(tiny_run, tmp_path, np_, sig):
    d = tmp_path / "killed"
    render(load_case(CASE), d)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # SIGINT back to its default in the runner: a test suite started in the background
    # (nohup ... &) inherits it ignored, and Python then never raises KeyboardInterrupt
    p = subprocess.Popen([sys.executable, "-m", "dem_cases.run", str(d), "--np", str(np_)], cwd=ROOT,
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # two drain restarts take about a minute on an idle machine; a loaded one can take
    # several times that, and a run that finished before the signal would test nothing
    deadline = time.time() + 900
    while time.time() < deadline:
        if len(list((d / "restart").glob("drain.*.restart"))) >= 2:
            break
        time.sleep(0.2)
    assert p.poll() is None, "the run ended before it could be interrupted"
    os.kill(p.pid, sig)                         # the runner only, as make or a shell would
    err = p.communicate(timeout=60)[1]
    if sig == signal.SIGINT:
        assert p.returncode == 130 and "resumes from the newest restart" in err
        assert "Traceback" not in err
    deadline = time.time() + 10                 # the ranks need a moment to notice
    while live_liggghts_in(d) and time.time() < deadline:
        time.sleep(0.2)
    assert live_liggghts_in(d) == []            # LIGGGHTS did not outlive its runner
    assert not (d / "dumps.done").exists()      # an interrupted run never looks complete
    Runner(d, np_=np_, quiet=True).run()
    assert (d / "dumps.done").is_file()
    assert not list(d.glob("restart_forced_*"))
    info = json.loads((d / "run.json").read_text())
    assert info["resumed_from"] is not None
    ref = sorted(p.name for p in (tiny_run / "dumps").glob("dump.*.bin"))
    got = sorted(p.name for p in (d / "dumps").glob("dump.*.bin"))
    assert got == ref                           # no frame lost, none duplicated
    s0 = info["resumed_from"]
    if np_ == 2:                                # same decomposition as the reference run
        for name in ref:
            if int(name.split(".")[1]) <= s0:   # frames before the restart: identical
                assert (tiny_run / "dumps" / name).read_bytes() == (d / "dumps" / name).read_bytes()
    # After the restart (and with another rank count, from the start) the trajectories
    # part bit by bit: LIGGGHTS rebuilds its neighbour lists in another order and a dense
    # granular flow amplifies round-off within a few milliseconds. What must carry over
    # is the flow: the grains left in the last frame agree to within 10 % of those
    # discharged after the restart (4 % measured; the discharge of a 7 D orifice
    # fluctuates by a few per cent over 0.4 s).
    end = last_name(ref)
    discharged = natoms(tiny_run, f"dump.{s0}.bin") - natoms(tiny_run, end)
    assert abs(natoms(d, end) - natoms(tiny_run, end)) <= 0.1 * discharged
    th = np.loadtxt(d / "thermo.txt")
    assert (np.diff(th[:, 0]) > 0).all()       # thermo history without repeats
    # the meter continued from its totals: every grain missing is counted (none lost)
    fill = json.loads((d / "fill.json").read_text())
    counted = th[:, 6] + th[:, 8]
    assert ((fill["atoms"] - th[:, 2]) <= counted).all() and (counted - (fill["atoms"] - th[:, 2])).max() <= 20


def last_name(names):
    return max(names, key=lambda n: int(n.split(".")[1]))


def natoms(run, name):
    import analysis.dumps as dm
    return next(dm.read_frames([str(run / "dumps" / name)])).natoms


def test_pipeline_on_ci_tiny(tiny_run):
    """Coarse-grain, fit and report the real run, as `make report` does."""
    d = tiny_run
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "analysis.coarse_grain", "--case", str(d / "case.json"),
                    "--dumps", str(d / "dumps" / "dump.*.bin"), "--outflow", str(d / "outflow.txt"),
                    "-o", str(d / "fields.h5")], check=True, cwd=ROOT, env=env)
    subprocess.run([sys.executable, "scripts/fit.py", str(d)], check=True, cwd=ROOT, env=env)
    subprocess.run([sys.executable, "scripts/report.py", str(d)], check=True, cwd=ROOT, env=env)
    fit = json.loads((d / "fit.json").read_text())
    case = json.loads((d / "case.json").read_text())["params"]
    D, b = case["grains"]["diameter"], case["geometry"]["orifice_opening"]
    # the solid flux through the rows and the meter measure one discharge: in ci-tiny
    # (12 D wide) the rows carry 0.88 of the metered flux, in ref-l30-b5 (30 D) 1.01-1.05,
    # and the report flags every row off by more than 2 %; the paper's PTV and scale
    # differed by 5-26 %. Here: within 20 %
    assert 0.8 < fit["Q_ratio"] < 1.2
    # Beverloo-type discharge Q = C g^1/2 (b - k D)^3/2 with C = 0.36, k = 1.6 fitted to
    # eight other runs of this harness (wider silos, other gaps and orifices); ci-tiny's
    # silo is only 12 D wide (Mankoc et al. 2007: the discharge depends on the width
    # below L = b + 30 D), so 30 % allows for that
    q_bev = 0.36 * math.sqrt(9.81) * (b - 1.6 * D) ** 1.5
    assert fit["Q_meter"] == pytest.approx(q_bev, rel=0.3)
    # settled, slightly polydisperse spheres between smooth walls 4 D apart
    assert 0.54 < fit["c0"] < 0.64
    # the kinematic constant of the literature is a few grain diameters (Nedderman &
    # Tuzun 1979: 2-3 D; Choi, Kudrolli & Bazant 2005: 1.3 D; the paper's lambda = 0.26
    # gives 1 D at B = 4 D); 0.5-5 D brackets all of them
    assert 0.5 * D < fit["K"] < 5 * D and fit["K_stderr"] < 0.3 * fit["K"]
    for f in ("index.html", "summary.json", "jmax.png", "W_profiles.png", "J_profiles.png"):
        assert (d / "report" / f).is_file()


def test_bottom_orifice_variant(tmp_path):
    """The centred bottom orifice (figure 1a): grains leave only through it, and Q (half the
    outflow per unit gap, (2.5)) from velocities agrees with the meter."""
    d = tmp_path / "bottom"
    render(load_case(ROOT / "dem_cases" / "cases" / "ci-tiny-bottom.toml"), d)
    Runner(d, np_=1, quiet=True).run()
    fill = json.loads((d / "fill.json").read_text())
    th = np.loadtxt(d / "thermo.txt")
    missing = fill["atoms"] - th[:, 2]
    counted = th[:, 6] + th[:, 8]
    assert (missing <= counted).all() and (counted - missing).max() <= 20
    assert counted[-1] > 0.2 * fill["atoms"]
    run = json.loads((d / "run.json").read_text())
    assert run["outflow_linearity_R2"] >= 0.99
    from analysis.coarse_grain import coarse_grain, load_case_info
    res = coarse_grain(load_case_info(d / "case.json"), str(d / "dumps" / "dump.*.bin"), d / "fields.h5",
                       quiet=True, outflow=d / "outflow.txt")
    # velocities and meter measure the same discharge (<= 20 %, as PTV and scale in the paper)
    assert 0.8 < res["attrs"]["Q_ratio"] < 1.2


def test_dump_estimate_matches_the_written_dumps(tiny_run):
    # the estimate (frames x mean grains x columns x 8 bytes) against the bytes written:
    # the grain count is estimated from the bulk solid fraction and assumed to fall
    # linearly with H, both good to about 10 % in a silo this small, so 25 % is allowed
    derived = json.loads((tiny_run / "case.json").read_text())["derived"]
    written = sum(p.stat().st_size for p in (tiny_run / "dumps").glob("dump.*.bin"))
    assert abs(written / derived["dump_bytes_estimate"] - 1) < 0.25
    frames = len(list((tiny_run / "dumps").glob("dump.*.bin")))
    assert abs(frames - derived["dump_frames"]) <= 1


def _rate_and_error(run_dir, blocks=4):
    """The metered outflow (kg/s) over the run's steady window and its standard error from
    the scatter of the rates of `blocks` consecutive parts of the window."""
    info = json.loads((run_dir / "run.json").read_text())
    out = np.loadtxt(run_dir / "outflow.txt")
    t0, t1 = info["steady_window_s"]
    sel = (out[:, 0] >= t0) & (out[:, 0] <= t1)
    t, m = out[sel, 0], out[sel, 2]
    rate = np.polyfit(t, m, 1)[0]
    parts = np.array_split(np.arange(len(t)), blocks)
    sub = [np.polyfit(t[p], m[p], 1)[0] for p in parts]
    return rate, np.std(sub, ddof=1) / math.sqrt(blocks)


def _grid_variant(d, grid):
    from dem_cases.case import parse_case
    text = CASE.read_text().replace("restart_interval = 0.1", f"restart_interval = 0.1\ngrid = \"{grid}\"")
    render(parse_case(text), d)
    return d


# two more ci-tiny runs (about 7 min): the cluster deck's X x Z grid changes rarely, so
# make test-all runs it, not make test
@pytest.mark.slow
@pytest.mark.exhaustive
def test_x_by_z_grids_match_one_and_two_ranks(tiny_run, tmp_path):
    """ci-tiny on a 2 x 2 and a 4 x 2 X x Z grid (ranks oversubscribed on this machine)
    against 1 rank and 2 X slabs: no grain lost at the sub-domain borders, the box top
    followed the bed down, and the same outflow within its statistical error.
    Byte-equality is not expected: another decomposition orders the pair forces
    differently, and a dense granular flow amplifies that round-off within milliseconds
    (see test_resume_after_kill); what must agree is the flow."""
    runs = {"1 rank": _grid_variant(tmp_path / "np1", "x"), "2x2": _grid_variant(tmp_path / "g22", "2x2"),
            "4x2": _grid_variant(tmp_path / "g42", "4x2")}
    for (name, d), np_ in zip(runs.items(), (1, 4, 8)):
        Runner(d, np_=np_, quiet=True).run()
    runs["2 X slabs"] = tiny_run
    rates = {name: _rate_and_error(d) for name, d in runs.items()}
    ref, ref_se = rates["1 rank"]
    for name, d in runs.items():
        info = json.loads((d / "run.json").read_text())
        fill = json.loads((d / "fill.json").read_text())
        th = np.loadtxt(d / "thermo.txt")
        # every grain missing from the silo was metered (the runner also stops a run that
        # loses one); counted grains are deleted at the next re-neighbouring (<= 20 here)
        missing = fill["atoms"] - th[:, 2]
        counted = th[:, 6] + th[:, 8]
        assert (missing <= counted).all() and (counted - missing).max() <= 20, name
        if name in ("2x2", "4x2"):
            assert info["grid"] == [int(n) for n in name.split("x")]
            # the bed fell by about 20 mm: the box top moved down at least three times
            assert info["grid_changes"] >= 3, name
        r, se = rates[name]
        # the same discharge within 3 combined standard errors of the block rates
        assert abs(r - ref) < 3 * math.hypot(se, ref_se), (name, r, ref, se, ref_se)
