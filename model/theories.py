"""Continuum theories of the deep flow, in the form ``analysis.scoring`` and ``silo-score``
score against the DEM reference runs.

A theory is any object with this protocol (scikit-learn's convention: settings in the
constructor, ``fit`` learns from data and returns self, learned attributes end in ``_``):

    fit(run) -> self
        ``run`` is an ``analysis.scoring.RunData``: the silo (L, B, D, b, Q) and the
        measured rows Z (m), j = J_max/Q and its standard error j_se. A theory with no
        free parameter returns self unchanged.
    jmax(Z) -> array
        J_max / Q at heights Z (m) above the orifice, for the fitted parameters.
    params_ -> dict
        after fit: the fitted parameters, each ``name`` with its error ``name_se``.

Optional:
    W(X, Z) -> array
        the vertical velocity (m/s, negative downwards) at (X, Z), X in [-L, 0] with the
        side orifice at X = 0, for the run's Q; scored against the coarse-grained W rows.

Three theories are shipped:
- ``PaperKinematic``: Nedderman-Tuzun diffusion from a point sink, (4.5), K fitted
  through the origin (the paper's estimator);
- ``VirtualOrigin``: the same with a virtual origin, Z - Z0 for Z;
- ``GrowingDiffusionLength``: a diffusion length that grows with height, K(Z) = K0 (1 + Z/Z1)
  (the stochastic-flow picture of Choi, Kudrolli & Bazant 2005, where the spreading of
  the flow is not the constant-K diffusion of the kinematic model), so that
  Z^ = (K0 / L^2)(Z + Z^2 / (2 Z1)).
"""
from __future__ import annotations

import numpy as np

from . import calibrate, kinematic


class PaperKinematic:
    """(4.5) with one K through the origin: J_max/Q = F(Z K / L^2)."""

    name = "kinematic, K through the origin (the paper)"

    def fit(self, run):
        f = calibrate.fit_rows(run.Z, run.j, run.j_se, run.L)
        self.L_, self.Q_ = run.L, run.Q
        self.params_ = {"K": f["K"], "K_se": f["K_se"]}
        return self

    def _zhat(self, Z):
        return np.asarray(Z, float) * self.params_["K"] / self.L_ ** 2

    def jmax(self, Z):
        return kinematic.max_current(np.maximum(self._zhat(Z), 1e-9))[0]

    def W(self, X, Z):
        Xh = np.clip(np.asarray(X, float) / self.L_, -1.0, 0.0)
        return kinematic.vertical_velocity(Xh, np.maximum(self._zhat(Z), 1e-9)) * self.Q_ / self.L_


class VirtualOrigin(PaperKinematic):
    """(4.5) at Z - Z0: J_max/Q = F((Z - Z0) K / L^2), K and Z0 fitted."""

    name = "kinematic with a virtual origin Z0"

    def fit(self, run):
        f = calibrate.fit_rows(run.Z, run.j, run.j_se, run.L, virtual_origin=True)
        self.L_, self.Q_ = run.L, run.Q
        self.params_ = {"K": f["K"], "K_se": f["K_se"], "Z0": f["Z0"], "Z0_se": f["Z0_se"]}
        return self

    def _zhat(self, Z):
        return (np.asarray(Z, float) - self.params_["Z0"]) * self.params_["K"] / self.L_ ** 2


class GrowingDiffusionLength(PaperKinematic):
    """A diffusion coefficient growing linearly with height, K(Z) = K0 (1 + Z / Z1):
    dW/dZ = K(Z) d^2W/dX^2 is (4.5)'s equation in the variable Z^ = int K dZ / L^2, so
    J_max/Q = F(K0 (Z + Z^2 / (2 Z1)) / L^2). K0 and 1/Z1 are fitted by weighted least
    squares on F^-1(j) (linear in K0 and K0/Z1), errors from the covariance scaled by
    sqrt(chi^2/dof) when above 1."""

    name = "diffusion length growing with height, K = K0 (1 + Z/Z1)"

    def fit(self, run):
        Z, L = np.asarray(run.Z, float), run.L
        x, dx = calibrate._F_inverse_and_slope(np.asarray(run.j, float))
        w = 1.0 / (np.abs(dx) * np.asarray(run.j_se, float)) ** 2
        A = np.column_stack([Z, 0.5 * Z ** 2]) / L ** 2       # x = a Z/L^2 + c Z^2/(2 L^2)
        p, cov, chi2, dof = calibrate.weighted_lstsq(A, x, w)
        dof = max(dof, 1)
        cov = cov * max(1.0, chi2 / dof)
        K0, c = p                                                 # c = K0 / Z1
        self.L_, self.Q_ = L, run.Q
        inv_z1 = c / K0
        g = np.array([-c / K0 ** 2, 1.0 / K0])                    # d(1/Z1)/d(K0, c)
        self.params_ = {"K0": float(K0), "K0_se": float(np.sqrt(cov[0, 0])),
                        "inv_Z1": float(inv_z1), "inv_Z1_se": float(np.sqrt(g @ cov @ g))}
        return self

    def _zhat(self, Z):
        Z = np.asarray(Z, float)
        return self.params_["K0"] * (Z + 0.5 * self.params_["inv_Z1"] * Z ** 2) / self.L_ ** 2


SHIPPED = {"paper": "model.theories:PaperKinematic",
           "virtual-origin": "model.theories:VirtualOrigin",
           "growing-diffusion": "model.theories:GrowingDiffusionLength"}
