"""Fast parsing of whitespace-separated numbers for the text-dump reader.

A small C routine (``_fastparse.c``, written for this harness) compiled on first use with
the system C compiler into a per-user cache; every value equals what ``strtod`` (and
Python's ``float``) gives. Without a compiler the reader falls back to numpy's loadtxt,
about 2.5x slower. ``make deps`` builds it ahead of time.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

SRC = Path(__file__).with_name("_fastparse.c")
_lib = None
_tried = False


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "silo-harness"


def build(verbose: bool = False):
    """Compile the parser (if needed) and return the loaded library, or None."""
    global _lib, _tried
    if _lib is not None or _tried:
        return _lib
    _tried = True
    tag = hashlib.sha256(SRC.read_bytes()).hexdigest()[:12]
    so = _cache_dir() / f"fastparse-{tag}.so"
    if not so.exists():
        cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
        if cc is None:
            return None
        so.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=so.parent)
        os.close(fd)
        r = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", tmp, str(SRC)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            os.unlink(tmp)
            if verbose:
                print(r.stderr)
            return None
        os.replace(tmp, so)
    lib = ctypes.CDLL(str(so))
    lib.parse_doubles.restype = ctypes.c_long
    lib.parse_doubles.argtypes = [ctypes.c_char_p, ctypes.c_long,
                                  np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS"), ctypes.c_long]
    _lib = lib
    return lib


def parse(body: bytes, expected: int) -> np.ndarray | None:
    """Up to ``expected`` + 1 numbers of ``body`` (one more reveals extra values), or None
    when the C parser is unavailable. Raises ValueError at a token that is not a number."""
    lib = build()
    if lib is None:
        return None
    out = np.empty(expected + 1)
    n = lib.parse_doubles(body, len(body), out, expected + 1)
    if n < 0:
        pos = -n - 1
        raise ValueError(f"not a number at byte {pos}: {body[pos:pos + 20]!r}")
    return out[:n]
