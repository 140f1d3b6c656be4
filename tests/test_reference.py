"""The reference campaign's report rebuilds from the committed compact outputs alone, and
each committed case is self-consistent (what `make reference` relies on)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = sorted(p.parent for p in (ROOT / "reference").glob("*/fit.json"))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """The reference campaign's report built once from the committed cases."""
    if not CASES:
        pytest.skip("no reference case committed")
    out = tmp_path_factory.mktemp("campaign") / "rep"
    subprocess.run([sys.executable, "scripts/campaign.py", *map(str, CASES), "-o", str(out)],
                   check=True, cwd=ROOT, capture_output=True)
    return out


def test_reference_report_rebuilds_from_committed_outputs(campaign):
    tmp_path = campaign.parent
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    # the campaign is of the draining runs; a recirculating one is named on the page and
    # compared with its draining peers in docs/results.md
    from analysis.ladder import shipped_material
    params = {c: json.loads((c / "case.json").read_text())["params"] for c in CASES}
    recirc = [c for c in CASES if params[c]["drain"].get("recirculate")]
    # and of one material: a run in another is set beside its shipped peer there too
    other = [c for c in CASES if not shipped_material(params[c])]
    assert s["runs"] == [json.loads((c / "fit.json").read_text())["case"] for c in CASES
                         if c not in recirc and c not in other]
    page = (tmp_path / "rep" / "index.html").read_text()
    assert all(c.name in page for c in recirc + other)
    # the Table 1 analogue lists every committed run, those left out of the fits included
    assert [r["case"].split(" (")[0] for r in s["table"]] == [c.name for c in CASES]


