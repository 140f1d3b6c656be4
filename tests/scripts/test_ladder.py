"""The campaign's verdict numerics (analysis/ladder.py) and sections (scripts/campaign.py)
against synthetic runs whose answers are known by construction."""
import json

import h5py
import numpy as np
import pytest

from analysis import ladder
from scripts import campaign


def test_weighted_fit_recovers_a_line_and_its_errors(rng):
    # y = 2 + 3 x with Gaussian errors of known size: over many seeds the quoted standard
    # error of the slope must match the scatter of the fitted slopes (within 10 %: 400
    # seeds give the scatter to about 4 %), and chi^2/dof must average 1
    x = np.linspace(0, 1, 8)
    se = np.full_like(x, 0.1)
    slopes, quoted, chi = [], [], []
    for _ in range(400):
        y = 2 + 3 * x + rng.normal(0, 0.1, x.size)
        f = ladder.weighted_linear_fit(np.column_stack([np.ones_like(x), x]), y, se)
        slopes.append(f["p"][1])
        chi.append(f["chi2_dof"])
        # the unscaled error (chi^2/dof scaling only inflates): sqrt(1 / sum w (x - xbar)^2)
        quoted.append(0.1 / np.sqrt(np.sum((x - x.mean()) ** 2)))
    assert np.mean(slopes) == pytest.approx(3, abs=0.02)
    assert np.std(slopes) == pytest.approx(np.mean(quoted), rel=0.1)
    assert np.mean(chi) == pytest.approx(1, abs=0.1)


def test_weighted_fit_refuses_bad_errors():
    with pytest.raises(ValueError, match="se ="):
        ladder.weighted_linear_fit(np.ones((3, 1)), np.ones(3), np.array([1.0, 0.0, 1.0]))


def test_lambda_extrapolation_exact():
    LD = np.array([20.0, 30, 45, 60])
    lam = 0.26 + 1.5 / LD
    ex = ladder.lambda_extrapolation(LD, lam, np.full(4, 0.005))
    assert ex["lambda_inf"] == pytest.approx(0.26, abs=1e-12)
    assert ex["a"] == pytest.approx(1.5, abs=1e-10)


@pytest.mark.parametrize("truth", ["B", "D"])
def test_scaling_models_tell_B_from_D(truth, rng):
    # the campaign's design: (B, D) = (4, 1), (5, 1), (5, 1.25), (8, 1) mm with 2 %
    # errors; K = 0.26 B or K = 1.3 D. The true one-parameter model must be preferred.
    B = np.array([4, 5, 5, 8.0]) * 1e-3
    D = np.array([1, 1, 1.25, 1.0]) * 1e-3
    K = 0.26 * B if truth == "B" else 1.3 * D
    se = 0.02 * K
    K = K + rng.normal(0, 1, 4) * se
    res = ladder.scaling_models(B, D, K, se)
    assert res["preferred"] in (("K = lambda B", "K = K0 + lambda B") if truth == "B"
                                else ("K = kappa D", "K = alpha D + lambda B"))
    other = "K = kappa D" if truth == "B" else "K = lambda B"
    assert res["delta_aic"][other] > 10


def _fake_run(d, name, L, B, D, K, K_se, swf=0.5, peak=-0.0025):
    d.mkdir()
    X = -np.arange(0.5, L * 1e3, 1.0)[::-1] * 1e-3       # cell centres, orifice wall at X = 0
    Z = np.arange(0.5, 40, 1.0) * 1e-3
    # downward speed peaked at `peak` (a Gaussian bump on a ramp), the same in every row
    s = 0.03 * np.exp(-((X - peak) / (0.3 * L)) ** 2)
    W = -np.tile(s, (Z.size, 1))
    with h5py.File(d / "fields.h5", "w") as h:
        h.attrs["geometry"] = "side"
        g = h.create_group("deep")
        g["X"], g["Z"], g["W"], g["row_frames"] = X, Z, W, np.ones(Z.size)
    z = np.arange(0.012, 0.03, 0.001)
    fit = {"case": name, "L": L, "B": B, "D": D, "b": 0.2 * L, "K": K, "K_stderr": K_se,
           "K_virtual_origin": K * 1.2, "K_virtual_origin_stderr": 2 * K_se, "geometry": "side",
           "z_min": 0.012, "z_min_rule": "default max(2 b, 10 D)", "Z_data": z.tolist(),
           "Xmax_data": (-0.3 - 0.005 * np.arange(z.size)).tolist(), "Jmax_data": [0.5] * z.size,
           "nrms": {"J": 0.1, "W": 0.2}, "Q_meter": 3e-4, "Q": 3e-4, "c0": 0.57, "lambda": K / B,
           "surface_angle_deg": 25.0, "avalanche": {}}
    from dem_cases.case import SCHEMA
    contact = {**{k: v[1] for k, v in SCHEMA["contact"].items()}, "side_wall_friction": swf}
    params = {"case": {"name": name}, "contact": contact,
              "geometry": {"width": L, "gap": B}, "grains": {"diameter": D}}
    (d / "fit.json").write_text(json.dumps(fit))
    (d / "case.json").write_text(json.dumps({"params": params}))
    return d


