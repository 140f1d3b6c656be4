"""The shear cell's and the confined chute's analysis against synthetic runs of known
stress, shear rate and wall forces."""
import json
import math

import numpy as np
import pytest

from analysis import rheology
from analysis.synthetic import write_binary

D, RHO, LX, LY = 0.001, 2450.0, 0.008, 0.008
ZBASE, GAP = 0.0015, 0.012


def _shear_run(tmp, rng, mu=0.42, P=100.0, gdot=(20.0, 20.0), frames=40, rows=400, lid_push=1.0):
    """A shear-cell run directory: thermo rows of plate forces with a true friction mu and
    normal stress P (the lid pushed with lid_push x the load), 5 % noise on each row; dumps
    of grains uniform in the gap whose speed is u = gdot (z - ZBASE), gdot[0] in the first
    half of the frames and gdot[1] in the second."""
    run = tmp / "shear"
    (run / "dumps").mkdir(parents=True)
    A = LX * LY
    json.dump({"inertia_target": 0.1, "pressure": P, "shear_rate": gdot[0], "D": D, "Lx": LX, "Ly": LY,
               "zbase": ZBASE, "density": RHO, "columns": rheology_columns()}, open(run / "shear.json", "w"))
    n = rng.normal
    Fz = lid_push * P * A * (1 + 0.05 * n(size=rows))
    Fzb = lid_push * P * A * (1 + 0.05 * n(size=rows))
    lid = ZBASE + GAP + 0.75 * D
    lines = ["Step Time Atoms drive[1] load[3] hold[1] hold[3] lid", "SHEAR-SAMPLE",
             "    Step           Time    Atoms       drive[1]        load[3]        hold[1]        hold[3]            lid"]
    Fx = lid_push * mu * P * A * (1 + 0.05 * n(size=rows))
    Fxb = lid_push * mu * P * A * (1 + 0.05 * n(size=rows))
    for k in range(rows):
        lines.append(f"{1000 + 10 * k} {1e-3 * k:.6f} 1000 {-Fx[k]:.8e} {Fz[k]:.8e} "
                     f"{Fxb[k]:.8e} {-Fzb[k]:.8e} {lid:.8e}")
    lines.append("SHEAR-DONE step 9999")
    (run / "log.shear").write_text("\n".join(lines) + "\n")
    r = D / 2
    v = 4 / 3 * np.pi * r ** 3
    ng = int(0.58 * A * GAP / v)
    for k in range(frames):
        g = gdot[0] if k < frames // 2 else gdot[1]
        z = rng.uniform(ZBASE, ZBASE + GAP, ng)
        data = np.column_stack([np.arange(ng), np.ones(ng), rng.uniform(0, LX, ng), rng.uniform(0, LY, ng), z,
                                g * (z - ZBASE) + 0.002 * n(size=ng), np.zeros(ng), np.zeros(ng), np.full(ng, r)])
        write_binary(run / "dumps" / f"shear.{1000 * (k + 1)}.bin", [(1000 * (k + 1), data)])
    return run


def rheology_columns():
    from dem_cases.chute import SHEAR_COLUMNS
    return SHEAR_COLUMNS


def test_shear_cell_point_of_a_known_flow(tmp_path, rng):
    run = _shear_run(tmp_path, rng)
    p = rheology.shear_cell_point(run)
    # mu from the plates: the ratio of the summed forces, exact but for the 5 % noise of
    # each force, averaged over 400 rows (0.25 % on a plate's mu, 4 sigma within 1 %)
    assert p["mu"] == pytest.approx(0.42, rel=0.01)
    assert p["mu_lid"] == pytest.approx(0.42, rel=0.01) and p["mu_bottom"] == pytest.approx(0.42, rel=0.01)
    assert p["P"] == pytest.approx(100.0, rel=0.01)
    # the core shear rate: slope of u(z) 2 D away from each plate; the speed noise (2 mm/s
    # on a 240 mm/s profile) over 40 frames leaves it within 1 %
    assert p["shear_rate"] == pytest.approx(20.0, rel=0.01)
    assert p["I"] == pytest.approx(20.0 * D / math.sqrt(100.0 / RHO), rel=0.015)
    assert p["phi"] == pytest.approx(0.58, rel=0.03)
    # the error bar is that of the noise: 5 % on each of two forces of two plates over 400
    # rows gives 0.05 mu / sqrt(400) = 1.05e-3 on mu; within a factor 3 of it (10 blocks)
    assert 1.05e-3 / 3 < p["mu_se"] < 3 * 1.05e-3
    assert p["steady"]


