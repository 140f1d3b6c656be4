"""fields.h5 has one home (analysis.fields_io): a new field is one entry there."""
import numpy as np
import pytest

from analysis import coarse_grain as cg
from analysis import fields_io
from analysis.synthetic import case_info, make_frames, write_binary


def test_a_new_field_is_one_entry_in_the_table(tmp_path, rng, monkeypatch):
    """A field added to a result and to fields_io.UNITS is written with its units and
    coordinates, read back by fields_io.load_fields and opened by xarray on (Z, X)."""
    L, B = 0.03, 0.005
    for s, d in make_frames(rng, L=L, B=B, n_frames=8):
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    res = cg.SiloCoarseGraining(case_info(L, B), str(tmp_path / "dump.*.bin"), quiet=True,
                                deep_margin=0.01).run()
    res["deep"]["twice_W"] = 2 * res["deep"]["W"]
    monkeypatch.setitem(fields_io.UNITS, "twice_W", "m/s")
    fields_io.write_h5(res, tmp_path / "f.h5")
    F = fields_io.load_fields(tmp_path / "f.h5")
    np.testing.assert_array_equal(F["deep"]["twice_W"], 2 * F["deep"]["W"])
    import h5py
    with h5py.File(tmp_path / "f.h5") as f:
        assert f["deep/twice_W"].attrs["units"] == "m/s"
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    ds = xr.open_dataset(tmp_path / "f.h5", group="deep", engine="h5netcdf")
    assert ds["twice_W"].dims == ("Z", "X") and ds["twice_W"].attrs["units"] == "m/s"


def test_every_dataset_written_has_units_or_is_a_group():
    """The table covers what the coarse-graining writes: every name it stores in deep,
    timeseries and the windows is in UNITS (dimensionless ones as "1")."""
    import h5py
    from pathlib import Path
    ref = Path(__file__).resolve().parents[2] / "reference" / "ref-l30-b5" / "fields.h5"
    with h5py.File(ref) as f:
        names = set()
        f.visititems(lambda n, o: names.add(n.split("/")[-1]) if isinstance(o, h5py.Dataset) else None)
    missing = sorted(n for n in names if n not in fields_io.UNITS)
    assert missing == [], missing
