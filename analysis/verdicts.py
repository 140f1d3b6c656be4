"""The campaign's verdicts over several runs, computed from their fit.json and case
parameters (scripts/campaign.py draws and writes them; summary.json holds ``to_json``):

- ``size_ladder``: lambda = K/B against L/D at one B/D (analysis.ladder.width_ladder_member
  admits the runs), under both estimators, extrapolated as lambda_inf + a D/L, with every
  other gap run at two widths or more;
- ``k_b_d``: K against B and D at each width with two gaps or more (analysis.ladder's
  scaling models); the verdict comes from the largest width with two gaps and two grain
  sizes;
- ``side_wall_control``: the pairs of runs differing only in the side walls' friction.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import ladder
from analysis.results import Result, quantity
from model.calibrate import PAPER_LAMBDA

ESTIMATORS = ("origin", "virtual origin")


def within_paper_2se(LD, lam, lam_se) -> list[float]:
    """The widths L/D whose lambda is within two of its standard errors of the paper's."""
    return [float(x) for x, l_, s_ in zip(LD, lam, lam_se) if abs(l_ - PAPER_LAMBDA) <= 2 * s_]


class RunTable:
    """The per-run numbers the verdicts select on, as arrays over the runs."""

    def __init__(self, fits, params):
        self.fits, self.params = fits, params
        self.LD = np.array([f["L"] / f["D"] for f in fits])
        self.BD = np.array([f["B"] / f["D"] for f in fits])
        self.B = np.array([f["B"] for f in fits])
        self.D = np.array([f["D"] for f in fits])
        self.side_wall = np.array([p["contact"]["side_wall_friction"] if p else np.nan for p in params])
        self.default_contact = np.array([ladder.default_contact(p) for p in params], bool)
        side = np.array([f["geometry"] == "side" for f in fits])
        near = np.array([str(f.get("z_min_rule", "default")).startswith("lowered") for f in fits])
        self.K = {"origin": np.array([f["K"] for f in fits]),
                  "virtual origin": np.array([f.get("K_virtual_origin", np.nan) for f in fits])}
        self.K_se = {"origin": np.array([f["K_stderr"] for f in fits]),
                     "virtual origin": np.array([f.get("K_virtual_origin_stderr", np.nan) for f in fits])}
        self.usable = side & ~near & np.isfinite(self.K["origin"])

    def cases(self, idx) -> list[str]:
        return [self.fits[i]["case"] for i in idx]


@dataclass
class SizeLadder(Result):
    """lambda against L/D at one B/D; per estimator: lambda and its error per run, the
    extrapolation, the widths within 2 standard errors of the paper's lambda."""
    cases: list
    B_over_D: float
    L_over_D: list
    origin: dict
    virtual_origin: dict = quantity(json="virtual origin")
    other_gaps: dict | None = quantity(optional=True)
    members: list = quantity(internal=True, default=None)      # run indices, by L/D
    other_members: dict = quantity(internal=True, default=None)


def size_ladder(t: RunTable) -> SizeLadder | None:
    groups = {}
    for i, (f, p) in enumerate(zip(t.fits, t.params)):
        if ladder.width_ladder_member(f, p):
            groups.setdefault(round(t.BD[i], 2), []).append(i)
    sel = max(groups.values(), key=lambda g: len(set(np.round(t.LD[g])))) if groups else []
    if len(set(np.round(t.LD[sel]))) < 2:
        return None
    sel = np.array(sorted(sel, key=lambda i: t.LD[i]))
    per = {}
    for name in ESTIMATORS:
        lam, lam_se = t.K[name][sel] / t.B[sel], t.K_se[name][sel] / t.B[sel]
        ok = np.isfinite(lam) & np.isfinite(lam_se) & (lam_se > 0)
        r = {"lambda": lam.tolist(), "lambda_stderr": lam_se.tolist()}
        if len(set(np.round(t.LD[sel][ok]))) >= 2:
            r["extrapolation"] = ladder.lambda_extrapolation(t.LD[sel][ok], lam[ok], lam_se[ok])
            r["L_over_D_within_paper_2se"] = within_paper_2se(t.LD[sel][ok], lam[ok], lam_se[ok])
        per[name] = r
    others, other_members = {}, {}
    for bd, g in sorted(groups.items()):
        g = np.array(sorted(g, key=lambda i: t.LD[i]))
        if bd == round(t.BD[sel[0]], 2) or len(set(np.round(t.LD[g]))) < 2:
            continue
        lam, lam_se = t.K["origin"][g] / t.B[g], t.K_se["origin"][g] / t.B[g]
        others[str(bd)] = {"cases": t.cases(g), "L_over_D": t.LD[g].tolist(),
                           "lambda": lam.tolist(), "lambda_stderr": lam_se.tolist(),
                           "extrapolation": ladder.lambda_extrapolation(t.LD[g], lam, lam_se),
                           "L_over_D_within_paper_2se": within_paper_2se(t.LD[g], lam, lam_se)}
        other_members[str(bd)] = g.tolist()
    return SizeLadder(cases=t.cases(sel), B_over_D=float(t.BD[sel[0]]), L_over_D=t.LD[sel].tolist(),
                      origin=per["origin"], virtual_origin=per["virtual origin"],
                      other_gaps=others or None, members=sel.tolist(), other_members=other_members)


