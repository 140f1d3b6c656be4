"""Readers for LIGGGHTS particle dumps: text (``dump custom``) and binary (``.bin``).

Both yield ``Frame`` objects with absolute coordinates, any number of frames per file and
a grain count that may change from frame to frame (grains leave through the orifice).

Formats
- Text: blocks of ``ITEM: TIMESTEP`` / ``ITEM: NUMBER OF ATOMS`` / ``ITEM: BOX BOUNDS`` /
  ``ITEM: ATOMS <columns>`` followed by one line per grain; columns in any order.
- Binary (LIGGGHTS 3.8 ``dump custom`` to a file ending in ``.bin``), per frame: int64
  step, int64 natoms, int32 triclinic flag, 6 int32 boundary flags, 6 float64 box bounds,
  int32 columns per grain, int32 number of chunks, then per chunk an int32 count and that
  many float64 values (row-major). The file carries no column names: they are passed in
  (the harness's decks write ``HARNESS_COLUMNS``).

MDAnalysis (``mdanalysis_frames``) is offered for comparison and for users who want its
ecosystem: its LAMMPS dump reader refuses a changing atom count, returns float32 sorted
by id and shifts positions by the box's lower bounds; the wrapper undoes the shift and
reports the refusal as a ``DumpError``.
"""
from __future__ import annotations

import glob
import mmap
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

HARNESS_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")
REQUIRED = ("x", "z", "vx", "vz")


class DumpError(ValueError):
    """A dump that cannot be read; the message names the file and the frame."""


@dataclass
class Frame:
    step: int
    box: np.ndarray            # (3, 2) lower and upper bounds, m
    columns: tuple[str, ...]
    data: np.ndarray           # (natoms, ncolumns) float64
    source: str = ""

    @property
    def _cols(self) -> np.ndarray:
        # column-major copy made once: contiguous columns are much faster to compute with
        if not hasattr(self, "_t"):
            self._t = np.ascontiguousarray(self.data.T)
        return self._t

    @property
    def natoms(self) -> int:
        return self.data.shape[0]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._cols[self.columns.index(name)]
        except ValueError:
            raise DumpError(f"{self.source}: frame at step {self.step} has no column {name!r} "
                            f"(columns: {' '.join(self.columns)})") from None

    def has(self, name: str) -> bool:
        return name in self.columns


# ------------------------------------------------------------------------------ text
def _parse_floats(body: bytes, ncol: int, natoms: int = 0) -> np.ndarray:
    """Whitespace-separated numbers of a frame body, flattened: the harness's C parser
    (analysis.fastparse) when it can be built, else numpy's loadtxt; a malformed token
    gives NaN there so that the caller reports a clear count mismatch or NaN error."""
    import io
    from . import fastparse
    try:
        fast = fastparse.parse(body, natoms * ncol)
        if fast is not None:
            return fast
    except ValueError:
        pass
    try:
        return np.loadtxt(io.BytesIO(body), dtype=float, ndmin=2).ravel()
    except ValueError:
        out = []
        for tok in body.split():
            try:
                out.append(float(tok))
            except ValueError:
                out.append(np.nan)
        return np.array(out)


_NONSPACE = re.compile(rb"\S")


def _text_frames(path: str, allow_partial: bool) -> Iterator[Frame]:
    # memory-mapped: a many-frame file is paged in frame by frame, never held whole
    with open(path, "rb") as fh:
        if os.fstat(fh.fileno()).st_size == 0:
            return
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as raw:
            yield from _text_frames_of(raw, path, allow_partial)


def _text_frames_of(raw, path: str, allow_partial: bool) -> Iterator[Frame]:
    pos, index, n = 0, 0, len(raw)
    while pos < n:
        m = _NONSPACE.search(raw, pos)
        if m is None:                 # only whitespace left
            return
        pos = m.start()
        try:
            start = pos
            def line():
                nonlocal pos
                end = raw.find(b"\n", pos)
                if end < 0:
                    end = n
                s = raw[pos:end]
                pos = end + 1
                return s.decode("ascii").strip()
            if line() != "ITEM: TIMESTEP":
                raise DumpError(f"{path}: frame {index}: expected 'ITEM: TIMESTEP' at byte {start}")
            step = int(line())
            if line() != "ITEM: NUMBER OF ATOMS":
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: NUMBER OF ATOMS'")
            natoms = int(line())
            if not line().startswith("ITEM: BOX BOUNDS"):
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: BOX BOUNDS'")
            box = np.array([[float(v) for v in line().split()[:2]] for _ in range(3)])
            head = line()
            if not head.startswith("ITEM: ATOMS"):
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: ATOMS'")
            cols = tuple(head.split()[2:])
        except (ValueError, UnicodeDecodeError, IndexError) as exc:
            if isinstance(exc, DumpError):
                raise
            raise DumpError(f"{path}: frame {index}: corrupt header ({exc})") from None
        # the body runs to the next frame's header (or the end of the file)
        end = raw.find(b"ITEM: TIMESTEP", pos)
        last = end < 0
        end = n if last else end
        vals = _parse_floats(raw[pos:end], len(cols), natoms) if natoms else np.empty(0)
        if vals.size != natoms * len(cols):
            if last and vals.size < natoms * len(cols):
                if allow_partial:
                    return
                raise DumpError(f"{path}: frame {index} (step {step}) is truncated: "
                                f"{vals.size // max(len(cols), 1)} of {natoms} grains")
            raise DumpError(f"{path}: frame {index} (step {step}) is corrupt: {vals.size} values "
                            f"for {natoms} grains x {len(cols)} columns")
        yield Frame(step, box, cols, vals.reshape(natoms, len(cols)), f"{path}")
        pos = end
        index += 1


