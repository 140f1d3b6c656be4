"""Trends of window values against drawdown, checked against closed forms."""
import numpy as np
import pytest

from analysis import stationarity as st


def test_exact_line_has_its_slope_and_no_error():
    x = np.arange(6.0)
    t = st.linear_trend(x, 0.3 + 0.05 * x)
    assert t.slope == pytest.approx(0.05, rel=1e-12)
    assert t.slope_se == pytest.approx(0.0, abs=1e-12)
    assert t.significant


def test_slope_error_is_the_ordinary_least_squares_one(rng):
    """Against the textbook formula se^2 = s^2 / sum (x - xbar)^2, s^2 the residual
    variance with n - 2 degrees of freedom."""
    x = np.linspace(1, 5, 9)
    y = 0.2 + 0.01 * x + 0.02 * rng.standard_normal(x.size)
    t = st.linear_trend(x, y)
    b = np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2)
    a = y.mean() - b * x.mean()
    s2 = np.sum((y - a - b * x) ** 2) / (x.size - 2)
    assert t.slope == pytest.approx(b, rel=1e-12)
    assert t.slope_se == pytest.approx(np.sqrt(s2 / np.sum((x - x.mean()) ** 2)), rel=1e-12)
    assert t.mean == pytest.approx(y.mean(), rel=1e-12)


def test_trend_test_has_its_false_alarm_rate():
    """No trend, Gaussian scatter, 10 windows: |slope| > 2 se happens with the
    probability of Student's t with 8 dof beyond 2, 0.081; 2000 series give it to
    +- 0.012 (two binomial standard errors)."""
    rng = np.random.default_rng(7)
    x = np.linspace(1, 5.5, 10)
    hits = np.mean([st.linear_trend(x, rng.standard_normal(10)).significant for _ in range(2000)])
    assert hits == pytest.approx(0.081, abs=0.012)


def test_a_drift_that_stops_settles_where_it_stops(rng):
    x = np.linspace(1.0, 5.5, 10)
    y = np.r_[0.10, 0.13, 0.16, np.full(7, 0.19)] + 1e-4 * rng.standard_normal(10)
    assert st.settles_from(x, y) == 3
    q = st.quantity_stationarity("mu_base", x, y)
    assert not q.stationary
    assert q.settles_at_drawdown_L == pytest.approx(x[3])
    assert q.mean_settled == pytest.approx(0.19, abs=1e-4)


def test_a_steady_drift_never_settles():
    x = np.arange(1.0, 5.0)
    y = 0.1 + 0.03 * x + np.array([1, -1, 1, -1]) * 1e-4
    assert st.settles_from(x, y) is None


def test_verdict_windows_start_where_the_last_quantity_settles(rng):
    x = np.linspace(1.0, 5.5, 10)
    flat = 0.3 + 1e-3 * rng.standard_normal(10)
    late = np.r_[0.5, 0.4, 0.3, 0.2, 0.1, np.full(5, 0.05)] + 1e-4 * rng.standard_normal(10)
    res = st.windows_stationarity(x, {"a": flat, "b": late})
    assert res.quantities["a"]["settles_at_window"] == 0
    assert res.quantities["b"]["settles_at_window"] == 5
    assert res.verdict_from == 5 and res.verdict_windows == 5
    assert res.non_stationary == ["b"]
    drifting = np.linspace(0.1, 0.2, 10) + 1e-4 * rng.standard_normal(10)
    res = st.windows_stationarity(x, {"a": flat, "c": drifting})
    assert res.verdict_from is None and res.never_settle == ["c"]


def test_weighted_trend_uses_the_errors():
    """With given errors, a point with a large error barely moves the line (closed form:
    weighted least squares with weights 1/se^2)."""
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 1.0, 2.0, 30.0])
    se = np.array([1.0, 1.0, 1.0, 1e3])
    t = st.linear_trend(x, y, se)
    w = 1 / se ** 2
    xm, ym = np.sum(w * x) / w.sum(), np.sum(w * y) / w.sum()
    b = np.sum(w * (x - xm) * (y - ym)) / np.sum(w * (x - xm) ** 2)
    assert t.slope == pytest.approx(b, rel=1e-12)
    assert t.slope == pytest.approx(1.0, abs=1e-4)


def test_leading_point_prediction_error_by_hand():
    """The rest [0, 2]: mean 1, s = std (sqrt 2) times sqrt(1 + 1/2) = sqrt 3; a first
    point fits within TREND_SIGMAS (2) s = 3.46 of the mean: 4.4 fits, 4.5 does not
    (without the (1 + 1/m) factor the bound would be 2.31 and 4.4 would not fit)."""
    assert st.TREND_SIGMAS == 2.0
    assert st.leading_point_fits([4.4, 0.0, 2.0])
    assert not st.leading_point_fits([4.5, 0.0, 2.0])


def test_no_verdict_leaves_no_verdict_windows(rng):
    x = np.linspace(1.0, 5.5, 10)
    res = st.windows_stationarity(x, {"c": np.linspace(0.1, 0.2, 10) + 1e-4 * rng.standard_normal(10)})
    assert res.verdict_from is None and res.verdict_windows == 0
