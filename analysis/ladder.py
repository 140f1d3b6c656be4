"""Numerics of the campaign report's verdicts, separate from its figures:

- the size ladder: lambda = K/B against L/D, extrapolated as lambda(L/D) = lambda_inf + a D/L;
- the K-B-D question of the paper (section 4.1): K = lambda B, K = kappa D, K = K0 + lambda B
  and K = D f(B/D) with f linear (K = alpha D + lambda B), fitted and compared;
- the slow layer along the orifice wall, from the gap-averaged velocity W(Z, X) of the deep
  rows: where the downward speed peaks (the kinematic model, with no flux through the wall
  and no friction, puts the peak on the wall) and the speed at the wall over the peak.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dem_cases.case import SCHEMA
from model import calibrate
from model.calibrate import weighted_lstsq


def weighted_linear_fit(A: np.ndarray, y: np.ndarray, se: np.ndarray) -> dict:
    """Least squares of y = A p weighted by 1/se^2. Standard errors from the covariance,
    scaled by sqrt(chi^2/dof) when that exceeds 1 (scatter beyond the quoted errors)."""
    A = np.asarray(A, float)
    y, se = np.asarray(y, float), np.asarray(se, float)
    if np.any(~np.isfinite(se)) or np.any(se <= 0):
        raise ValueError(f"se = {se}: every standard error must be finite and positive")
    n, k = A.shape
    if n < k:
        raise ValueError(f"{n} points for {k} parameters: need at least {k}")
    p, cov, chi2, dof = weighted_lstsq(A, y, 1.0 / se ** 2)
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    return {"p": p.tolist(), "se": np.sqrt(np.diag(cov) * scale).tolist(), "chi2": chi2,
            "dof": dof, "chi2_dof": chi2 / dof if dof > 0 else float("nan"),
            # Akaike's criterion for Gaussian errors, up to a constant: 2k + chi^2
            "aic": 2 * k + chi2}


# the width ladder's orifices are b/L = 0.2 (0.25 for the tall L = 20 D run); a wider one
# changes K over the same rows (the orifice pair b = 6 D and 9 D at L = 30 D), so it stays out
LADDER_MAX_B_OVER_L = 0.25


DEFAULT_CONTACT = {k: v[1] for k, v in SCHEMA["contact"].items()}


def shipped_material(params: dict | None) -> bool:
    """Whether a run's grains are the shipped material: every contact value but the side
    walls' the cases' default (the side walls are the geometry's, not the material's)."""
    return params is not None and all(params["contact"].get(k) == v for k, v in DEFAULT_CONTACT.items()
                                      if k != "side_wall_friction")


def default_contact(params: dict | None) -> bool:
    """Whether a run has the cases' default contact law: the shipped material (grain
    friction, restitution, rolling resistance, stiffness) and the default walls. A run in
    another material (the glass-matched one) or with other side walls (the frictionless-wall
    control) is another experiment: it joins no width ladder or K-B-D series."""
    return (shipped_material(params)
            and params["contact"].get("side_wall_friction") == DEFAULT_CONTACT["side_wall_friction"])


def width_ladder_member(fit: dict, params: dict) -> bool:
    """Whether a run belongs to a width ladder (lambda against L/D at one B/D): a side
    orifice of at most LADDER_MAX_B_OVER_L of the width, the default contact law, a
    draining silo (a recirculating one has another top boundary) and deep rows clear of
    the orifice's near field. The one rule of the campaign report and the results page."""
    if params is None:
        return False
    return (fit.get("geometry") == "side"
            and fit["b"] / fit["L"] <= LADDER_MAX_B_OVER_L + 1e-9
            and default_contact(params)
            and not params.get("drain", {}).get("recirculate", False)
            and not str(fit.get("z_min_rule", "default")).startswith("lowered")
            and math.isfinite(fit.get("K", float("nan"))))


def lambda_extrapolation(LD, lam, lam_se) -> dict:
    """lambda(L/D) = lambda_inf + a D/L over a width ladder (two widths or more)."""
    LD = np.asarray(LD, float)
    A = np.column_stack([np.ones_like(LD), 1 / LD])
    f = weighted_linear_fit(A, lam, lam_se)
    return {"lambda_inf": f["p"][0], "lambda_inf_stderr": f["se"][0], "a": f["p"][1],
            "a_stderr": f["se"][1], "chi2_dof": f["chi2_dof"], "points": len(LD)}


