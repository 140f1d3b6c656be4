"""The block bootstrap of the rows' errors against the closed form for a mean of blocks."""
import numpy as np
import pytest

from analysis.coarse_grain import _row_flux_current, bootstrap_rows
from analysis.grid import Accumulator, Grid

L, B, cell, H, c0 = 0.03, 0.005, 0.001, 0.02, 0.6


def blocks_with_known_spread(rng, nb=16):
    """nb one-frame blocks, grains at the cell centres (bins: exact cell sums); each
    block's downward velocity W_b(X) = -a_b (1 + s_b cos(pi X / L)) with a_b and s_b drawn
    per block, so that both Q_row and J_max differ from block to block."""
    g = Grid.regular(-L, 0.0, 0.0, H, cell, cell, B)
    X, Z = np.meshgrid(g.x, g.z)
    # three grains at each cell centre: a cell counts once three grains were seen in it
    x, z = np.repeat(X.ravel(), 3), np.repeat(Z.ravel(), 3)
    vol = c0 * np.repeat(np.broadcast_to(g.cell_volume, X.shape).ravel(), 3) / 3
    out = []
    for _ in range(nb):
        a = 0.02 * (1 + 0.1 * rng.standard_normal())
        s = 0.5 * (1 + 0.2 * rng.standard_normal())
        acc = Accumulator(g, "bins")
        acc.add(x, z, np.zeros_like(x), -a * (1 + s * np.cos(np.pi * x / L)), vol)
        out.append(acc)
    return g, out


def test_row_errors_are_the_standard_error_of_a_mean_of_blocks(rng):
    """A resample weights block b by its multinomial count n_b (sum nb), so Q_row of a
    resample is the n_b-weighted mean of the blocks' Q_b: its spread is the population
    standard deviation of Q_b over sqrt(nb). J_max is a weighted mean too (the profile's
    shape, and so its maximum's position, is the same in every block), and J_max / Q_row
    spreads as the ratio of two means, sd(J_b - R Q_b) / (Q sqrt(nb)) to first order.
    Tolerance 12 %: three times the relative error 1/sqrt(2 x 300) of a standard deviation
    estimated from 300 resamples (the first-order ratio formula is exact to ~1e-3 here)."""
    g, blocks = blocks_with_known_spread(rng)
    nb = len(blocks)
    per = [_row_flux_current(b, g, c0, True) for b in blocks]
    Qb = np.array([p[0] for p in per])          # blocks x rows
    Jb = np.array([p[1] for p in per])
    res = bootstrap_rows(blocks, g, c0, True, None)
    rows = np.isfinite(res["Q_row_se"])
    assert rows.sum() >= 10
    want_q = Qb.std(axis=0, ddof=0) / np.sqrt(nb)
    np.testing.assert_allclose(res["Q_row_se"][rows], want_q[rows], rtol=0.12)
    Q, J = Qb.mean(axis=0), Jb.mean(axis=0)
    R = J / Q
    want_j = (Jb - R * Qb).std(axis=0, ddof=0) / (np.abs(Q) * np.sqrt(nb))
    np.testing.assert_allclose(res["jmax_over_Q_se"][rows], want_j[rows], rtol=0.12)
    # the resamples are kept (rows x resamples) and their spread is the error
    boot = res["jmax_over_Q_boot"].astype(float)
    np.testing.assert_allclose(np.nanstd(boot, axis=1, ddof=1)[rows], res["jmax_over_Q_se"][rows],
                               rtol=1e-6)


def test_cell_errors_of_W_and_J_are_the_standard_error_of_a_mean_of_blocks(rng):
    """Every block holds the same grain volume in each cell, so a resample's cell W is the
    n_b-weighted mean of the blocks' W_b, and its current J (linear in the flux) the
    n_b-weighted mean of the J_b: both spread as the population standard deviation over
    the blocks divided by sqrt(nb). Tolerance 12 %, as above (300 resamples)."""
    g, blocks = blocks_with_known_spread(rng)
    nb = len(blocks)
    per = [_row_flux_current(b, g, c0, True) for b in blocks]
    Wb = np.array([p[2] for p in per])          # blocks x rows x columns
    Jb = np.array([p[3] for p in per])
    res = bootstrap_rows(blocks, g, c0, True, None)
    want_w = Wb.std(axis=0, ddof=0) / np.sqrt(nb)
    want_j = Jb.std(axis=0, ddof=0) / np.sqrt(nb)
    assert res["W_se"].shape == Wb.shape[1:] and np.isfinite(res["W_se"]).all()
    np.testing.assert_allclose(res["W_se"], want_w, rtol=0.12)
    # J vanishes at the closed wall X = -L, and its error with it: compare elsewhere
    live = want_j > 1e-3 * want_j.max()
    assert live.sum() > 0.5 * live.size
    np.testing.assert_allclose(res["J_se"][live], want_j[live], rtol=0.12)
