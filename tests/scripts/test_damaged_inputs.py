"""Files a user can damage give a named error and a non-zero exit, never a traceback; a
refused output inside a run directory is set aside so that the next make rebuilds it, and
a committed reference file is never touched."""
import errno
import json
import shutil
from pathlib import Path

import h5py
import pytest

from scripts import fit, report, silo_io

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "reference" / "ref-l30-b5"


@pytest.fixture
def run_dir(tmp_path):
    """A run directory holding a committed run's compact outputs and a deck."""
    d = tmp_path / "ref-l30-b5"
    d.mkdir()
    for f in ("case.json", "fields.h5", "fit.json", "run.json", "fill.json"):
        shutil.copy(REF / f, d / f)
    (d / "in.silo").write_text("# stand-in deck: marks a run directory\n")
    return d


def exits_with(fn, argv, match):
    with pytest.raises(SystemExit) as exc:
        fn(argv)
    assert exc.value.code not in (0, None)
    assert match in str(exc.value.code), exc.value.code
    return str(exc.value.code)


def test_truncated_fields_is_refused_and_set_aside(run_dir):
    data = (run_dir / "fields.h5").read_bytes()
    (run_dir / "fields.h5").write_bytes(data[:20000])
    msg = exits_with(fit.main, [str(run_dir)], "not a readable HDF5 file")
    assert "moved to fields.h5.refused; the next make rebuilds fields.h5" in msg
    assert not (run_dir / "fields.h5").exists()
    assert (run_dir / "fields.h5.refused").read_bytes() == data[:20000]


def test_empty_hdf5_is_refused_by_name(run_dir):
    with h5py.File(run_dir / "fields.h5", "w"):
        pass
    exits_with(fit.main, [str(run_dir)], "has no dataset deep/Z")


def test_foreign_hdf5_is_refused_by_name(run_dir):
    with h5py.File(run_dir / "fields.h5", "w") as f:
        f.create_dataset("deep/Z", data=[1.0])
    exits_with(fit.main, [str(run_dir)], "has no dataset deep/Xhalf")


@pytest.mark.parametrize("text, match", [
    ("{}", "has no key 'case'"),
    ("null", "holds a JSON NoneType, not an object"),
    ("[1, 2]", "holds a JSON list, not an object"),
    ('{"case": "x"', "not valid JSON"),
])
def test_damaged_fit_json_is_refused_by_name(run_dir, text, match):
    (run_dir / "fit.json").write_text(text)
    exits_with(report.main, [str(run_dir)], match)
    assert (run_dir / "fit.json.refused").read_text() == text


def test_fit_json_with_a_wrong_type_is_refused(run_dir):
    fitj = json.loads((run_dir / "fit.json").read_text())
    fitj["L"] = "thirty"
    (run_dir / "fit.json").write_text(json.dumps(fitj))
    exits_with(report.main, [str(run_dir)], "key 'L' is str 'thirty', expected float")


def test_a_committed_file_is_never_moved(tmp_path):
    """Outside a run directory (reference/, a user's folder) the refused file stays."""
    d = tmp_path / "published"
    d.mkdir()
    for f in ("case.json", "fields.h5"):
        shutil.copy(REF / f, d / f)
    (d / "fit.json").write_text("null")
    msg = exits_with(report.main, [str(d)], "holds a JSON NoneType")
    assert "left as it is" in msg
    assert (d / "fit.json").read_text() == "null"


def test_loaders_never_change_their_input(run_dir):
    before = (run_dir / "fields.h5").read_bytes()
    silo_io.load_fields(run_dir / "fields.h5")
    (run_dir / "fit.json").write_text("{}")
    with pytest.raises(silo_io.StageInputError):
        silo_io.load_fit(run_dir / "fit.json")
    assert (run_dir / "fields.h5").read_bytes() == before
    assert (run_dir / "fit.json").read_text() == "{}"


def test_read_only_run_directory_is_refused_before_the_work(run_dir, monkeypatch):
    import dem_cases.atomic as atomic

    def no_write(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")
    monkeypatch.setattr(atomic.tempfile, "NamedTemporaryFile", no_write)
    monkeypatch.setattr(fit, "fit_run", lambda *a, **k: pytest.fail("the fit ran before the check"))
    exits_with(fit.main, [str(run_dir)], f"cannot write in {run_dir}")
    monkeypatch.setattr(report, "load_run", lambda *a, **k: pytest.fail("the report read before the check"))
    exits_with(report.main, [str(run_dir)], f"cannot write in {run_dir}")


def test_full_disk_leaves_the_old_output_and_no_temporary_file(run_dir, monkeypatch):
    """The disk fills while fit.json is written: a named error, the old fit.json byte for
    byte, and no temporary file beside it."""
    import dem_cases.atomic as atomic
    old = (run_dir / "fit.json").read_bytes()
    real = Path.write_text

    def full(self, data, *a, **k):
        real(self, data[:100], *a, **k)      # part of it reached the disk
        raise OSError(errno.ENOSPC, "No space left on device", str(self))
    monkeypatch.setattr(atomic.Path, "write_text", full)
    exits_with(fit.main, [str(run_dir)], "No space left on device; nothing was replaced")
    assert (run_dir / "fit.json").read_bytes() == old
    assert not [p for p in run_dir.iterdir() if ".tmp" in p.name]
