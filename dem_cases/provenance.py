"""What physics a run directory holds, and which dumps belong to it.

- ``physics_hash(run_dir)``: a hash of the rendered deck with its comments and layout
  removed, and of the meshes: what decides the grains' trajectories. A case's
  description, a comment or a template's formatting
  do not change it; a parameter that reaches LIGGGHTS does.
- ``dumps/manifest.json``: written by the runner when a drain completes; the physics hash
  and the SHA-256 of every dump. The coarse-graining refuses dumps that are not in it,
  differ from it, or come from another physics (``verify_dumps``).
- ``harness_version()``: the git commit of the code that made a result.
"""
from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

from .atomic import atomic_write, strict_json

PHYSICS_STAMP = "physics.sha"
MANIFEST = "dumps/manifest.json"
VERSION_FALLBACK = "unknown"
# what produces the results: harness_version is "-dirty" when one of these has changes
CODE_PATHS = ("analysis", "model", "scripts", "dem_cases", "Makefile", "pyproject.toml",
              "requirements.txt")


class ProvenanceError(ValueError):
    """Dumps that do not provably belong to the run's case."""


def harness_version() -> str:
    try:
        here = Path(__file__).parent
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, cwd=here, timeout=5)
        sha = out.stdout.strip()
        # a change to the code (not to the docs or the published outputs) makes it dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                *(f":(top){p}" for p in CODE_PATHS)],
                               capture_output=True, text=True, cwd=here, timeout=5).stdout.strip()
        return (sha + ("-dirty" if dirty else "")) if sha else VERSION_FALLBACK
    except (OSError, subprocess.SubprocessError):
        return VERSION_FALLBACK


def _strip_comment(line: str) -> str:
    """The line without its comment: LIGGGHTS starts a comment at a '#' outside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


# a deck line ending with this comment only lays the box out over the ranks (the X x Z grid)
LAYOUT_MARK = "# [layout]"


def deck_physics_text(deck: str) -> str:
    """The commands of a deck, one per line, whitespace collapsed, comments, blank lines
    and the layout lines (LAYOUT_MARK) removed: what LIGGGHTS executes for the grains, not
    how it is written down or cut among the ranks."""
    out = []
    for line in deck.splitlines():
        if line.rstrip().endswith(LAYOUT_MARK):
            continue   # decides which rank owns a grain and where the box ends, not the physics
        words = _strip_comment(line).split()
        if words:
            out.append(" ".join(words))
    return "\n".join(out) + "\n"


def physics_hash(run_dir) -> str:
    run_dir = Path(run_dir)
    deck = run_dir / "in.silo"
    if not deck.is_file():
        raise ProvenanceError(f"run directory {run_dir}: no rendered deck in.silo")
    h = hashlib.sha256(deck_physics_text(deck.read_text()).encode())
    for m in sorted((run_dir / "meshes").glob("*.stl")):
        h.update(m.name.encode() + b"\0" + m.read_bytes())
    return h.hexdigest()[:16]


def run_controls(params: dict, derived: dict) -> dict:
    """How far the runner drains (passed to LIGGGHTS as variables, not in the deck): the
    same trajectory, stopped at another point, is the same physics."""
    return {"drain_steps": derived["drain_steps"], "final_height": params["drain"]["final_height"]}


def extends(old: dict, new: dict) -> bool:
    """Whether controls ``new`` drain at least as far as ``old`` did (a lower final
    height, or more steps when the drain is set by its duration)."""
    if (old["final_height"] is None) != (new["final_height"] is None):
        return False
    if new["final_height"] is not None:
        return new["final_height"] <= old["final_height"]
    return new["drain_steps"] >= old["drain_steps"]


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(run_dir, dumps) -> Path:
    run_dir = Path(run_dir)
    man = {"physics_hash": physics_hash(run_dir),
           "harness_version": harness_version(),
           "dumps": {Path(p).name: file_sha256(p) for p in sorted(dumps)}}
    path = run_dir / MANIFEST
    atomic_write(path, strict_json(man, indent=1))
    return path


def verify_dumps(run_dir, dumps) -> dict:
    """Check that `dumps` are exactly the run's own: the manifest exists, its physics hash
    is that of the run's deck, and every file is listed with its checksum. Returns the
    manifest; raises ProvenanceError naming the first mismatch."""
    run_dir = Path(run_dir)
    path = run_dir / MANIFEST
    if not path.is_file():
        raise ProvenanceError(f"{path} is missing: these dumps cannot be shown to come from the "
                              f"case in {run_dir} (rerun `make run`, which writes it when the "
                              "drain completes)")
    try:
        man = json.loads(path.read_text())
        want, listed = man["physics_hash"], dict(man["dumps"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ProvenanceError(f"{path}: not a dump manifest ({exc!r})") from None
    have = physics_hash(run_dir)
    if want != have:
        raise ProvenanceError(f"{path}: the dumps were written by physics {want}, but the deck "
                              f"in {run_dir} is physics {have} (another case or a changed one)")
    names = {Path(p).name: p for p in dumps}
    extra = sorted(set(names) - set(listed))
    if extra:
        raise ProvenanceError(f"dump {extra[0]} is not in {path}: not written by this run")
    missing = sorted(set(listed) - set(names))
    if missing:
        raise ProvenanceError(f"dump {missing[0]} listed in {path} is missing")
    for name, p in sorted(names.items()):
        if file_sha256(p) != listed[name]:
            raise ProvenanceError(f"dump {p}: its checksum differs from {path} (changed or "
                                  "replaced after the run wrote it)")
    return man
