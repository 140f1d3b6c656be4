"""The runner's guards: lost grains, jams, LIGGGHTS errors, bad arguments."""
import math
import os
import shutil

import pytest

from dem_cases import chute
from dem_cases.case import CaseError, load_case
from dem_cases.render import render
from dem_cases.run import Runner, RunError
from tests.dem_cases.test_liggghts import CASE, ROOT


@pytest.fixture
def runner(tmp_path):
    render(load_case(CASE), tmp_path)
    r = Runner(tmp_path, np_=1, quiet=True)
    r._fill = {"atoms": 1000, "time": 0.2}
    r._rows = []
    return r


def row(step, t, atoms, counted):
    # step time atoms ke rke meter_mass meter_count catch_mass catch_count zmax cpu
    return [step, t, atoms, 0, 0, 0, counted, 0, 0, 0.03, 0]


def test_grains_lost_elsewhere_stop_the_run(runner):
    runner._check_row(row(10, 0.25, 990, 10))          # 10 gone, 10 metered: fine
    with pytest.raises(RunError, match="5 grains left the silo other than through the orifice"):
        runner._check_row(row(20, 0.26, 985, 10))


def test_jam_stops_the_run(runner):
    window = runner.params["numerics"]["jam_window"]
    with pytest.raises(RunError, match="jam: no grain left through the orifice"):
        for i in range(100):
            r = row(i, 0.2 + 0.01 * i, 990, 10)            # nothing leaves any more
            runner._check_row(r)
            runner._rows.append(r)
    # raised once a whole window has passed without outflow, not before
    assert len(runner._rows) >= int(window / 0.01)
    assert len(runner._rows) <= int(window / 0.01) + 2


def test_bad_np(tmp_path):
    render(load_case(CASE), tmp_path)
    with pytest.raises(RunError, match="np = 0: allowed range is"):
        Runner(tmp_path, np_=0)


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed")
def test_liggghts_error_is_reported(tmp_path):
    render(load_case(CASE), tmp_path)
    deck = (tmp_path / "in.silo").read_text().replace("pair_style     gran model hertz",
                                                      "pair_style     gran model nosuchmodel")
    (tmp_path / "in.silo").write_text(deck)
    with pytest.raises(RunError, match="LIGGGHTS"):
        Runner(tmp_path, np_=1, quiet=True).run()
    assert not (tmp_path / "dumps.done").exists()
    assert not (tmp_path / "fill.json").exists()


def test_undecodable_output_does_not_hide_the_error(tmp_path, monkeypatch):
    """After an error LIGGGHTS 3.8 may print stray bytes that are not UTF-8; the runner
    still reports the LIGGGHTS error (and not a decoding failure)."""
    import stat
    import dem_cases.run as run_mod
    fake = tmp_path / "bin" / "liggghts"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\nprintf 'ERROR: Illegal pair_style command\\n\\376\\315\\273[\\005\\n'\nexit 1\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake.parent}:{os.environ['PATH']}")
    monkeypatch.delenv("SILO_MPIRUN", raising=False)
    render(load_case(CASE), tmp_path / "run")
    with pytest.raises(run_mod.RunError, match="Illegal pair_style"):
        Runner(tmp_path / "run", np_=1, quiet=True).run()
    assert not (tmp_path / "run" / "fill.json").exists()


def test_resume_point_needs_the_thermo_row(tmp_path):
    """A restart written just before a kill has no thermo row yet (LIGGGHTS prints the row
    after writing the restart): resuming must go back to the newest restart with a row."""
    from dem_cases.run import resume_point
    r = [tmp_path / f"drain.{s}.restart" for s in (1000, 2000, 3000)]
    assert resume_point(r, [900, 1000, 1500, 2000, 2500]) == (r[1], 1)
    assert resume_point(r, [1000, 2000, 3000.0]) == (r[2], 0)
    assert resume_point(r, [500]) == (None, 3)
    assert resume_point([], [1000]) == (None, 0)


def fake_liggghts(tmp_path, monkeypatch, script: str):
    import stat
    fake = tmp_path / "bin" / "liggghts"
    fake.parent.mkdir(exist_ok=True)
    fake.write_text("#!/bin/sh\n" + script)
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake.parent}:{os.environ['PATH']}")
    monkeypatch.delenv("SILO_MPIRUN", raising=False)


