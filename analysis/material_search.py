"""The search for contact parameters whose mu(I) matches a target curve (the paper's glass
beads: Jop et al. 2005, mu_s = 0.38, mu_2 = 0.64, I0 = 0.279, dem_cases/paper).

A calibration file's ``[search]`` table names the contact parameters searched with their
ranges, the start points, the inertia numbers of the shear cells run at each point, the
tolerance on mu and the most points to evaluate:

    [search]
    parameters = ["friction", "rolling_friction", "restitution"]
    lower = [0.3, 0.0, 0.3]
    upper = [1.0, 0.3, 0.9]
    start = [[0.5, 0.05, 0.6], [0.5, 0.12, 0.6], [0.8, 0.05, 0.6], [0.5, 0.05, 0.85]]
    inertia = [0.01, 0.05, 0.2, 0.45]
    tolerance = 0.02
    max_points = 9

Each evaluated point is the shear cell's mu at those I (analysis.rheology.shear_cell_point)
and its departures from the target at the measured I. After the start points, the next
point is the minimum, inside the box, of the summed squared departures predicted by a
model linear in the parameters, fitted (weighted by the measured errors) to every point
evaluated so far, the model being refitted as points accrue; the search stops when the
best point is within the tolerance at every I and the next proposal lies within 2 % of
the box of a point already evaluated, or after ``max_points``. The record (every point,
its shear cells, its cost) is kept in the calibration's search JSON; a rerun reuses the
points already evaluated there, so the search is reproducible and resumable.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from dem_cases.paper import JOP_MU_I
from model import scales
from model.calibrate import weighted_lstsq

def target_mu(I):
    """The target curve (3.1) with the paper's glass-bead constants."""
    return scales.mu_of_inertia(np.asarray(I, float), JOP_MU_I["mu_s"], JOP_MU_I["mu_2"], JOP_MU_I["I0"])


def departures(shear_points) -> dict:
    """A point's shear cells against the target: mu - mu_target at each measured I, the
    largest |departure| and the summed squares."""
    I = np.array([p["I"] for p in shear_points])
    mu = np.array([p["mu"] for p in shear_points])
    d = mu - target_mu(I)
    return {"I": I.tolist(), "mu": mu.tolist(), "mu_se": [p["mu_se"] for p in shear_points],
            "departure": d.tolist(), "max_abs_departure": float(np.max(np.abs(d))),
            "sum_sq_departure": float(np.sum(d ** 2))}


def linear_model(X, Y, W):
    """mu_k(p) = a_k + g_k . p for each inertia number k, weighted least squares over the
    evaluated points (rows of X), weights W = 1/mu_se^2 per point and k."""
    X = np.asarray(X, float)
    A = np.column_stack([np.ones(len(X)), X])
    return np.array([weighted_lstsq(A, Y[:, k], W[:, k])[0] for k in range(Y.shape[1])])   # (k, 1 + n)


def propose(points, lower, upper, inertia, grid=21) -> list[float]:
    """The next point: the minimum over a grid of the box of the summed squared departures
    of the linear model (linear_model over ``points``) from the target at the target I."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    X = np.array([p["params"] for p in points])
    # each point's mu interpolated (in log I) to the search's inertia numbers, so that all
    # points are compared at the same I
    Y, W = [], []
    for p in points:
        li = np.log(p["I"])
        Y.append(np.interp(np.log(inertia), li, p["mu"]))
        W.append(1 / np.maximum(np.interp(np.log(inertia), li, p["mu_se"]), 1e-3) ** 2)
    coef = linear_model(X, np.array(Y), np.array(W))
    axes = [np.linspace(a, b, grid) for a, b in zip(lo, hi)]
    cand = np.array(list(itertools.product(*axes)))
    pred = coef[:, :1].T + cand @ coef[:, 1:].T          # (candidates, k)
    cost = np.sum((pred - target_mu(inertia)[None, :]) ** 2, axis=1)
    return cand[int(np.argmin(cost))].tolist()


def is_new(p, points, lower, upper, share=0.02) -> bool:
    """Whether p lies farther than ``share`` of the box (in every scaled direction's
    Euclidean sum) from each evaluated point."""
    span = np.asarray(upper, float) - np.asarray(lower, float)
    return all(math.dist(np.asarray(p) / span, np.asarray(q["params"]) / span) > share for q in points)


def best(points) -> dict:
    return min(points, key=lambda p: (p["max_abs_departure"], p["sum_sq_departure"]))
