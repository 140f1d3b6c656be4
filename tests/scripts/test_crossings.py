"""The instrument-free discharge (scripts/crossings.py) on grains whose paths are known."""
import numpy as np

from scripts.crossings import plane_crossings


def _columns(rng, n_cols=7, n_per=60, a=1e-3, w=0.013, dt=0.02, n_frames=25):
    """Grains in columns, spaced a apart with a random phase per column, all falling at w;
    a grain leaves (is deleted, as at the orifice) once below z = 0. Masses are random."""
    z0 = (np.arange(n_per)[None, :] + rng.uniform(0, 1, (n_cols, 1))) * a
    z0 = z0.ravel()
    ids = rng.permutation(z0.size) + 100
    m = rng.uniform(0.5, 2.0, z0.size)
    t = np.arange(n_frames) * dt
    frames = []
    for tk in t:
        z = z0 - w * tk
        keep = z >= 0
        order = rng.permutation(np.flatnonzero(keep))     # the dump's order is arbitrary
        frames.append((tk, ids[order], z[order], m[order]))
    return frames, z0, m, w, t


def test_crossings_count_every_grain_that_passes_a_plane():
    rng = np.random.default_rng(7)
    frames, z0, m, w, t = _columns(rng)
    planes = np.array([0.005, 0.0123, 0.03])
    cross, out, time = plane_crossings(frames, planes, lambda k: np.ones(3, bool))
    # independent count from the initial positions: a grain passes plane p between the
    # first and the last frame if p < z0 - w t0 and z0 - w t_end <= p; it leaves if it is
    # in the first frame (z >= 0) and below 0 at the last
    # (the same grains, summed in another order: equal to rounding)
    for j, p in enumerate(planes):
        passed = (z0 - w * t[0] > p) & (z0 - w * t[-1] <= p)
        assert passed.any() and np.isclose(cross[j], np.sum(m[passed]), rtol=1e-12, atol=0)
    left = (z0 - w * t[0] >= 0) & (z0 - w * t[-1] < 0)
    assert np.allclose(out, np.sum(m[left]), rtol=0, atol=1e-12)
    assert np.allclose(time, t[-1] - t[0])


def test_a_plane_counts_only_in_pairs_where_it_is_deep_and_upward_passes_subtract():
    rng = np.random.default_rng(11)
    frames, z0, m, w, t = _columns(rng, n_frames=11)
    p = 0.02
    # the plane is deep in frames 0-5 only: pairs (0,1)...(4,5) count, 5 pairs
    cross, out, time = plane_crossings(frames, [p], lambda k: np.array([k <= 5]))
    passed = (z0 - w * t[0] > p) & (z0 - w * t[5] <= p)
    left = (z0 - w * t[0] >= 0) & (z0 - w * t[5] < 0)
    assert np.isclose(cross[0], np.sum(m[passed]), rtol=1e-12) and np.isclose(out[0], np.sum(m[left]), rtol=1e-12)
    assert np.isclose(time[0], t[5] - t[0])
    # the same grains moving up through the plane: the crossing mass changes sign
    up = [(tk, ids, 0.05 - z, mm) for tk, ids, z, mm in frames]
    cross_up, _, _ = plane_crossings(up, [0.05 - p], lambda k: np.array([k <= 5]))
    assert cross[0] > 0 and np.isclose(cross_up[0], -cross[0], rtol=1e-12)