def test_resume_refuses_a_zero_meter_offset(tmp_path, monkeypatch):
    """A resumed drain whose first thermo row has no recorded counterpart stops with a
    message instead of restarting the meter from zero (which reported hundreds of grains
    'lost' on every retry)."""
    fake_liggghts(tmp_path, monkeypatch,
                  "echo '5000 0.1 900 0 0 0 0 0 0 0.03 0'\necho 'SILO-DRAINED step 5000'\n")
    render(load_case(CASE), tmp_path / "run")
    r = Runner(tmp_path / "run", np_=1, quiet=True)
    r._fill, r._rows, r._n_stop, r._resumed, r._meter_offset = {"atoms": 1000, "time": 0.0}, [], 0, True, None
    r._thermo_file = open(tmp_path / "thermo.txt", "w")

    class Lock:
        def fileno(self):
            return r._thermo_file.fileno()
    r._lock = Lock()
    with pytest.raises(RunError, match="no recorded thermo row at step 5000, so the meter's totals cannot be continued"):
        r._liggghts({"stage": 2}, "log.drain.x", total_steps=10000, stage="drain", first_step=4000)


def test_a_second_run_in_the_same_directory_is_refused(tmp_path):
    from dem_cases.run import RunLock
    render(load_case(CASE), tmp_path)
    with RunLock(tmp_path):
        with pytest.raises(RunError, match="another run is live in .*runner pid"):
            with RunLock(tmp_path, grace=0.5):
                pass


def test_read_only_run_directory_gives_a_message(tmp_path, monkeypatch):
    import dem_cases.run as run_mod
    render(load_case(CASE), tmp_path)
    if os.geteuid() == 0:
        # root writes anywhere: make the first write in the run directory fail as it
        # would for a user without write permission
        def refuse(self):
            raise PermissionError(13, "Permission denied", str(self.path))
        monkeypatch.setattr(run_mod.RunLock, "__enter__", refuse)
    else:
        os.chmod(tmp_path, 0o555)
    try:
        with pytest.raises(RunError, match=r"cannot write in the run directory .*Permission denied .*run\.lock"):
            Runner(tmp_path, np_=1, quiet=True).run()
    finally:
        os.chmod(tmp_path, 0o755)


def test_chute_runs_are_reused_only_for_the_same_deck(tmp_path):
    """chute.done records the deck's hash: a changed material (another deck) is rerun,
    and the wall time survives a re-render of the same deck."""
    import json
    from dataclasses import replace
    from dem_cases import chute
    info = chute.load_calibration(ROOT / "dem_cases" / "calibration" / "glass-tiny.toml")
    d = tmp_path / "theta"
    chute.render_chute(info, 23.0, d)
    (d / "chute.done").write_text(json.dumps({"deck_sha": chute.deck_sha(d / "in.chute"), "wall_time": 12.5}))
    chute.render_chute(info, 23.0, d)                   # same deck: still done
    assert chute.chute_done(d)["wall_time"] == 12.5
    case = info["case"]
    softer = {**case.params, "contact": {**case.params["contact"], "friction": 0.3}}
    chute.render_chute({**info, "case": replace(case, params=softer)}, 23.0, d)
    assert chute.chute_done(d) is None                  # another material: rerun


def test_wall_slide_reports_its_own_inclination(tmp_path):
    import json
    from dem_cases import chute
    info = chute.load_calibration(ROOT / "dem_cases" / "calibration" / "glass-tiny.toml")
    chute.render_wallslide(info, tmp_path, theta=17.5)
    assert json.loads((tmp_path / "wallslide.json").read_text())["theta_deg"] == 17.5
    deck = (tmp_path / "in.wallslide").read_text()
    assert "theta = 17.5 deg" in deck
    gx = float(next(ln.split()[3] for ln in deck.splitlines() if ln.startswith("variable gx")))
    assert gx == pytest.approx(math.sin(math.radians(17.5)), rel=1e-7)


def test_calibration_tables_are_checked(tmp_path):
    """Bad [shear] and [confined] values are refused with the key, the value and the range."""
    base = (ROOT / "dem_cases" / "calibration" / "glass-tiny.toml").read_text()
    for old, new, msg in (("inertia = [0.1, 0.2, 0.4]", "inertia = [0.1, 5.0]", r"shear.inertia .* \[0.001, 2\]"),
                          ("gap = 8.0", "gap = 3.0", "gap = 3.0"),
                          ("pressure = 100.0", "pressure = -1.0", "shear.pressure = -1.0"),
                          ("gaps = [5.0]", "gaps = [1.0]", r"confined.gaps .* \[2, 30\]"),
                          ("inclination = 30.0", "inclination = 70.0", r"confined.inclination = 70.0")):
        assert old in base
        f = tmp_path / "bad.toml"
        f.write_text(base.replace(old, new))
        with pytest.raises(CaseError, match=msg):
            chute.load_calibration(f)
    f.write_text(base + "\n[extra]\nx = 1\n")
    with pytest.raises(CaseError, match="optional tables"):
        chute.load_calibration(f)
