"""The tiny mu(I) calibration through the real liggghts binary."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.dem, pytest.mark.skipif(shutil.which("liggghts") is None,
                                                  reason="liggghts not installed (make deps)")]


def test_tiny_calibration(tmp_path):
    out = tmp_path / "cal"
    subprocess.run([sys.executable, "scripts/calibrate.py", "dem_cases/calibration/glass-tiny.toml",
                    "-o", str(out), "--jobs", "2"], check=True, cwd=ROOT)
    cal = json.loads((out / "calibration.json").read_text())
    flowing = [p for p in cal["inclinations"] if p["flowing"]]
    assert len(flowing) >= 3
    for p in flowing:
        # steady, fully developed flow: the momentum balance fixes mu = tan(theta); the
        # tiny layer's bulk average carries a few standard errors of noise
        assert abs(p["mu"] - math.tan(math.radians(p["theta_deg"]))) < max(4 * p["mu_se"], 0.03)
        # the normal stress carries the weight of the grains above (within the noise of
        # the short sample, 35 %)
        assert p["P_vs_weight_max_rel"] < 0.35
        assert 0.5 < p["phi"] < 0.65
    # the fit says which points it used: steady shear-cell points only when 3 are steady
    # (the tiny runs are too short to be), else a fallback named as such
    steady_shear = [p for p in cal["shear_cell"] if p["steady"]]
    assert cal["fit_points"].startswith("steady shear") == (len(steady_shear) >= 3)
    assert cal["chi"] > 0 and cal["mu_2"] > cal["mu_s"] > 0.2
    # grains sliding on the wall plane: tangential / normal force is the contact's Coulomb
    # coefficient (1 %: a few contacts roll instead of sliding)
    assert cal["mu_w_sliding"] == pytest.approx(cal["mu_w_contact"], rel=0.01)
    # the shear cell: the plates carry the imposed load (the lid's momentum balance over
    # the sample; 10 %: the tiny sample's lid still oscillates), and mu lies between the
    # static friction of such packings and the contact friction plus dilatancy
    assert len(cal["shear_cell"]) == 3
    for p in cal["shear_cell"]:
        assert p["P"] == pytest.approx(p["P_imposed"], rel=0.10)
        assert 0.25 < p["mu"] < 0.8 and p["I"] > 0
    # the confined chute: each contact obeys |F_t| <= mu_c F_n, so do the sums; the part
    # along the flow is at most the whole tangential force
    (w,) = cal["mu_w_confined"]
    assert 0 < w["mu_along"] <= w["mu_tangential"] <= w["mu_w_contact"] * (1 + 1e-6)
    assert 0 <= w["sliding_fraction"] <= 1
    assert cal["mu_w"] == w["mu_along"]
    assert (out / "wall_friction.png").is_file()
    assert (out / "mu_I.png").is_file() and (out / "profiles.png").is_file()


def test_tiny_material_search_reaches_liggghts_and_rolling_resistance_acts(tmp_path):
    """glass-tiny-search: the shear cell at I = 0.2 without and with a rolling resistance
    of 0.3 (LIGGGHTS's cdt model). The keywords reach LIGGGHTS (its log echoes them and
    the run completes), both points are kept in the record, and the resistance raises mu:
    rolling resistance opposes the grains' rolling, the cheap way to shear a packing, so
    the same I needs more shear stress (about +0.15 here against errors of 0.02-0.03; the
    test asks for three combined standard errors)."""
    out = tmp_path / "search"
    subprocess.run([sys.executable, "scripts/calibrate.py", "dem_cases/calibration/glass-tiny-search.toml",
                    "-o", str(out), "--jobs", "2", "--search-only"], check=True, cwd=ROOT)
    rec = json.loads((out / "search.json").read_text())
    assert [p["contact"] for p in rec["points"]] == [{"rolling_friction": 0.0}, {"rolling_friction": 0.3}]
    assert rec["status"] == "max_points reached" and rec["spec"]["parameters"] == ["rolling_friction"]
    log = (out / "search" / "p_rolling_friction0.3000" / "shear_I0.2000" / "log.shear").read_text()
    assert "rolling_friction cdt" in log and "coefficientRollingFriction" in log
    none = (out / "search" / "p_rolling_friction0.0000" / "shear_I0.2000" / "log.shear").read_text()
    assert "rolling_friction cdt" not in none
    (mu0,), (mu3,) = (p["mu"] for p in rec["points"])
    (se0,), (se3,) = (p["mu_se"] for p in rec["points"])
    assert mu3 - mu0 > 3 * math.hypot(se0, se3)
    # the departures are from the paper's law at the measured I
    from analysis.material_search import target_mu
    for p in rec["points"]:
        assert p["departure"][0] == pytest.approx(p["mu"][0] - float(target_mu(p["I"][0])), abs=1e-12)
