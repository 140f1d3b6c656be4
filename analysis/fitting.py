"""The fit of one run: the paper's model against a run's coarse-grained fields, as one
typed result (``RunFit``) that the fit stage writes (fit.json) and the report draws.

``fit_run(run)`` takes an analysis.run.Run: the deep-flow verdict (analysis.deep_flow, with
the covariance-aware fits of model.inference), K from the W(X) profiles and the paper's
unweighted K over every complete row for comparison, lambda, the rows' height range, the
NRMS of W and J, and the layer's verdict (analysis.layer: the gate, the verdict windows,
the predictions). ``RunFit.to_json()`` gives fit.json's keys.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis import layer
from analysis.deep_flow import DeepVerdict, deep_rows, deep_verdict, row_flux_balance
from analysis.run import Run
from analysis.scoring import nrms
from model import calibrate, kinematic, scales


@dataclass
class RunFit:
    """One run's fit: ``deep`` (a DeepVerdict), ``rows`` (indices of the fitted rows into
    fields.h5 deep/Z), the run-level numbers (``summary``) and the layer's verdict
    (``layer``, the JSON of analysis.layer.layer_verdict)."""
    deep: DeepVerdict
    rows: np.ndarray
    summary: dict
    layer: dict
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = dict(self.summary)
        out.update(self.deep.to_json())
        out.update(self.extra)
        out.update(self.layer)
        av = self.layer.get("avalanche") or {}
        if av.get("status") == "ok":
            out["nrms"] = {**out["nrms"], "q": av["nrms_q"], "k": av["nrms_k"]}
        return out


def fitted_rows(Z_all, Z_data) -> np.ndarray:
    """The indices into fields.h5 deep/Z of the rows a fit used (its Z_data): the one home
    of that lookup."""
    return np.searchsorted(np.asarray(Z_all), np.asarray(Z_data))


def fit_run(run: Run, z_min=None) -> RunFit:
    case, F = run.case, run.fields
    p = case["params"]
    g, gr, c = p["geometry"], p["grains"], p["contact"]
    L, B, D, b = g["width"], g["gap"], gr["diameter"], g["orifice_opening"]
    at, deep = F["attrs"], F["deep"]
    Q = float(at["Q"])
    c0 = float(at["c0"])
    try:
        verdict = deep_verdict(deep, Q, L, b, D, z_min, n_blocks=at.get("bootstrap_blocks"))
    except ValueError as exc:
        raise ValueError(f"{run.path}: {exc}") from None
    Z, X = deep["Z"], deep["Xhalf"]
    idx = fitted_rows(Z, verdict.Z_data)
    ok = np.zeros(len(Z), bool)
    ok[idx] = True
    K, K_se = verdict.K, verdict.K_se
    # the paper's unweighted fit over every complete row above b/2, for comparison
    old = deep_rows(deep, Q, b)
    K_all, K_all_se = calibrate.fit_kinematic_constant(Z[old], deep["Jmax"][old] / Q, L)
    Kp, Kp_se = calibrate.fit_kinematic_constant_profiles(X, Z[ok], deep["W"][ok][:, :len(X)], L, Q, K0=K)
    wall = layer.wall_friction_summary(F, c["wall_friction"], c0)
    flow = kinematic.DeepFlow(L, K, Q)
    XX, ZZ = np.meshgrid(X, Z[ok])
    W_model = flow.W(np.clip(XX, -L, 0.0), ZZ)
    J_model = flow.J(np.clip(XX, -L, 0.0), ZZ)
    summary = {
        "case": p["case"]["name"], "geometry": g["orifice"], "L": L, "B": B, "D": D, "b": b,
        "wall_friction_mobilised": wall.to_json() if wall is not None else None,
        "Q": Q, "Q_flux": Q, "Q_velocities": float(at.get("Q_velocity", float("nan"))),
        "Q_meter": float(at["Q_meter"]), "Q_ratio": float(at["Q_ratio"]),
        "H_steady": [float(v) for v in at.get("H_steady", [float("nan")] * 2)],
        "c0": c0, "Hdot": float(at["Hdot"]),
        "K_unweighted_all_rows": K_all, "K_unweighted_all_rows_stderr": K_all_se,
        "K_profiles": Kp, "K_profiles_stderr": Kp_se,
        "lambda": calibrate.gap_ratio(K, B), "lambda_stderr": K_se / B,
        "Z_range": [float(Z[ok].min()), float(Z[ok].max())],
        "Hhat_range": [float(scales.submergence(Z[ok].min(), B, L)),
                       float(scales.submergence(Z[ok].max(), B, L))],
        "nrms": {"W": nrms(W_model, deep["W"][ok][:, :len(X)]),
                 "J": nrms(J_model, deep["J"][ok])},
    }
    extra = (row_flux_balance(deep["Q_row_over_meter"][ok], deep["Q_row_se"][ok] / float(at["Q_meter"]))
             if "Q_row_over_meter" in deep and "Q_row_se" in deep else {})
    lay = layer.layer_verdict(case, F, K, Q, B, D, L, c0)
    return RunFit(deep=verdict, rows=idx, summary=summary, layer=lay, extra=extra)
