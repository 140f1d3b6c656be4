"""Stationarity of measured quantities across the descent windows of one run.

A layer closure measured in a window (the basal friction, the walls' share, the layer's
depth, ...) is a steady-state value only if it has stopped changing as the silo drains.
Each quantity is tested on its own: a straight line through its window values against the
drawdown (in silo widths L); a slope beyond ``TREND_SIGMAS`` standard errors marks the
quantity non-stationary over those windows. The quantity settles at the first window from
which the remaining windows (at least ``MIN_TAIL``) show no such trend and that window's
value lies within the scatter of the later ones.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from analysis.results import Result
from model.calibrate import weighted_lstsq

TREND_SIGMAS = 2.0
MIN_TAIL = 3     # a slope with an error from its own scatter needs three points


@dataclass
class Trend:
    """Slope of a quantity against drawdown (per L) with its standard error."""
    slope: float
    slope_se: float
    mean: float
    mean_se: float
    windows: int

    @property
    def significant(self) -> bool:
        return bool(np.isfinite(self.slope_se) and abs(self.slope) > TREND_SIGMAS * self.slope_se)


def linear_trend(x, y, y_se=None) -> Trend:
    """Least-squares line y = a + s x. With ``y_se`` the points are weighted by it and the
    errors scaled by sqrt(chi^2/dof) when that exceeds 1; without, the errors come from the
    scatter about the line (ordinary least squares). NaN points are left out; fewer than
    three points give NaN errors."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    w = np.ones_like(y) if y_se is None else 1.0 / np.asarray(y_se, float) ** 2
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(w) & (w > 0)
    x, y, w = x[ok], y[ok], w[ok]
    n = len(x)
    nan = float("nan")
    if n == 0:
        return Trend(nan, nan, nan, nan, 0)
    mean = float(np.sum(w * y) / np.sum(w))
    if n < 3 or np.ptp(x) == 0:
        return Trend(nan, nan, mean, nan, n)
    A = np.column_stack([np.ones(n), x - np.sum(w * x) / np.sum(w)])
    p, cov, chi2, dof = weighted_lstsq(A, y, w)
    chi2_dof = chi2 / dof
    scale = chi2_dof if y_se is None else max(1.0, chi2_dof)
    cov = cov * scale
    return Trend(float(p[1]), float(np.sqrt(cov[1, 1])), mean, float(np.sqrt(cov[0, 0])), n)


def leading_point_fits(y) -> bool:
    """Whether the first point of a tail belongs to the rest: within TREND_SIGMAS of the
    rest's mean in units of the prediction error s (1 + 1/m)^1/2 (s the rest's standard
    deviation, m its points). A line fitted with errors from its own scatter cannot see a
    single offset point at its start (the offset inflates the scatter); this can."""
    y = np.asarray(y, float)
    y = y[np.isfinite(y)]
    rest = y[1:]
    if len(rest) < 2:
        return True
    s = float(np.std(rest, ddof=1)) * np.sqrt(1 + 1 / len(rest))
    return bool(abs(y[0] - rest.mean()) <= TREND_SIGMAS * s)


def settles_from(x, y, y_se=None, min_tail=MIN_TAIL):
    """The first index i such that the points i, i+1, ... (at least ``min_tail`` finite
    ones) show no significant trend and their first point fits the rest; None when no
    tail qualifies."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    se = None if y_se is None else np.asarray(y_se, float)
    for i in range(len(x)):
        t = linear_trend(x[i:], y[i:], None if se is None else se[i:])
        if t.windows < min_tail:
            return None
        if not t.significant and leading_point_fits(y[i:]):
            return i
    return None


@dataclass
class QuantityStationarity:
    """One quantity across the windows: its trend over all of them, and where it settles."""
    name: str
    values: list
    trend: Trend
    settles_at_window: int | None
    settles_at_drawdown_L: float | None
    mean_settled: float
    mean_settled_se: float

    @property
    def stationary(self) -> bool:
        """No trend over all windows."""
        return not self.trend.significant

    def to_dict(self) -> dict:
        d = asdict(self)
        d["trend"] = {**asdict(self.trend), "significant": self.trend.significant}
        d["stationary"] = self.stationary
        return d


# plain names of the descent-window quantities tested for stationarity (keys of
# windows_stationarity's "quantities"), for reports and the results page
WINDOW_QUANTITY_NAMES = {
    "surface_angle_deg": "surface angle",
    "layer_depth_over_D": "layer depth",
    "k_max": "peak kinetic energy k_max",
    "mu_base": "basal friction",
    "wall_share": "walls' share of the slope",
    "wall_mu_mobilised": "mobilised wall friction",
    "flux_share": "momentum-flux share",
}


def quantity_names(keys) -> str:
    """The quantities ``keys`` in plain words, comma-separated (unknown keys as they are)."""
    return ", ".join(WINDOW_QUANTITY_NAMES.get(k, k) for k in keys)


def quantity_stationarity(name, drawdown_L, values, values_se=None) -> QuantityStationarity:
    x, y = np.asarray(drawdown_L, float), np.asarray(values, float)
    t = linear_trend(x, y, values_se)
    i = settles_from(x, y, values_se)
    nan = float("nan")
    if i is None:
        m = Trend(nan, nan, nan, nan, 0)
    else:
        m = linear_trend(x[i:], y[i:], None if values_se is None else np.asarray(values_se, float)[i:])
    return QuantityStationarity(name, [float(v) for v in y], t, i,
                                None if i is None else float(x[i]), m.mean, m.mean_se)


@dataclass
class WindowStationarity(Result):
    """The stationarity of every quantity across the descent windows (fit.json's
    ``window_stationarity``): each quantity's test, those that trend, those that never
    settle, the first window of the verdicts (None: no verdict) and how many windows that
    leaves, with the rule in words."""
    drawdown_L: list
    quantities: dict
    non_stationary: list
    never_settle: list
    verdict_from: int | None
    verdict_windows: int
    rule: str


def windows_stationarity(drawdown_L, quantities: dict, errors: dict | None = None) -> WindowStationarity:
    """Every quantity's stationarity across the same windows, and the first window from
    which all of them have settled (``verdict_from``; None when some quantity never
    settles within the drawdown reached: then no verdict may rest on those windows)."""
    errors = errors or {}
    res = {k: quantity_stationarity(k, drawdown_L, v, errors.get(k)) for k, v in quantities.items()}
    starts = [r.settles_at_window for r in res.values()]
    first = None if (not starts or any(s is None for s in starts)) else max(starts)
    n = len(np.asarray(drawdown_L))
    if first is not None and n - first < 2:
        first = None
    return WindowStationarity(
        drawdown_L=[float(v) for v in drawdown_L],
        quantities={k: r.to_dict() for k, r in res.items()},
        non_stationary=sorted(k for k, r in res.items() if not r.stationary),
        never_settle=sorted(k for k, r in res.items() if r.settles_at_window is None),
        verdict_from=first, verdict_windows=0 if first is None else n - first,
        rule=f"a line through each quantity's window values against the drawdown (in L); "
             f"a slope beyond {TREND_SIGMAS:g} standard errors (from the scatter about the "
             f"line) is a trend; a quantity settles at the first window from which the "
             f">= {MIN_TAIL} remaining windows show none and that window lies within "
             f"{TREND_SIGMAS:g} prediction errors of the later ones' mean; verdicts use "
             "the windows from the last of those settling points")
