"""Typed results. A verdict of the harness is a dataclass whose fields are its numbers,
with one convention for errors: the standard error of ``x`` is the field ``x_se`` (as in
every ``model`` result).

``Result.to_json`` writes each field under the name fit.json and summary.json use: the
token ``se`` becomes ``stderr`` (``K_se`` -> ``K_stderr``, ``K_se_rows`` ->
``K_stderr_rows``, ``Z0_se`` -> ``Z0_stderr``), and a field whose metadata gives ``json``
keeps that key (the per-row arrays ``Jmax_se_data``, ``residual_se_data``, whose names
predate the rule). Nested dicts (``estimators``, from ``model.calibrate``) are written
as they are. A field declared ``optional`` is left out of the JSON while it is None; a
field whose value is ``UNSET`` is left out too (for results in which None is a value: "no
verdict" is written as null, a quantity never computed not at all).

A field made with ``quantity(label, unit, scale)`` is also a row of the report's table
of fitted quantities (``Result.table``): a new fitted quantity is one field here and the
line that computes it, and shows up in the JSON and in the report.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import MISSING, field
from typing import Any

import numpy as np


class _Unset:
    """A field not computed for this result (left out of the JSON)."""

    def __repr__(self):
        return "UNSET"

    def __bool__(self):
        return False


UNSET = _Unset()


def quantity(label: str | None = None, unit: str = "", scale: float = 1.0, *, json: str | None = None,
             optional: bool = False, default: Any = MISSING, fmt: str = ".3f", internal: bool = False,
             none: str = "-"):
    """A dataclass field with its report label, unit (of the value times ``scale``), the
    JSON key when it is not the rule's, whether it may be absent (None), whether it is
    kept for the caller only (``internal``: indices for the figures, never written), and
    what the report's table says when it is None (``none``)."""
    md = {"label": label, "unit": unit, "scale": scale, "json": json, "optional": optional, "fmt": fmt,
          "internal": internal, "none": none}
    if optional and default is MISSING:
        default = None
    return field(default=default, metadata=md)


def json_name(name: str) -> str:
    """The fit.json key of a field: every ``se`` token spelled ``stderr``."""
    return "_".join("stderr" if t == "se" else t for t in name.split("_"))


def _plain(v):
    if isinstance(v, Result):
        return v.to_json()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


class Result:
    """Base of the typed results (subclasses are dataclasses)."""

    @classmethod
    def json_key(cls, name: str) -> str:
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        return f.metadata.get("json") or json_name(name)

    def to_json(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.metadata.get("internal") or v is UNSET or (v is None and f.metadata.get("optional")):
                continue
            out[f.metadata.get("json") or json_name(f.name)] = _plain(v)
        return out

    @classmethod
    def table(cls, obj: dict) -> list[tuple[str, str]]:
        """(label with unit, "value ± error") for every labelled field present in ``obj``
        (a fit.json or summary.json block written by to_json), its error from the field
        named ``<name>_se`` where there is one."""
        names = {f.name for f in dataclasses.fields(cls)}
        rows = []
        for f in dataclasses.fields(cls):
            md = f.metadata
            key = md.get("json") or json_name(f.name)
            if not md.get("label") or key not in obj:
                continue
            v = obj[key]
            if isinstance(v, bool) or v is None:
                rows.append((md["label"], md.get("none", "-") if v is None else ("yes" if v else "no")))
                continue
            if not isinstance(v, (int, float)):
                rows.append((md["label"], str(v)))
                continue
            s = md["scale"]
            text = f"{(v if s == 1.0 else v * s):{md['fmt']}}" if math.isfinite(v) else "-"
            se_name = f.name + "_se"
            if se_name in names:
                e = obj.get(cls.json_key(se_name))
                if isinstance(e, (int, float)) and math.isfinite(e):
                    text += f" ± {e * s:{md['fmt']}}"
            rows.append((md["label"] + (f" ({md['unit']})" if md["unit"] else ""), text))
        return rows
