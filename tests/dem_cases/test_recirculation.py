"""The recirculating drain (drain.recirculate): the case's rules, the deck it renders, and
one real LIGGGHTS run of ci-tiny-recirc, interrupted and resumed, checked against grain
conservation and a held surface, then coarse-grained and fitted."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dem_cases.case import CaseError, load_case, parse_case, recirculation_zone
from dem_cases.provenance import deck_physics_text
from dem_cases.render import deck_text, render
from dem_cases.run import RECIRC_COLS, THERMO_COLS, Runner

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "dem_cases" / "cases" / "ci-tiny-recirc.toml"
PLAIN = ROOT / "dem_cases" / "cases" / "ci-tiny.toml"


def _variant(**drain):
    """ci-tiny-recirc's text with its [drain] table replaced."""
    text = CASE.read_text().split("[drain]")[0]
    lines = "\n".join(f"{k} = {json.dumps(v)}" for k, v in drain.items())
    return text + "[drain]\n" + lines + "\n"


@pytest.mark.parametrize("drain,names", [
    (dict(duration=0.6, recirculate=True), "drain.recirculate_rate"),
    (dict(final_height=0.02, recirculate=True, recirculate_rate=0.0025), "drain.final_height"),
    (dict(duration=0.6, recirculate_rate=0.0025), "drain.recirculate_rate"),
    (dict(duration=0.6, recirculate=True, recirculate_rate=-1.0), "drain.recirculate_rate"),
    # the transient (0.4 L at the expected rate, ~0.13 s) leaves no steady window in 0.1 s
    (dict(duration=0.1, transient_widths=0.4, recirculate=True, recirculate_rate=0.0025), "drain.duration"),
])
def test_bad_recirculation_is_refused_by_name(drain, names):
    with pytest.raises(CaseError, match=names.replace(".", r"\.")):
        parse_case(_variant(**drain))


def test_reinsertion_above_the_walls_is_refused():
    text = CASE.read_text().replace("height = 0.055", "height = 0.044")
    with pytest.raises(CaseError, match=r"geometry\.height = 0\.044"):
        parse_case(text)


def test_deck_inserts_only_when_recirculating():
    rec, plain = load_case(CASE), load_case(PLAIN)
    deck = deck_physics_text(deck_text(rec))
    lines = [ln for ln in deck.splitlines() if "insert/rate/region" in ln]
    assert len(lines) == 1 and "massrate 0.0025" in lines[0]
    # the region lies inside the silo's width and gap, above the fill by 0.3 L + 2 D
    zlo, zhi = recirculation_zone(rec.params["geometry"], 0.001)
    region = next(ln for ln in deck.splitlines() if ln.startswith("region reins")).split()
    x0, x1, y0, y1, z0, z1 = map(float, region[3:9])
    assert -0.012 < x0 < x1 < 0.0 and 0.0 < y0 < y1 < 0.004
    assert (z0, z1) == pytest.approx((0.037 + 0.0036 + 0.002, 0.037 + 0.0036 + 0.006), rel=1e-9)
    assert (z0, z1) == pytest.approx((zlo, zhi), rel=1e-9)
    thermo = next(ln for ln in deck.splitlines() if ln.startswith("thermo_style") and "f_meter" in ln)
    assert len(thermo.split()) - 2 == len(THERMO_COLS) + len(RECIRC_COLS)
    # a plain drain's deck has neither, and its thermo columns are the plain ones
    pdeck = deck_physics_text(deck_text(plain))
    assert "insert/rate/region" not in pdeck and "reins" not in pdeck
    pthermo = next(ln for ln in pdeck.splitlines() if ln.startswith("thermo_style") and "f_meter" in ln)
    assert len(pthermo.split()) - 2 == len(THERMO_COLS)


