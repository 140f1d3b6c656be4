"""Coarse-graining: conservation, additivity, a known flow field recovered, bad input."""
import json
import sys
import h5py
import numpy as np
import pytest

from analysis import coarse_grain as cg
from analysis.grid import Accumulator, Grid
from model import calibrate, kinematic

from analysis.synthetic import case_info, make_frames, write_binary, write_text


@pytest.mark.parametrize("kernel", ["bins", "gaussian"])
def test_volume_conservation(rng, kernel):
    # bins put each grain's whole volume in one cell (exact); the Gaussian reflects at the
    # side walls and drops only what lies beyond 3 widths of the open Z ends (grains here
    # are >= 5 D inside), the rest to within the erf truncation constant (< 1e-8)
    g = Grid.regular(-0.03, 0.0, 0.0, 0.06, 0.001, 0.001, 0.005)
    n = 4000
    x = rng.uniform(-0.03, 0.0, n)
    z = rng.uniform(0.005, 0.055, n)
    vol = rng.uniform(4e-10, 7e-10, n)
    a = Accumulator(g, kernel, 5e-4)
    a.add(x, z, rng.normal(size=n), rng.normal(size=n), vol)
    assert a.total_volume() == pytest.approx(vol.sum(), rel=1e-12 if kernel == "bins" else 1e-8)


@pytest.mark.parametrize("kernel", ["bins", "gaussian"])
def test_subset_additivity(rng, kernel):
    g = Grid.regular(-0.03, 0.0, 0.0, 0.04, 0.001, 0.001, 0.005)
    n = 3000
    x, z = rng.uniform(-0.03, 0, n), rng.uniform(0, 0.04, n)
    u, w, vol = rng.normal(size=n), rng.normal(size=n), np.full(n, 5e-10)
    whole, a, b = (Accumulator(g, kernel, 5e-4) for _ in range(3))
    whole.add(x, z, u, w, vol)
    m = rng.random(n) < 0.4
    a.add(x[m], z[m], u[m], w[m], vol[m])
    b.add(x[~m], z[~m], u[~m], w[~m], vol[~m])
    for k in ("vol", "vol_u", "vol_w", "count"):
        assert np.allclose(a.sums[k] + b.sums[k], whole.sums[k], rtol=1e-12, atol=1e-25)


def test_uniform_packing_solid_fraction(rng):
    # grains uniformly at solid fraction c: bins give c within counting noise, relative
    # standard deviation 1/sqrt(grains per cell over all frames); 5 sigma bounds the
    # largest of the 100 cells
    g = Grid.regular(-0.03, 0.0, 0.0, 0.03, 0.003, 0.003, 0.005)
    a = Accumulator(g, "bins")
    v = 4 / 3 * np.pi * 0.0005 ** 3
    c = 0.6
    n = int(c * 0.03 * 0.03 * 0.005 / v)
    for _ in range(10):
        a.add(rng.uniform(-0.03, 0, n), rng.uniform(0, 0.03, n), np.zeros(n), np.zeros(n), np.full(n, v))
    F = a.fields()
    sigma = 1 / np.sqrt(F["count"].mean())
    assert np.abs(F["phi"] - c).max() < 5 * sigma * c
    assert F["phi"].mean() == pytest.approx(c, rel=5 * sigma / 10)


