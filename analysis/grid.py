"""Coarse-graining of grains onto an (X, Z) grid, averaged over the gap.

``Accumulator`` owns the sums of one field set; ``add`` takes one frame's grains (any
count), ``fields`` normalises once at the end. Two kernels:

- ``bins``: Heaviside cells, as the paper's PTV cells; each grain counts in the cell of its
  centre (its whole volume, so the coarse-grained solid volume equals the grains' volume).
- ``gaussian``: each grain's volume spread over the cells by the cell-integrated Gaussian
  of standard deviation ``width`` (default D/2, full width at half maximum 1.18 D),
  reflected at the side walls (the ends of the X axis), so that the fields do not hinge
  on bin placement and the solid volume is conserved: exactly across the width, and in Z
  wherever a grain lies more than 3 widths inside the grid (a grain near an open end of
  the grid, such as a window cut through the bed, keeps only its part inside).

Solid fraction phi = (grain volume in a cell) / (cell area x gap), averaged over the
frames in which the cell was sampled; velocities are mass-weighted (grain mass = rho_s x
volume with one density), i.e. U = sum(V_i u_i w_i) / sum(V_i w_i).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

KERNELS = ("bins", "gaussian")


@dataclass(frozen=True)
class Grid:
    x_edges: np.ndarray
    z_edges: np.ndarray
    gap: float

    @classmethod
    def regular(cls, x0, x1, z0, z1, dx, dz, gap):
        nx = max(int(round((x1 - x0) / dx)), 1)
        nz = max(int(round((z1 - z0) / dz)), 1)
        return cls(np.linspace(x0, x1, nx + 1), np.linspace(z0, z1, nz + 1), float(gap))

    @property
    def x(self):
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def z(self):
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])

    @property
    def shape(self):
        return (len(self.z_edges) - 1, len(self.x_edges) - 1)

    @property
    def cell_volume(self):
        return np.outer(np.diff(self.z_edges), np.diff(self.x_edges)) * self.gap


def _axis_weights(p, edges, width, k, walls=False):
    """Cell-integrated 1-D Gaussian weights of points p over cells i0-k..i0+k around the
    cell i0 of each point. Parts of the kernel beyond the grid are dropped, or, with
    ``walls``, reflected back in at both ends (the grid ends are solid walls), which
    keeps each grain's full volume inside the silo."""
    n = len(edges) - 1
    d = edges[1] - edges[0]
    s = np.sqrt(2.0) * width
    i0 = np.floor((p - edges[0]) / d).astype(np.int64)
    offs = np.arange(-k, k + 1)
    idx = i0[:, None] + offs[None, :]
    lo = edges[0] + idx * d

    def cellw(q):
        return 0.5 * (erf((lo + d - q[:, None]) / s) - erf((lo - q[:, None]) / s))
    w = cellw(p)
    if walls:
        w = w + cellw(2 * edges[0] - p) + cellw(2 * edges[-1] - p)
    inside = (idx >= 0) & (idx < n)
    return np.where(inside, w, 0.0), np.clip(idx, 0, n - 1)


