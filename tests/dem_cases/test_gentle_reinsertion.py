"""The gentle re-insertion (drain.reinsert = "gentle") and the pre-cut start
(geometry.precut_angle): the case's rules, the deck they render, and one real LIGGGHTS run
of a tiny pre-cut silo held at its height, checked against grain conservation, the held
count, the cut's angle and the landing of the re-inserted grains."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dem_cases.case import CaseError, parse_case
from dem_cases.provenance import deck_physics_text
from dem_cases.render import deck_text, gentle_columns, geometry, render
from dem_cases.run import Runner

TINY = """
[case]
name = "tiny-gentle"
description = "tiny side-orifice silo, gentle recirculation from a pre-cut start"
[geometry]
width = 0.012
gap = 0.004
height = 0.060
fill_height = 0.030
orifice_opening = 0.007
orifice_height = 0.003
orifice = "side"
precut_angle = 25.0
[grains]
diameter = 0.001
[numerics]
dump_interval = 0.02
restart_interval = 0.1
[drain]
duration = 0.5
transient_widths = 0.4
recirculate = true
reinsert = "gentle"
"""


def test_gentle_needs_recirculation_and_precut_needs_room():
    with pytest.raises(CaseError, match=r"drain\.reinsert"):
        parse_case(TINY.replace("recirculate = true\n", ""))
    # 40 deg over 12 mm adds 5 mm + 2 D above the fill: no room under a 36 mm wall
    with pytest.raises(CaseError, match=r"geometry\.(height|precut_angle)"):
        parse_case(TINY.replace("height = 0.060", "height = 0.036").replace("precut_angle = 25.0", "precut_angle = 40.0"))
    with pytest.raises(CaseError, match=r"geometry\.precut_angle"):
        parse_case(TINY.replace('orifice = "side"', 'orifice = "bottom"\norifice_height = 0.0')
                   .replace("orifice_height = 0.003\n", ""))


def test_deck_of_a_gentle_case():
    """The rain's fix is absent; one slab per column spans the width; the pre-cut deletes
    above a plane through (-L/2, H) at the angle; every insertion draws a new prime seed."""
    case = parse_case(TINY)
    deck = deck_physics_text(deck_text(case))
    assert "insert/rate/region" not in deck
    cols = gentle_columns(case, geometry(case))
    assert cols[0][0] == pytest.approx(-0.012) and cols[-1][1] == pytest.approx(0.0)
    assert len(cols) == 4                                   # 12 mm / 3 D
    assert deck.count("region gslab") >= 2 * len(cols)
    plane = next(ln for ln in deck.splitlines() if "region precut plane" in ln)
    nums = [float(v) for v in plane.split("plane")[1].split()[:6]]
    assert nums[0] == pytest.approx(-0.006) and nums[2] == pytest.approx(0.030)
    assert math.degrees(math.atan2(nums[3], nums[5])) == pytest.approx(25.0, abs=1e-6)
    seeds = deck.split("variable gseed index")[1].split("label")[0].replace("&", " ").split()
    seeds = [int(s) for s in seeds if s.isdigit()]
    assert len(set(seeds)) == len(seeds) > case.derived["drain_steps"] // 4000
    assert all(all(s % k for k in range(2, int(s ** 0.5) + 1)) for s in seeds[:20])
    # a flat case renders the same drain as before: no gentle loop, no cut
    flat = deck_physics_text(deck_text(parse_case(TINY.replace('reinsert = "gentle"\n', "reinsert = \"rain\"\nrecirculate_rate = 0.0025\n")
                                                  .replace("precut_angle = 25.0\n", ""))))
    assert "gentle_chunk" not in flat and "precut" not in flat


@pytest.fixture(scope="module")
def gentle_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("gentle") / "tiny-gentle"
    case = parse_case(TINY)
    render(case, d)
    Runner(d, np_=1, quiet=True).run()
    return d


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_gentle_run_holds_the_count_and_conserves_grains(gentle_run):
    d = gentle_run
    fill = json.loads((d / "fill.json").read_text())
    th = np.loadtxt(d / "thermo.txt")
    atoms, counted, inserted = th[:, 2], th[:, 6] + th[:, 8], th[:, 11]
    # conservation on every row (metered grains deleted at the next re-neighbouring: a few)
    excess = atoms - (fill["atoms"] + inserted - counted)
    assert (excess >= 0).all() and excess.max() <= 20
    # the count feedback: never above the fill's count, and below it by at most two
    # insertion intervals' discharge (the discharge per 0.02 s is about 40 grains here)
    case = json.loads((d / "case.json").read_text())
    per_interval = counted[-1] / (th[-1, 1] - th[0, 1]) * case["params"]["drain"]["reinsert_interval"]
    late = th[:, 1] > th[0, 1] + 0.1
    assert atoms.max() <= fill["atoms"]
    assert (fill["atoms"] - atoms[late]).max() <= 2 * per_interval + 5
    assert inserted[-1] >= counted[-1] - 2 * per_interval


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_precut_fill_has_the_cut_angle(gentle_run):
    """The settled, cut bed's surface (column tops of 2 D) falls towards the orifice at the
    cut's 25 deg within 4 deg (grains of 1 D on a 12 D wide silo: the tops scatter by
    about D/2, i.e. 4 deg over the width), and its mean height is the case's H within 2 D."""
    from analysis.dumps import read_frames
    fr = next(read_frames(gentle_run / "dumps" / "filled.txt"))
    x, z, r = fr["x"], fr["z"], fr["radius"]
    edges = np.arange(-0.012, 1e-9, 0.002)
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    top = np.full(len(edges) - 1, -np.inf)
    np.maximum.at(top, idx, z + r)
    xc = 0.5 * (edges[1:] + edges[:-1])
    slope = np.polyfit(xc[1:-1], top[1:-1], 1)[0]
    assert math.degrees(math.atan(-slope)) == pytest.approx(25.0, abs=4.0)
    assert json.loads((gentle_run / "fill.json").read_text())["fill_height"] == pytest.approx(0.030, abs=0.002)


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_reinserted_grains_land_gently(gentle_run):
    """No grain moves down faster than one released at rest from the slab's top could
    (gap 0.5 D + 2.5 dmax of slab + the 3 D column's tilt at 35 deg: at most about 5 mm,
    0.31 m/s) anywhere above the bed's interior, far from the orifice's jet: the rain's
    grains arrive at about 0.7 m/s."""
    from analysis.dumps import read_frames
    frames = sorted((gentle_run / "dumps").glob("dump.*.bin"), key=lambda p: int(p.name.split(".")[1]))
    vmax = 0.0
    for f in frames[len(frames) // 2:]:
        fr = next(read_frames(f))
        away = (fr["x"] < -0.006) & (fr["z"] > 0.015)      # the far half, above the jet
        vmax = max(vmax, float(-fr["vz"][away].min()))
    assert vmax < math.sqrt(2 * 9.81 * 0.005) * 1.1
