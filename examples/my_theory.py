"""A continuum theory to copy: score it on the reference runs with

    silo-score --reference --model examples.my_theory:PowerLawSpreading

(run from the repository's top folder). It follows the protocol of model.theories: fit(run)
returns self and sets params_ (each parameter with its error, name_se); jmax(Z) gives
J_max / Q at heights Z. This one lets the kinematic variable grow as a power of height,
Z^ = (Z / Lz)^n with two parameters, fitted by least squares weighted by the rows' errors.
"""
import numpy as np
from scipy.optimize import curve_fit

from model import kinematic


class PowerLawSpreading:
    name = "power-law spreading, Z^ = (Z / Lz)^n"

    def fit(self, run):
        def f(Z, lz, n):
            return kinematic.max_current(np.maximum((Z / lz) ** n, 1e-9))[0]
        p0 = (run.L ** 2 / 2e-3, 1.0)            # K ~ 2 mm, n = 1: the kinematic model
        p, cov = curve_fit(f, run.Z, run.j, p0=p0, sigma=run.j_se, absolute_sigma=True)
        self._f, self.p_ = f, p
        se = np.sqrt(np.diag(cov))
        self.params_ = {"Lz": float(p[0]), "Lz_se": float(se[0]), "n": float(p[1]), "n_se": float(se[1])}
        return self

    def jmax(self, Z):
        return self._f(np.asarray(Z, float), *self.p_)
