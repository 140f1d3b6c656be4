"""The coarse-graining and the K fit as an instrument of known bias: synthetic dumps
(analysis.synthetic) whose grains carry the kinematic deep flow with a known K and Q, at the
geometry of each shipped case, go through the whole chain (binary dumps,
SiloCoarseGraining, block bootstrap, fit_deep_flow with the default row rule) and come
back with K and Q. Used by tests/analysis/test_instrument.py and scripts/instrument.py.

The geometry table is built from the case files (L, B, D, b, the fill height and the
orifice), with K and Q from the committed reference fit where the case has one
(reference/<case>/fit.json: K through the origin, the metered Q), else from the planning
rules (K = 0.34 B, the order of the reference runs' lambda; Q from the Beverloo estimate
of dem_cases.case).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from analysis import coarse_grain as cg
from analysis.synthetic import case_info, make_frames, write_binary
from dem_cases.case import BEVERLOO_C, BEVERLOO_K, load_case
from model import calibrate
from model.scales import G

ROOT = Path(__file__).resolve().parent.parent
# the shipped cases the instrument is checked at: the demo, the test case, campaign cases
# at the narrowest gap and the larger grain, and every reference geometry
CASES = ("demo", "ci-tiny", "campaign-b4-o10", "campaign-b6-d15", "ref-l30-b5", "ref-l20-b5-tall",
         "ref-l45-b5", "ref-l60-b5", "ref-l30-b8", "ref-l30-b10", "ref-l60-b8", "ref-l60-b4",
         "ref-l30-b4", "ref-l30-b4-d125", "ref-l60-b4-d125", "ref-l30-b5-deep")
# kernel, width / D, cell / D
SETTINGS = [("gaussian", 0.25, 1.0), ("gaussian", 0.5, 1.0), ("gaussian", 1.0, 1.0),
            ("bins", None, 1.0), ("gaussian", 0.5, 0.5)]
LAMBDA_PLANNING = 0.34


def geometry(case: str) -> dict:
    """L, B, D, b, K, Q, H0 and the orifice of a shipped case (see the module docstring)."""
    p = load_case(ROOT / "dem_cases" / "cases" / f"{case}.toml").params
    g, D = p["geometry"], p["grains"]["diameter"]
    out = {"L": g["width"], "B": g["gap"], "D": D, "b": g["orifice_opening"],
           "H0": g["fill_height"], "orifice": g["orifice"]}
    ref = ROOT / "reference" / case / "fit.json"
    if ref.is_file():
        f = json.loads(ref.read_text())
        out.update(K=float(f["K"]), Q=float(f["Q_meter"]))
    else:
        out.update(K=LAMBDA_PLANNING * g["gap"],
                   Q=BEVERLOO_C * math.sqrt(G) * max(g["orifice_opening"] - BEVERLOO_K * D, 0.0) ** 1.5)
    return out


def geometries() -> list[tuple[str, dict]]:
    """Every case of CASES, and "bottom": the shipped bottom-orifice case (ci-tiny-bottom,
    too shallow for rows above z_min) 1.5 times wider and twice as deep."""
    out = [(c, geometry(c)) for c in CASES]
    bot = geometry("ci-tiny-bottom")
    bot.update(L=1.5 * bot["L"], H0=2 * bot["H0"])
    out.append(("bottom", bot))
    return out


def measure(tmp_path, rng, L, B, D, b, K, Q, H0, kernel="gaussian", width=None, cell=None, nf=40,
            orifice="side", noise=0.0, positions="jittered"):
    dt_frame = 0.5 * (H0 - b - L / 4) / (Q / L) / nf      # the steady window spans the drain
    frames = make_frames(rng, L=L, B=B, D=D, K=K, Q=Q, H0=H0, n_frames=nf, frame_dt=dt_frame,
                         orifice=orifice, noise=noise, positions=positions)
    for s, d in frames:
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    info = case_info(L, B, D, dt=dt_frame / 1000, orifice=orifice)
    info["params"]["geometry"]["orifice_opening"] = b
    info["derived"]["dump_every"] = 1000
    res = cg.coarse_grain(info, str(tmp_path / "dump.*.bin"), tmp_path / "f.h5", quiet=True,
                          kernel=kernel, width=width, cell=cell)
    deep, at = res["deep"], res["attrs"]
    v = calibrate.fit_deep_flow(deep["Z"], deep["Jmax_over_Q_row"], deep["jmax_over_Q_se"], L,
                                calibrate.default_z_min(b, D), calibrate.MIN_FRAME_SHARE, deep["row_frames"],
                                boot=deep["jmax_over_Q_boot"])
    return v["origin"], at["Q"]