SCALING_MODELS = {
    "K = lambda B": lambda B, D: np.column_stack([B]),
    "K = kappa D": lambda B, D: np.column_stack([D]),
    "K = K0 + lambda B": lambda B, D: np.column_stack([np.ones_like(B), B]),
    "K = alpha D + lambda B": lambda B, D: np.column_stack([D, B]),
}
SCALING_PARAMS = {"K = lambda B": ("lambda",), "K = kappa D": ("kappa",),
                  "K = K0 + lambda B": ("K0", "lambda"), "K = alpha D + lambda B": ("alpha", "lambda")}


def scaling_models(B, D, K, K_se) -> dict:
    """Each model of K against B and D fitted by weighted least squares; the preferred one
    has the lowest Akaike criterion (models with as many parameters as points excluded)."""
    B, D = np.asarray(B, float), np.asarray(D, float)
    out = {}
    for name, design in SCALING_MODELS.items():
        A = design(B, D)
        if A.shape[0] <= A.shape[1]:
            continue
        f = weighted_linear_fit(A, K, K_se)
        out[name] = {"params": dict(zip(SCALING_PARAMS[name], f["p"])),
                     "stderr": dict(zip(SCALING_PARAMS[name], f["se"])),
                     "chi2": f["chi2"], "dof": f["dof"], "chi2_dof": f["chi2_dof"], "aic": f["aic"]}
    if out:
        best = min(out, key=lambda m: out[m]["aic"])
        out = {"models": out, "preferred": best,
               "delta_aic": {m: out[m]["aic"] - out[best]["aic"] for m in out}}
    return out


def wall_layer(fields: Path, z_min: float, frames_fraction: float = calibrate.MIN_FRAME_SHARE) -> dict:
    """The slow layer along the orifice wall (X = 0, the orifice's side) in the deep rows at
    Z >= z_min seen in at least frames_fraction of the steady frames: per row the distance
    from the wall to the peak of the downward speed (parabola through the peak cell and its
    neighbours) and the wall cell's speed over the peak's. Mean and standard error over rows."""
    import h5py
    with h5py.File(fields) as f:
        g = f["deep"]
        X, Z, W = g["X"][:], g["Z"][:], g["W"][:]
        seen = g["row_frames"][:]
        orifice = str(f.attrs.get("geometry", "side"))
    dx = float(np.median(np.diff(X)))
    if orifice == "bottom":
        # bottom orifice: the centre line X = 0 of the half-silo is a symmetry line, not a wall
        return {"rows": 0, "note": "bottom orifice: no orifice wall"}
    wall = int(np.argmin(np.abs(X)))          # the cell next to the orifice wall, X = 0
    rows = [i for i in range(len(Z)) if Z[i] >= z_min and seen[i] >= frames_fraction
            and np.all(np.isfinite(W[i]))]
    dist, slip = [], []
    for i in rows:
        s = -W[i]                              # downward speed
        j = int(np.argmax(s))
        if s[j] <= 0:
            continue
        off = 0.0
        if 0 < j < len(s) - 1:
            den = s[j - 1] - 2 * s[j] + s[j + 1]
            if den < 0:
                off = 0.5 * (s[j - 1] - s[j + 1]) / den
        x_peak = X[j] + off * dx
        dist.append(abs(x_peak))               # the orifice wall is X = 0
        slip.append(s[wall] / s[j])
    n = len(dist)
    if n == 0:
        return {"rows": 0}
    se = lambda v: float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")  # noqa: E731
    return {"rows": n, "peak_distance": float(np.mean(dist)), "peak_distance_stderr": se(dist),
            "wall_over_peak_speed": float(np.mean(slip)), "wall_over_peak_speed_stderr": se(slip)}


def case_params(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "case.json").read_text())["params"]


def differing_parameters(a: dict, b: dict) -> list[str]:
    """Dotted names of the parameters in which two cases differ (name and description aside).
    A key the schema has and a case's stored parameters lack (a case written before the key
    existed) stands at the schema's default, which is what the case file left it at."""
    def value(p, sec, k):
        sec_p = p.get(sec, {})
        if k in sec_p:
            return sec_p[k]
        return SCHEMA.get(sec, {}).get(k, (None, None))[1]
    out = []
    for sec in sorted(set(a) | set(b)):
        if sec == "case":
            continue
        for k in sorted(set(a.get(sec, {})) | set(b.get(sec, {}))):
            if value(a, sec, k) != value(b, sec, k):
                out.append(f"{sec}.{k}")
    return out
