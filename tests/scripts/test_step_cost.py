"""The step-cost breakdown's log parser and case editing (scripts/step_cost.py), on a
LIGGGHTS log written here with known numbers."""
import pytest

from dem_cases.case import parse_case
from scripts.step_cost import log_breakdown, with_modulus

LOG = """LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled 2021)
run 40600 upto
Loop time of 2.0 on 1 procs for 1000 steps with 2000 atoms, finish time x
Pair  time (%) = 1.5 (75)
Neigh time (%) = 0.1 (5)
Comm  time (%) = 0.0 (0)
Outpt time (%) = 0.1 (5)
Other time (%) = 0.3 (15)
Ave neighs/atom = 5.0
Neighbor list builds = 10
run 43600 upto
Loop time of 5.0 on 1 procs for 3000 steps with 1000 atoms, finish time x
Pair  time (%) = 3.0 (60)
Neigh time (%) = 0.5 (10)
Comm  time (%) = 0.0 (0)
Outpt time (%) = 0.5 (10)
Other time (%) = 1.0 (20)
Ave neighs/atom = 4.0
Neighbor list builds = 30
"""


def test_log_breakdown_sums_the_runs():
    b = log_breakdown(LOG)
    assert b["steps"] == 4000 and b["wall_s"] == pytest.approx(7.0)
    assert b["pair_s"] == pytest.approx(4.5) and b["neigh_s"] == pytest.approx(0.6)
    assert b["other_s"] == pytest.approx(1.3) and b["outpt_s"] == pytest.approx(0.6)
    assert b["neighbour_builds"] == 40 and b["neighbours_per_grain"] == pytest.approx(4.5)
    # grains per step weighted by the steps: (1000 x 2000 + 3000 x 1000) / 4000
    assert b["grains_mean"] == pytest.approx(1250.0)


def test_log_without_a_run_is_refused():
    with pytest.raises(ValueError, match="Loop time"):
        log_breakdown("LIGGGHTS (Version 3.8.0)\n")


def test_with_modulus_reaches_the_case():
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    text = (root / "dem_cases" / "cases" / "ci-tiny.toml").read_text()   # no [contact] table
    assert parse_case(with_modulus(text, 6.25e6)).params["contact"]["youngs_modulus"] == 6.25e6
    again = with_modulus(with_modulus(text, 6.25e6), 1e7)
    assert parse_case(again).params["contact"]["youngs_modulus"] == 1e7