@pytest.mark.parametrize("fmt", ["bin", "txt"])
def test_known_flow_recovered(tmp_path, rng, fmt):
    L, B, K, Q = 0.03, 0.005, 1.5e-3, 5e-4
    frames = make_frames(rng, L=L, B=B, K=K, Q=Q, n_frames=40)
    if fmt == "bin":
        for s, d in frames:
            write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
        pattern = str(tmp_path / "dump.*.bin")
    else:
        write_text(tmp_path / "dump.all.txt", frames)
        pattern = str(tmp_path / "dump.all.txt")
    res = cg.coarse_grain(case_info(L, B), pattern, tmp_path / "f.h5", quiet=True, deep_margin=0.01)
    deep = res["deep"]
    Z, X = deep["Z"], deep["X"]
    flow = kinematic.DeepFlow(L, K, Q)
    rows = (Z > 0.01) & np.isfinite(deep["W"]).all(axis=1)
    assert rows.sum() >= 10
    XX, ZZ = np.meshgrid(X, Z[rows])
    # the kernel averages W over ~1 D: near the sink that smoothing is the error; above
    # Z = 10 D it is below 3 % of the mean descent rate Q/L
    err = np.abs(deep["W"][rows] - flow.W(XX, ZZ)).max() / (Q / L)
    assert err < 0.05
    # discharge from velocities: grains carry exact model velocities, so -L <W> = Q to
    # the smoothing error of the rows used (< 1 %)
    assert res["attrs"]["Q"] == pytest.approx(Q, rel=0.01)
    ok = rows & (deep["Jmax"] / res["attrs"]["Q"] > 0.02) & (deep["Jmax"] / res["attrs"]["Q"] < 0.98)
    Kf, se = calibrate.fit_kinematic_constant(Z[ok], deep["Jmax"][ok] / res["attrs"]["Q"], L)
    assert Kf == pytest.approx(K, rel=0.03)   # the target for synthetic data of known K
    with h5py.File(tmp_path / "f.h5") as f:
        assert f["deep/W"].shape == (len(Z), len(X))
        assert f["deep/W"].attrs["units"] == "m/s"
        assert f.attrs["kernel"] == "gaussian" and f.attrs["L"] == L
        assert "window_00" in f["surface"]
        # the descent rate is fitted from the measured H(t)
        assert f.attrs["Hdot"] == pytest.approx(-Q / L, rel=0.02)


def test_bad_input(tmp_path, rng):
    frames = make_frames(rng, n_frames=5)
    with pytest.raises(cg.dmp.DumpError, match="no file matches"):
        cg.coarse_grain(case_info(), str(tmp_path / "none*.bin"), tmp_path / "o.h5", quiet=True)
    # NaN in a velocity
    bad = [(s, d.copy()) for s, d in frames]
    bad[3][1][10, 7] = np.nan
    write_binary(tmp_path / "nan.bin", bad)
    with pytest.raises(ValueError, match="step .*: 1 non-finite values in column 'vz'"):
        cg.coarse_grain(case_info(), str(tmp_path / "nan.bin"), tmp_path / "o.h5", quiet=True)
    # grains outside the silo / a case that does not match the dumps
    write_binary(tmp_path / "ok.bin", frames)
    with pytest.raises(ValueError, match=r"grains with y outside \[-0.0005, 0.0025\] .*a corrupt dump or another case's"):
        cg.coarse_grain(case_info(B=0.002), str(tmp_path / "ok.bin"), tmp_path / "o.h5", quiet=True)
    with pytest.raises(ValueError, match=r"grains with x outside .*a corrupt dump or another case's"):
        cg.coarse_grain(case_info(L=0.01), str(tmp_path / "ok.bin"), tmp_path / "o.h5", quiet=True)
    with pytest.raises(ValueError, match="kernel = 'tophat'"):
        cg.coarse_grain(case_info(), str(tmp_path / "ok.bin"), tmp_path / "o.h5", kernel="tophat")
    assert not (tmp_path / "o.h5").exists()   # nothing written that looks complete


def test_missing_columns(tmp_path, rng):
    """x, z, vx and vz are required (a clear error before any binning); without a radius
    column every grain gets the case's diameter. The synthetic grains all have radius D/2,
    so the fields with and without the column are the same numbers."""
    frames = make_frames(rng, n_frames=4)
    assert all((d[:, 8] == 0.0005).all() for _, d in frames)
    cols = ("id", "type", "x", "y", "z", "vx", "vy", "vz")
    write_text(tmp_path / "norad.txt", [(s, d[:, :8]) for s, d in frames], columns=cols)
    write_text(tmp_path / "full.txt", frames)
    a = cg.coarse_grain(case_info(), str(tmp_path / "norad.txt"), tmp_path / "a.h5", quiet=True)
    b = cg.coarse_grain(case_info(), str(tmp_path / "full.txt"), tmp_path / "f.h5", quiet=True)
    assert np.array_equal(a["deep"]["phi"], b["deep"]["phi"], equal_nan=True)
    assert np.nanmax(a["deep"]["phi"]) > 0.3
    novz = ("id", "type", "x", "y", "z", "vx", "vy", "radius")
    write_text(tmp_path / "novz.txt", [(s, d[:, [0, 1, 2, 3, 4, 5, 6, 8]]) for s, d in frames],
               columns=novz)
    with pytest.raises(cg.dmp.DumpError, match="no column 'vz'"):
        cg.coarse_grain(case_info(), str(tmp_path / "novz.txt"), tmp_path / "b.h5", quiet=True)
    assert not (tmp_path / "b.h5").exists()


