"""The deep-flow verdict of one run from its coarse-grained rows (fields.h5 ``deep``):
J_max/Q per row, the rows the fit may use, the weighted fit of (4.5) under both estimators
(model.calibrate.fit_deep_flow) as the fit.json keys, and the rows' solid-flux balance.
Computes and returns only; scripts/fit.py writes the result."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.results import Result, quantity
from model import calibrate, inference

FIT_RULE = (f"rows with Z >= z_min (default max(2 b, 10 D)), {calibrate.ROW_J_RANGE[0]:g} < J_max/Q "
            f"< {calibrate.ROW_J_RANGE[1]:g}, a bootstrap error, seen in >= "
            f"{100 * calibrate.MIN_FRAME_SHARE:g} % of the steady frames; J_max over "
            "each row's own solid-flux discharge; weighted by "
            "the block-bootstrap errors; K_stderr the larger of the propagated row "
            "errors (scaled by sqrt(chi^2/dof) when above 1) and the spread of the "
            "fit repeated on each bootstrap resample, times the instrument's measured "
            "factor model.calibrate.INSTRUMENT_SE_FACTOR")


@dataclass
class DeepVerdict(Result):
    """The deep-flow fit of one run (fit.json's top-level deep-flow keys): K of (4.5)
    through the origin and with a virtual origin Z0, each half of the rows, the residuals'
    trend, a local K(Z), the rows used and each row's solid flux against the meter."""
    K: float = quantity("K through the origin, (4.5), weighted", "mm", 1e3)
    K_se: float = quantity()
    K_chi2_dof: float = quantity("chi^2/dof of the fit through the origin", fmt=".2f")
    K_se_rows: float = quantity()          # K_se before the bootstrap and the factor: propagated rows
    K_se_bootstrap: float = quantity()     # the spread of K over the bootstrap resamples
    K_se_factor: float = quantity()        # model.calibrate.INSTRUMENT_SE_FACTOR as applied
    K_virtual_origin: float = quantity("K with a virtual origin", "mm", 1e3)
    K_virtual_origin_se: float = quantity()
    K_virtual_origin_chi2_dof: float = quantity("chi^2/dof with a virtual origin", fmt=".2f")
    Z0: float = quantity("virtual origin Z0", "mm", 1e3, fmt=".2f")
    Z0_se: float = quantity()
    estimators: dict = quantity()          # model.calibrate.compare_estimators as it returns it
    K_lower_half: float = quantity("K through the origin, lower half of the rows", "mm", 1e3)
    K_lower_half_se: float = quantity()
    K_upper_half: float = quantity("K through the origin, upper half of the rows", "mm", 1e3)
    K_upper_half_se: float = quantity()
    halves_agree: bool | None = quantity("halves agree within 2 combined standard errors")
    halves_differ_by: float = quantity("upper minus lower half", "mm", 1e3)
    halves_differ_se: float = quantity()
    residual_trend_per_m: float = quantity()
    residual_trend_se: float = quantity()
    residual_trend_flag: bool = quantity("residuals trend with Z beyond 2 standard errors")
    z_min: float = quantity("lowest row of the fit", "mm", 1e3, fmt=".1f")
    z_min_rule: str = quantity()
    rows_used: int = quantity("rows in the fit")
    fit_rule: str = quantity()
    local_K: dict | None = quantity()
    Z_data: list = quantity()
    Jmax_data: list = quantity()
    Jmax_se_data: list = quantity(json="Jmax_se_data")
    Xmax_data: list = quantity()
    residual_data: list = quantity()
    residual_se_data: list = quantity(json="residual_se_data")
    deep_inference: dict | None = quantity(optional=True)   # model.inference.deep_inference
    diffusion_bound: dict | None = quantity(optional=True)  # model.inference.diffusion_bound_test
    row_flux_over_meter: list | None = quantity(optional=True)
    rows_off_meter: int | None = quantity(optional=True)
    row_flux_over_meter_range: list | None = quantity(optional=True)


def row_current(deep, Q):
    """J_max/Q per row: each row over its own solid-flux discharge (fields.h5 has it since
    the rows' errors were decoupled), else over the run's Q."""
    return deep["Jmax_over_Q_row"] if "Jmax_over_Q_row" in deep else deep["Jmax"] / Q


def deep_rows(deep, Q, b):
    W = deep["W"]
    Z = deep["Z"]
    j = row_current(deep, Q)
    full = np.isfinite(W[:, :len(deep["Xhalf"])]).all(axis=1)
    return full & (Z > 0.5 * b) & calibrate.usable_current(j)


def deep_verdict(deep, Q, L, b, D, z_min=None, n_blocks=None) -> DeepVerdict:
    """The weighted deep-flow fit (model.calibrate.fit_deep_flow) on the rows of fields.h5:
    solid-flux J_max/Q with its block-bootstrap error, rows above z_min (default
    model.calibrate.default_z_min(b, D)) seen in at least a quarter of the steady frames."""
    if "jmax_over_Q_se" not in deep:
        raise ValueError("fields.h5 has no per-row errors (deep/jmax_over_Q_se): "
                         "coarse-grain the run again with this version")
    rule = "given"
    if z_min is None:
        z_min, rule = calibrate.default_z_min(b, D), "default max(2 b, 10 D)"
    # the bootstrap resamples (fields.h5 from before they were stored: errors from the
    # rows' own errors only, as fit_rows says)
    args = dict(min_frames=calibrate.MIN_FRAME_SHARE, row_frames=deep.get("row_frames"), boot=deep.get("jmax_over_Q_boot"),
                se_factor=calibrate.INSTRUMENT_SE_FACTOR)
    j, se = row_current(deep, Q), deep["jmax_over_Q_se"]
    try:
        v = calibrate.fit_deep_flow(deep["Z"], j, se, L, z_min, **args)
    except ValueError:
        # a shallow run has too few rows clear of the orifice: lower z_min to the 4th
        # usable row from the top (never below b/2) and say so; those rows lie in the
        # orifice's near field, where (4.5) is not meant to hold
        usable = np.flatnonzero(np.isfinite(j) & np.isfinite(se) & (se > 0) & calibrate.usable_current(j)
                                & inference.measured(j, se) & (deep["Z"] > 0.5 * b)
                                & (np.asarray(deep.get("row_frames", np.ones_like(j))) >= calibrate.MIN_FRAME_SHARE))
        if len(usable) < 4:
            raise
        lowered = float(deep["Z"][usable][-4])
        rule = (f"lowered from {z_min * 1e3:.1f} mm ({rule}) to {lowered * 1e3:.1f} mm: fewer than "
                "4 rows above it; the rows used lie in the orifice's near field")
        z_min = lowered
        v = calibrate.fit_deep_flow(deep["Z"], j, se, L, z_min, **args)
    o, vo = v["origin"], v["virtual_origin"]
    nan = float("nan")
    rows = v["rows"]
    lower, upper = v["lower"] or {}, v["upper"] or {}
    out = DeepVerdict(
        K=o["K"], K_se=o["K_se"], K_chi2_dof=o["chi2_dof"],
        K_se_rows=o["K_se_rows"], K_se_bootstrap=o.get("K_se_bootstrap", nan), K_se_factor=v["se_factor"],
        K_virtual_origin=vo["K"], K_virtual_origin_se=vo["K_se"], K_virtual_origin_chi2_dof=vo["chi2_dof"],
        Z0=vo["Z0"], Z0_se=vo["Z0_se"], estimators=v["estimators"],
        K_lower_half=lower.get("K", nan), K_lower_half_se=lower.get("K_se", nan),
        K_upper_half=upper.get("K", nan), K_upper_half_se=upper.get("K_se", nan),
        halves_agree=v["halves_agree"], halves_differ_by=v["halves_differ_by"],
        halves_differ_se=v["halves_differ_se"],
        residual_trend_per_m=o["residual_trend"], residual_trend_se=o["residual_trend_se"],
        residual_trend_flag=v["trend_flag"], z_min=v["z_min"], z_min_rule=rule,
        rows_used=int(rows.sum()), fit_rule=FIT_RULE,
        local_K={"Z": v["local"]["Z"].tolist(), "K": v["local"]["K"].tolist(),
                 "K_se": v["local"]["K_se"].tolist(), "window_rows": v["local"]["window"]}
        if v["local"] else None,
        Z_data=deep["Z"][rows].tolist(), Jmax_data=j[rows].tolist(),
        Jmax_se_data=deep["jmax_over_Q_se"][rows].tolist(), Xmax_data=(deep["Xmax"][rows] / L).tolist(),
        residual_data=o["residual"].tolist(), residual_se_data=o["residual_se"].tolist())
    Xd = np.asarray(deep.get("X", deep.get("Xhalf", [])), float)
    if Xd.size >= 2 and "Xmax" in deep:
        out.diffusion_bound = inference.diffusion_bound_test(deep["Z"][rows], deep["Xmax"][rows] / L,
                                                             float(Xd[1] - Xd[0]) / L)
    boot = deep.get("jmax_over_Q_boot")
    if boot is not None and n_blocks:
        # the same rows fitted with their bootstrap covariance (model.inference)
        try:
            out.deep_inference = inference.deep_inference(deep["Z"][rows], j[rows], np.asarray(boot)[rows],
                                                          L, int(n_blocks))
        except (ValueError, np.linalg.LinAlgError) as exc:
            out.deep_inference = {"status": f"not fitted: {exc}"}
    if "Q_row_over_meter" in deep:
        r = deep["Q_row_over_meter"][rows]
        out.row_flux_over_meter = r.tolist()
        out.rows_off_meter = int((np.abs(r - 1) > 0.02).sum())
        out.row_flux_over_meter_range = [float(np.nanmin(r)), float(np.nanmax(r))]
    return out


def row_flux_balance(r, se) -> dict:
    """The solid-flux balance of the fitted rows: each row's discharge over the metered
    one (r) with its block-bootstrap error (se), combined as the inverse-variance weighted
    mean, so that rows seen in few frames count little; and the rows more than two of
    their own standard errors off 1. Rows without a finite positive error are left out.
    The rows share frames, so their errors are correlated and the mean's standard error
    (from the weights alone) is a lower bound."""
    r, se = np.asarray(r, float), np.asarray(se, float)
    ok = np.isfinite(r) & np.isfinite(se) & (se > 0)
    if not ok.any():
        return {}
    w = 1 / se[ok] ** 2
    return {"row_flux_over_meter_weighted": float(np.sum(w * r[ok]) / np.sum(w)),
            "row_flux_over_meter_weighted_stderr": float(np.sqrt(1 / np.sum(w))),
            "rows_off_meter_2se": int(np.sum(np.abs(r[ok] - 1) > 2 * se[ok])),
            "rows_with_flux_error": int(ok.sum())}
