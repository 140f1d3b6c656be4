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

from dem_cases.case import DUMP_COLUMNS

HARNESS_COLUMNS = DUMP_COLUMNS     # the harness's grain columns (dem_cases.case)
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
    (analysis.fastparse) when it can be built, else numpy's loadtxt. A token that is not
    a number raises ValueError naming it."""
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
        for k, tok in enumerate(body.split()):
            try:
                float(tok)
            except ValueError:
                raise ValueError(f"value {k} (grain {k // max(ncol, 1)}, column {k % max(ncol, 1)}) "
                                 f"is not a number: {tok[:40]!r}") from None
        raise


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
        # the frame runs to the next frame's header (or the end of the file)
        nxt = raw.find(b"ITEM: TIMESTEP", pos + 1)
        last = nxt < 0
        try:
            start = pos
            def line():
                nonlocal pos
                end = raw.find(b"\n", pos)
                if end < 0 or (not last and end >= nxt):
                    raise IndexError("header ends inside a line")
                s = raw[pos:end]
                pos = end + 1
                return s.decode("ascii").strip()
            if line() != "ITEM: TIMESTEP":
                raise DumpError(f"{path}: frame {index}: expected 'ITEM: TIMESTEP' at byte {start}")
            step = int(line())
            if line() != "ITEM: NUMBER OF ATOMS":
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: NUMBER OF ATOMS'")
            natoms = int(line())
            if natoms < 0:
                raise ValueError(f"negative grain count {natoms}")
            if not line().startswith("ITEM: BOX BOUNDS"):
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: BOX BOUNDS'")
            box = np.array([[float(v) for v in line().split()[:2]] for _ in range(3)])
            head = line()
            if not head.startswith("ITEM: ATOMS"):
                raise DumpError(f"{path}: frame {index} (step {step}): expected 'ITEM: ATOMS'")
            cols = tuple(head.split()[2:])
        except (ValueError, UnicodeDecodeError, IndexError) as exc:
            if isinstance(exc, DumpError) and not last:
                raise
            if last and allow_partial:
                return                # a run still writing its last frame's header
            if isinstance(exc, DumpError):
                raise
            kind = "is truncated inside its header" if last else "has a corrupt header"
            raise DumpError(f"{path}: frame {index} {kind} ({exc})") from None
        end = n if last else nxt
        body = raw[pos:end]
        # LIGGGHTS ends every grain's line with a newline: a last frame whose body does
        # not end with one was cut, possibly inside its last number
        cut = last and natoms > 0 and not body.rstrip(b" \t").endswith(b"\n")
        try:
            vals = _parse_floats(body, len(cols), natoms) if natoms else np.empty(0)
        except ValueError as exc:
            if not (cut and allow_partial):
                raise DumpError(f"{path}: frame {index} (step {step}): {exc}") from None
            return
        if vals.size != natoms * len(cols) or cut:
            if last and (vals.size < natoms * len(cols) or cut):
                if allow_partial:
                    return
                raise DumpError(f"{path}: frame {index} (step {step}) is truncated: "
                                f"{vals.size // max(len(cols), 1)} of {natoms} grains"
                                + (", the last line cut" if cut else ""))
            raise DumpError(f"{path}: frame {index} (step {step}) is corrupt: {vals.size} values "
                            f"for {natoms} grains x {len(cols)} columns")
        data = vals.reshape(natoms, len(cols))
        _check_finite(data, cols, path, index, step)
        yield Frame(step, box, cols, data, f"{path}")
        pos = end
        index += 1


def _check_finite(data, cols, path, index, step):
    bad = ~np.isfinite(data)
    if bad.any():
        j = int(np.flatnonzero(bad.any(axis=0))[0])
        raise DumpError(f"{path}: frame {index} (step {step}): {int(bad[:, j].sum())} non-finite "
                        f"values in column {cols[j]!r}")


# ---------------------------------------------------------------------------- binary
_HEAD = struct.Struct("<qqi6i6dii")


def _binary_walk(raw, path: str, ncol_expected, allow_partial: bool, payload: bool):
    """The one walker over binary frames: yields (index, step, natoms, box, ncol, values)
    with values None when payload is False (headers and chunk counts are still checked)."""
    pos, index, n = 0, 0, len(raw)
    while pos < n:
        step_txt = ""

        def fail(why):
            if allow_partial:
                return True
            raise DumpError(f"{path}: frame {index}{step_txt} {why}")
        if pos + _HEAD.size > n:
            if fail("is truncated (incomplete header)"):
                return
        h = _HEAD.unpack_from(raw, pos)
        step, natoms, tri = h[0], h[1], h[2]
        step_txt = f" (step {step})"
        box = np.array(h[9:15]).reshape(3, 2)
        ncol, nchunk = h[15], h[16]
        if (step < 0 or natoms < 0 or tri not in (0, 1) or ncol <= 0 or nchunk < 0
                or natoms > 10 ** 10 or not np.isfinite(box).all()):
            raise DumpError(f"{path}: frame {index}{step_txt} is corrupt (header: natoms {natoms}, "
                            f"triclinic {tri}, columns {ncol}, chunks {nchunk})")
        if tri:
            raise DumpError(f"{path}: frame {index}{step_txt}: triclinic boxes are not supported")
        if ncol_expected is not None and ncol != ncol_expected:
            raise DumpError(f"{path}: frame {index}{step_txt} has {ncol} columns per grain but "
                            f"{ncol_expected} names were given")
        pos += _HEAD.size
        parts, total = [], 0
        for _ in range(nchunk):
            if pos + 4 > n:
                if fail("is truncated (missing chunk)"):
                    return
            (cnt,) = struct.unpack_from("<i", raw, pos)
            pos += 4
            if cnt < 0:
                raise DumpError(f"{path}: frame {index}{step_txt} is corrupt (chunk count {cnt})")
            if pos + 8 * cnt > n:
                if fail("is truncated (chunk shorter than its count)"):
                    return
            if payload:
                parts.append(np.frombuffer(raw, dtype="<f8", count=cnt, offset=pos))
            pos += 8 * cnt
            total += cnt
        if total != natoms * ncol:
            raise DumpError(f"{path}: frame {index}{step_txt} is corrupt: {total} values for "
                            f"{natoms} grains x {ncol} columns")
        vals = (np.concatenate(parts) if parts else np.empty(0)) if payload else None
        yield index, step, natoms, box, ncol, vals
        index += 1


def _binary_frames(path: str, columns, allow_partial: bool) -> Iterator[Frame]:
    raw = Path(path).read_bytes()
    cols = tuple(columns)
    for index, step, natoms, box, ncol, vals in _binary_walk(raw, path, len(cols), allow_partial, True):
        data = vals.reshape(natoms, ncol)
        _check_finite(data, cols, path, index, step)
        yield Frame(step, box, cols, data, f"{path}")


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


def _check_not_empty(f: str, last: bool) -> bool:
    """False for an empty file that may be skipped (the last one of a run still writing)."""
    if os.path.getsize(f) == 0:
        if last:
            return False
        raise DumpError(f"{f}: the file is empty (a frame lost by a crash or a full disk)")
    return True


def read_frames(pattern, columns=HARNESS_COLUMNS, allow_partial_last: bool = False) -> Iterator[Frame]:
    """All frames of all files matching ``pattern``, in order. ``.bin`` files are read
    as binary with the given column names, anything else as text. With
    ``allow_partial_last`` an incomplete final frame (a run still writing) is skipped.
    Every frame has the columns of the first, and only finite values."""
    files = expand(pattern)
    first_cols = None
    for i, f in enumerate(files):
        last = allow_partial_last and i == len(files) - 1
        if not _check_not_empty(f, last):
            return
        frames = _binary_frames(f, columns, last) if f.endswith(".bin") else _text_frames(f, last)
        for fr in frames:
            if first_cols is None:
                first_cols = fr.columns
            elif fr.columns != first_cols:
                raise DumpError(f"{f}: frame at step {fr.step} has columns {' '.join(fr.columns)}, "
                                f"the first frame had {' '.join(first_cols)}")
            yield fr


def frame_headers(pattern, columns=HARNESS_COLUMNS, allow_partial_last: bool = False) -> np.ndarray:
    """(step, natoms) of every frame, (frames, 2) int64; binary files are walked without
    reading their grains (the same checks of headers and chunk counts as read_frames)."""
    files = expand(pattern)
    out = []
    for i, f in enumerate(files):
        last = allow_partial_last and i == len(files) - 1
        if not _check_not_empty(f, last):
            break
        if f.endswith(".bin"):
            with open(f, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as raw:
                out += [(st, na) for _, st, na, _, _, _ in _binary_walk(raw, f, len(columns), last, False)]
        else:
            out += [(fr.step, fr.natoms) for fr in _text_frames(f, last)]
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def mdanalysis_frames(path, columns=HARNESS_COLUMNS) -> Iterator[Frame]:
    """Frames of one text dump through MDAnalysis's LAMMPSDUMP reader, with positions
    shifted back to absolute coordinates and velocities and radius from its
    ``additional_columns``. Raises DumpError where MDAnalysis refuses a changing count."""
    import warnings
    import MDAnalysis as mda
    extra = [c for c in columns if c not in HARNESS_COLUMNS[:8]]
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
                cols = list(HARNESS_COLUMNS[:8]) + extra
                data = np.column_stack([u.atoms.ids.astype(float),
                                        u.atoms.types.astype(float), pos, vel]
                                       + [np.asarray(ts.data[c], float) for c in extra])
                yield Frame(int(ts.data.get("step", i)), box, tuple(cols), data, str(path))
        except (ValueError, RuntimeError) as exc:
            raise DumpError(f"{path}: MDAnalysis refuses frame {i}: {exc}") from None
