"""Score any continuum theory of the deep flow (model.theories describes the protocol) on
a DEM run with the harness's own metrics.

    run = RunData.from_run_dir("reference/ref-l60-b5")
    s = score(VirtualOrigin(), run)      # a Score; s.to_dict() for JSON

Metrics, each with what it is computed from:
- ``chi2_dof``: the weighted residuals of J_max/Q over the run's fitted rows (the rows
  and errors of its fit.json), sum((j - j_theory)^2 / j_se^2) / (n - k), k the theory's
  fitted parameters;
- ``pulls``: (j - j_theory) / j_se per row, and ``pull_trend``: their slope against Z (per
  10 mm) with its error, which a theory that holds leaves at zero;
- ``nrms_J``: the normalised RMS of J_max/Q over the rows;
- ``nrms_W``: of the vertical velocity over the rows' full W profiles (fields.h5), when
  the theory gives W(X, Z);
- the theory's fitted parameters with their errors.
"""
from __future__ import annotations

import importlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class RunData:
    """What a theory is fitted to and scored on: one run's silo and measured rows."""
    case: str
    L: float
    B: float
    D: float
    b: float
    Q: float
    Z: np.ndarray
    j: np.ndarray
    j_se: np.ndarray
    X: np.ndarray | None = None          # the deep grid's X of the half silo (m)
    W_rows: np.ndarray | None = None     # coarse-grained W at the rows (rows x X), m/s

    @classmethod
    def from_run_dir(cls, run_dir, with_fields: bool = True) -> "RunData":
        """From a run (or reference) folder's fit.json, and its fields.h5 for the W rows."""
        run_dir = Path(run_dir)
        f = json.loads((run_dir / "fit.json").read_text())
        Z = np.asarray(f["Z_data"], float)
        X = W = None
        h5 = run_dir / "fields.h5"
        if with_fields and h5.is_file():
            import h5py
            with h5py.File(h5, "r") as F:
                Zg, Xh = F["deep/Z"][()], F["deep/Xhalf"][()]
                rows = np.searchsorted(Zg, Z)
                ok = (rows < len(Zg)) & np.isclose(Zg[np.minimum(rows, len(Zg) - 1)], Z, rtol=0, atol=1e-9)
                if ok.all():
                    X, W = Xh, F["deep/W"][()][rows][:, :len(Xh)]
        return cls(f["case"], f["L"], f["B"], f["D"], f["b"], f["Q"], Z,
                   np.asarray(f["Jmax_data"], float), np.asarray(f["Jmax_se_data"], float), X, W)


@dataclass
class Score:
    case: str
    theory: str
    rows: int
    chi2_dof: float
    nrms_J: float
    nrms_W: float | None
    pull_trend_per_10mm: float
    pull_trend_per_10mm_se: float
    params: dict
    pulls: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def format_params(p: dict) -> str:
    """A theory's fitted parameters with their errors, in mm where they are lengths."""
    out = []
    for k, v in p.items():
        if k.endswith("_se"):
            continue
        se = p.get(k + "_se")
        scale, unit = (1e3, " mm") if k in ("K", "K0", "Z0") else (1e-3, " /mm") if k == "inv_Z1" else (1, "")
        out.append(f"{k} = {v * scale:.3g}" + (f" ± {se * scale:.2g}" if se is not None else "") + unit)
    return ", ".join(out)


def load_theory(spec: str):
    """A theory object from "package.module:Name" (a class is instantiated without
    arguments, an instance used as it is)."""
    if ":" not in spec:
        raise ValueError(f"model = {spec!r}: expected package.module:object")
    mod, name = spec.split(":", 1)
    try:
        obj = getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"model = {spec!r}: cannot import it ({exc})") from None
    theory = obj() if isinstance(obj, type) else obj
    for need in ("fit", "jmax"):
        if not callable(getattr(theory, need, None)):
            raise ValueError(f"model = {spec!r}: has no method {need}() (see model.theories)")
    return theory


def nrms(model, data):
    """Normalised RMS difference sqrt(mean((m - d)^2)) / sqrt(mean(d^2)) over finite pairs
    (NaN when there are none, or the data are all zero): the harness's one model-vs-DEM
    distance, for the paper's model (fit.json ``nrms``) and for any scored theory."""
    m, d = np.asarray(model, float), np.asarray(data, float)
    ok = np.isfinite(m) & np.isfinite(d)
    if ok.sum() == 0 or not np.any(d[ok]):
        return float("nan")
    return float(np.sqrt(np.mean((m[ok] - d[ok]) ** 2)) / np.sqrt(np.mean(d[ok] ** 2)))


def score(theory, run: RunData) -> Score:
    theory.fit(run)
    params = dict(getattr(theory, "params_", {}))
    k = sum(1 for p in params if not p.endswith("_se"))
    jt = np.asarray(theory.jmax(run.Z), float)
    pulls = (run.j - jt) / run.j_se
    n = len(run.Z)
    chi2_dof = float(np.sum(pulls ** 2) / max(n - k, 1))
    # the pulls' trend with height: weighted by nothing (pulls are already in errors)
    A = np.column_stack([np.ones(n), (run.Z - run.Z.mean()) / 0.01])
    p, *_ = np.linalg.lstsq(A, pulls, rcond=None)
    s2 = float(np.sum((pulls - A @ p) ** 2) / max(n - 2, 1))
    trend_se = float(np.sqrt(np.linalg.inv(A.T @ A)[1, 1] * s2)) if n > 2 else float("nan")
    nrms_W = None
    if run.W_rows is not None and callable(getattr(theory, "W", None)):
        XX, ZZ = np.meshgrid(run.X, run.Z)
        nrms_W = nrms(theory.W(XX, ZZ), run.W_rows)
    return Score(run.case, getattr(theory, "name", type(theory).__name__), n, chi2_dof,
                 nrms(jt, run.j), nrms_W, float(p[1]), trend_se, params, pulls.tolist())
