"""Atomic outputs: a file appears under its final name only once it is complete.

Every output of the harness (decks, case.json, thermo and outflow tables, fields.h5,
fit.json, figures, reports) is written to a temporary name beside its final one and
renamed (``os.replace`` is atomic within a file system), so a crash or an interrupt never
leaves a file that looks complete.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block ends
    normally, delete it otherwise. ``suffix`` keeps an extension that a writer needs
    (matplotlib picks the format from it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(path, data):
    """Write text or bytes to ``path`` atomically."""
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)


def require_writable(folder):
    """Refuse before any work when outputs cannot be written into ``folder``."""
    folder = Path(folder)
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-check"):
            pass
    except OSError as exc:
        raise PermissionError(exc.errno, f"cannot write in {folder} ({exc.strerror})", str(folder)) from None


def plain(obj):
    """``obj`` with numpy scalars and arrays as Python numbers and lists, and every
    non-finite float (NaN, +-Infinity, which strict JSON has no word for) as None."""
    import math
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):   # numpy array or scalar
        return plain(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def strict_json(obj, **kw) -> str:
    """Strict JSON text of ``obj`` (plain(): no NaN or Infinity tokens; they become null)."""
    import json
    return json.dumps(plain(obj), allow_nan=False, **kw)