def test_campaign_table1_gives_the_results_pages_discharge_ratios(campaign):
    """The campaign's Table 1 analogue against answers computed here by other means: the
    paper's Beverloo fit must satisfy its own normal equations on table1.csv, each run's
    Q meter / Beverloo must be Q_meter over that law written out by hand, camera / meter
    must be camera / gap times the gap average's discharge over the meter, and the same
    ratios must stand in docs/results.md (written by scripts/results_page.py)."""
    import numpy as np

    from dem_cases.paper import table1
    s = json.loads((campaign / "summary.json").read_text())
    pb = s["paper_beverloo"]
    C, k = pb["C"], pb["k"]
    t = table1()
    b = np.array([r["b_mm"] for r in t]) * 1e-3
    D = np.array([r["D_mm"] for r in t]) * 1e-3
    Q = np.array([r["Q_mm2_s"] for r in t]) * 1e-6
    g = 9.81
    u = b - k * D
    res = Q - C * np.sqrt(g) * u ** 1.5
    # least squares: the residuals are orthogonal to dQ/dC and dQ/dk. Each product is
    # compared with |res| |dQ| (the size it would have with no fit); 1e-5 of it is far
    # below what any other (C, k) gives and above curve_fit's default convergence
    dC, dk = np.sqrt(g) * u ** 1.5, -1.5 * C * np.sqrt(g) * D * u ** 0.5
    for d in (dC, dk):
        assert abs(res @ d) < 1e-5 * np.linalg.norm(res) * np.linalg.norm(d)
    results = (ROOT / "docs" / "results.md").read_text()
    for row, case in zip(s["table"], CASES):
        fit = json.loads((case / "fit.json").read_text())
        by_hand = fit["Q_meter"] / (C * np.sqrt(g) * (fit["b"] - k * fit["D"]) ** 1.5)
        # the same arithmetic in another order: equal to rounding (1e-12)
        assert row["Q_meter_over_beverloo"] == pytest.approx(by_hand, rel=1e-12)
        assert row["Q_meter_over_beverloo_se"] > 0
        if row["camera_over_gap"] is not None:
            assert row["camera_over_meter"] == pytest.approx(
                row["camera_over_gap"] * fit["Q_velocities"] / fit["Q_meter"], rel=1e-12)
            # the front layer moves slower than the gap average (wall friction): at most
            # 1, with 0.02 for the rows' noise; and its deficit stays within the paper's
            # largest camera deficit (camera / scale down to 0.735 in table1.csv)
            assert pb["camera_over_scale"][0] - 0.05 < row["camera_over_gap"] <= 1.02
        # the results page prints the same ratio to two decimals in its Table 1 analogue
        cell = f"{row['Q_meter_over_beverloo']:.2f} ± {row['Q_meter_over_beverloo_se']:.2f}"
        assert any(x.startswith(f"| {case.name} |") and f"| {cell} |" in x for x in results.splitlines()), \
            (case.name, cell)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_reference_case_is_complete_and_consistent(case):
    import h5py
    for f in ("case.json", "fields.h5", "fit.json", "run.json", "fill.json", "PROVENANCE.md",
              "report/index.html", "report/local_K.png"):
        assert (case / f).is_file(), f
    fit = json.loads((case / "fit.json").read_text())
    params = json.loads((case / "case.json").read_text())["params"]
    assert fit["case"] == case.name == params["case"]["name"]
    with h5py.File(case / "fields.h5") as f:
        # the fit is of these fields: same discharge, same case
        assert f.attrs["case"] == case.name
        assert fit["Q"] == pytest.approx(float(f.attrs["Q"]), rel=1e-12)
        assert not str(f.attrs["harness_version"]).endswith("-dirty")
    assert not str(fit.get("fit_harness_version", "")).endswith("-dirty")
    # the committed run is not a partial one: the meter's outflow was steady
    assert json.loads((case / "run.json").read_text())["outflow_linearity_R2"] > 0.99


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_planned_deep_rows_match_the_measured_ones(case):
    # the planning rule for the highest usable deep row (dem_cases.case.derive: 0.6 L
    # below the surface height a quarter into the steady window, read off the first runs)
    # against what each committed run measured: the top of the rows seen in a quarter of
    # the steady frames. The plan assumes the window opens at the minimum drawdown; the
    # stationarity rule may open it later, so the rule is applied to the window the run
    # really had, and the plan is an upper bound. 0.15 L (a quarter of the 0.6 L offset)
    # is the accuracy the rule is meant to have.
    from dem_cases.case import deep_rows_top, load_case
    fit = json.loads((case / "fit.json").read_text())
    derived = load_case(ROOT / "dem_cases" / "cases" / f"{case.name}.toml").derived
    measured = max(fit["Z_data"])   # the rows used: above z_min, seen often enough
    rule = deep_rows_top(*fit["H_steady"], fit["L"])
    assert measured < derived["deep_rows_top_estimate"] + 0.15 * fit["L"]
    if derived.get("H_end_estimate") == derived.get("H_start"):
        # a recirculating drain holds H: its rows end at the deep grid's top, H less the
        # coarse-graining's deep margin (0.5 L + 3 D), or lower, where the current falls
        # below the row floor J_max/Q = 0.02 (the tall column, K growing with height)
        import h5py
        with h5py.File(case / "fields.h5") as f:
            top = float(f.attrs["H_steady"][0]) - float(f.attrs["deep_margin"]) + float(f.attrs["cell"])
        assert measured < min(top, rule + 0.15 * fit["L"])
        return
    if measured < rule - 0.15 * fit["L"]:
        # the rows end below the rule only where the current stops being measured: every
        # row between the last one used and the rule's height is below 3 s.e. or the floor
        # J_max/Q = 0.02 (the tall and deep columns, where K grows with height)
        import numpy as np
        from analysis.deep_flow import row_current
        from analysis.fields_io import load_fields
        from model.calibrate import usable_current
        from model.inference import measured as is_measured
        F = load_fields(case / "fields.h5")
        d = F["deep"]
        above = (d["Z"] > measured) & (d["Z"] <= rule)
        j = row_current(d, float(F["attrs"]["Q"]))[above]
        ok = usable_current(j) & is_measured(j, d["jmax_over_Q_se"][above])
        assert not ok.any(), d["Z"][above][ok]
        return
    assert abs(rule - measured) < 0.15 * fit["L"]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_per_window_prediction_is_that_of_the_fields(case):
    """avalanche.per_window pairs each descent window of fields.h5 (by its height H) with
    the model: its DEM surface angle is the window's own alpha, its DEM k_max the peak of
    the window's k(x), and prediction_matches is the 2 s.e. test on the means of the
    verdict windows (None when there are none)."""
    import math
    import numpy as np
    from analysis.fields_io import load_fields
    from analysis.layer import windows
    fit = json.loads((case / "fit.json").read_text())
    per = fit.get("avalanche", {}).get("per_window")
    if not per:
        pytest.skip(f"{case.name}: no layer prediction (status {fit.get('avalanche', {}).get('status')})")
    wins = {round(float(w["attrs"]["H"]), 9): w for w in windows(load_fields(case / "fields.h5"))}
    for x in per:
        w = wins[round(x["H"], 9)]
        # the same numbers written twice: equal to rounding
        assert x["angle_dem_deg"] == pytest.approx(math.degrees(float(w["attrs"]["alpha"])), rel=1e-9)
        assert x["k_max_dem"] == pytest.approx(float(np.nanmax(w["k"])), rel=1e-9)
        assert x["k_max_model"] > 0 and 0 < x["angle_model_deg"] < 90
    av = fit["avalanche"]
    vidx = av.get("verdict_window_indices") or []
    if not vidx:
        # no verdict window (gated, quasi-steady, trend-free): no verdict
        assert av["prediction_matches"] is None
        return
    # recomputed here from the per-window numbers: the verdict windows' mean angle
    # difference and k_max ratio, each within 2 of the standard errors of its mean
    sel = [x for x in per if x["window"] in vidx]
    dang = np.array([x["angle_model_deg"] - x["angle_dem_deg"] for x in sel])
    dse = math.sqrt(sum(x["angle_dem_se_deg"] ** 2 for x in sel)) / len(sel)
    kr = np.array([x["k_max_model"] / x["k_max_dem"] for x in sel])
    kse = math.sqrt(sum((x["k_max_model"] * x["k_max_dem_se"] / x["k_max_dem"] ** 2) ** 2 for x in sel)) / len(sel)
    want = bool(abs(dang.mean()) <= 2 * dse and abs(kr.mean() - 1) <= 2 * kse)
    assert av["prediction_matches"] == want
