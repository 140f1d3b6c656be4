"""The current code refits committed reference runs from their fields.h5 and reproduces
their committed fit.json, and the report stage runs on them (no LIGGGHTS needed)."""
import json
import math
import shutil
from pathlib import Path

import pytest

from scripts import fit, report

ROOT = Path(__file__).resolve().parent.parent
# two widths, two gaps: the fit's deep-flow, layer and closure code paths
CASES = ["ref-l30-b5", "ref-l60-b8"]
# what records where and when the fit ran, not what it found
NOT_RESULTS = {"fit_harness_version", "run", "fill"}


# a quantity that is a cancellation (a difference the offset explains exactly) is zero to
# rounding: 4e-19 in one numpy build, 0.0 in another. Numbers this far below the smallest
# quantity fit.json holds (k ~ 1e-9 m^3/s^2, SI units throughout) are equal
ABS = 1e-17


def differences(a, b, path="", rel=1e-8):
    """Every place where two JSON values differ: numbers beyond ``rel`` (the refit runs the
    same arithmetic; 1e-8 leaves room for the order of floating-point sums in another
    numpy build) and beyond ABS, anything else when not equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in one" for k in set(a) ^ set(b)]
        for k in set(a) & set(b):
            if k not in NOT_RESULTS:
                out += differences(a[k], b[k], f"{path}/{k}", rel)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: lengths {len(a)} and {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]", rel)]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if math.isnan(a) and math.isnan(b):
            return []
        return [] if a == b or abs(a - b) <= max(rel * max(abs(a), abs(b)), ABS) else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def test_the_comparison_sees_a_change():
    assert differences({"a": [1.0, {"b": 2.0}]}, {"a": [1.0, {"b": 2.0 * (1 + 1e-7)}]})
    assert not differences({"a": 1.0, "run": 1}, {"a": 1.0 * (1 + 1e-12), "run": 2})
    # a cancellation's rounding is no change; the smallest real quantity's change still is
    assert not differences({"d": 4.3e-19}, {"d": 0.0})
    assert differences({"k": 2e-9}, {"k": 2e-9 * (1 + 1e-7)})


@pytest.mark.parametrize("case", CASES)
def test_refit_of_committed_fields_reproduces_fit_json(tmp_path, case):
    src = ROOT / "reference" / case
    d = tmp_path / case
    d.mkdir()
    for f in ("case.json", "fields.h5", "run.json", "fill.json"):
        shutil.copy(src / f, d / f)
    fit.main([str(d)])
    new = json.loads((d / "fit.json").read_text())
    old = json.loads((src / "fit.json").read_text())
    diff = differences(new, old)
    assert not diff, "\n".join(diff[:20])
    report.report(d)
    for f in ("index.html", "summary.json", "jmax.png", "local_K.png"):
        assert (d / "report" / f).is_file(), f
    # the layer's momentum balance is drawn where gated windows measured it
    assert (d / "report" / "layer_momentum.png").is_file() == bool(new.get("layer_momentum"))
    # a run whose descent windows were gated draws the layer's verdict windows
    if (new.get("avalanche") or {}).get("gates"):
        assert (d / "report" / "layer_verdict.png").is_file()
        assert "layer_verdict.png" in (d / "report" / "index.html").read_text()
