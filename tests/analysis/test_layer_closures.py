"""The layer model's chi and mu_w fitted to h(x) and the surface angle (analysis.layer)."""
import numpy as np
import pytest

from analysis.layer import fit_chi, layer_model, model_surface_angle


def _windows(m, heights, L):
    out = []
    xs = np.linspace(-0.45, 0.45, 31) * m.ell
    for H in heights:
        d = m.dimensional(m.solve(H))
        out.append({"x": xs, "h": np.interp(xs, d["x"], d["h"]),
                    "attrs": {"H": H, "alpha": model_surface_angle(m, d)}})
    return out


def test_chi_and_wall_friction_come_back_from_depth_and_slope():
    """Windows made by the model itself at two heights with chi = 1.2, mu_w = 0.15 (mu0 =
    0.36 held): the fit recovers both within 2 % (the stopping tolerance of the least
    squares on log parameters), starting from mu_w = 0.233 and chi = 1. The depth sets
    chi^(2/7) mu_w^(-2/7) and the slope mu_w^(5/7) chi^(2/7), so the two are separable."""
    L, K, Q, B, D = 0.03, 1.5e-3, 8e-4, 0.005, 0.001
    m = layer_model(L, K, Q, B, D, 0.15, 0.36, 1.2)
    wins = _windows(m, [0.045, 0.035], L)
    r = fit_chi(L, K, Q, B, D, 0.233, 0.36, wins)
    assert r["chi"] == pytest.approx(1.2, rel=0.02)
    assert r["mu_w"] == pytest.approx(0.15, rel=0.02)
    assert r["at_bound"] == []
    assert r["chi2_dof"] < 1e-4


def test_calibrated_wall_friction_of_the_nearest_gap():
    """The model's mu_w for a silo is the friction mobilised in the confined chute of the
    nearest gap (in ratio), else the calibration's single value."""
    from analysis.layer import calibrated_mu_w
    cal = {"mu_w": 0.2, "mu_w_confined": [{"gap_D": 4.0, "mu_along": 0.11}, {"gap_D": 5.0, "mu_along": 0.12},
                                          {"gap_D": 8.0, "mu_along": 0.14}]}
    assert calibrated_mu_w(cal, 5.0) == (0.12, "confined chute at B = 5 D")
    assert calibrated_mu_w(cal, 6.5)[0] == 0.14     # 6.5/5 = 1.3 > 8/6.5 = 1.23
    assert calibrated_mu_w(cal, 3.3)[0] == 0.11
    assert calibrated_mu_w({"mu_w": 0.2}, 5.0) == (0.2, "calibration mu_w")


def test_row_flux_balance_weights_rows_by_their_errors():
    from analysis.deep_flow import row_flux_balance
    # a well-sampled row at 1.00 +- 0.01 and two poorly sampled ones at 0.90 and 1.10 +- 0.1:
    # the inverse-variance mean is (1e4 * 1.0 + 100 * 0.9 + 100 * 1.1) / 10200 = 1 exactly,
    # with the error 1 / sqrt(10200); neither poor row is 2 of its errors off 1
    r = row_flux_balance([1.0, 0.9, 1.1, np.nan], [0.01, 0.1, 0.1, 0.05])
    assert r["row_flux_over_meter_weighted"] == pytest.approx(1.0, abs=1e-12)
    assert r["row_flux_over_meter_weighted_stderr"] == pytest.approx(10200 ** -0.5, rel=1e-12)
    assert r["rows_off_meter_2se"] == 0 and r["rows_with_flux_error"] == 3
    # a well-sampled row 5 of its errors low is flagged, one without an error is left out
    r = row_flux_balance([0.95, 1.0, 0.7], [0.01, 0.01, np.nan])
    assert r["rows_off_meter_2se"] == 1 and r["rows_with_flux_error"] == 2
    assert r["row_flux_over_meter_weighted"] == pytest.approx(0.975, abs=1e-12)
    assert row_flux_balance([1.0], [np.nan]) == {}


def test_mobilised_wall_friction_counts_every_loaded_cell():
    """The deep wall friction's quartiles over every cell with a positive normal stress,
    however small (0.5 Pa here, a few grains' weight near the surface): tau / sigma = 0.1
    in all 12 cells gives median 0.1 over 12 cells."""
    from analysis.layer import wall_friction_summary
    n = 12
    deep = {"wall_mu": np.full((3, 4), 0.1), "wall_sn": np.full((3, 4), 0.5), "speed": np.full((3, 4), 0.01)}
    out = wall_friction_summary({"deep": deep}, 0.2327, c0=0.6)
    assert out.deep["cells"] == n and out.deep["median"] == pytest.approx(0.1, abs=1e-15)
    assert out.assumed == 0.2327
    # no descent window measured: the layer's and the slip-speed blocks are not written
    # (12 cells are fewer than the 20 the slip-speed bins need)
    assert set(out.to_json()) == {"assumed", "deep"}


