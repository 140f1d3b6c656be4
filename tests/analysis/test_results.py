"""Typed results (analysis.results): one error convention, fit.json's names kept, and a new
quantity added in one place reaching the JSON and the report."""
import dataclasses
import json
from pathlib import Path

import pytest

from analysis.deep_flow import DeepVerdict
from analysis.results import Result, json_name, quantity

ROOT = Path(__file__).resolve().parents[2]


def test_the_error_token_is_spelled_stderr_in_json():
    assert json_name("K_se") == "K_stderr"
    assert json_name("K_se_rows") == "K_stderr_rows"
    assert json_name("K_virtual_origin_se") == "K_virtual_origin_stderr"
    # "se" only as a whole token: names that merely contain the letters are kept
    assert json_name("residual_trend_flag") == "residual_trend_flag"
    assert json_name("sensor_base") == "sensor_base"


@dataclasses.dataclass
class _Toy(Result):
    width: float = quantity("width", "mm", 1e3)
    width_se: float = quantity()
    rows: list = quantity(json="rows_se_data")
    note: str | None = quantity(optional=True)


def test_a_new_quantity_reaches_the_json_and_the_report_table():
    """One field declared: its value and error under the rule's names, its row in the
    table with the unit and the scaled value ± error; an absent optional field is left out."""
    t = _Toy(width=0.0123, width_se=0.0004, rows=[1, 2])
    js = t.to_json()
    assert js == {"width": 0.0123, "width_stderr": 0.0004, "rows_se_data": [1, 2]}
    assert _Toy.table(js) == [("width (mm)", "12.300 ± 0.400")]
    assert _Toy(width=1.0, width_se=0.1, rows=[], note="n").to_json()["note"] == "n"


def test_adding_a_field_to_the_deep_verdict_is_one_declaration():
    """A subclass with one more labelled quantity: the report's table of the deep-flow
    fit (built by DeepVerdict.table) lists it, with nothing else to edit."""
    fit = json.loads((ROOT / "reference" / "ref-l30-b5" / "fit.json").read_text())

    @dataclasses.dataclass
    class Extended(DeepVerdict):
        K_extra: float = quantity("an extra K", "mm", 1e3, default=0.0)
        K_extra_se: float = quantity(default=0.0)

    fit = {**fit, "K_extra": 2e-3, "K_extra_stderr": 1e-4}
    rows = dict(Extended.table(fit))
    assert rows["an extra K (mm)"] == "2.000 ± 0.100"
    assert len(rows) == len(DeepVerdict.table(fit)) + 1


@pytest.mark.parametrize("case", ["ref-l30-b5", "ref-l60-b8", "ref-l30-b5-recirc"])
def test_committed_fit_json_holds_every_deep_verdict_key(case):
    """The committed reference outputs were written by the dict-built fit: every key the
    typed verdict writes (optional ones aside) is one of theirs, so no name changed."""
    fit = json.loads((ROOT / "reference" / case / "fit.json").read_text())
    for f in dataclasses.fields(DeepVerdict):
        if f.metadata.get("optional"):
            continue
        assert DeepVerdict.json_key(f.name) in fit, f.name


def test_the_report_shows_every_labelled_deep_quantity(tmp_path):
    """scripts/report.py's page for a committed fit.json carries a row for each labelled
    field of the verdict."""
    from scripts import report
    fit = json.loads((ROOT / "reference" / "ref-l30-b5" / "fit.json").read_text())
    report.write_index(tmp_path, fit, [])
    page = (tmp_path / "index.html").read_text()
    import html
    for label, _ in DeepVerdict.table(fit):
        assert html.escape(label) in page
