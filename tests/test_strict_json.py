"""Every committed JSON file is strict JSON: no NaN or Infinity tokens (Python's json
writes them by default; other readers refuse them). dem_cases.atomic.strict_json writes
null instead, and this test parses every file as a strict reader would."""
import json
import subprocess
from pathlib import Path

import pytest

from dem_cases.atomic import strict_json

ROOT = Path(__file__).resolve().parent.parent


def _committed_json():
    out = subprocess.run(["git", "ls-files", "*.json"], cwd=ROOT, capture_output=True, text=True)
    return [ROOT / p for p in out.stdout.split()] if out.returncode == 0 else sorted(ROOT.rglob("reference/**/*.json"))


def _strict(text):
    def refuse(token):
        raise ValueError(f"non-standard token {token}")
    return json.loads(text, parse_constant=refuse)


def test_the_strict_reader_refuses_nan_and_the_writer_never_writes_it():
    with pytest.raises(ValueError):
        _strict('{"a": NaN}')
    with pytest.raises(ValueError):
        _strict('[Infinity]')
    assert _strict(strict_json({"a": float("nan"), "b": [float("inf"), 1.0]})) == {"a": None, "b": [None, 1.0]}


@pytest.mark.parametrize("path", _committed_json(), ids=lambda p: str(p.relative_to(ROOT)))
def test_committed_json_is_strict(path):
    _strict(path.read_text())
