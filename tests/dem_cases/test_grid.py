"""The drain's processor grid (numerics.grid): how it is chosen, that it never enters the
physics hash, the pre-cut walls it needs, and that a live run's deck is never rewritten.
The real runs on 2 x 2 and 4 x 2 grids are in test_liggghts.py."""
import fcntl
import re
from pathlib import Path

import pytest

from dem_cases.case import CaseError, load_case, parse_case, processor_grid
from dem_cases.provenance import LAYOUT_MARK, deck_physics_text, physics_hash
from dem_cases.render import DeckError, deck_text, grid_walls, render

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "dem_cases" / "cases" / "ci-tiny.toml"


def _with_grid(grid):
    return parse_case(CASE.read_text().replace("restart_interval = 0.1",
                                               f"restart_interval = 0.1\ngrid = \"{grid}\""))


def test_grid_choice():
    p = load_case(CASE).params
    # up to two ranks the deck's X slabs (balanced by its recentring), whatever "auto" says
    assert processor_grid(p, 1) == (1, 1) and processor_grid(p, 2) == (2, 1)
    # beyond, the squarest cells: ci-tiny's bed is 12 mm wide and 40 mm deep, so 4 ranks
    # give 1 x 4 (cells 12 x 10 mm) and 8 give 2 x 4 (6 x 10 mm), not 8 thin slabs
    assert processor_grid(p, 4) == (1, 4) and processor_grid(p, 8) == (2, 4)
    assert processor_grid(_with_grid("x").params, 8) == (8, 1)
    assert processor_grid(_with_grid("4x2").params, 8) == (4, 2)
    with pytest.raises(CaseError, match=r"numerics\.grid = '4x2'.*NP = 6"):
        processor_grid(_with_grid("4x2").params, 6)


@pytest.mark.parametrize("bad", ["4x", "2 x 2", "0x4", "xz", "auto2"])
def test_bad_grid_is_refused_by_name(bad):
    with pytest.raises(CaseError, match=r"numerics\.grid"):
        _with_grid(bad)


def test_layout_lines_are_not_physics(tmp_path):
    case = load_case(CASE)
    deck = deck_text(case)
    layout = [ln for ln in deck.splitlines() if ln.rstrip().endswith(LAYOUT_MARK)]
    # the grid's commands are all marked: the processors line, the box moves, the walls
    assert any(ln.startswith("if \"${pz} > 1\" then \"processors") for ln in layout)
    assert any(ln.startswith("change_box all z final") for ln in layout)
    physics = deck_physics_text(deck)
    assert "grid_" not in physics and "${pz}" not in physics
    # a deck that differs only in its layout lines has the same hash; one in a physics
    # line does not
    render(case, tmp_path / "a")
    h = physics_hash(tmp_path / "a")
    d = tmp_path / "a" / "in.silo"
    moved = deck.replace("variable grid_dz equal", "variable grid_dz   equal 0.5*2*")
    assert moved != deck
    d.write_text(moved)
    assert physics_hash(tmp_path / "a") == h
    rougher = deck.replace("variable mu_gg      equal 0.5", "variable mu_gg      equal 0.4")
    assert rougher != deck
    d.write_text(rougher)
    assert physics_hash(tmp_path / "a") != h


def test_pre_cut_walls_step_down_and_keep_the_orifice(tmp_path):
    case = load_case(CASE)
    render(case, tmp_path)
    g = grid_walls(case)
    walls = sorted((tmp_path / "meshes" / "grid").glob("wall.*.stl"), key=lambda p: int(p.name.split(".")[1]))
    assert len(walls) == g["grid_k_max"] + 1 >= 2
    # wall.0 is the full wall of meshes/wall.stl
    assert walls[0].read_text() == (tmp_path / "meshes" / "wall.stl").read_text()
    L, D, b = 0.012, 0.001, 0.007
    for k, w in enumerate(walls):
        zs = [float(m.group(1)) for m in re.finditer(r"vertex \S+ \S+ (\S+)", w.read_text())]
        # the top steps down by 0.1 L; the lowest still clears the orifice and the meter
        # (b + 3 D) by the margin 0.25 L + 2 D
        assert max(zs) == pytest.approx(0.055 - k * 0.1 * L, abs=1e-12)
        assert max(zs) >= b + 3 * D + 0.25 * L + 2 * D - 1e-12


def test_a_live_runs_deck_is_not_rewritten(tmp_path):
    case = load_case(CASE)
    render(case, tmp_path)
    before = (tmp_path / "in.silo").read_text()
    with open(tmp_path / "run.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)   # as dem_cases.run.RunLock holds it
        with pytest.raises(DeckError, match="a run is live"):
            render(case, tmp_path)
    assert (tmp_path / "in.silo").read_text() == before
    render(case, tmp_path)   # released: rendering works again