def _run_dir(tmp_path, frames, params=None):
    """A run directory as dem_cases.render/run leave it: case.json beside dumps/."""
    import json
    run = tmp_path / "run"
    (run / "dumps").mkdir(parents=True)
    for s, d in frames:
        write_binary(run / "dumps" / f"dump.{s}.bin", [(s, d)])
    if params is not None:
        (run / "case.json").write_text(json.dumps({"params": params, "derived": {}}))
    return run, str(run / "dumps" / "dump.*.bin")


def test_dumps_of_another_case_are_refused(tmp_path, rng):
    frames = make_frames(rng, n_frames=6)
    info = case_info()
    other = json_copy(info["params"])
    other["geometry"]["gap"] = 0.004
    other["grains"]["diameter"] = 0.0015
    run, pattern = _run_dir(tmp_path, frames, other)
    with pytest.raises(ValueError, match=r"belong to another case: geometry\.gap = 0\.004 there, 0\.005 here; "
                                         r"grains\.diameter = 0\.0015 there, 0\.001 here"):
        cg.coarse_grain(info, pattern, tmp_path / "o.h5", quiet=True)
    assert not (tmp_path / "o.h5").exists()


def json_copy(x):
    import json
    return json.loads(json.dumps(x))


def test_step_spacing_and_missing_frames(tmp_path, rng):
    frames = make_frames(rng, n_frames=12)
    info = case_info()
    info["derived"]["dump_every"] = 700          # the frames are 1000 steps apart
    run, pattern = _run_dir(tmp_path, frames, info["params"])
    with pytest.raises(ValueError, match=r"dump steps 1000 apart, not a multiple of the case's dump interval of 700 steps"):
        cg.coarse_grain(info, pattern, tmp_path / "o.h5", quiet=True)
    info["derived"]["dump_every"] = 1000
    (run / "dumps" / "dump.5000.bin").unlink()   # a frame lost
    res = cg.coarse_grain(info, pattern, tmp_path / "o.h5", quiet=True, deep_margin=0.01)
    assert res["attrs"]["frames_missing"] == 1
    assert "1 missing frames (steps [5000]" in res["attrs"]["notes"]
    assert res["attrs"]["provenance"] == "case.json beside the dumps matches"


def test_missing_outflow_file_is_an_error(tmp_path, rng):
    frames = make_frames(rng, n_frames=5)
    run, pattern = _run_dir(tmp_path, frames)
    with pytest.raises(ValueError, match=r"outflow = '.*nowhere\.txt': file does not exist"):
        cg.coarse_grain(case_info(), pattern, tmp_path / "o.h5", quiet=True, outflow=tmp_path / "nowhere.txt")


@pytest.mark.parametrize("col,value,what", [(7, 3e5, "speed"), (8, 0.0031, "radius"), (4, -0.5, "z")])
def test_implausible_values_are_refused(tmp_path, rng, col, value, what):
    """Flipped payload bytes give finite but absurd numbers (|v| of 1e5 m/s, a radius of
    3 D): every frame is bounded by the case (box, ten times free-fall speed, size classes)."""
    frames = make_frames(rng, n_frames=6)
    bad = [(s, d.copy()) for s, d in frames]
    bad[4][1][17, col] = value
    run, pattern = _run_dir(tmp_path, bad)
    with pytest.raises(ValueError, match=rf"frame at step 4000: 1 grains with {what} outside"):
        cg.coarse_grain(case_info(), pattern, tmp_path / "o.h5", quiet=True, deep_margin=0.01)