def test_campaign_verdicts_on_synthetic_runs(tmp_path):
    # a ladder at B = 5 D with lambda = 0.26 + 1.5 D/L exactly, a B-D set at L = 30 D with
    # K = 0.26 B, a gap series at L = 60 D (B = 5 D, 8 D, one grain size) whose K is
    # independent of B, and a side-wall pair whose speed peaks sit 2.5 mm and 0.5 mm from
    # the wall
    runs = []
    for LD in (20, 30, 45, 60):
        L = LD * 1e-3
        lam = 0.26 + 1.5 / LD
        runs.append(_fake_run(tmp_path / f"l{LD}", f"l{LD}", L, 0.005, 0.001, lam * 0.005, 1e-5))
    lam30 = 0.26 + 1.5 / 30
    runs.append(_fake_run(tmp_path / "b4", "b4", 0.030, 0.004, 0.001, lam30 * 0.004, 1e-5))
    runs.append(_fake_run(tmp_path / "d125", "d125", 0.0375, 0.005, 0.00125, lam30 * 0.005, 1e-5))
    lam60 = 0.26 + 1.5 / 60
    runs.append(_fake_run(tmp_path / "l60b8", "l60b8", 0.060, 0.008, 0.001, lam60 * 0.005, 1e-5))
    runs.append(_fake_run(tmp_path / "l30b8", "l30b8", 0.030, 0.008, 0.001, lam30 * 0.008, 1e-5))
    smooth = _fake_run(tmp_path / "sw0", "sw0", 0.030, 0.005, 0.001, lam30 * 0.005 * 1.1, 1e-5,
                       swf=0.0, peak=-0.0005)
    runs.append(smooth)
    fits = [json.loads((r / "fit.json").read_text()) for r in runs]
    out_dir = tmp_path / "rep"
    out_dir.mkdir()
    figs, parts, out = campaign.verdicts([str(r) for r in runs], fits, out_dir)
    ex = out["size_ladder"]["origin"]["extrapolation"]
    assert ex["lambda_inf"] == pytest.approx(0.26, abs=1e-9)
    assert out["K_B_D"]["origin"]["preferred"] == "K = lambda B"
    assert out["K_B_D"]["L_over_D"] == 30                     # the width with two grain sizes
    # the gap series at L = 60 D: K the same at both gaps, so K = kappa D (B-independent)
    # wins, with kappa = K / D exactly; the best K = lambda B (lambda = 13 K / 89 mm) misses
    # the points by 0.27 K and 0.17 K, 42 and 26 standard errors: delta AIC ~ 2400
    g60 = out["K_B_D"]["by_L_over_D"]["60"]
    assert g60["cases"] == ["l60", "l60b8"] and g60["grain_sizes"] == 1
    assert g60["origin"]["preferred"] == "K = kappa D"
    assert g60["origin"]["models"]["K = kappa D"]["params"]["kappa"] == pytest.approx(lam60 * 5, rel=1e-9)
    assert g60["origin"]["delta_aic"]["K = lambda B"] > 100
    assert "K = K0 + lambda B" not in g60["origin"]["models"]   # 2 points, 2 parameters
    # the second gap with two widths (B = 8 D at L = 30 D and 60 D) beside the ladder:
    # lambda = K/B of each run, and the line lambda_inf + a D/L through both points
    o8 = out["size_ladder"]["other_gaps"]["8.0"]
    assert o8["cases"] == ["l30b8", "l60b8"]
    lam8 = [lam30, lam60 * 5 / 8]
    assert o8["lambda"] == pytest.approx(lam8, rel=1e-12)
    ex8 = o8["extrapolation"]
    a8 = (lam8[0] - lam8[1]) / (1 / 30 - 1 / 60)
    assert ex8["a"] == pytest.approx(a8, rel=1e-9)
    assert ex8["lambda_inf"] == pytest.approx(lam8[1] - a8 / 60, rel=1e-9)
    (pair,) = out["side_wall_control"]
    assert pair["rough"]["case"] == "l30" and pair["smooth"]["case"] == "sw0"
    # peaks at 2.5 mm and at the wall cell's centre (0.5 mm): the parabola through three
    # cells of a Gaussian 9 mm wide locates the peak to well under 0.1 mm
    assert pair["rough"]["wall_layer"]["peak_distance"] == pytest.approx(0.0025, abs=1e-4)
    assert pair["smooth"]["wall_layer"]["peak_distance"] == pytest.approx(0.0005, abs=1e-4)
    for name, _ in figs:
        assert (out_dir / name).is_file()


