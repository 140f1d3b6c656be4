"""make publish: a published case is never deleted by a second publish, and a run made by
uncommitted code is refused (reference/VERSIONS.md could not name its code)."""
import json
import shutil

import h5py
import pytest

from scripts import reference
from scripts.silo_io import ROOT

REF = ROOT / "reference" / "ref-l30-b5"


@pytest.fixture
def run_dir(tmp_path):
    """A finished run's folder rebuilt from a published case (its compact outputs, the
    report and the dumps' completion marker)."""
    d = tmp_path / "runs" / "ref-l30-b5"
    d.mkdir(parents=True)
    for f in reference.FILES:
        shutil.copy2(REF / f, d / f)
    shutil.copytree(REF / "report", d / "report")
    (d / "dumps.done").write_text("")
    return d


def test_a_second_publish_moves_the_first_aside(run_dir, tmp_path):
    ref, aside = tmp_path / "reference", tmp_path / "aside"
    out = reference.publish(run_dir, ref_root=ref, aside_root=aside)
    (out / "marker").write_text("the first publication")
    reference.publish(run_dir, ref_root=ref, aside_root=aside)
    moved = list(aside.iterdir())
    assert len(moved) == 1 and moved[0].name.startswith("ref-l30-b5-")
    assert (moved[0] / "marker").read_text() == "the first publication"
    assert not (ref / "ref-l30-b5" / "marker").exists()
    assert json.loads((ref / "ref-l30-b5" / "fit.json").read_text())["K"] == json.loads(
        (REF / "fit.json").read_text())["K"]


@pytest.mark.parametrize("version", ["0123456789ab-dirty", "unknown"])
def test_fields_from_uncommitted_code_are_refused(run_dir, tmp_path, version):
    with h5py.File(run_dir / "fields.h5", "a") as f:
        f.attrs["harness_version"] = version
    with pytest.raises(SystemExit) as exc:
        reference.publish(run_dir, ref_root=tmp_path / "reference", aside_root=tmp_path / "aside")
    msg = str(exc.value)
    assert "fields.h5" in msg and version in msg
    assert not (tmp_path / "reference").exists()


def test_a_fit_from_uncommitted_code_is_refused(run_dir, tmp_path):
    fit = json.loads((run_dir / "fit.json").read_text())
    fit["fit_harness_version"] = "0123456789ab-dirty"
    (run_dir / "fit.json").write_text(json.dumps(fit))
    with pytest.raises(SystemExit, match="fit.json"):
        reference.publish(run_dir, ref_root=tmp_path / "reference", aside_root=tmp_path / "aside")
