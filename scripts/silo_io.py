"""Shared loading of a run directory's fields.h5 and case.json for the fit and report
scripts (thin layer; no physics). The project is installed into its virtual environment
(`pip install -e .`, done by make), so the scripts import model, analysis and dem_cases
as packages."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from analysis.fields_io import FIELDS_REQUIRED, FIELDS_REQUIRED_ATTRS, StageInputError, load_fields  # noqa: F401
from dem_cases.atomic import atomic_path, atomic_write, require_writable, strict_json  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent


from analysis.run import FIT_REQUIRED, Run, load_json_output  # noqa: F401,E402  (the one reader)


def load_fit(path) -> dict:
    return load_json_output(path, FIT_REQUIRED)


def load_run(run_dir) -> tuple[dict, dict]:
    r = Run(run_dir)
    return r.case, r.fields


def set_aside(path) -> str:
    """What the command line does with an input it refused: inside a run directory (one
    with a rendered deck) the file is renamed to <name>.refused, so that the next make
    rebuilds it; anywhere else (reference/, a user's folder) it is left as it is."""
    path = Path(path)
    if not path.exists() or not (path.parent / "in.silo").is_file():
        return "left as it is"
    dest = path.with_name(path.name + ".refused")
    if dest.is_dir():
        shutil.rmtree(dest)
    path.rename(dest)
    return f"moved to {dest.name}; the next make rebuilds {path.name}"


def command_line(fn):
    """Entry point wrapper: a refused input or an output that cannot be written ends the
    command with one line naming the file, and exit code 1, never a traceback."""
    import functools
    import sys

    @functools.wraps(fn)
    def wrapped(*a, **k):
        try:
            return fn(*a, **k)
        except StageInputError as exc:
            what = "" if exc.missing else f" ({set_aside(exc.path)})"
            sys.exit(f"error: {exc}{what}")
        except OSError as exc:   # a read-only folder, a full disk: the old output is untouched
            sys.exit(f"error: {exc.filename or ''}: {exc.strerror or exc}; nothing was replaced")
        except ValueError as exc:  # a run the stage cannot handle (too few rows, bad option)
            sys.exit(f"error: {exc}")
    return wrapped


def atomic_json(path, obj):
    atomic_write(path, strict_json(obj, indent=2, sort_keys=True))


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
    tmp, final = Path(tmp), Path(final)
    old = final.with_name(final.name + ".old")
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