def test_the_verdict_comes_from_the_largest_width_with_two_grain_sizes(tmp_path):
    # gaps and grain sizes at two widths: at L = 30 D K = 0.31 B (the paper's law), at
    # L = 60 D K = 1.7 D (no growth with B). The verdict is the larger width's, and each
    # width's law comes back exactly with its own coefficient
    lam, kap = 0.31, 1.7
    runs = [_fake_run(tmp_path / n, n, L, B, D, lam * B, 1e-5) for n, L, B, D in
            (("l30", 0.030, 0.005, 0.001), ("l30b4", 0.030, 0.004, 0.001),
             ("l30d125", 0.0375, 0.005, 0.00125))]
    runs += [_fake_run(tmp_path / n, n, L, B, D, kap * D, 1e-5) for n, L, B, D in
             (("l60", 0.060, 0.005, 0.001), ("l60b8", 0.060, 0.008, 0.001),
              ("l60d125", 0.075, 0.005, 0.00125))]
    fits = [json.loads((r / "fit.json").read_text()) for r in runs]
    out_dir = tmp_path / "rep"
    out_dir.mkdir()
    _, parts, out = campaign.verdicts([str(r) for r in runs], fits, out_dir)
    v = out["K_B_D"]
    assert v["L_over_D"] == 60 and v["grain_sizes"] == 2
    assert v["cases"] == ["l60", "l60d125", "l60b8"]          # ordered by B, then D
    assert v["origin"]["preferred"] == "K = kappa D"
    assert v["origin"]["models"]["K = kappa D"]["params"]["kappa"] == pytest.approx(kap, rel=1e-9)
    g30 = v["by_L_over_D"]["30"]
    assert g30["grain_sizes"] == 2 and g30["origin"]["preferred"] == "K = lambda B"
    assert g30["origin"]["models"]["K = lambda B"]["params"]["lambda"] == pytest.approx(lam, rel=1e-9)
    html_text = "\n".join(parts)
    assert "L/D = 60; the verdict" in html_text and "L/D = 30; gaps and grain sizes at a smaller width" in html_text


def test_stationarity_of_the_descent_windows():
    from analysis.layer import stationary_windows
    d = np.radians
    # a transient first window, then three within 1.5 deg of their median
    r = stationary_windows(d([18.0, 22.2, 23.1, 22.5]))
    assert r["stationary"] and r["first"] == 1
    # still turning at the end: no stationary stretch
    r = stationary_windows(d([15.0, 19.0, 23.0, 27.0]))
    assert not r["stationary"] and r["first"] is None
    # stationary from the start
    assert stationary_windows(d([22.0, 22.4, 21.8]))["first"] == 0