# ---------------------------------------------------------------------------- binary
_HEAD = struct.Struct("<qqi6i6dii")


def _binary_frames(path: str, columns, allow_partial: bool) -> Iterator[Frame]:
    raw = Path(path).read_bytes()
    pos, index, n = 0, 0, len(raw)
    cols = tuple(columns)
    while pos < n:
        def fail(why):
            if allow_partial:
                return True
            raise DumpError(f"{path}: frame {index}{step_txt} {why}")
        step_txt = ""
        if pos + _HEAD.size > n:
            if fail("is truncated (incomplete header)"):
                return
        h = _HEAD.unpack_from(raw, pos)
        step, natoms, tri = h[0], h[1], h[2]
        step_txt = f" (step {step})"
        box = np.array(h[9:15]).reshape(3, 2)
        ncol, nchunk = h[15], h[16]
        if natoms < 0 or tri not in (0, 1) or ncol <= 0 or nchunk < 0 or natoms > 10 ** 10:
            raise DumpError(f"{path}: frame {index}{step_txt} is corrupt (header: natoms {natoms}, "
                            f"triclinic {tri}, columns {ncol}, chunks {nchunk})")
        if tri:
            raise DumpError(f"{path}: frame {index}{step_txt}: triclinic boxes are not supported")
        if ncol != len(cols):
            raise DumpError(f"{path}: frame {index}{step_txt} has {ncol} columns per grain but "
                            f"{len(cols)} names were given ({' '.join(cols)})")
        pos += _HEAD.size
        parts = []
        for _ in range(nchunk):
            if pos + 4 > n:
                if fail("is truncated (missing chunk)"):
                    return
            (cnt,) = struct.unpack_from("<i", raw, pos)
            pos += 4
            if cnt < 0 or pos + 8 * cnt > n:
                if cnt >= 0 and fail("is truncated (chunk shorter than its count)"):
                    return
                raise DumpError(f"{path}: frame {index}{step_txt} is corrupt (chunk count {cnt})")
            parts.append(np.frombuffer(raw, dtype="<f8", count=cnt, offset=pos))
            pos += 8 * cnt
        vals = np.concatenate(parts) if parts else np.empty(0)
        if vals.size != natoms * ncol:
            raise DumpError(f"{path}: frame {index}{step_txt} is corrupt: {vals.size} values for "
                            f"{natoms} grains x {ncol} columns")
        yield Frame(step, box, cols, vals.reshape(natoms, ncol), f"{path}")
        index += 1


# --------------------------------------------------------------------------- public
def expand(pattern) -> list[str]:
    """Files matching a glob (or a list of paths), ordered by the step in their name when
    they carry one (dump.<step>.bin), else by name."""
    files = [str(f) for f in pattern] if isinstance(pattern, (list, tuple)) else glob.glob(str(pattern))
    if not files:
        raise DumpError(f"dumps = {pattern!r}: no file matches")

    def key(f):
        parts = os.path.basename(f).split(".")
        nums = [p for p in parts if p.isdigit()]
        return (int(nums[-1]) if nums else -1, f)
    return sorted(files, key=key)


def read_frames(pattern, columns=HARNESS_COLUMNS, allow_partial_last: bool = False) -> Iterator[Frame]:
    """All frames of all files matching ``pattern``, in order. ``.bin`` files are read
    as binary with the given column names, anything else as text. With
    ``allow_partial_last`` an incomplete final frame (a run still writing) is skipped."""
    files = expand(pattern)
    for i, f in enumerate(files):
        last = allow_partial_last and i == len(files) - 1
        if f.endswith(".bin"):
            yield from _binary_frames(f, columns, last)
        else:
            yield from _text_frames(f, last)


def mdanalysis_frames(path, columns=HARNESS_COLUMNS) -> Iterator[Frame]:
    """Frames of one text dump through MDAnalysis's LAMMPSDUMP reader, with positions
    shifted back to absolute coordinates and velocities and radius from its
    ``additional_columns``. Raises DumpError where MDAnalysis refuses a changing count."""
    import warnings
    import MDAnalysis as mda
    extra = [c for c in columns if c not in ("id", "type", "x", "y", "z", "vx", "vy", "vz")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            u = mda.Universe(str(path), format="LAMMPSDUMP", additional_columns=extra,
                             lammps_coordinate_convention="unscaled")
        except Exception as exc:
            raise DumpError(f"{path}: MDAnalysis cannot read it ({exc})") from None
        boxes = [f.box for f in _text_frames(str(path), False)]
        try:
            for i, ts in enumerate(u.trajectory):
                box = boxes[i]
                pos = ts.positions.astype(float) + box[:, 0]
                vel = ts.velocities.astype(float) if ts.has_velocities else np.zeros_like(pos)
                cols = ["id", "type", "x", "y", "z", "vx", "vy", "vz"] + extra
                data = np.column_stack([u.atoms.ids.astype(float),
                                        u.atoms.types.astype(float), pos, vel]
                                       + [np.asarray(ts.data[c], float) for c in extra])
                yield Frame(int(ts.data.get("step", i)), box, tuple(cols), data, str(path))
        except (ValueError, RuntimeError) as exc:
            raise DumpError(f"{path}: MDAnalysis refuses frame {i}: {exc}") from None
