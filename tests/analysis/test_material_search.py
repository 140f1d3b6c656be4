"""The material search's numerics (analysis.material_search) and its input checks
(dem_cases.chute.check_search, with_contact), against closed forms."""
import numpy as np
import pytest

from analysis import material_search as ms
from dem_cases import chute
from dem_cases.case import CaseError, load_case
from dem_cases.paper import JOP_MU_I


def test_target_is_the_papers_law():
    # (3.1) by hand: mu_s + (mu_2 - mu_s) / (I0 / I + 1), the paper's glass constants
    for I in (0.005, 0.05, 0.279, 0.5):
        by_hand = 0.38 + (0.64 - 0.38) / (0.279 / I + 1)
        assert ms.target_mu(I) == pytest.approx(by_hand, rel=1e-12)
    assert JOP_MU_I == {"mu_s": 0.38, "mu_2": 0.64, "I0": 0.279}


def _points(params, coef, inertia, se=0.005):
    """Points whose mu at each I is exactly linear in the parameters: mu_k = a_k + g_k . p."""
    out = []
    for p in params:
        mu = coef[:, 0] + coef[:, 1:] @ np.asarray(p, float)
        out.append({"params": list(p), "I": list(inertia), "mu": mu.tolist(), "mu_se": [se] * len(inertia)})
    return out


def test_the_proposal_is_the_linear_models_exact_minimum():
    """mu_k(p) linear, built so that p* = (0.65, 0.08) on the search grid meets the target
    exactly at every I: four points around it give back p* (the grid of 21 per axis over
    [0.3, 1.0] x [0, 0.2] contains it), and the exact linear fit of linear data has no
    error to move it."""
    inertia = np.array([0.01, 0.05, 0.2, 0.45])
    g = np.array([[0.10, 0.50], [0.08, 0.40], [0.05, 0.20], [0.02, 0.10]])   # d mu / d p per I
    p_star = np.array([0.65, 0.08])
    a = ms.target_mu(inertia) - g @ p_star
    coef = np.column_stack([a, g])
    pts = _points([[0.5, 0.03], [0.5, 0.15], [0.8, 0.03], [0.8, 0.15]], coef, inertia)
    assert ms.propose(pts, [0.3, 0.0], [1.0, 0.2], inertia) == pytest.approx(p_star.tolist(), abs=1e-12)
    assert not ms.is_new(p_star.tolist(), pts + _points([p_star], coef, inertia), [0.3, 0.0], [1.0, 0.2])
    assert ms.is_new(p_star.tolist(), pts, [0.3, 0.0], [1.0, 0.2])


def test_departures_and_the_best_point():
    sp = [{"I": 0.05, "mu": float(ms.target_mu(0.05)) + 0.01, "mu_se": 0.003},
          {"I": 0.2, "mu": float(ms.target_mu(0.2)) - 0.03, "mu_se": 0.004}]
    d = ms.departures(sp)
    assert d["departure"] == pytest.approx([0.01, -0.03], abs=1e-12)
    assert d["max_abs_departure"] == pytest.approx(0.03, abs=1e-12)
    assert d["sum_sq_departure"] == pytest.approx(0.001, abs=1e-12)
    a = {"max_abs_departure": 0.03, "sum_sq_departure": 0.001, "contact": "a"}
    b = {"max_abs_departure": 0.02, "sum_sq_departure": 0.002, "contact": "b"}
    assert ms.best([a, b])["contact"] == "b"


GOOD = {"parameters": ["friction", "rolling_friction"], "lower": [0.3, 0.0], "upper": [1.0, 0.2],
        "start": [[0.5, 0.03], [0.5, 0.09], [0.8, 0.03]], "inertia": [0.01, 0.2], "tolerance": 0.02,
        "max_points": 6}


@pytest.mark.parametrize("change, message", [
    ({"parameters": ["friction", "density"]}, "search.parameters"),
    ({"lower": [0.3, 0.3]}, "search.lower"),
    ({"start": [[0.5, 0.5]]}, "search.start point"),
    ({"inertia": [0.0]}, "search.inertia"),
    ({"tolerance": 0.5}, "search.tolerance = 0.5: allowed range is (0, 0.2]"),
    ({"max_points": 2}, "search.max_points = 2: allowed range is [3 (the start points), 50]"),
    ({"extra": 1}, "unknown key search.extra"),
])
def test_bad_search_tables_are_refused_by_name(change, message):
    with pytest.raises(CaseError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        chute.check_search({**GOOD, **change})
    assert chute.check_search(GOOD) == GOOD


def test_with_contact_checks_the_range_and_keeps_the_rest():
    from pathlib import Path
    base = load_case(Path(chute.__file__).parent / "cases" / "demo.toml")
    c = chute.with_contact(base, {"rolling_friction": 0.05, "friction": 0.7})
    assert c.params["contact"]["rolling_friction"] == 0.05 and c.params["contact"]["friction"] == 0.7
    assert base.params["contact"]["rolling_friction"] == 0.0          # the base case untouched
    # friction does not enter the Rayleigh time step: every derived value but none changes
    assert c.derived["timestep"] == base.derived["timestep"]
    with pytest.raises(CaseError, match="contact.rolling_friction"):
        chute.with_contact(base, {"rolling_friction": 5.0})
    with pytest.raises(CaseError, match="unknown key contact.stickiness"):
        chute.with_contact(base, {"stickiness": 1.0})
