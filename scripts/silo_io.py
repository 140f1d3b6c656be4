"""Shared loading of a run directory's fields.h5 and case.json for the fit and report
scripts (thin layer; no physics). The project is installed into its virtual environment
(`pip install -e .`, done by make), so the scripts import model, analysis and dem_cases
as packages."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from dem_cases.atomic import atomic_path, atomic_write

ROOT = Path(__file__).resolve().parent.parent


def load_fields(path) -> dict:
    """fields.h5 as nested dicts of numpy arrays, attributes under 'attrs'."""
    def grp(g):
        out = {k: (grp(v) if isinstance(v, h5py.Group) else v[()]) for k, v in g.items()}
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        return out
    try:
        with h5py.File(path, "r") as f:
            return grp(f)
    except FileNotFoundError:
        raise SystemExit(f"error: {path} does not exist: run `make coarse-grain CASE=...` first") from None
    except OSError as exc:
        # an unreadable output must not block make: remove it so that the stage reruns
        Path(path).unlink(missing_ok=True)
        raise SystemExit(f"error: {path} is not a readable HDF5 file ({exc}); removed it, "
                         "rerun make to rebuild it") from None


def load_json_output(path) -> dict:
    """A JSON output of an earlier stage (fit.json); an unreadable one is removed so that
    make rebuilds it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit(f"error: {path} does not exist: run the earlier stage first") from None
    except ValueError as exc:
        path.unlink(missing_ok=True)
        raise SystemExit(f"error: {path} is not valid JSON ({exc}); removed it, rerun make to "
                         "rebuild it") from None


def load_run(run_dir) -> tuple[dict, dict]:
    run_dir = Path(run_dir)
    case = json.loads((run_dir / "case.json").read_text())
    return case, load_fields(run_dir / "fields.h5")


def atomic_json(path, obj):
    atomic_write(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable))


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o))


def save_figure(fig, path):
    """Write a matplotlib figure atomically (temporary name, then rename) and close it."""
    import matplotlib.pyplot as plt
    with atomic_path(path, suffix=Path(path).suffix) as tmp:
        fig.savefig(tmp, bbox_inches="tight", dpi=110)
    plt.close(fig)


def replace_dir(tmp, final):
    """Swap a finished output folder into place, so a crash never leaves a half report."""
    import shutil
    tmp, final = Path(tmp), Path(final)
    old = final.with_name(final.name + ".old")
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def windows(fields) -> list[dict]:
    s = fields.get("surface", {})
    return [s[k] for k in sorted(s) if k.startswith("window_")]


def layer_cells(w) -> np.ndarray:
    """The avalanching layer's cells in a descent window: |V - V0| above a tenth of its
    peak and a solid fraction above 0.3 (none when the window has no finite |V - V0|)."""
    ds = w.get("dspeed")
    if ds is None or not np.isfinite(ds).any():
        return np.zeros(np.shape(w["phi"]), bool)
    with np.errstate(invalid="ignore"):
        return (ds > 0.1 * np.nanmax(ds)) & (w["phi"] > 0.3)


def wall_slip_speed(deep):
    """The grains' speed at the front wall (the deep front layer's), else the gap average."""
    return deep["front"]["speed"] if "front" in deep and "speed" in deep["front"] else deep["speed"]


def nrms(model, data):
    """Normalised RMS difference sqrt(mean((m - d)^2)) / sqrt(mean(d^2)) over finite pairs."""
    m, d = np.asarray(model, float), np.asarray(data, float)
    ok = np.isfinite(m) & np.isfinite(d)
    if ok.sum() == 0 or not np.any(d[ok]):
        return float("nan")
    return float(np.sqrt(np.mean((m[ok] - d[ok]) ** 2)) / np.sqrt(np.mean(d[ok] ** 2)))
