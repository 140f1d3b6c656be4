"""The harness's one error rule: comparisons within n standard errors, and fits whose errors
keep the correlations of the rows (or windows) they are fitted to.

Rows of one run share frames, so their errors are correlated (adjacent rows of the deep
flow at 0.97); a diagonal chi^2/dof is then no goodness of fit. The block bootstrap over
frames gives each row's value in every resample, hence the rows' covariance C. With B
blocks that covariance has rank at most B - 1, so it is used in the basis of its leading
eigenvectors: the modes that together carry MODE_SHARE of the variance, never more than
the resamples can estimate. A fit is generalised least squares in those modes, and its
goodness of fit is chi^2 on the modes left after the parameters, with its p-value.

Pure numerics: arrays in, numbers out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

# the modes of a bootstrap covariance kept in a fit: the leading ones that carry this share
# of the variance (the rest is rounding and the resampling's own noise)
MODE_SHARE = 0.999
# a test "fails" when its p-value falls below this
P_FAIL = 0.01
# two numbers are consistent within this many combined standard errors, unless a caller
# names another (one home for the 2 s.e. of every verdict)
N_SIGMA = 2.0


def consistent(a, b, se, n_sigma: float = N_SIGMA) -> bool:
    """|a - b| <= n_sigma se (se the combined standard error of a - b). False when either
    value or the error is not finite: an unmeasured difference is no agreement."""
    a, b, se = float(a), float(b), float(se)
    if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(se)):
        return False
    return bool(abs(a - b) <= n_sigma * se)


def significant(value, se, n_sigma: float = N_SIGMA) -> bool:
    """A value that differs from zero by more than n_sigma standard errors."""
    return bool(np.isfinite(value) and np.isfinite(se) and not consistent(value, 0.0, se, n_sigma))


def bootstrap_covariance(resamples) -> np.ndarray:
    """The covariance of values (rows) from their bootstrap resamples, shape (rows,
    resamples); resamples with a non-finite value are left out."""
    r = np.asarray(resamples, float)
    if r.ndim != 2:
        raise ValueError(f"resamples has shape {r.shape}: expected (rows, resamples)")
    good = np.isfinite(r).all(axis=0)
    if good.sum() < 3:
        raise ValueError(f"{int(good.sum())} complete bootstrap resamples: at least 3 are needed")
    return np.cov(r[:, good])


@dataclass
class Modes:
    """The leading eigen-directions of a covariance: ``vectors`` (rows x k), ``values`` (k),
    and how many there are (``k``) of ``n``."""
    vectors: np.ndarray
    values: np.ndarray
    k: int
    n: int


def modes(cov, share: float = MODE_SHARE, max_modes: int | None = None) -> Modes:
    """The fewest leading eigenvectors of ``cov`` that carry ``share`` of its variance
    (at most ``max_modes``, e.g. resamples' blocks - 1)."""
    c = np.asarray(cov, float)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"cov has shape {c.shape}: expected a square matrix")
    lam, vec = np.linalg.eigh(0.5 * (c + c.T))
    o = np.argsort(lam)[::-1]
    lam, vec = lam[o], vec[:, o]
    lam = np.clip(lam, 0.0, None)
    tot = lam.sum()
    if tot <= 0:
        raise ValueError("cov has no positive variance")
    k = int(np.searchsorted(np.cumsum(lam) / tot, share) + 1)
    k = min(k, len(lam), max_modes or len(lam))
    keep = lam[:k] > 1e-14 * lam[0]
    k = int(keep.sum())
    return Modes(vec[:, :k], lam[:k], k, len(lam))


def effective_modes(cov, share: float = MODE_SHARE) -> int:
    """How many independent directions carry ``share`` of the variance."""
    return modes(cov, share).k


@dataclass
class GLSFit:
    """A generalised least-squares fit: parameters ``p`` with covariance ``cov``, chi^2 on
    the ``modes`` used, the degrees of freedom (modes - parameters) and the p-value of
    chi^2 (None when no degree of freedom is left)."""
    p: np.ndarray
    cov: np.ndarray
    chi2: float
    modes: int
    dof: int
    p_value: float | None
    residual: np.ndarray

    @property
    def se(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    @property
    def fits(self) -> bool | None:
        """Whether the model describes the data to their correlated errors: p >= P_FAIL."""
        return None if self.p_value is None else bool(self.p_value >= P_FAIL)


def chi2_in_modes(r, m: Modes) -> float:
    """r^T C^+ r with C restricted to the modes ``m``."""
    u = m.vectors.T @ np.asarray(r, float)
    return float(np.sum(u ** 2 / m.values))


def p_value(chi2: float, dof: int) -> float | None:
    return None if dof <= 0 else float(_st.chi2.sf(chi2, dof))


def gls(A, y, cov, share: float = MODE_SHARE, max_modes: int | None = None) -> GLSFit:
    """Generalised least squares y ~ A p with the data covariance ``cov``, in the modes of
    ``cov`` that carry ``share`` of its variance: p = (A' C+ A)^-1 A' C+ y, cov(p) =
    (A' C+ A)^-1, chi^2 = r' C+ r on those modes, dof = modes - parameters."""
    A = np.atleast_2d(np.asarray(A, float))
    if A.shape[0] == 1 and np.ndim(y) == 1 and len(y) != 1:
        A = A.T
    y = np.asarray(y, float)
    m = modes(cov, share, max_modes)
    P = m.vectors / np.sqrt(m.values)          # whitening in the kept modes
    Aw, yw = P.T @ A, P.T @ y
    if np.linalg.matrix_rank(Aw) < A.shape[1]:
        raise ValueError(f"{m.k} covariance modes cannot determine {A.shape[1]} parameters")
    p, *_ = np.linalg.lstsq(Aw, yw, rcond=None)
    cp = np.linalg.inv(Aw.T @ Aw)
    r = y - A @ p
    chi2 = chi2_in_modes(r, m)
    dof = m.k - A.shape[1]
    return GLSFit(p, cp, chi2, m.k, dof, p_value(chi2, dof), r)


def pulls_test(r, cov, share: float = MODE_SHARE, max_modes: int | None = None) -> dict:
    """Whether residuals ``r`` (a prediction's misses) are consistent with zero under their
    covariance ``cov``: chi^2 on the kept modes, its p-value, and the pulls r / sqrt(diag)."""
    m = modes(cov, share, max_modes)
    chi2 = chi2_in_modes(r, m)
    pv = p_value(chi2, m.k)
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    return {"chi2": chi2, "modes": m.k, "p_value": pv, "passes": None if pv is None else bool(pv >= P_FAIL),
            "pulls": (np.asarray(r, float) / sd).tolist()}