class Accumulator:
    """Time-summed grain volume, momentum and kinetic energy on a grid (streaming)."""

    FIELDS = ("vol", "vol_u", "vol_w", "vol_e", "count")

    def __init__(self, grid: Grid, kernel: str = "gaussian", width: float | None = None,
                 x_walls: bool = True, extras: tuple = ()):
        """``extras``: names of further per-grain quantities, summed with the same kernel
        weights (not volume-weighted); ``fields`` returns each as a density per unit cell
        volume and frame, e.g. a per-grain stress times volume becomes a stress."""
        if kernel not in KERNELS:
            raise ValueError(f"kernel = {kernel!r}: allowed values are {', '.join(KERNELS)}")
        if kernel == "gaussian":
            if width is None or not width > 0:
                raise ValueError(f"width = {width!r}: a positive kernel width (m) is needed")
        self.grid, self.kernel, self.width, self.x_walls = grid, kernel, width, x_walls
        n = grid.shape[0] * grid.shape[1]
        self.extras = tuple(extras)
        self.sums = {f: np.zeros(n) for f in self.FIELDS + tuple(f"x_{e}" for e in self.extras)}
        self.frames = np.zeros(n)      # frames in which each cell was sampled
        self.nframes = 0
        if kernel == "gaussian":
            dx = grid.x_edges[1] - grid.x_edges[0]
            dz = grid.z_edges[1] - grid.z_edges[0]
            self.kx = int(np.ceil(3 * width / dx)) + 1
            self.kz = int(np.ceil(3 * width / dz)) + 1
            # mass of the Gaussian within the +-k cells around a grain, for both axes;
            # k >= 3 widths + 1 cell, so this is >= erf(3/sqrt 2)^2 = 0.9946 and constant
            # to < 1e-9 whatever the grain's position in its cell
            self._trunc = float(erf((self.kx * dx) / (np.sqrt(2) * width))
                                * erf((self.kz * dz) / (np.sqrt(2) * width)))

    def add(self, x, z, u, w, vol, cell_mask=None, extra=None):
        """One frame: centres (x, z), velocities (u, w) and volumes of its grains.
        ``cell_mask`` (flat, bool) limits the frame to some cells (others not sampled);
        ``extra``: the per-grain arrays of the accumulator's extras, by name."""
        if self.extras and (extra is None or set(extra) != set(self.extras)):
            raise ValueError(f"extra: expected arrays {', '.join(self.extras)}")
        g = self.grid
        nz, nx = g.shape
        sampled = np.ones(nx * nz, bool) if cell_mask is None else np.asarray(cell_mask, bool).ravel()
        self.frames += sampled
        self.nframes += 1
        if len(x) == 0:
            return
        if self.kernel == "bins":
            # regular grid: the cell index by arithmetic (searchsorted is ~5x slower)
            fx = (x - g.x_edges[0]) * (nx / (g.x_edges[-1] - g.x_edges[0]))
            fz = (z - g.z_edges[0]) * (nz / (g.z_edges[-1] - g.z_edges[0]))
            ok = (fx >= 0) & (fx < nx) & (fz >= 0) & (fz < nz)
            flat = fz[ok].astype(np.int64) * nx + fx[ok].astype(np.int64)
            if cell_mask is not None:
                keep = sampled[flat]
                flat, sel = flat[keep], np.flatnonzero(ok)[keep]
            else:
                sel = np.flatnonzero(ok)
            vol, u, w = vol[sel], u[sel], w[sel]
            m = nx * nz
            for e in self.extras:
                self.sums[f"x_{e}"] += np.bincount(flat, weights=np.asarray(extra[e])[sel], minlength=m)
            vu, vw = vol * u, vol * w
            self.sums["vol"] += np.bincount(flat, weights=vol, minlength=m)
            self.sums["vol_u"] += np.bincount(flat, weights=vu, minlength=m)
            self.sums["vol_w"] += np.bincount(flat, weights=vw, minlength=m)
            self.sums["vol_e"] += np.bincount(flat, weights=vu * u + vw * w, minlength=m)
            self.sums["count"] += np.bincount(flat, minlength=m)
            return
        wx, ixs = _axis_weights(x, g.x_edges, self.width, self.kx, walls=self.x_walls)
        wz, izs = _axis_weights(z, g.z_edges, self.width, self.kz)
        # the truncation at 3 widths leaves 0.27 % of each weight out: renormalise it per
        # axis over the full (untruncated-domain) kernel, not over the grid
        ok = (wx.sum(1) > 0) & (wz.sum(1) > 0)
        wx, wz, ixs, izs = wx[ok], wz[ok], ixs[ok], izs[ok]
        wgt = (wz[:, :, None] * wx[:, None, :]) / self._trunc
        flat = (izs[:, :, None] * nx + ixs[:, None, :])
        keep = sampled[flat] & (wgt > 0)
        flat, wgt = flat[keep], wgt[keep]
        rows = np.broadcast_to(np.flatnonzero(ok)[:, None, None], keep.shape)[keep]
        v = vol[rows] * wgt
        uu, ww = u[rows], w[rows]
        self.sums["vol"] += np.bincount(flat, weights=v, minlength=nx * nz)
        self.sums["vol_u"] += np.bincount(flat, weights=v * uu, minlength=nx * nz)
        self.sums["vol_w"] += np.bincount(flat, weights=v * ww, minlength=nx * nz)
        self.sums["vol_e"] += np.bincount(flat, weights=v * (uu ** 2 + ww ** 2), minlength=nx * nz)
        self.sums["count"] += np.bincount(flat, weights=wgt, minlength=nx * nz)
        for e in self.extras:
            self.sums[f"x_{e}"] += np.bincount(flat, weights=np.asarray(extra[e])[rows] * wgt,
                                               minlength=nx * nz)

    @classmethod
    def merged(cls, parts, weights=None):
        """The accumulator of the union of the frames of ``parts`` (sums add; with
        ``weights``, part i counts weights[i] times, as a bootstrap resample does)."""
        first = parts[0]
        out = cls.__new__(cls)
        out.__dict__.update({k: v for k, v in first.__dict__.items() if k not in ("sums", "frames", "nframes")})
        w = np.ones(len(parts)) if weights is None else np.asarray(weights, float)
        out.sums = {f: sum(wi * p.sums[f] for wi, p in zip(w, parts)) for f in first.sums}
        out.frames = sum(wi * p.frames for wi, p in zip(w, parts))
        out.nframes = int(sum(wi * p.nframes for wi, p in zip(w, parts)))
        return out

    def total_volume(self) -> float:
        return float(self.sums["vol"].sum())

    def fields(self, min_count: float = 1.0) -> dict:
        """phi, U, W, speed (|mean velocity|), ke (mean of |v|^2/2, per unit mass),
        count (grains per cell, summed over frames) and frames; velocities are NaN where
        fewer than ``min_count`` grains were seen."""
        g = self.grid
        shape = g.shape
        cellv = g.cell_volume.ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            phi = np.where(self.frames > 0, self.sums["vol"] / (cellv * self.frames), np.nan)
            enough = self.sums["count"] >= min_count
            U = np.where(enough, self.sums["vol_u"] / self.sums["vol"], np.nan)
            W = np.where(enough, self.sums["vol_w"] / self.sums["vol"], np.nan)
            ke = np.where(enough, 0.5 * self.sums["vol_e"] / self.sums["vol"], np.nan)
        out = {"phi": phi, "U": U, "W": W, "speed": np.hypot(U, W), "ke": ke,
               "count": self.sums["count"], "frames": self.frames}
        with np.errstate(divide="ignore", invalid="ignore"):
            for e in self.extras:
                out[e] = np.where(self.frames > 0, self.sums[f"x_{e}"] / (cellv * self.frames), np.nan)
        return {k: v.reshape(shape) for k, v in out.items()}
