"""Load balance of a spatial decomposition of a draining silo, measured on a run's frames.

LIGGGHTS 3.8 splits its box into a regular Px x Py x Pz grid of equal sub-domains and has
no load balancer. Two ways of cutting a tall narrow silo (y, the gap, is never cut):

- ``x-slabs``: P equal slabs across the width (``processors P 1 1``, the decks' layout);
- ``grid``: Px x Pz equal cells, with the box's top following the free surface, so that the
  Z cuts divide the bed (not the empty box above it) into equal slabs. Px and Pz are chosen
  to make the cells as square as the bed allows.

Per frame and sub-domain: the grains it owns (N) and its ghosts, the grains of other
sub-domains within the neighbour cut-off (G). The pair work of a step scales with the
owned grains (each rank computes its own grains' contacts, ghosts included, with
``newton off``), and the communication with the ghosts; a step lasts as long as the
slowest rank, so max(N) / mean(N) is the imbalance and max(G / N) the communication load.
The geometric imbalance (``filled_area``) is the large-N limit: the area of the bed in each
sub-domain, from the bed's top in columns, free of the grain-count noise of a small run.
"""
from __future__ import annotations

import math

import numpy as np


def grid_shape(P: int, width: float, height: float) -> tuple[int, int]:
    """(Px, Pz) with Px Pz = P and cells of aspect closest to 1 (width/Px against height/Pz)."""
    best = None
    for px in range(1, P + 1):
        if P % px:
            continue
        pz = P // px
        bad = abs(math.log((width / px) / (height / pz)))
        if best is None or bad < best[0]:
            best = (bad, px, pz)
    return best[1], best[2]


def _edges(lo, hi, n):
    return np.linspace(lo, hi, n + 1)


def owned_and_ghosts(x, z, xe, ze, cut):
    """Counts per cell (Pz, Px) of grains owned and of ghosts within ``cut`` of the cell."""
    px, pz = len(xe) - 1, len(ze) - 1
    ix = np.clip(np.searchsorted(xe, x, side="right") - 1, 0, px - 1)
    iz = np.clip(np.searchsorted(ze, z, side="right") - 1, 0, pz - 1)
    N = np.zeros((pz, px))
    np.add.at(N, (iz, ix), 1)
    G = np.zeros((pz, px))
    # a grain is a ghost of every cell whose box, grown by cut, contains it (but its own)
    ix_lo = np.clip(np.searchsorted(xe, x - cut, side="right") - 1, 0, px - 1)
    ix_hi = np.clip(np.searchsorted(xe, x + cut, side="right") - 1, 0, px - 1)
    iz_lo = np.clip(np.searchsorted(ze, z - cut, side="right") - 1, 0, pz - 1)
    iz_hi = np.clip(np.searchsorted(ze, z + cut, side="right") - 1, 0, pz - 1)
    for dx in (-1, 0, 1):
        for dz in (-1, 0, 1):
            if dx == dz == 0:
                continue
            jx, jz = ix + dx, iz + dz
            ok = (jx >= ix_lo) & (jx <= ix_hi) & (jz >= iz_lo) & (jz <= iz_hi)
            np.add.at(G, (jz[ok], jx[ok]), 1)
    return N, G


def filled_area(xcols, ztop_cols, xe, ze, zfloor):
    """Bed area per cell (Pz, Px): columns of the bed from zfloor to their top."""
    dx = np.diff(xcols).mean() if len(xcols) > 1 else 1.0
    A = np.zeros((len(ze) - 1, len(xe) - 1))
    ix = np.clip(np.searchsorted(xe, xcols, side="right") - 1, 0, len(xe) - 2)
    for k in range(len(ze) - 1):
        h = np.clip(np.minimum(ztop_cols, ze[k + 1]) - max(ze[k], zfloor), 0.0, None)
        np.add.at(A[k], ix, h * dx)
    return A


def frame_balance(x, z, r, xlo, xhi, zfloor, P, layout, cut, D):
    """Imbalance of one frame for P sub-domains: counted (max N / mean N), geometric
    (max / mean bed area), and the largest ghost-to-owned ratio."""
    ztop = float(np.max(z + r))
    if layout == "x-slabs":
        px, pz, ze = P, 1, np.array([zfloor, ztop])
    else:
        px, pz = grid_shape(P, xhi - xlo, ztop - zfloor)
        ze = _edges(zfloor, ztop, pz)
    xe = _edges(xlo, xhi, px)
    N, G = owned_and_ghosts(x, z, xe, ze, cut)
    # the bed's top in columns of D/2, sampled finer than the narrowest sub-domain
    cols = np.arange(xlo + 0.25 * D, xhi, 0.5 * D)
    icol = np.clip(((x - xlo) / (0.5 * D)).astype(int), 0, len(cols) - 1)
    tops = np.full(len(cols), zfloor)
    np.maximum.at(tops, icol, z + r)
    dx = min(0.25 * D, (xhi - xlo) / (4 * px))
    fine = np.arange(xlo + 0.5 * dx, xhi, dx)
    A = filled_area(fine, np.interp(fine, cols, tops), xe, ze, zfloor)
    own = N > 0
    return {"counted": float(N.max() / N.mean()), "geometric": float(A.max() / A.mean()),
            "ghost_over_owned_max": float((G[own] / N[own]).max()) if own.any() else float("nan"),
            "empty_domains": float(np.mean(~own)), "Px": px, "Pz": pz,
            "grains_per_domain": float(N.mean())}