def test_layer_cells_stop_where_the_free_surface_is_drawn():
    """The layer's cells and its free surface share one edge: in a column whose solid
    fraction falls linearly from 0.6 at z = 0 to 0 at z = 6 mm, with c0 = 0.64, the surface
    is where phi = 0.32 (z = 2.8 mm), so cells at z <= 2.75 mm are in the layer and cells
    from 2.85 mm up are not (the old fixed cut phi > 0.3 took z = 2.85-2.95 mm too)."""
    from analysis import fields as fl
    from analysis.layer import layer_cells
    z = np.arange(0.05, 6.0, 0.1) * 1e-3
    phi = (0.6 * (1 - z / 6e-3))[:, None]
    w = {"phi": phi, "dspeed": np.ones_like(phi)}
    cells = layer_cells(w, 0.64)[:, 0]
    zs = fl.free_surface(z, phi, fl.SURFACE_PHI_SHARE * 0.64)
    # the surface lies inside the first cell above the layer's top cell (linear phi: exact)
    top = z[cells].max()
    assert top < float(np.ravel(zs)[0]) < top + 0.1e-3 + 1e-12
    assert np.isclose(float(np.ravel(zs)[0]), 2.8e-3, atol=1e-9)
    # the speed edge: cells below a tenth of the peak |V - V0| are not in the layer
    w["dspeed"] = np.where(z < 1e-3, 0.05, 1.0)[:, None]
    assert not layer_cells(w, 0.64)[z < 1e-3, 0].any() and layer_cells(w, 0.64)[(z > 1e-3) & (z < 2.7e-3), 0].all()


def test_avalanche_result_writes_what_was_computed_and_null_verdicts():
    """A status-only comparison writes its status alone; a verdict of "no verdict" (None)
    is written as null while a quantity never computed is left out; the report's table
    formats integer and scaled quantities."""
    from analysis.layer import Avalanche
    assert Avalanche(status="no descent window with a layer profile").to_json() == {
        "status": "no descent window with a layer profile"}
    a = Avalanche(status="ok", prediction_matches=None, windows_used=4, h_a=2.5e-3, chi_predicted=1.2,
                  chi_predicted_se=0.1)
    js = a.to_json()
    assert js["prediction_matches"] is None and "nrms_q" not in js
    assert js["chi_predicted_se"] == 0.1       # the key fit.json has always had
    rows = dict(Avalanche.table(js))
    assert rows["descent windows used"] == "4"
    assert rows["depth scale h_a (mm)"] == "2.500"
    assert rows["chi predicted by the calibration"] == "1.2 ± 0.1"
    assert rows["the layer prediction matches (verdict windows, 2 s.e.)"] == "no verdict: no gated, quasi-steady window"


def test_a_case_finds_its_materials_calibration(tmp_path, monkeypatch):
    """calibration_for_case matches a case to the calibration of its material: the same
    contact, grain and timestep values (a search's 0.6849999999999999 is the case's 0.685),
    any grain diameter (mu(I) is dimensionless); a different friction finds none."""
    import json

    from analysis import layer
    cal_dir = tmp_path / "dem_cases" / "calibration"
    cal_dir.mkdir(parents=True)
    contact = {"friction": 0.6849999999999999, "restitution": 0.9, "rolling_friction": 0.02,
               "poisson_ratio": 0.25, "side_wall_friction": 0.5, "wall_friction": 0.23270728955462788,
               "youngs_modulus": 25000000.0}
    grains = {"density": 2450.0, "diameter": 0.001, "polydispersity": 0.1, "size_classes": 5}
    (cal_dir / "m.json").write_text(json.dumps({"material_parameters": {
        "contact": contact, "grains": grains, "timestep_fraction": 0.2}, "mu0": 0.4}))
    monkeypatch.setattr(layer, "CALIBRATION_DIR", cal_dir)

    def case(friction, diameter):
        return {"params": {"contact": {**contact, "friction": friction},
                           "grains": {**grains, "diameter": diameter}, "numerics": {"timestep_fraction": 0.2}}}
    cal, path = layer.calibration_for_case(case(0.685, 0.00125))
    assert cal["mu0"] == 0.4 and path == "dem_cases/calibration/m.json"
    assert layer.calibration_for_case(case(0.69, 0.001)) == (None, None)