@dataclass
class KBD(Result):
    """K against B and D: each width's fits (``by_L_over_D``) and the verdict width's
    fits at the top level (none when no width has two gaps and two grain sizes)."""
    by_L_over_D: dict
    verdict_L_over_D: int | None = quantity(internal=True, default=None)
    series: dict = quantity(internal=True, default=None)      # L/D -> run indices, by (B, D)

    def to_json(self) -> dict:
        top = dict(self.by_L_over_D[self.verdict_L_over_D]) if self.verdict_L_over_D is not None else {}
        return {**top, "by_L_over_D": {str(ld): r for ld, r in self.by_L_over_D.items()}}


def k_b_d(t: RunTable) -> KBD | None:
    groups = {}
    for i in np.flatnonzero(t.usable & t.default_contact):
        groups.setdefault(round(t.LD[i]), []).append(i)
    series = {ld: np.array(sorted(g, key=lambda i: (t.B[i], t.D[i])))
              for ld, g in sorted(groups.items()) if len(set(np.round(t.BD[g], 2))) >= 2}
    if not series:
        return None
    verdict = None
    for ld, g in sorted(series.items(), reverse=True):
        if len(set(t.B[g])) >= 2 and len(set(t.D[g])) >= 2 and len(g) >= 3:
            verdict = ld
            break
    by_ld = {}
    for ld, g in series.items():
        res = {"L_over_D": ld, "cases": t.cases(g), "B_over_D": t.BD[g].tolist(),
               "grain_sizes": len(set(t.D[g]))}
        for name in ESTIMATORS:
            ok = np.isfinite(t.K[name][g]) & np.isfinite(t.K_se[name][g])
            if ok.sum() >= 2:
                res[name] = ladder.scaling_models(t.B[g][ok], t.D[g][ok], t.K[name][g][ok], t.K_se[name][g][ok])
        by_ld[ld] = res
    return KBD(by_L_over_D=by_ld, verdict_L_over_D=verdict, series={ld: g.tolist() for ld, g in series.items()})


def side_wall_pairs(t: RunTable) -> list[tuple[int, int]]:
    """(rough, smooth) index pairs of runs whose parameters differ only in
    contact.side_wall_friction."""
    pairs = []
    for i in range(len(t.fits)):
        for j in range(i + 1, len(t.fits)):
            if t.params[i] and t.params[j] and \
                    ladder.differing_parameters(t.params[i], t.params[j]) == ["contact.side_wall_friction"]:
                pairs.append((i, j) if t.side_wall[i] > t.side_wall[j] else (j, i))
    return pairs


def side_wall_control(t: RunTable, run_dirs, pairs) -> list[dict]:
    """Per pair: K, the mean X_max/L and the slow wall layer (analysis.ladder.wall_layer)
    of the rough and of the smooth run."""
    out = []
    for i, j in pairs:
        row = {}
        for k, lab in ((i, "rough"), (j, "smooth")):
            f = t.fits[k]
            row[lab] = {"case": f["case"], "side_wall_friction": float(t.side_wall[k]), "K": f["K"],
                        "K_stderr": f["K_stderr"], "Xmax_mean": float(np.mean(f["Xmax_data"])),
                        "wall_layer": ladder.wall_layer(Path(run_dirs[k]) / "fields.h5", f["z_min"])}
        out.append(row)
    return out