def ghost_ratio(layout, P, width, height, cut):
    """Ghosts per owned grain of an interior sub-domain of a bed filling it (large-N):
    x-slabs 2 c / w; grid cells ((w + 2 c)(h + 2 c) - w h) / (w h)."""
    if layout == "x-slabs":
        return 2 * cut / (width / P)
    px, pz = grid_shape(P, width, height)
    w, h = width / px, height / pz
    return ((w + 2 * cut) * (h + 2 * cut) - w * h) / (w * h)


def efficiency(imbalance, ghosts, beta):
    """Parallel efficiency of a step: the slowest rank's work over the mean, and each ghost
    costing ``beta`` of an owned grain's step (communication)."""
    return 1.0 / (imbalance * (1.0 + beta * ghosts))


def beta_from_two_ranks(speedup, width, cut):
    """The ghost cost that makes two x-slabs (balanced, as the decks keep them) give the
    measured two-rank speed-up: speedup / 2 = 1 / (1 + beta 2 c / (width / 2))."""
    g = ghost_ratio("x-slabs", 2, width, 1.0, cut)
    return (2.0 / speedup - 1.0) / g


def drain_balance(frames, xlo, xhi, zfloor, Ps, cut, D) -> dict:
    """Means over the frames of frame_balance for every P and both layouts. ``frames``
    yields (x, z, r) arrays."""
    acc = {(lay, P): [] for lay in ("x-slabs", "grid") for P in Ps}
    n = 0
    for x, z, r in frames:
        n += 1
        for (lay, P), v in acc.items():
            v.append(frame_balance(x, z, r, xlo, xhi, zfloor, P, lay, cut, D))
    out = {"frames": n, "P": list(Ps), "cut_m": cut, "layouts": {}}
    for lay in ("x-slabs", "grid"):
        rows = []
        for P in Ps:
            v = acc[(lay, P)]
            rows.append({"P": P, "Px": v[-1]["Px"], "Pz_last": v[-1]["Pz"],
                         **{k: float(np.mean([f[k] for f in v])) for k in
                            ("counted", "geometric", "ghost_over_owned_max", "empty_domains",
                             "grains_per_domain")},
                         "counted_worst": float(np.max([f["counted"] for f in v]))})
        out["layouts"][lay] = rows
    return out


def measured(root) -> dict | None:
    """The committed measurement (reference/<case>/decomposition.json) of the tallest run
    that has one, or None."""
    import json
    from pathlib import Path
    found = sorted(Path(root).glob("reference/*/decomposition.json"))
    return json.loads(found[-1].read_text()) if found else None


def parallel_estimate(meas: dict, np_: int, width: float, height: float, D: float,
                      grains: int, cut: float) -> dict:
    """Efficiency of np_ ranks on a silo of ``width`` x ``height`` (the bed's mean height)
    with ``grains`` grains, for both layouts, from a measurement ``meas``: its bed-shape
    imbalance at P = np_ (interpolated in log P), its grain-count excess scaled to this
    silo's grains per sub-domain as 1/sqrt(N/P), the ghosts of this silo's sub-domains,
    and the measurement's ghost cost beta."""
    out = {}
    for lay, rows in meas["layouts"].items():
        P = np.array([r["P"] for r in rows], float)
        lp = np.log(np.clip(np_, P.min(), P.max()))
        geo = float(np.interp(lp, np.log(P), [r["geometric"] for r in rows]))
        excess = float(np.interp(lp, np.log(P), [max(r["counted"] / r["geometric"] - 1, 0.0) for r in rows]))
        n_meas = float(np.interp(lp, np.log(P), [r["grains_per_domain"] for r in rows]))
        imb = geo * (1 + excess * math.sqrt(n_meas / max(grains / np_, 1e-9)))
        g = ghost_ratio(lay, np_, width, height, cut)
        out[lay] = {"imbalance": imb, "ghosts_per_grain": g,
                    "efficiency": efficiency(imb, g, meas["ghost_cost_beta"])}
    return out
