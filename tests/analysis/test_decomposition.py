"""Load balance of processor grids, on lattices whose counts are known in closed form."""
import numpy as np
import pytest

from analysis import decomposition as dc


def lattice(w, h, a):
    """Grains at the centres of an a x a lattice filling [-w, 0] x [0, h]."""
    x, z = np.meshgrid(np.arange(-w + a / 2, 0, a), np.arange(a / 2, h, a))
    return x.ravel(), z.ravel()


def test_grid_shape_makes_square_cells():
    assert dc.grid_shape(16, 0.03, 0.24) == (1, 16) or dc.grid_shape(16, 0.03, 0.24) == (2, 8)
    px, pz = dc.grid_shape(64, 0.03, 0.24)
    assert px * pz == 64 and abs(np.log((0.03 / px) / (0.24 / pz))) <= np.log(2)
    assert dc.grid_shape(7, 1.0, 1.0) in ((1, 7), (7, 1))


def test_owned_and_ghosts_on_a_lattice():
    """100 x 100 lattice of spacing 1 cut into 2 x 2 cells of 50 x 50: each owns 2500; with
    a cut-off of 2 spacings the ghosts of a cell are the neighbours' grains within 2 of it
    (at 0.5 and 1.5 beyond the boundary): two strips of 50 x 2 and a corner of 2 x 2."""
    x, z = lattice(100, 100, 1.0)
    xe, ze = np.array([-100.0, -50.0, 0.0]), np.array([0.0, 50.0, 100.0])
    N, G = dc.owned_and_ghosts(x, z, xe, ze, 2.0)
    assert (N == 2500).all()
    assert (G == 2 * 50 * 2 + 2 * 2).all()


def test_ghost_ratio_is_the_grown_cell():
    assert dc.ghost_ratio("x-slabs", 4, 0.04, 1.0, 0.001) == pytest.approx(2 * 0.001 / 0.01)
    px, pz = dc.grid_shape(64, 0.04, 0.16)
    w, h = 0.04 / px, 0.16 / pz
    assert dc.ghost_ratio("grid", 64, 0.04, 0.16, 0.001) == pytest.approx(((w + 0.002) * (h + 0.002) - w * h) / (w * h))


def test_measured_imbalance_of_a_uniform_bed_is_one_and_of_a_sloped_bed_its_wedge():
    """A bed with a flat top: every X slab holds the same grains. A bed whose top rises
    linearly from h to 2 h across the width: the slab at the high wall holds (2h - dh/2)
    against the mean 1.5 h, the bed-area imbalance (2 - 1/(2P)) / 1.5 for P slabs."""
    D = 1e-3
    x, z = lattice(0.03, 0.06, D / 2)
    r = np.full(x.size, D / 4)
    flat = dc.frame_balance(x, z, r, -0.03, 0.0, 0.0, 4, "x-slabs", 1.5 * D, D)
    assert flat["counted"] == pytest.approx(1.0, abs=1e-9)
    h = 0.03
    top = h + h * (x + 0.03) / 0.03
    keep = z < top
    sl = dc.frame_balance(x[keep], z[keep], r[keep], -0.03, 0.0, 0.0, 4, "x-slabs", 1.5 * D, D)
    # 3 %: the lattice's staircase along the sloped top (spacing D/2 over a 30 mm rise)
    assert sl["geometric"] == pytest.approx((2 - 1 / 8) / 1.5, rel=0.03)
    assert sl["counted"] == pytest.approx((2 - 1 / 8) / 1.5, rel=0.03)


def test_ghost_cost_reproduces_the_two_rank_speedup():
    beta = dc.beta_from_two_ranks(1.85, 0.03, 1.5e-3)
    g = dc.ghost_ratio("x-slabs", 2, 0.03, 1.0, 1.5e-3)
    assert 2 * dc.efficiency(1.0, g, beta) == pytest.approx(1.85, rel=1e-12)