def test_shear_cell_unsteady_rate_or_load(tmp_path, rng):
    # the core rate changes by 20 % between the halves of the sample: not steady
    p = rheology.shear_cell_point(_shear_run(tmp_path / "a", rng, gdot=(18.0, 22.0)))
    assert p["shear_rate_change_over_sample"] == pytest.approx(0.2, abs=0.02)
    assert not p["steady"]
    # the lid pushed with 90 % of its load (still compacting): not steady
    p = rheology.shear_cell_point(_shear_run(tmp_path / "b", rng, lid_push=0.9))
    assert p["P_off_imposed"] == pytest.approx(-0.1, abs=0.01)
    assert not p["steady"]


def test_shear_log_without_sample_is_refused():
    with pytest.raises(ValueError, match="SHEAR-SAMPLE"):
        rheology.shear_rows("Step Time\n1 0.0\n")


def test_confined_wall_friction_of_sliding_and_rolling_grains(tmp_path, rng):
    """Wall contacts of two kinds: sliding grains (no spin, |F_t| = mu_c F_n against the
    flow) and rolling grains (spin such that the contact point is at rest, F_t = 0), with
    equal normal forces. The wall then mobilises mu_c / 2 along the flow, half of the normal
    force slides, and the rolling grains' contact-point slip is zero."""
    from dem_cases.chute import CHUTE_COLUMNS, WALL_COLUMNS
    mu_c, B = 0.23, 0.005
    run = tmp_path / "conf"
    (run / "dumps").mkdir(parents=True)
    cols = CHUTE_COLUMNS + WALL_COLUMNS
    json.dump({"gap_D": 5.0, "theta_deg": 30.0, "Ly": B, "columns": cols,
               "material": {"contact": {"wall_friction": mu_c}}}, open(run / "chute.json", "w"))
    r = D / 2
    for k in range(10):
        m = 200
        front = rng.random(m) < 0.5
        y = np.where(front, r, B - r)
        u = rng.uniform(0.05, 0.3, m)
        rolling = np.arange(m) % 2 == 0
        s = np.where(front, -r, r)                    # contact point offset along y
        # rolling: slip_x = u - omega_z s = 0  ->  omega_z = u / s
        wz = np.where(rolling, u / s, 0.0)
        fn = rng.uniform(1e-5, 3e-5, m)
        fn[rolling] = fn[~rolling]                    # equal normal force in each pair
        fx = np.where(rolling, 0.0, -mu_c * fn)
        data = np.zeros((m, len(cols)))
        c = {name: i for i, name in enumerate(cols)}
        data[:, c["id"]] = np.arange(m)
        data[:, c["y"]] = y
        data[:, c["z"]] = rng.uniform(0.002, 0.008, m)
        data[:, c["vx"]] = u
        data[:, c["radius"]] = r
        data[:, c["omegaz"]] = wz
        data[:, c["wf_x"]] = fx
        data[:, c["wf_n"]] = fn
        write_binary(run / "dumps" / f"chute.{1000 * (k + 1)}.bin", [(1000 * (k + 1), data)])
    w = rheology.confined_wall_friction(run, speed_bins=4)
    # exact up to rounding: each frame's forces are in closed form
    assert w["mu_along"] == pytest.approx(mu_c / 2, rel=1e-6)
    assert w["mu_tangential"] == pytest.approx(mu_c / 2, rel=1e-6)
    assert w["sliding_fraction"] == pytest.approx(0.5, rel=1e-6)
    # exactly half the contacts roll (slip 0 to rounding) and half slide without spin
    # (slip = speed): the median of an even count is the mean of the middle pair, 0 and 1
    assert w["slip_over_speed_median"] == pytest.approx(0.5, abs=1e-9)
    assert all(b["mu_along"] == pytest.approx(mu_c / 2, rel=0.3) for b in w["speed_bins"])


def test_fit_constrains_all_three_parameters_over_the_shear_cell_range(rng):
    """Points on (3.1) over the shear cell's I = 0.005-0.5 with 1 % noise on mu: each of
    mu_s, mu_2 and I0 comes out with a relative error below 30 % (the calibration's
    requirement) and within 3 of its standard errors of the truth."""
    mu_s, mu_2, I0 = 0.36, 0.62, 0.30
    I = np.array([0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5])
    se = 0.01 * rheology.mu_i(I, mu_s, mu_2, I0)
    mu = rheology.mu_i(I, mu_s, mu_2, I0) + se * rng.standard_normal(I.size)
    pts = [{"I": i, "I_se": 0.02 * i, "mu": m, "mu_se": s, "flowing": True, "steady": True}
           for i, m, s in zip(I, mu, se)]
    fit = rheology.fit_mu_i(pts)
    for k, true in (("mu_s", mu_s), ("mu_2", mu_2), ("I0", I0)):
        assert fit[f"{k}_se"] / fit[k] < 0.3
        assert abs(fit[k] - true) < 3 * fit[f"{k}_se"]