def test_solid_flux_discharge_obeys_continuity(tmp_path, rng):
    """A dilated, fast column (phi halved, W doubled: the same solid flux) beside the orifice
    wall: the solid-flux Q is unchanged, the velocity-based Q is biased high. Built by
    thinning the grains of the column and doubling their velocity."""
    L, B, K, Q = 0.03, 0.005, 1.5e-3, 5e-4
    frames = make_frames(rng, L=L, B=B, K=K, Q=Q, n_frames=30)
    thin = frames[:1]          # the first frame is the settled bed that fixes c0
    for s, d in frames[1:]:
        col = d[:, 2] > -0.006
        drop = col & (rng.random(len(d)) < 0.5)
        e = d[~drop].copy()
        e[e[:, 2] > -0.006, 5:8] *= 2.0
        thin.append((s, e))
    run, pattern = _run_dir(tmp_path, thin)
    res = cg.coarse_grain(case_info(L, B), pattern, tmp_path / "o.h5", quiet=True, deep_margin=0.01)
    at = res["attrs"]
    # the solid flux through every row is Q to the counting noise of the thinned column
    # and the kernel's smoothing (2 %); the velocity-based one counts the column's doubled
    # W at full weight: it is high by about the column's share of the flux (~20 % here)
    assert at["Q"] == pytest.approx(Q, rel=0.02)
    assert at["Q_velocity"] > 1.1 * Q


def test_fields_open_in_xarray_with_coordinates(tmp_path, rng):
    """The exact call a user makes: each group opens with its coordinates attached
    (netCDF-4 dimension scales), not phony dimensions."""
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    L, B, K, Q = 0.03, 0.005, 1.5e-3, 5e-4
    frames = make_frames(rng, L=L, B=B, K=K, Q=Q, n_frames=12)
    run, pattern = _run_dir(tmp_path, frames)
    res = cg.coarse_grain(case_info(L, B), pattern, tmp_path / "f.h5", quiet=True, deep_margin=0.01)
    ds = xr.open_dataset(tmp_path / "f.h5", group="deep", engine="h5netcdf")
    assert ds["W"].dims == ("Z", "X")
    assert ds["J"].dims == ("Z", "Xhalf") and ds["Jmax"].dims == ("Z",)
    assert np.array_equal(ds["X"].values, res["deep"]["X"]) and ds["X"].attrs["units"] == "m"
    # a value picked by coordinate is the stored one
    iz = len(res["deep"]["Z"]) // 2
    z = res["deep"]["Z"][iz]
    assert float(ds["W"].sel(Z=z, X=res["deep"]["X"][3])) == res["deep"]["W"][iz, 3]
    ts = xr.open_dataset(tmp_path / "f.h5", group="timeseries", engine="h5netcdf")
    assert ts["H"].dims == ("t",)
    sf = xr.open_dataset(tmp_path / "f.h5", group="surface/window_00", engine="h5netcdf")
    assert sf["phi"].dims == ("Zrel", "X")


def read_legacy_vtk(path):
    """A minimal reader of the legacy ASCII rectilinear grid, written for this test from
    the VTK file-format specification (independent of the writer)."""
    tok = path.read_text().split("\n")
    assert tok[0].startswith("# vtk DataFile Version") and tok[2] == "ASCII"
    words = " ".join(tok[3:]).split()
    out, i = {}, 0
    while i < len(words):
        w = words[i]
        if w == "DIMENSIONS":
            out["dims"] = tuple(int(v) for v in words[i + 1:i + 4]); i += 4
        elif w.endswith("_COORDINATES"):
            n = int(words[i + 1]); out[w[0]] = np.array(words[i + 3:i + 3 + n], float); i += 3 + n
        elif w == "POINT_DATA":
            npts = int(words[i + 1]); i += 2
        elif w == "SCALARS":
            name = words[i + 1]; i += 6
            out[name] = np.array(words[i:i + npts], float); i += npts
        elif w == "VECTORS":
            name = words[i + 1]; i += 3
            out[name] = np.array(words[i:i + 3 * npts], float).reshape(npts, 3); i += 3 * npts
        else:
            i += 1
    return out


