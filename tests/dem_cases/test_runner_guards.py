"""The runner's guards: lost grains, jams, LIGGGHTS errors, bad arguments."""
import os
import shutil

import pytest

from dem_cases.case import load_case
from dem_cases.render import render
from dem_cases.run import Runner, RunError
from tests.dem_cases.test_liggghts import CASE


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