@pytest.fixture(scope="module")
def recirc_run(tmp_path_factory):
    """ci-tiny-recirc at one rank, killed once two drain restarts exist and resumed."""
    d = tmp_path_factory.mktemp("ci-tiny-recirc")
    render(load_case(CASE), d)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "dem_cases.run", str(d), "--np", "1"], cwd=ROOT,
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((d / "restart").glob("drain.*.restart"))) < 2:
        time.sleep(0.2)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    time.sleep(2.0)   # the rank notices its runner's death
    Runner(d, np_=1, quiet=True).run()
    return d


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_recirculation_conserves_grains_and_holds_the_surface(recirc_run):
    d = recirc_run
    info = json.loads((d / "run.json").read_text())
    assert info["resumed_from"] is not None
    fill = json.loads((d / "fill.json").read_text())
    th = np.loadtxt(d / "thermo.txt")
    assert (np.diff(th[:, 0]) > 0).all()
    atoms, counted, inserted = th[:, 2], th[:, 6] + th[:, 8], th[:, 11]
    # conservation on every row, across the resume: the grains present are the fill's
    # plus those inserted minus those metered; metered grains are deleted at the next
    # re-neighbouring, so at most a few are counted but still present (the plain drain's
    # bound in test_liggghts)
    excess = atoms - (fill["atoms"] + inserted - counted)
    assert (excess >= 0).all() and excess.max() <= 20
    # the totals continued over the resume: never falling
    assert (np.diff(inserted) >= 0).all() and (np.diff(counted) >= 0).all()
    # grains do recirculate: more than a third of the fill passed through
    assert counted[-1] > fill["atoms"] / 3
    rec = info["recirculation"]
    # the set rate is Beverloo's estimate; the metered discharge of this orifice was 2.43 g/s:
    # within 15 % (Beverloo's C carries about that for b = 7 D)
    assert 0.85 < rec["inserted_over_metered"] < 1.15
    assert rec["inserted_count"] == int(inserted[-1])
    # the bed holds its height: the count stays within 10 % of the fill's over the steady
    # window (a 15 % rate mismatch over the 0.45 s window moves it by about 6 %)
    t = th[:, 1]
    w0, w1 = info["steady_window_s"]
    sel = (t >= w0) & (t <= w1)
    assert np.abs(atoms[sel] / fill["atoms"] - 1).max() < 0.10
    # the window opens once the metered grains equal 0.4 L of drawdown at the fill's packing
    case = json.loads((d / "case.json").read_text())
    v = case["derived"]["grain_volume_mean"]
    drawn = counted * v / (0.012 * 0.004 * fill["solid_fraction"])
    first = int(np.flatnonzero(t >= w0)[0])
    assert drawn[first] >= 0.4 * 0.012 and drawn[first - 1] < 0.4 * 0.012


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_recirculating_run_coarse_grains_and_fits(recirc_run):
    d = recirc_run
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "analysis.coarse_grain", "--case", str(d / "case.json"),
           "--dumps", str(d / "dumps" / "dump.*.bin"), "--outflow", str(d / "outflow.txt"),
           "-o", str(d / "fields.h5")]
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
    import h5py
    with h5py.File(d / "fields.h5") as f:
        at = dict(f.attrs)
        H = f["timeseries/H"][:]
    assert at["recirculating"] == 1
    # the held bed: the surface moves by less than 2 D over the steady frames, against the
    # 16 mm a plain drain of this outflow would draw down in them
    assert abs(at["Hdot"]) * 0.45 < 0.002
    assert np.ptp(H) < 0.004
    # mass balance of the steady flow: the flux through the rows and the meter measure one
    # discharge; the plain ci-tiny (12 D wide) rows carry 0.88 of the metered flux and its
    # pipeline test allows 20 % (test_liggghts.test_pipeline_on_ci_tiny): the same here
    assert 0.8 < at["Q"] / at["Q_meter"] < 1.2
    out = subprocess.run([sys.executable, "scripts/fit.py", str(d)], cwd=ROOT, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    fit = json.loads((d / "fit.json").read_text())
    assert "recirculating" in fit["avalanche"]["status"]
    out = subprocess.run([sys.executable, "scripts/report.py", str(d)], cwd=ROOT, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    # the deep-flow figures, and none of the layer's (its layer is not the paper's)
    figs = {p.name for p in (d / "report").glob("*.png")}
    assert {"jmax.png", "W_profiles.png", "J_profiles.png"} <= figs
    assert not figs & {"streamlines.png", "layer_speed.png", "q_k.png", "depth_surface.png"}
    assert "not compared" in (d / "report" / "index.html").read_text()
    # the kinematic constant within the literature's 0.5-5 D (the plain pipeline test's
    # bracket, with its sources there)
    assert 0.0005 < fit["K"] < 0.005 and fit["K_stderr"] < 0.3 * fit["K"]