def test_vtk_export_round_trip(tmp_path, rng):
    from analysis import vtk_export
    frames = make_frames(rng, n_frames=12)
    run, pattern = _run_dir(tmp_path, frames)
    res = cg.coarse_grain(case_info(), pattern, tmp_path / "f.h5", quiet=True, deep_margin=0.01)
    paths = vtk_export.export(tmp_path / "f.h5", tmp_path / "vtk")
    assert [p.name for p in paths][:2] == ["deep.vtk", "window_00.vtk"]
    v = read_legacy_vtk(tmp_path / "vtk" / "deep.vtk")
    X, Z = res["deep"]["X"], res["deep"]["Z"]
    assert v["dims"] == (len(X), 1, len(Z))
    assert np.allclose(v["X"], X, rtol=1e-8) and np.allclose(v["Z"], Z, rtol=1e-8)
    # point (i, k) is x-fastest: W at row k, column i (9 significant digits written)
    W = res["deep"]["W"]
    got = v["V"][:, 2].reshape(len(Z), len(X))
    fin = np.isfinite(W)
    assert np.allclose(got[fin], W[fin], rtol=1e-8, atol=0) and np.isnan(got[~fin]).all()
    assert np.allclose(v["V"][:, 1], 0.0)


def test_case_json_is_validated(tmp_path):
    import json
    from dem_cases.case import load_case
    from pathlib import Path
    case = load_case(Path(__file__).resolve().parents[2] / "dem_cases" / "cases" / "ci-tiny.toml")
    good = json.loads(case.to_json())
    f = tmp_path / "case.json"
    f.write_text(json.dumps(good))
    assert cg.load_case_info(f)["params"] == good["params"]
    f.write_text('{"params": {}')
    with pytest.raises(ValueError, match=r"case = '.*case\.json': not valid JSON"):
        cg.load_case_info(f)
    f.write_text(json.dumps({"params": good["params"]}))
    with pytest.raises(ValueError, match=r"not a case.json written by dem_cases.render \(missing derived, toml\)"):
        cg.load_case_info(f)
    edited = json.loads(json.dumps(good))
    edited["params"]["geometry"]["gap"] = 0.006
    f.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="its params do not match its own case TOML"):
        cg.load_case_info(f)


def test_unreadable_outputs_give_a_message_and_stay_as_they_are(tmp_path):
    """The loaders name what is wrong and never delete or change the file (the command
    lines set a refused one aside: tests/scripts/test_damaged_inputs.py)."""
    from scripts.silo_io import StageInputError, load_fields, load_json_output
    bad = b"\x89HDF\r\n\x1a\n" + b"\0" * 40   # truncated
    (tmp_path / "fields.h5").write_bytes(bad)
    with pytest.raises(StageInputError, match=r"fields\.h5: not a readable HDF5 file"):
        load_fields(tmp_path / "fields.h5")
    assert (tmp_path / "fields.h5").read_bytes() == bad
    (tmp_path / "fit.json").write_text('{"K": 0.0017, "K_st')
    with pytest.raises(StageInputError, match=r"fit\.json: not valid JSON"):
        load_json_output(tmp_path / "fit.json")
    assert (tmp_path / "fit.json").read_text() == '{"K": 0.0017, "K_st'


