"""Export coarse-grained fields to legacy VTK files that ParaView (and VisIt) read.

    silo-vtk runs/<case>/fields.h5 -o runs/<case>/vtk

One RECTILINEAR_GRID file per field set: ``deep.vtk`` (the steady deep flow in the silo
frame) and ``window_NN.vtk`` (each descent window, in the frame descending with the
surface). The grid is the (X, Z) cell centres with a single layer in y (the gap average);
point data: solid fraction ``phi``, the velocity vector ``V`` = (U, 0, W), ``speed`` and,
where stored, ``ke`` and the solid-flux current ``J``. NaN (cells without data) is written
as NaN, which ParaView shows as missing. Lengths in m, velocities in m/s.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from dem_cases.atomic import atomic_write


def rectilinear_vtk(title: str, X, Z, scalars: dict, vectors: dict) -> str:
    """Legacy ASCII VTK rectilinear grid of nx x 1 x nz points; arrays are (nz, nx)."""
    X, Z = np.asarray(X, float), np.asarray(Z, float)
    nx, nz = len(X), len(Z)
    out = ["# vtk DataFile Version 3.0", title.replace("\n", " ")[:250], "ASCII",
           "DATASET RECTILINEAR_GRID", f"DIMENSIONS {nx} 1 {nz}",
           f"X_COORDINATES {nx} double", " ".join(f"{v:.9g}" for v in X),
           "Y_COORDINATES 1 double", "0",
           f"Z_COORDINATES {nz} double", " ".join(f"{v:.9g}" for v in Z),
           f"POINT_DATA {nx * nz}"]

    def flat(a):
        a = np.asarray(a, float)
        if a.shape != (nz, nx):
            raise ValueError(f"{title}: array of shape {a.shape}, expected (nz, nx) = ({nz}, {nx})")
        return a.ravel()   # x fastest, then z: the VTK point order for a 1-layer y
    for name, a in scalars.items():
        out += [f"SCALARS {name} double 1", "LOOKUP_TABLE default",
                "\n".join(f"{v:.9g}" for v in flat(a))]
    for name, (ax, az) in vectors.items():
        fx, fz = flat(ax), flat(az)
        out += [f"VECTORS {name} double",
                "\n".join(f"{a:.9g} 0 {b:.9g}" for a, b in zip(fx, fz))]
    return "\n".join(out) + "\n"


def export(fields_h5, out_dir) -> list[Path]:
    import h5py
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    with h5py.File(fields_h5, "r") as f:
        case = f.attrs.get("case", "")
        d = f["deep"]
        X, Z = d["X"][()], d["Z"][()]
        sc = {k: d[k][()] for k in ("phi", "speed", "ke") if k in d}
        if "J" in d and d["J"].shape == (len(Z), len(X)):
            sc["J"] = d["J"][()]
        path = out_dir / "deep.vtk"
        atomic_write(path, rectilinear_vtk(f"{case} deep flow, silo frame", X, Z, sc,
                                           {"V": (d["U"][()], d["W"][()])}))
        written.append(path)
        s = f["surface"]
        SX, SZ = s["X"][()], s["Zrel"][()]
        for name in sorted(k for k in s if k.startswith("window_")):
            w = s[name]
            path = out_dir / f"{name}.vtk"
            atomic_write(path, rectilinear_vtk(
                f"{case} {name}, frame descending with the surface (H = {float(w.attrs['H']):.5g} m)",
                SX, SZ, {k: w[k][()] for k in ("phi", "speed", "dspeed") if k in w},
                {"V": (w["U"][()], w["W"][()])}))
            written.append(path)
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fields", help="fields.h5 of a run")
    ap.add_argument("-o", "--out", required=True, help="folder for the .vtk files")
    a = ap.parse_args(argv)
    if not Path(a.fields).is_file():
        sys.exit(f"error: fields = {a.fields!r}: file does not exist")
    try:
        paths = export(a.fields, a.out)
    except OSError as exc:
        sys.exit(f"error: {a.fields}: not a readable fields.h5 ({exc})")
    print(f"wrote {len(paths)} VTK files to {a.out}")


if __name__ == "__main__":
    main()
