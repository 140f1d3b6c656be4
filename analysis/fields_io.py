"""fields.h5: the one module that writes and reads it (dataset names, units, long names,
dimension scales, the checks a reader makes). A new field is one entry in UNITS (and in
LONG_NAMES if its name does not say what it is) plus the line of the coarse-graining that
computes it; the writer stores every array of the result it is given.

Layout (docs/hdf5.md): attributes at the root (the case, the resolved parameters, the
harness version, the kernel, the windows, the discharges); groups ``deep`` (silo frame, Z x
X; ``front`` the front-wall layer), ``timeseries`` (per frame) and ``surface`` (the frame
descending with the surface, one ``window_NN`` group per descent window).
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from dem_cases.atomic import atomic_path

UNITS = {"Q_row_se": "m^2/s", "W_se": "m/s", "J_se": "m^2/s", "jmax_over_Q_se": "1", "row_frames": "1", "jmax_over_Q_boot": "1", "Jmax_over_Q_row": "1", "Jmax_over_Q_row_velocity": "1",
         "resample": "1", "sigma_xx": "Pa", "sigma_yy": "Pa", "sigma_zz": "Pa", "sigma_xz": "Pa",
         "pressure": "Pa", "sigma_k_xz": "Pa", "wall_tx": "Pa", "wall_tz": "Pa", "wall_sn": "Pa",
         "wall_mu": "1",
         "Q_row_over_meter": "1", "Q_row_velocity_over_meter": "1", "Q_row": "m^2/s",
         "Q_row_velocity": "m^2/s", "J_velocity": "m^2/s", "Jmax_velocity": "m^2/s",
         "Xmax_velocity": "m", "psi_velocity": "m^2/s", "X": "m", "Z": "m", "phi": "1", "U": "m/s", "W": "m/s", "speed": "m/s", "ke": "m^2/s^2",
         "count": "grains (summed over frames)", "frames": "frames", "J": "m^2/s",
         "Jmax": "m^2/s", "Xmax": "m", "psi": "m^2/s", "Xhalf": "m", "t": "s", "H": "m",
         "natoms": "grains", "step": "steps", "x": "m", "h": "m", "q": "m^2/s", "k": "m^3/s^2",
         "zsurf": "m", "q_flux": "m^2/s", "alpha": "rad", "Zs": "m", "dspeed": "m/s", "Zrel": "m",
         "h_se": "m", "q_se": "m^2/s", "k_se": "m^3/s^2", "q_flux_se": "m^2/s", "zsurf_se": "m", "Zs_se": "m"}

# the standard errors of a descent window's profiles (a mean of blocks of its frames)
WINDOW_PROFILE_ERRORS = ("h_se", "q_se", "k_se", "q_flux_se", "zsurf_se")

# the stress and wall-traction fields (analysis.coarse_grain.stress_fields)
STRESS_FIELDS = ("sigma_xx", "sigma_yy", "sigma_zz", "sigma_xz", "pressure", "sigma_k_xz",
                 "wall_tx", "wall_tz", "wall_sn", "wall_mu")

LONG_NAMES = {"X": "horizontal position, silo frame (orifice wall at 0)",
              "Z": "height above the orifice's lower edge",
              "Xhalf": "horizontal position on the half silo", "t": "simulated time",
              "Zrel": "height relative to the mean surface, Z - H(t)",
              "x": "downslope position along the tilted line",
              "W_se": "standard error of W (block bootstrap over the steady frames)",
              "J_se": "standard error of the current J (block bootstrap over the steady frames)",
              **{k: f"standard error of {k[:-3]} (blocks of the window's frames)"
                 for k in WINDOW_PROFILE_ERRORS + ("Zs_se",)}}
HALF_WIDTH = ("J", "J_se", "psi", "J_velocity", "psi_velocity")


class StageInputError(ValueError):
    """An input a stage cannot use (missing, damaged, or not written by this harness);
    the message names the file and what is wrong with it."""

    def __init__(self, path, reason, missing=False):
        self.path, self.reason, self.missing = Path(path), reason, missing
        super().__init__(f"{path}: {reason}")


# what every fields.h5 of this harness holds (the fit and the report read these)
FIELDS_REQUIRED_ATTRS = ("Q", "c0", "Hdot", "Q_meter", "Q_ratio")
FIELDS_REQUIRED = ("deep/Z", "deep/Xhalf", "deep/W", "deep/J", "deep/Jmax", "deep/Xmax",
                   "deep/jmax_over_Q_se", "timeseries/H")
def load_fields(path) -> dict:
    """fields.h5 as nested dicts of numpy arrays, attributes under 'attrs'. Never
    changes the file; raises StageInputError when it is missing, unreadable or lacks
    what every fields.h5 of this harness holds."""
    def grp(g):
        out = {k: (grp(v) if isinstance(v, h5py.Group) else v[()]) for k, v in g.items()}
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        return out
    path = Path(path)
    if not path.exists():
        raise StageInputError(path, "does not exist: run `make coarse-grain CASE=...` first", missing=True)
    try:
        with h5py.File(path, "r") as f:
            F = grp(f)
    except OSError as exc:
        raise StageInputError(path, f"not a readable HDF5 file ({exc})") from None
    for name in FIELDS_REQUIRED:
        node = F
        for part in name.split("/"):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            raise StageInputError(path, f"has no dataset {name}: not a fields.h5 of this harness "
                                        "(or of a version before per-row errors)")
    missing = [k for k in FIELDS_REQUIRED_ATTRS if k not in F["attrs"]]
    if missing:
        raise StageInputError(path, f"has no attribute {missing[0]}: not a fields.h5 of this harness")
    return F


def write_h5(res, out):
    """Write a coarse-graining result (SiloCoarseGraining.run) to ``out`` atomically."""
    out = Path(out)

    def put(grp, name, val):
        ds = grp.create_dataset(name, data=np.asarray(val))
        if name in UNITS:
            ds.attrs["units"] = UNITS[name]
    with atomic_path(out) as tmp, h5py.File(tmp, "w") as f:
        for k, v in res["attrs"].items():
            f.attrs[k] = v if v is not None else float("nan")
        f.attrs["layout"] = "narrow-silo harness fields v1 (see README)"
        gd = f.create_group("deep")
        for k, v in res["deep"].items():
            if k == "front":
                gf = gd.create_group("front")
                gf.attrs["selection"] = "grains with centre within one D of the front wall y = 0"
                for k2, v2 in v.items():
                    put(gf, k2, v2)
            else:
                put(gd, k, v)
        gt = f.create_group("timeseries")
        for k, v in res["timeseries"].items():
            put(gt, k, v)
        gs = f.create_group("surface")
        for s in res["surface"]:
            gw = gs.create_group(f"window_{s['window']:02d}")
            for a in ("t0", "t1", "H", "alpha", "nframes", "deep_cells_filled", "deep_extrapolated_by", "blocks"):
                if a in s:
                    gw.attrs[a] = s[a]
            put(gw, "H", s["H"])
            for k2 in ("phi", "U", "W", "speed", "count") + STRESS_FIELDS:
                if k2 in s["fields"]:
                    put(gw, k2, s["fields"][k2])
            put(gw, "Zs", s["Zs"])
            if s.get("Zs_se") is not None:
                put(gw, "Zs_se", s["Zs_se"])
            put(gw, "dspeed", s["dspeed"])
            if s["prof"] is not None:
                for k2 in ("x", "h", "q", "k", "zsurf", "q_flux") + WINDOW_PROFILE_ERRORS:
                    if k2 in s["prof"]:
                        put(gw, k2, s["prof"][k2])
                gw.attrs["peak_speed"] = s["prof"]["peak_speed"]
        put(gs, "X", res["surface_grid"]["X"])
        put(gs, "Zrel", res["surface_grid"]["Zrel"])
        gs.attrs["frame"] = "descending with the mean surface: Zrel = Z - H(t)"
        attach_dimension_scales(f)


def attach_dimension_scales(f):
    """Mark the coordinates as HDF5 dimension scales and attach them to every field, the
    netCDF-4 convention, so that xarray (engine h5netcdf) opens each group with its
    coordinates: deep (Z, X; J and psi on Z, Xhalf), timeseries (t), surface (Zrel, X),
    each window's profiles (x)."""
    def scale(grp, name):
        ds = grp[name]
        ds.make_scale(name)
        ds.attrs["long_name"] = LONG_NAMES.get(name, name)
        return ds

    def attach(ds, *dims):
        for i, d in enumerate(dims):
            ds.dims[i].attach_scale(d)

    gd = f["deep"]
    X, Z, Xh = scale(gd, "X"), scale(gd, "Z"), scale(gd, "Xhalf")
    R = scale(gd, "resample") if "resample" in gd else None
    for grp in (gd, gd["front"]):
        for name, ds in grp.items():
            if not hasattr(ds, "shape") or name in ("X", "Z", "Xhalf", "resample"):
                continue
            if name == "jmax_over_Q_boot":
                attach(ds, Z, R)
            elif ds.ndim == 2:
                attach(ds, Z, Xh if name in HALF_WIDTH else X)
            elif ds.ndim == 1 and ds.shape[0] == Z.shape[0]:
                attach(ds, Z)
    gt = f["timeseries"]
    t = scale(gt, "t")
    for name, ds in gt.items():
        if name != "t":
            attach(ds, t)
    gs = f["surface"]
    SX, SZ = scale(gs, "X"), scale(gs, "Zrel")
    for wname, gw in gs.items():
        if not wname.startswith("window_"):
            continue
        x = scale(gw, "x") if "x" in gw else None
        for name, ds in gw.items():
            if name == "x" or ds.ndim == 0:
                continue
            if ds.ndim == 2:
                attach(ds, SZ, SX)
            elif name in ("Zs", "Zs_se"):
                attach(ds, SX)
            elif x is not None and ds.shape == x.shape:
                attach(ds, x)
