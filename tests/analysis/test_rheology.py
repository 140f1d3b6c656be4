"""The mu(I) fit against points drawn from a known law."""
import numpy as np
import pytest

from analysis import rheology


def test_fit_recovers_known_law(rng):
    mu_s, mu_2, I0 = 0.38, 0.64, 0.28
    I = np.array([0.005, 0.02, 0.05, 0.1, 0.2, 0.4])
    se = 0.004
    mu = rheology.mu_i(I, mu_s, mu_2, I0) + se * rng.standard_normal(I.size)
    pts = [{"I": i, "I_se": 0.0, "mu": m, "mu_se": se, "flowing": True} for i, m in zip(I, mu)]
    fit = rheology.fit_mu_i(pts)
    # within 4 standard errors of the truth (noise of 0.004 on each mu)
    assert abs(fit["mu_s"] - mu_s) < 4 * fit["mu_s_se"]
    assert abs(fit["mu_2"] - mu_2) < 4 * fit["mu_2_se"]
    assert abs(fit["I0"] - I0) < 4 * fit["I0_se"]
    assert fit["within_uncertainty"]


def test_fit_needs_three_flowing_points():
    pts = [{"I": 0.1, "I_se": 0, "mu": 0.5, "mu_se": 0.01, "flowing": True}] * 2
    with pytest.raises(ValueError, match="at least 3"):
        rheology.fit_mu_i(pts)
    # an accelerating (unsteady) inclination does not count
    pts = pts + [{"I": 0.2, "I_se": 0, "mu": 0.55, "mu_se": 0.01, "flowing": True, "steady": False}]
    with pytest.raises(ValueError, match="at least 3"):
        rheology.fit_mu_i(pts)


def test_steadiness_of_a_constant_and_an_accelerating_flow(rng):
    """A mean speed with 1 % frame-to-frame noise is steady; one growing by 1 % per frame
    over 30 frames (a 29 % change) is not; the change is measured within 2 % (the noise
    of a linear fit to 30 points of 1 % scatter)."""
    k = np.arange(30)
    flat = 0.3 * (1 + 0.01 * rng.standard_normal(30))
    s = rheology.steadiness(flat)
    assert s["steady"] and abs(s["u_change_over_sample"]) < 0.02
    acc = 0.3 * (1 + 0.01 * k)
    s = rheology.steadiness(acc)
    assert not s["steady"]
    assert s["u_change_over_sample"] == pytest.approx(0.29 / 1.145, abs=0.02)


def test_chute_profiles_one_sign_convention(tmp_path, rng):
    """Synthetic chute dumps with known stresses: grains in a periodic box, a linear
    velocity profile u = gamma z plus fluctuations with <u'w'> = -s^2/2 (momentum carried
    down the gradient: the kinetic shear stress adds to the contact one), and per-grain
    contact stresses (LIGGGHTS convention, tensile-positive, times volume) of a uniform
    pressure P_c and downslope shear tau_c. Then P = P_c phi + rho_s phi <w'w'> and
    tau = tau_c phi + rho_s phi (-<u'w'>): the kinetic shear has the sign of the contact
    shear. Adding it with the opposite sign (the old error) gives tau lower by
    rho phi s^2 (20 % here), far outside the 3 % allowed for the sampling noise."""
    import json
    from analysis.synthetic import write_binary
    D, rho, Lx, Ly, H = 0.001, 2450.0, 0.016, 0.008, 0.016
    r = D / 2
    v = 4 / 3 * np.pi * r ** 3
    run = tmp_path / "theta"
    (run / "dumps").mkdir(parents=True)
    cols = ["id", "type", "x", "y", "z", "vx", "vy", "vz", "radius", "ske_xx", "ske_zz", "ske_xz",
            "sc_xx", "sc_zz", "sc_xz"]
    json.dump({"D": D, "Lx": Lx, "Ly": Ly, "density": rho, "columns": cols, "theta_deg": 24.0,
               "zbase": 0.0015}, open(run / "chute.json", "w"))
    n = int(0.55 * Lx * Ly * H / v)
    gamma, s = 20.0, 0.05
    Pc, tc = 60.0, 25.0
    for k in range(20):
        z = rng.uniform(0, H, n)
        a, b = rng.standard_normal(n), rng.standard_normal(n)
        du = s * a
        dw = s * (-0.5 * a + np.sqrt(0.75) * b)      # var s^2, <du dw> = -s^2 / 2
        data = np.column_stack([np.arange(n), np.ones(n), rng.uniform(0, Lx, n), rng.uniform(r, Ly - r, n),
                                z, gamma * z + du, np.zeros(n), dw, np.full(n, r),
                                np.zeros(n), np.zeros(n), np.zeros(n),
                                np.full(n, -Pc * v), np.full(n, -Pc * v), np.full(n, tc * v)])
        write_binary(run / "dumps" / f"chute.{1000 * k}.bin", [(1000 * k, data)])
    p = rheology.chute_profiles(run)
    mid = (p["z"] > 3 * D) & (p["z"] < H - 3 * D)
    phi = p["phi"][mid]
    # a grain's stress times volume summed over a slab, over the slab's volume: P_c phi
    assert np.allclose(p["P"][mid], Pc * phi + rho * phi * s ** 2, rtol=0.03)
    assert np.allclose(p["tau"][mid], tc * phi + rho * phi * 0.5 * s ** 2, rtol=0.03)
    # the kinetic part alone, averaged over the slabs (each slab's is noisy by ~15 %)
    assert np.mean(p["tau_kinetic"][mid]) == pytest.approx(np.mean(rho * phi * 0.5 * s ** 2), rel=0.05)
    # the old error, kinetic shear added with the contact's opposite sign, is far off
    old = p["tau_contact"][mid] - p["tau_kinetic"][mid]
    assert not np.allclose(old, tc * phi + rho * phi * 0.5 * s ** 2, rtol=0.1)
    # the bulk average (3 D above the base to 3 D below the surface): mu = tau / P, where
    # phi cancels, = (tau_c + rho s^2/2) / (P_c + rho s^2); I = gamma D / sqrt(P / rho_s)
    b = rheology.bulk(p)
    assert b["mu"] == pytest.approx((tc + rho * 0.5 * s ** 2) / (Pc + rho * s ** 2), rel=0.02)
    assert b["phi"] == pytest.approx(0.55, rel=0.03)
    I_ref = gamma * D / np.sqrt(np.mean(p["P"][mid]) / rho)
    assert b["I"] == pytest.approx(I_ref, rel=0.05) and b["flowing"]
    # the synthetic flow does not change from frame to frame: steady
    assert b["steady"] and abs(b["u_change_over_sample"]) < 0.02
    assert b["surface"] == pytest.approx(H, abs=D)