def test_layer_rheology_recovers_a_known_sheared_state():
    # a layer on a surface inclined at 20 deg: in the frame along it (t downslope towards
    # the orifice wall, n up out of the surface) the stress is sigma_tt = sigma_nn = P,
    # sigma_tn = MU P, and the downslope speed grows linearly along n (shear rate G).
    # Rotated into x, z independently of the code under test (sigma = sum of dyads), it
    # must come back as mu = MU and I = G D / (P / rho_s)^1/2 in every cell.
    from analysis.layer import layer_rheology
    a, P, MU, G, D, L, rho = np.radians(20.0), 50.0, 0.42, 30.0, 1e-3, 0.03, 2450.0
    X = np.linspace(-L + 0.5e-3, -0.5e-3, 30)
    Z = np.linspace(-0.015, 0.005, 21)
    XX, ZZ = np.meshgrid(X, Z)
    t, n = np.array([np.cos(a), -np.sin(a)]), np.array([np.sin(a), np.cos(a)])
    sig = P * np.outer(t, t) + P * np.outer(n, n) + MU * P * (np.outer(t, n) + np.outer(n, t))
    ut = G * (n[0] * XX + n[1] * ZZ) + 0.05
    ones = np.ones_like(XX)
    win = {"attrs": {"alpha": a}, "sigma_xx": sig[0, 0] * ones, "sigma_zz": sig[1, 1] * ones,
           "sigma_xz": sig[0, 1] * ones, "U": ut * t[0], "W": ut * t[1], "phi": 0.55 * ones,
           "dspeed": np.abs(ut)}
    F = {"surface": {"X": X, "Zrel": Z, "window_00": win}}
    r = layer_rheology(F, rho, D, L, c0=0.6)
    assert r.cells > 100
    assert np.allclose(r.mu, MU, rtol=1e-9)
    assert np.allclose(r.I, G * D / np.sqrt(P / rho), rtol=1e-6)


def test_flux_balance_section_reads_each_runs_crossings(tmp_path):
    # two runs with crossings.json, one without: the section covers the two, and its
    # ranges are the files' own numbers (the instrument's gap = row - crossing)
    runs, fits = [], []
    for name, cm, row in (("a", [1.0, 0.99], [1.02, 0.95]), ("b", [1.004, 1.0], [1.0, 1.01]), ("c", None, None)):
        d = _fake_run(tmp_path / name, name, 0.03, 0.005, 0.001, 1.5e-3, 1e-5)
        if cm is not None:
            (d / "crossings.json").write_text(json.dumps({
                "case": name, "Z": [0.012, 0.02], "pair_time_s": [2.0, 1.0],
                "crossing_over_outflow": [1.001, 0.998], "crossing_over_meter": cm,
                "coarse_grained_row_over_meter": row}))
        runs.append(str(d))
        fits.append(json.loads((d / "fit.json").read_text()))
    out_dir = tmp_path / "rep"
    out_dir.mkdir()
    figs, parts, out = campaign.flux_balance(runs, fits, out_dir)
    fb = out["flux_balance"]
    assert sorted(fb) == ["a", "b"]
    assert fb["a"]["coarse_grained_minus_crossing_range"] == pytest.approx([-0.04, 0.02], abs=1e-12)
    assert fb["b"]["crossing_over_meter_range"] == pytest.approx([1.0, 1.004], abs=1e-12)
    assert fb["a"]["crossing_over_outflow_range"] == [0.998, 1.001]
    assert (out_dir / "flux_balance.png").is_file() and "Solid-flux balance" in parts[0]
    assert campaign.flux_balance(runs[2:], fits[2:], out_dir) == ([], [], {})