def test_front_wall_fields_and_mass_check(tmp_path, rng):
    """Grains within one D of the front wall move at half the speed of the rest (a
    camera's view of a sheared gap): deep/front/W is half of the W of the kinematic model,
    the gap average lies between; with bins the descent windows hold exactly the grains'
    volume (mass_check = 1), with the Gaussian all but what leaves their open ends."""
    L, B, K, Q = 0.03, 0.005, 1.5e-3, 5e-4
    frames = make_frames(rng, L=L, B=B, K=K, Q=Q, n_frames=16)
    slow = []
    for s, d in frames:
        e = d.copy()
        fm = e[:, 3] < 0.001
        e[fm, 5:8] *= 0.5
        slow.append((s, e))
    run, pattern = _run_dir(tmp_path, slow)
    res = cg.coarse_grain(case_info(L, B), pattern, tmp_path / "f.h5", quiet=True, deep_margin=0.01,
                          kernel="bins")
    deep = res["deep"]
    Z, X = deep["Z"], deep["X"]
    rows = (Z > 0.015) & np.isfinite(deep["front"]["W"]).all(axis=1)
    XX, ZZ = np.meshgrid(X, Z[rows])
    model = kinematic.DeepFlow(L, K, Q).W(XX, ZZ)
    # bins of 1 mm average the model over a cell: 5 % of the mean descent rate
    assert np.abs(deep["front"]["W"][rows] - 0.5 * model).max() < 0.05 * Q / L
    assert np.all(np.abs(deep["W"][rows]) > np.abs(deep["front"]["W"][rows]))
    assert res["attrs"]["mass_check"] == pytest.approx(1.0, abs=1e-12)
    g = cg.coarse_grain(case_info(L, B), pattern, tmp_path / "g.h5", quiet=True, deep_margin=0.01)
    assert 0.98 < g["attrs"]["mass_check"] <= 1.0 + 1e-12


@pytest.mark.parametrize("orifice", ["side", "bottom"])
def test_steady_window_opens_when_the_surface_angle_settles(tmp_path, rng, orifice):
    """Synthetic frames whose surface turns from flat to 20 deg over the first 15 frames
    and stays there: with the stationarity rule (the default) the window opens where the
    smoothed angle (running median of 7 frames) enters the 1.5 deg band around the
    plateau, a frame or three before the knee; with the fixed rule it opens at the case's
    minimum drawdown (0 here, the first frame clear of the orifice). The measured angle
    series is stored, within 1 deg of the imposed one on the plateau (the column-top
    scatter of a random packing, tests/analysis/test_fields.py)."""
    tilt = np.minimum(np.arange(40), 15) * (20.0 / 15)
    frames = make_frames(rng, n_frames=40, tilt=tilt, orifice=orifice)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    pattern = str(tmp_path / "dump.*.bin")
    info = case_info(orifice=orifice)
    res = cg.coarse_grain(info, pattern, tmp_path / "s.h5", quiet=True, deep_margin=0.01)
    st = json.loads(res["attrs"]["stationarity"])
    assert st["stationary"] and 11 <= st["start_frame"] <= 15
    assert res["attrs"]["H_steady"][0] == pytest.approx(res["timeseries"]["H"][st["start_frame"]])
    alpha = np.degrees(res["timeseries"]["alpha"])
    assert np.abs(alpha[16:] - 20.0).max() < 1.0
    fixed = cg.coarse_grain(info, pattern, tmp_path / "f.h5", quiet=True, deep_margin=0.01,
                            transient="fixed")
    assert json.loads(fixed["attrs"]["stationarity"])["rule"] == "fixed"
    assert fixed["attrs"]["H_steady"][0] == pytest.approx(res["timeseries"]["H"][st["fixed_start_frame"]])
    assert st["fixed_start_frame"] < st["start_frame"]


def test_a_late_stationary_start_gives_way_to_the_deep_rows(tmp_path, rng):
    """The surface settles only at frame 25 of 40, but a window opened there would leave
    the deep rows (their top 0.6 L below the surface a quarter into the window) under the
    near-field limit the case asks for (deep_rows_top_needed = 40 mm here): the window
    opens at the latest frame that keeps them above it, the rule's arithmetic redone
    here on the run's H(t), and the notes say so."""
    tilt = np.minimum(np.arange(40), 25) * (20.0 / 25)
    frames = make_frames(rng, n_frames=40, tilt=tilt)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    info = case_info()
    info["derived"]["deep_rows_top_needed"] = 0.040
    res = cg.coarse_grain(info, str(tmp_path / "dump.*.bin"), tmp_path / "s.h5", quiet=True,
                          deep_margin=0.01)
    st = json.loads(res["attrs"]["stationarity"])
    assert st["stationary"] and st["limited_by_height"]
    H = res["timeseries"]["H"]
    i1 = int(np.flatnonzero(H == res["attrs"]["H_steady"][1])[0])
    top = lambda i: H[i] - 0.25 * (H[i] - H[i1]) - 0.6 * 0.03
    i0 = st["start_frame"]
    assert i0 < st["stationary_frame"]
    assert top(i0) >= 0.040 > top(i0 + 1)
    assert "near field" in res["attrs"]["notes"]


