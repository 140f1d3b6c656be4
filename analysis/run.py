"""A run or reference directory, opened once: ``Run(path)`` reads each of its files through
one reader (``case`` and ``fit`` JSON, ``fields`` lazily through analysis.fields_io), the
way MDAnalysis's Universe is the one handle on a simulation. Every stage that reads a run
takes a Run; nothing else parses case.json or fit.json.

    >>> run = Run("reference/ref-l30-b5")          # doctest: +SKIP
    >>> run.params["geometry"]["width"], run.fields["deep"]["Z"].shape, run.fit["K"]
"""
from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

from analysis.fields_io import StageInputError, load_fields

# what every fit.json holds, with its type (the report and the campaign read these)
FIT_REQUIRED = {"case": str, "geometry": str, "L": float, "B": float, "D": float, "b": float,
                "K": float, "K_stderr": float, "Q": float, "Q_meter": float, "lambda": float,
                "Z_data": list, "Jmax_data": list, "Jmax_se_data": list, "avalanche": dict}
CASE_REQUIRED = {"params": dict, "derived": dict}


def _type_ok(v, t) -> bool:
    if t is float:
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    return isinstance(v, t)


def load_json_output(path, required: dict | None = None) -> dict:
    """A JSON output of an earlier stage: an object with the ``required`` keys of the given
    types. Never changes the file; raises StageInputError (naming the file) otherwise."""
    path = Path(path)
    if not path.exists():
        raise StageInputError(path, "does not exist: run the earlier stage first", missing=True)
    if not path.is_file():
        raise StageInputError(path, "is not a file")
    try:
        obj = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise StageInputError(path, f"not valid JSON ({exc})") from None
    except OSError as exc:
        raise StageInputError(path, f"cannot be read ({exc.strerror})") from None
    if not isinstance(obj, dict):
        raise StageInputError(path, f"holds a JSON {type(obj).__name__}, not an object")
    for k, t in (required or {}).items():
        if k not in obj:
            raise StageInputError(path, f"has no key {k!r}: not an output of this harness's stage")
        if not _type_ok(obj[k], t):
            raise StageInputError(path, f"key {k!r} is {type(obj[k]).__name__} {obj[k]!r:.40}, "
                                        f"expected {t.__name__}")
    return obj


class Run:
    """One run directory (runs/<case> or reference/<case>)."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise StageInputError(self.path, "is not a run directory")

    def __repr__(self):
        return f"Run({str(self.path)!r})"

    @cached_property
    def case(self) -> dict:
        return load_json_output(self.path / "case.json", CASE_REQUIRED)

    @property
    def params(self) -> dict:
        return self.case["params"]

    @property
    def derived(self) -> dict:
        return self.case["derived"]

    @property
    def name(self) -> str:
        return self.params["case"]["name"]

    @cached_property
    def fields(self) -> dict:
        return load_fields(self.path / "fields.h5")

    @cached_property
    def fit(self) -> dict:
        return load_json_output(self.path / "fit.json", FIT_REQUIRED)

    def optional_json(self, name) -> dict | None:
        """run.json, fill.json, plateau.json...: the object, or None when absent."""
        p = self.path / name
        return load_json_output(p) if p.is_file() else None

    @property
    def recirculating(self) -> bool:
        """The one test of a recirculating drain (H held by re-inserting the metered grains)."""
        return bool(self.params["drain"].get("recirculate", False))

    @property
    def fixed_hhat(self) -> bool:
        """A silo held at fixed H^ by the gentle re-insertion (the layer is compared)."""
        return self.recirculating and self.params["drain"].get("reinsert", "rain") == "gentle"
