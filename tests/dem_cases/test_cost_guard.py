"""silo-run prices a case before the DEM starts and refuses one above MAX_WALL_HOURS on its
ranks (or whose dumps exceed the free disk) unless told yes: one line, no traceback, no
LIGGGHTS started. A cheap case passes the same check, so it comes out both ways."""
import subprocess
import sys
from pathlib import Path

import pytest

from dem_cases.case import cost_estimate, load_case
from dem_cases.render import render
from dem_cases.run import MAX_WALL_HOURS, Runner, RunError

ROOT = Path(__file__).resolve().parents[2]


def _rendered(tmp_path, name):
    d = tmp_path / name
    render(load_case(ROOT / "dem_cases" / "cases" / f"{name}.toml"), d)
    return d


def test_an_expensive_case_is_refused_unless_confirmed(tmp_path, capsys):
    d = _rendered(tmp_path, "paper-run5")
    hours = cost_estimate(load_case(ROOT / "dem_cases" / "cases" / "paper-run5.toml").derived, 1)["wall_time_s"] / 3600
    assert hours > MAX_WALL_HOURS          # the Table 1 run at the paper's size, on one rank
    with pytest.raises(RunError, match=r"not started: the estimate is .* h on 1 rank\(s\).*CONFIRM=1"):
        Runner(d, np_=1, quiet=True, confirmed=False).check_cost()
    Runner(d, np_=1, quiet=False, confirmed=True).check_cost()    # warned, not refused
    assert "going ahead (confirmed)" in capsys.readouterr().out
    assert not (d / "log.fill").exists()


def test_a_cheap_case_passes_the_same_check(tmp_path):
    d = _rendered(tmp_path, "ci-tiny")
    Runner(d, np_=1, quiet=True, confirmed=False).check_cost()


def test_the_command_line_refuses_in_one_line(tmp_path):
    d = _rendered(tmp_path, "paper-run5")
    r = subprocess.run([sys.executable, "-m", "dem_cases.run", str(d), "--np", "1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    out = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert out[-1].startswith("error: paper-run5: not started") and not (d / "log.fill").exists()