def test_a_surface_that_never_settles_keeps_the_fixed_start_and_says_so(tmp_path, rng):
    """The angle rises by 1 deg per frame to the end: no tail of 40 % of the frames stays
    in a 1.5 deg band, so the window opens at the minimum drawdown and the notes say why."""
    frames = make_frames(rng, n_frames=30, tilt=np.arange(30) * 1.0)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    res = cg.coarse_grain(case_info(), str(tmp_path / "dump.*.bin"), tmp_path / "s.h5", quiet=True,
                          deep_margin=0.01)
    st = json.loads(res["attrs"]["stationarity"])
    assert not st["stationary"] and st["start_frame"] == st["fixed_start_frame"]
    assert "not stationary" in res["attrs"]["notes"]


def test_harness_version_is_dirty_only_for_code(tmp_path):
    """A clone with a changed README or published output keeps a clean version; a changed
    file under analysis/ makes it dirty (git run on a throwaway clone of this repository)."""
    import shutil
    import subprocess
    from pathlib import Path
    root = Path(cg.__file__).resolve().parents[1]
    if shutil.which("git") is None or not (root / ".git").exists():
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--depth", "1", f"file://{root}", str(clone)], check=True)
    # the clone gets this checkout's harness_version, committed there
    code = (root / "analysis" / "coarse_grain.py").read_text()
    (clone / "analysis" / "coarse_grain.py").write_text(code)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-a",
                    "--allow-empty", "-m", "this checkout's code"], cwd=clone, check=True)

    def version():
        out = subprocess.run([sys.executable, "-c", "from dem_cases.provenance import harness_version as h; print(h())"],
                             cwd=clone, capture_output=True, text=True, check=True)
        return out.stdout.strip()
    assert not version().endswith("-dirty")
    (clone / "README.md").write_text("changed\n")
    assert not version().endswith("-dirty")
    (clone / "analysis" / "coarse_grain.py").write_text(code + "\n# changed\n")
    assert version().endswith("-dirty")


@pytest.mark.parametrize("kernel", ["bins", "gaussian"])
def test_kinetic_energy_of_two_velocity_populations(rng, kernel):
    """ke is the volume-weighted mean of |v|^2 / 2: grains of equal volume, half moving at
    (u1, w1) and half at (u2, w2), mixed uniformly, give (|v1|^2 + |v2|^2) / 4 in every
    cell (closed form; the two populations' volume shares per cell differ only by noise,
    so the cells are compared with the shares they hold, exact to rounding). A survivor of
    the mutation run (ke from vol_e was untested)."""
    g = Grid.regular(-0.03, 0.0, 0.0, 0.02, 0.002, 0.002, 0.005)
    n = 6000
    x, z = rng.uniform(-0.03, 0, n), rng.uniform(0.0, 0.02, n)
    fast = np.arange(n) % 2 == 0
    u = np.where(fast, 0.3, -0.1)
    w = np.where(fast, -0.4, 0.2)
    vol = np.full(n, 5e-10)
    a = Accumulator(g, kernel, 1e-3)
    a.add(x, z, u, w, vol)
    b = Accumulator(g, kernel, 1e-3)            # the fast grains alone: their volume share
    b.add(x[fast], z[fast], u[fast], w[fast], vol[fast])
    share = b.sums["vol"] / a.sums["vol"]
    ke = 0.5 * (share * (0.3 ** 2 + 0.4 ** 2) + (1 - share) * (0.1 ** 2 + 0.2 ** 2))
    f = a.fields()
    ok = np.isfinite(f["ke"]).ravel()
    assert ok.sum() > 20
    assert np.allclose(f["ke"].ravel()[ok], ke[ok], rtol=1e-12)


