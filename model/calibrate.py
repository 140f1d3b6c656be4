"""Calibration of the kinematic constant K (section 4.1 of the reference paper)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from . import kinematic


def fit_kinematic_constant(Z, Jmax_over_Q, L):
    """K (m) and its standard error from measured (Z, J_max/Q) pairs through (4.5):
    Z/L = (L/K) F^-1(J_max/Q), a line through the origin in the slope c = L/K, fitted by
    least squares in Z/L (as in figure 8a); se(K) = L se(c) / c^2."""
    Z = kinematic.check_positive("Z", Z).ravel()
    j = np.asarray(Jmax_over_Q, dtype=float).ravel()
    kinematic.check_positive("L", L)
    if Z.shape != j.shape:
        raise ValueError(f"Z and Jmax_over_Q differ in length: {Z.size} and {j.size}")
    if len(Z) < 2:
        raise ValueError(f"len(Z) = {len(Z)}: at least 2 heights are needed")
    x = kinematic.height_for_current(j)    # Z^ = F^-1(J/Q); raises outside (0, 1)
    y = Z / L
    c = float(np.dot(x, y) / np.dot(x, x))
    resid = y - c * x
    se_c = float(np.sqrt(np.dot(resid, resid) / (len(x) - 1) / np.dot(x, x)))
    return L / c, L * se_c / c ** 2


def fit_kinematic_constant_profiles(X, Z, W, L, Q, K0=None):
    """K (m) and its standard error from vertical-velocity profiles W(X) (m/s) measured at
    heights Z (m): nonlinear least squares of W - W_0(X, Z; K) over all points.
    X has shape (nx,), Z (nz,), W (nz, nx); NaN entries are ignored."""
    X = np.asarray(X, float)
    Z = kinematic.check_positive("Z", Z)
    W = np.asarray(W, float)
    kinematic.check_positive("L", L)
    kinematic.check_positive("Q", Q)
    if W.shape != (Z.size, X.size):
        raise ValueError(f"W has shape {W.shape}: expected (len(Z), len(X)) = {(Z.size, X.size)}")
    XX, ZZ = np.meshgrid(X, Z)
    ok = np.isfinite(W)
    Xh = np.clip(XX[ok] / L, -1.0, 0.0)
    if K0 is None:
        K0 = 0.01 * L
    kinematic.check_positive("K0", K0)

    def resid(p):
        K = np.exp(p[0])
        return kinematic.vertical_velocity(Xh, ZZ[ok] * K / L ** 2) * Q / L - W[ok]

    r = least_squares(resid, [np.log(K0)], method="lm")
    K = float(np.exp(r.x[0]))
    dof = max(ok.sum() - 1, 1)
    s2 = float(np.dot(r.fun, r.fun) / dof)
    J = r.jac
    cov = s2 / float(J[:, 0] @ J[:, 0])
    return K, K * float(np.sqrt(cov))


def gap_ratio(K, B):
    """lambda = K / B (figure 9; the paper finds lambda = 0.26 for glass beads)."""
    kinematic.check_positive("K", K)
    kinematic.check_positive("B", B)
    return K / B
