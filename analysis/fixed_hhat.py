"""The layer at fixed H^: silos held at one surface height by the gentle re-insertion
(drain.reinsert = "gentle"), beside the draining runs' descent windows at the same
H^ = H B / L^2 (VALIDATION.md section 7: a state that depends only on H^ is tested by
holding H^ fixed).

What is compared needs no deep flow subtracted, so it is measured the same way in both:
the surface angle of each half (far half X < -L/2, orifice half) and of the whole width,
each by a line weighted by the surface's block errors, and the peak of the total downslope
flux q_flux in the frame descending at Hdot (at fixed H, the equivalent descent -Q/L of the
re-inserted grains: analysis.coarse_grain). A fixed-H^ run's windows are consecutive
stretches of one steady state: its value is their mean, with the standard error of the mean
across them (the windows are disjoint).
"""
from __future__ import annotations

import json
import math

import numpy as np

from analysis import layer_gate

HHAT_MATCH = 0.25   # draining windows within this share of the fixed run's H^ are compared


def window_observables(F, w) -> dict:
    """The surface and flux observables of one window of fields.h5."""
    X = F["surface"]["X"]
    D, B, L = float(F["attrs"]["D"]), float(F["attrs"]["B"]), float(F["attrs"]["L"])
    H = float(w["attrs"]["H"])
    ang, ang_se = layer_gate.surface_angle_se(X, w["Zs"], w.get("Zs_se"), 2 * D)
    halves = layer_gate.half_angles(X, w["Zs"], w.get("Zs_se"), 2 * D)
    qf = np.asarray(w.get("q_flux", [np.nan]), float)
    qf_se = np.asarray(w.get("q_flux_se", np.full_like(qf, np.nan)), float)
    i = int(np.nanargmax(qf)) if np.isfinite(qf).any() else 0
    Q = float(F["attrs"]["Q"])
    return {"H": H, "Hhat": H * B / L ** 2, "angle_deg": ang, "angle_se_deg": ang_se,
            "angle_far_deg": halves["far"][0], "angle_far_se_deg": halves["far"][1],
            "angle_orifice_deg": halves["orifice"][0], "angle_orifice_se_deg": halves["orifice"][1],
            "q_flux_max_over_Q": float(qf[i] / Q), "q_flux_max_over_Q_se": float(qf_se[i] / Q)}


KEYS = ("angle_deg", "angle_far_deg", "angle_orifice_deg", "q_flux_max_over_Q")


def steady_state(F) -> dict:
    """A fixed-H^ run's state: each observable's mean over its windows with the standard
    error of that mean (and the largest block error, which the scatter must exceed to
    dominate)."""
    wins = [F["surface"][k] for k in sorted(F["surface"]) if k.startswith("window_")]
    obs = [window_observables(F, w) for w in wins]
    out = {"windows": len(obs), "H": float(np.mean([o["H"] for o in obs])),
           "Hhat": float(np.mean([o["Hhat"] for o in obs]))}
    for k in KEYS:
        v = np.array([o[k] for o in obs], float)
        se_k = k.replace("_deg", "_se_deg") if k.endswith("_deg") else k + "_se"
        s = np.array([o[se_k] for o in obs], float)
        ok = np.isfinite(v)
        out[k] = float(v[ok].mean()) if ok.any() else float("nan")
        scatter = float(v[ok].std(ddof=1) / math.sqrt(ok.sum())) if ok.sum() > 1 else float("nan")
        block = float(np.sqrt(np.nanmean(s[ok] ** 2)) / math.sqrt(ok.sum())) if ok.any() else float("nan")
        out[se_k] = float(np.nanmax([scatter, block])) if np.isfinite([scatter, block]).any() else float("nan")
    out["per_window"] = obs
    return out


def _params(attrs) -> dict:
    p = attrs["params"]
    return p if isinstance(p, dict) else json.loads(p)


def same_material(pa: dict, pb: dict) -> bool:
    """The grains, the contacts (walls included) and the named material are the same."""
    return all(pa.get(k) == pb.get(k) for k in ("grains", "contact", "material"))


def matching_windows(F_fixed_attrs, draining: dict) -> list[dict]:
    """The descent windows of draining runs (``draining``: case name -> fields) of the same
    L, B and material (grains, contacts) whose H^ lies within HHAT_MATCH of the fixed
    run's: their observables, with the run's name, its orifice b and the window's index."""
    L, B, Hh = (float(F_fixed_attrs[k]) for k in ("L", "B", "Hhat"))
    pf = _params(F_fixed_attrs)
    out = []
    for name, F in draining.items():
        a = F["attrs"]
        if not (math.isclose(float(a["L"]), L, rel_tol=1e-6) and math.isclose(float(a["B"]), B, rel_tol=1e-6)):
            continue
        p = _params(a)
        if not same_material(p, pf):
            continue
        for k in sorted(F["surface"]):
            if not k.startswith("window_"):
                continue
            o = window_observables(F, F["surface"][k])
            if abs(o["Hhat"] - Hh) <= HHAT_MATCH * Hh:
                out.append({"case": name, "window": int(k.split("_")[1]),
                            "b_over_D": p["geometry"]["orifice_opening"] / p["grains"]["diameter"], **o})
    return out