def test_a_range_of_one_cell_is_one_cell():
    g = Grid.regular(0.0, 1e-3, 0.0, 1.2e-3, 1e-3, 1e-3, 0.005)
    assert len(g.x_edges) == 2 and len(g.z_edges) == 2


def test_block_standard_error_is_that_of_a_mean_of_blocks():
    # column 0: four blocks, s.e. = sample s.d. / sqrt(4) (closed form: the values 1, 2, 3, 6
    # have mean 3, squared deviations 4 + 1 + 0 + 9 = 14, s.d. sqrt(14/3)); column 1: one
    # NaN leaves three blocks; column 2: a single finite block has no error
    v = np.array([[1.0, 1.0, np.nan], [2.0, np.nan, 5.0], [3.0, 4.0, np.nan], [6.0, 7.0, np.nan]])
    se = cg.block_se(v)
    assert se[0] == pytest.approx(np.sqrt(14 / 3) / 2, rel=1e-12)
    assert se[1] == pytest.approx(np.std([1.0, 4.0, 7.0], ddof=1) / np.sqrt(3), rel=1e-12)
    assert np.isnan(se[2])


def test_jackknife_of_the_mean_is_its_standard_error():
    # for the mean, the delete-one jackknife reproduces the textbook standard error
    # s / sqrt(n) exactly (Efron & Tibshirani 1993, ch. 11): an identity, to rounding
    x = np.random.default_rng(3).normal(size=(7, 5))
    loo = np.array([(x.sum(axis=0) - x[i]) / 6 for i in range(7)])
    assert cg.jackknife_se(loo) == pytest.approx(x.std(axis=0, ddof=1) / np.sqrt(7), rel=1e-12)


def test_window_profile_errors_cover_the_scatter_between_realisations(tmp_path):
    """Two independent realisations of one tilted, noisy synthetic drain: the difference of
    their descent-window profiles (h, q, k, q_flux) and surface shapes, over the combined
    standard errors, is a standard normal variable if the errors are right, with median
    |z| = 0.67. Errors twice too large would give 0.34, twice too small 1.35: the bounds
    0.3-1.5 hold the errors to about a factor two, which is what errors estimated from four
    blocks (three degrees of freedom) can promise. The surface is compared as a shape
    (its mean over the columns removed): its level moves with the packing fraction c0
    measured on the first frame, common to every block and not in Zs_se (docs/hdf5.md)."""
    res = []
    for seed in (1, 2):
        d = tmp_path / f"r{seed}"
        d.mkdir()
        frames = make_frames(np.random.default_rng(seed), n_frames=40, tilt=np.full(40, 20.0), noise=0.3)
        for s, fr in frames:
            write_binary(d / f"dump.{s}.bin", [(s, fr)])
        res.append(cg.coarse_grain(case_info(), str(d / "dump.*.bin"), d / "f.h5", quiet=True,
                                   deep_margin=0.01, n_windows=2))
    z = []
    for a, b in zip(res[0]["surface"], res[1]["surface"]):
        assert a["blocks"] == b["blocks"] >= 3
        pairs = [(a["Zs"] - np.nanmean(a["Zs"]), b["Zs"] - np.nanmean(b["Zs"]), a["Zs_se"], b["Zs_se"])]
        pairs += [(a["prof"][k], b["prof"][k], a["prof"][k + "_se"], b["prof"][k + "_se"])
                  for k in ("h", "q", "k", "q_flux")]
        for va, vb, sa, sb in pairs:
            se = np.hypot(sa, sb)
            ok = np.isfinite(va) & np.isfinite(vb) & np.isfinite(se) & (se > 0)
            assert ok.sum() >= 10
            z.append(np.abs(va - vb)[ok] / se[ok])
    med = float(np.median(np.concatenate(z)))
    assert 0.3 < med < 1.5, med
    with h5py.File(tmp_path / "r1" / "f.h5") as f:
        w = f["surface/window_00"]
        assert w.attrs["blocks"] >= 3
        for k, unit in (("h_se", "m"), ("q_se", "m^2/s"), ("k_se", "m^3/s^2"), ("Zs_se", "m")):
            assert w[k].attrs["units"] == unit
