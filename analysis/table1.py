"""The paper's Table 1 set beside a DEM run: one home for the quantities the campaign report
and docs/results.md both show.

- `paper_beverloo()`: the paper's Table 1 discharges (dem_cases/paper/table1.csv) fitted as
  Q = C g^1/2 (b - k D)^3/2 by least squares, with the fit's covariance, and the range of
  the paper's camera discharge over its scale's, Q / (mdot / (c0 rho_s B));
- `beverloo_ratio(pb, Q, b, D)`: a metered discharge over that law at (b, D), with the
  error the law's covariance gives there;
- `front_over_gap(run_dir)`: the camera's discharge (the front layer's vertical velocity,
  integrated across the width) over the gap average's, on the run's fitted rows;
- `row(run_dir, fit, pb)`: the analogue's columns for one run.

The fit has no B in it: the paper's gaps were 4 and 5 D with b from 5.5 to 14 D, and the
discharge per unit gap still grows with B at fixed b (wall friction), which this law does
not carry.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def _law(X, C, k):
    from model.scales import G
    b, D = X
    return C * np.sqrt(G) * np.clip(b - k * D, 0, None) ** 1.5


def paper_camera_over_scale(r: dict) -> float:
    """One Table 1 row's camera discharge Q over the scale's, mdot / (c0 rho_s B), with the
    paper's c0 and rho_s (dem_cases.paper.SOLID_FRACTION, GLASS_DENSITY): the paper's
    camera / meter."""
    from dem_cases.paper import GLASS_DENSITY, SOLID_FRACTION
    return r["Q_mm2_s"] * 1e-6 / (r["mdot_g_s"] * 1e-3 / (SOLID_FRACTION * GLASS_DENSITY * r["B_mm"] * 1e-3))


def paper_beverloo() -> dict:
    """C, k with their standard errors and covariance, the law `f((b, D), C, k)` and the
    paper's camera-over-scale range (c0 and rho_s: dem_cases.paper.SOLID_FRACTION,
    GLASS_DENSITY)."""
    from scipy.optimize import curve_fit

    from dem_cases.paper import table1
    t = table1()
    b = np.array([r["b_mm"] for r in t]) * 1e-3
    D = np.array([r["D_mm"] for r in t]) * 1e-3
    Q = np.array([r["Q_mm2_s"] for r in t]) * 1e-6
    (C, k), cov = curve_fit(_law, (b, D), Q, p0=(0.3, 1.5))
    cam = [paper_camera_over_scale(r) for r in t]
    return {"C": float(C), "k": float(k), "C_se": float(np.sqrt(cov[0, 0])), "k_se": float(np.sqrt(cov[1, 1])),
            "cov": cov, "f": _law, "camera_over_scale": (float(np.min(cam)), float(np.max(cam)))}


def beverloo_ratio(pb: dict, Q: float, b: float, D: float) -> tuple[float, float]:
    """Q over the paper's fitted law at (b, D), with the error the fit's covariance gives
    the law there (d ln Q_fit / d(C, k) propagated; the metered Q's own error is far
    smaller)."""
    if not b > pb["k"] * D:
        raise ValueError(f"b = {b:g} m: the paper's law needs b > k D = {pb['k'] * D:g} m")
    qb = float(pb["f"]((b, D), pb["C"], pb["k"]))
    # d ln Q_fit / dC = 1/C, d ln Q_fit / dk = -1.5 D / (b - k D)
    g = np.array([1.0 / pb["C"], -1.5 * D / (b - pb["k"] * D)])
    rel = float(np.sqrt(g @ pb["cov"] @ g))
    return Q / qb, Q / qb * rel


def front_over_gap(run_dir) -> tuple[float, float] | None:
    """The front layer's velocity discharge over the gap average's on the run's fitted rows
    (fit.json `Z_data`): mean and its standard error over the rows. None when fields.h5 has
    no front layer or fewer than two rows are complete."""
    import h5py
    run_dir = Path(run_dir)
    fit = json.loads((run_dir / "fit.json").read_text())
    with h5py.File(run_dir / "fields.h5", "r") as F:
        if "deep/front/W" not in F:
            return None
        Z, X = F["deep/Z"][()], F["deep/Xhalf"][()]
        rows = np.searchsorted(Z, fit["Z_data"])
        n = len(X)
        Wf, Wg = F["deep/front/W"][()][rows][:, :n], F["deep/W"][()][rows][:, :n]
    ok = np.isfinite(Wf).all(axis=1) & np.isfinite(Wg).all(axis=1)
    if ok.sum() < 2:
        return None
    r = np.trapezoid(Wf[ok], X, axis=1) / np.trapezoid(Wg[ok], X, axis=1)
    return float(r.mean()), float(r.std(ddof=1) / np.sqrt(r.size))


def camera_over_meter(fg: tuple[float, float] | None, fit: dict) -> float | None:
    """The analogue of the paper's Q / (mdot / (c0 rho_s B)): the front layer's velocity
    discharge over the metered one (front / gap times the gap average's over the meter)."""
    if fg is None:
        return None
    return fg[0] * fit["Q_velocities"] / fit["Q_meter"]


def row(run_dir, fit: dict, pb: dict) -> dict:
    """The Table 1 analogue's columns for one run: Q^ and I_max (the paper's (2.35) and
    (3.3), from fit.json's avalanche block), the meter over the paper's Beverloo fit with
    its error, and the camera over the gap average (with its error) and over the meter."""
    av = fit.get("avalanche") or {}
    rb, rb_se = beverloo_ratio(pb, fit["Q_meter"], fit["b"], fit["D"])
    fg = front_over_gap(run_dir)
    cm = camera_over_meter(fg, fit)

    def num(v):
        return None if v is None or not math.isfinite(v) else float(v)
    return {"Qhat": av.get("Qhat"), "I_max": av.get("I_max"),
            "Q_meter_over_beverloo": rb, "Q_meter_over_beverloo_se": rb_se,
            "camera_over_gap": None if fg is None else num(fg[0]),
            "camera_over_gap_se": None if fg is None else num(fg[1]),
            "camera_over_meter": None if cm is None else num(cm)}