def test_width_ladder_membership_is_one_rule():
    """The runs a width ladder admits (analysis.ladder.width_ladder_member, used by the
    campaign report and the results page): a draining side-orifice silo with the default
    contact law (the shipped material, the default walls) and b/L <= 0.25; each other kind
    of run is left out for its own reason."""
    from dem_cases.case import SCHEMA
    base_fit = {"geometry": "side", "b": 0.006, "L": 0.030, "K": 1.5e-3, "z_min_rule": "default"}
    contact = {k: v[1] for k, v in SCHEMA["contact"].items()}
    base = {"contact": contact, "drain": {"recirculate": False}}
    assert ladder.width_ladder_member(base_fit, base)
    assert ladder.width_ladder_member({**base_fit, "b": 0.0075}, base)          # b/L = 0.25
    assert not ladder.width_ladder_member({**base_fit, "b": 0.009}, base)       # b/L = 0.3
    assert not ladder.width_ladder_member({**base_fit, "geometry": "bottom"}, base)
    assert not ladder.width_ladder_member({**base_fit, "z_min_rule": "lowered to 2 D"}, base)
    assert not ladder.width_ladder_member(base_fit, {**base, "contact": {**contact, "side_wall_friction": 0.0}})
    # another material (the glass-matched one's grain friction and rolling resistance)
    assert not ladder.width_ladder_member(base_fit, {**base, "contact": {**contact, "friction": 0.685}})
    assert not ladder.width_ladder_member(base_fit, {**base, "contact": {**contact, "rolling_friction": 0.02}})
    # the frictionless-wall control is the shipped material; the glass-matched one is not
    assert ladder.shipped_material({"contact": {**contact, "side_wall_friction": 0.0}})
    assert not ladder.shipped_material({"contact": {**contact, "restitution": 0.9}})
    assert not ladder.width_ladder_member(base_fit, {**base, "drain": {"recirculate": True}})
    assert not ladder.width_ladder_member(base_fit, None)


def test_the_verdicts_compute_without_the_campaign_script(tmp_path):
    """analysis.verdicts alone (no figures): a ladder at B = 5 D with lambda = 0.3 + 2 D/L
    exactly gives lambda_inf = 0.3 and a = 2 to rounding, its members by L/D; at L = 30 D
    a second gap with K = lambda B prefers K = lambda B; the smooth-walled copy is the
    side-wall pair. Nothing is drawn."""
    from analysis import verdicts as av
    runs = [_fake_run(tmp_path / f"l{LD}", f"l{LD}", LD * 1e-3, 0.005, 0.001, (0.3 + 2 / LD) * 0.005, 1e-5)
            for LD in (60, 30, 45)]
    runs.append(_fake_run(tmp_path / "b8", "b8", 0.030, 0.008, 0.001, (0.3 + 2 / 30) * 0.008, 1e-5))
    runs.append(_fake_run(tmp_path / "sw0", "sw0", 0.030, 0.005, 0.001, 1.6e-3, 1e-5, swf=0.0))
    fits = [json.loads((r / "fit.json").read_text()) for r in runs]
    t = av.RunTable(fits, [ladder.case_params(r) for r in runs])
    lad = av.size_ladder(t)
    assert lad.cases == ["l30", "l45", "l60"] and lad.members == [1, 2, 0]
    ex = lad.to_json()["origin"]["extrapolation"]
    assert ex["lambda_inf"] == pytest.approx(0.3, abs=1e-9) and ex["a"] == pytest.approx(2.0, abs=1e-7)
    assert "members" not in lad.to_json()                  # indices stay with the caller
    kb = av.k_b_d(t)
    assert kb.to_json()["by_L_over_D"]["30"]["origin"]["preferred"] == "K = lambda B"
    assert kb.verdict_L_over_D is None                     # one grain size: no verdict width
    assert av.side_wall_pairs(t) == [(1, 4)]


def test_a_key_older_cases_lack_stands_at_its_default():
    """A case stored before a key existed is compared at the schema's default for it: a new
    case that leaves the key at its default differs only where it truly differs."""
    from dem_cases.case import SCHEMA, load_case
    from scripts.silo_io import ROOT
    new = load_case(ROOT / "dem_cases" / "cases" / "ref-l30-b5.toml").params
    old = json.loads(json.dumps(new))
    del old["drain"]["windows"]          # written before the key existed
    assert ladder.differing_parameters(new, old) == []
    new["drain"]["windows"] = SCHEMA["drain"]["windows"][1] + 2
    assert ladder.differing_parameters(new, old) == ["drain.windows"]
    new["drain"]["windows"] = SCHEMA["drain"]["windows"][1]
    new["contact"]["friction"] += 0.1
    assert ladder.differing_parameters(new, old) == ["contact.friction"]
