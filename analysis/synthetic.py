"""Synthetic silo dumps with a known flow field, written in LIGGGHTS's own formats.

Grains sit at random positions below a flat free surface that descends at Hdot = -Q/L;
each grain carries the kinematic model's velocity (Nedderman-Tuzun with a chosen K, from an
image sum written here, not from model.kinematic, so that an error there cannot cancel
in a test of the chain) at its position; the count falls from frame to frame as the silo drains. The writers follow the
dump layouts independently of the harness's readers.
"""
import struct

import numpy as np

from dem_cases.paper import GLASS_DENSITY
from model.scales import G, sphere_volume

COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")


# DEM-sized velocity fluctuations: in the demo's steady drain the standard deviation of a
# grain's vx or vz about its 2 mm cell's mean is 0.6, 2.3, 3.7, 5.6 and 7.8 mm/s in cells
# moving at 0-2, 2-5, 5-10, 10-20 and 20-50 mm/s (20 frames, rows 12-30 mm above the
# orifice), close to 1.2 mm/s x (|v| / 1 mm/s)^(1/2): DEM_NOISE is that prefactor.
DEM_NOISE = 1.2e-3


class ImageSumFlow:
    """The kinematic deep flow of a side orifice at X = 0, silo -L < X < 0, written here
    independently of model.kinematic: the point sink's Green function G = (pi Z^)^-1/2
    exp(-X^2 / 4 Z^) (integral 2) and its mirror images at X^ = 2k, summed by brute force,
    W^ = -sum_k G(X^ - 2k, Z^), U^ = -dW^/dX^ = -sum_k G(X^ - 2k, Z^) (X^ - 2k) / (2 Z^)
    (Nedderman-Tuzun, the paper's (2.1) and (2.8)); W = W^ Q / L, U = U^ K Q / L^2."""

    IMAGES = 40     # |k| <= 40: the last image weighs exp(-1600 / Z^), nothing for Z^ < 40

    def __init__(self, L, K, Q):
        self.L, self.K, self.Q = L, K, Q

    def _terms(self, X, Z):
        Xh = np.asarray(X, float)[..., None] / self.L
        Zh = np.asarray(Z, float)[..., None] * self.K / self.L ** 2
        d = Xh - 2.0 * np.arange(-self.IMAGES, self.IMAGES + 1)
        G = np.exp(-d ** 2 / (4 * Zh)) / np.sqrt(np.pi * Zh)
        return G, d, Zh

    def W(self, X, Z):
        G, _, _ = self._terms(X, Z)
        return -G.sum(axis=-1) * self.Q / self.L

    def U(self, X, Z):
        G, d, Zh = self._terms(X, Z)
        return -(G * d / (2 * Zh)).sum(axis=-1) * self.K * self.Q / self.L ** 2


def make_frames(rng, L=0.03, B=0.005, D=0.001, K=1.5e-3, Q=5e-4, H0=0.09, zf=-0.003,
                n_frames=30, frame_dt=0.1, c=0.58, steps_per_frame=1000, orifice="side",
                noise=0.0, positions="uniform", tilt=None):
    """Frames of a draining silo: a side orifice at X = 0 of a silo on -L < x < 0, or a
    bottom orifice centred in a silo on -L < x < L (each half the side solution mirrored,
    Q per half). ``noise``: velocity fluctuations of standard deviation
    noise x (|v| / 1 mm/s)^(1/2), independent per grain, frame and component.
    ``positions``: "uniform" (independent, a Poisson gas: its density noise in a cell of
    N grains is N^-1/2) or "jittered" (one grain in each cell of a regular lattice of the
    mean spacing, at a uniform random place within it: the nearly fixed density of a
    packing). ``tilt``: the surface angle (degrees) of each frame, a sequence; the free
    surface is then the plane through (-L/2, H) falling towards the side orifice (for a
    bottom orifice, towards the centre from both walls), with the same mean height H."""
    flow = ImageSumFlow(L, K, Q)
    side = orifice == "side"
    span = L if side else 2 * L
    r = 0.5 * D
    v = sphere_volume(r)
    frames = []
    n0 = None
    for i in range(n_frames):
        t = i * frame_dt
        H = H0 - Q / L * t
        n = int(c * span * B * (H - zf) / v)
        n0 = n0 or n
        if tilt is None:
            x, y, z = _positions(rng, n, (-L, 0 if side else L), (r, B - r), (zf, H), positions)
        else:
            ta = np.tan(np.radians(tilt[i]))
            top = H + ta * L / 2
            m = int(n * (top - zf) / (H - zf))
            x, y, z = _positions(rng, m, (-L, 0 if side else L), (r, B - r), (zf, top), positions)
            zs = H - ta * (x + L / 2) if side else H - ta * (L / 2 - np.abs(x))
            keep = z < zs
            x, y, z = x[keep], y[keep], z[keep]
            n = len(x)
            n0 = max(n0, n)
        zeval = np.maximum(z, 0.5 * D)
        xm = -np.abs(x)                         # the mirror image in the left half
        vx = flow.U(xm, zeval) * np.where(x > 0, -1.0, 1.0)
        vz = flow.W(xm, zeval)
        if noise:
            sd = noise * np.sqrt(np.hypot(vx, vz) / 1e-3)
            vx = vx + sd * rng.standard_normal(n)
            vz = vz + sd * rng.standard_normal(n)
        ids = np.arange(n0 - n + 1, n0 + 1)    # the lowest ids have left
        data = np.column_stack([ids, np.ones(n), x, y, z, vx, np.zeros(n), vz, np.full(n, r)])
        frames.append((i * steps_per_frame, data))
    return frames


def _positions(rng, n, xr, yr, zr, kind):
    if kind == "uniform":
        return rng.uniform(*xr, n), rng.uniform(*yr, n), rng.uniform(*zr, n)
    if kind != "jittered":
        raise ValueError(f"positions = {kind!r}: allowed values are uniform, jittered")
    ext = np.array([xr[1] - xr[0], yr[1] - yr[0], zr[1] - zr[0]])
    a = (np.prod(ext) / n) ** (1 / 3)
    m = np.maximum(np.ceil(ext / a).astype(int), 1)
    while np.prod(m) < n:
        m[np.argmax(ext / m)] += 1
    idx = np.stack(np.unravel_index(rng.permutation(np.prod(m))[:n], m), axis=1)
    p = (idx + rng.uniform(0, 1, (n, 3))) * (ext / m) + np.array([xr[0], yr[0], zr[0]])
    return p[:, 0], p[:, 1], p[:, 2]


BOX = ((-0.04, 0.01), (-1e-4, 0.0051), (-0.01, 0.12))


def write_text(path, frames, columns=COLUMNS, box=BOX, liggghts_format=False):
    """Text dump; with ``liggghts_format`` numbers are written as LIGGGHTS does (%g,
    6 significant digits), otherwise exactly (repr)."""
    num = (lambda v: f"{v:g}") if liggghts_format else (lambda v: repr(float(v)))
    with open(path, "w") as f:
        for step, data in frames:
            f.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(data)}\n")
            f.write("ITEM: BOX BOUNDS ff ff ff\n")
            for lo, hi in box:
                f.write(f"{lo:.16e} {hi:.16e}\n")
            f.write("ITEM: ATOMS " + " ".join(columns) + " \n")
            for row in data:
                f.write(" ".join(num(v) if j > 1 else str(int(v)) for j, v in enumerate(row)) + " \n")


def write_binary(path, frames, box=BOX, chunks=2):
    with open(path, "wb") as f:
        for step, data in frames:
            n, ncol = data.shape
            f.write(struct.pack("<qqi", step, n, 0))
            f.write(struct.pack("<6i", 1, 1, 1, 1, 1, 1))
            f.write(struct.pack("<6d", *[b for pair in box for b in pair]))
            f.write(struct.pack("<ii", ncol, chunks))
            for part in np.array_split(data, chunks):
                f.write(struct.pack("<i", part.size))
                f.write(np.ascontiguousarray(part, "<f8").tobytes())


def case_info(L=0.03, B=0.005, D=0.001, zf=-0.003, dt=1e-4, transient=0.0, orifice="side"):
    """A case.json-like dict matching make_frames (time step such that a frame is 0.1 s)."""
    return {"params": {"case": {"name": "synthetic"},
                       "geometry": {"width": L, "gap": B, "orifice_height": -zf, "orifice": orifice,
                                    "orifice_opening": 0.008},
                       "grains": {"diameter": D, "density": GLASS_DENSITY},
                       "contact": {"wall_friction": 0.2327},
                       "drain": {"transient_widths": transient}},
            "derived": {"timestep": dt}, "toml": ""}


def silo_stress(stt, stn, snn, a):
    """Silo-frame (x, z) components of a stress given in the tilted frame t = (cos a,
    -sin a), n = (sin a, cos a)."""
    ca, sa = np.cos(a), np.sin(a)
    sxx = stt * ca * ca + 2 * stn * ca * sa + snn * sa * sa
    szz = stt * sa * sa - 2 * stn * ca * sa + snn * ca * ca
    sxz = -stt * ca * sa + stn * (ca * ca - sa * sa) + snn * ca * sa
    return sxx, szz, sxz


def window_grid(L, n=80):
    c = 0.5 * L / n
    return (np.linspace(-L + c, -c, n), np.linspace(-0.6 * L + 1.6 * c, 0.4 * L - 1.6 * c, n))


def sliding_layer(L, a, rho, B, phi0, delta, h, c, u0, wall_normal=0.8, g=G):
    """Window fields (grid X, Zrel) of a layer sliding down a bed at angle ``a``, uniform
    along the slope and in exact equilibrium: solid fraction phi0 below the surface (a
    linear ramp over ``delta``), downslope velocity u0 (1 - d/h)^2 at depth d, a wall
    force per unit volume f_t = -c d (wall traction f B / 2), the shear stress that
    balances gravity and walls at every depth, sigma_tn(d) = -(rho g sin a Phi(d) -
    c d^2 / 2) with Phi(d) the solid depth above, sigma_nn = rho g cos a Phi(d),
    sigma_tt = 0.7 sigma_nn, and a wall normal stress ``wall_normal`` x sigma_nn. The
    surface passes through (-L/2, 0)."""
    ca, sa = np.cos(a), np.sin(a)
    X, Z = window_grid(L)
    XX, ZZ = np.meshgrid(X, Z)
    n = (XX + L / 2) * sa + ZZ * ca
    d = np.clip(-n, 0, None)
    phi = phi0 * np.clip(d / delta, 0, 1)
    Phi = phi0 * np.where(d < delta, d ** 2 / (2 * delta), d - delta / 2)
    snn = rho * g * ca * Phi
    stn = -(rho * g * sa * Phi - c * d ** 2 / 2)
    sxx, szz, sxz = silo_stress(0.7 * snn, stn, snn, a)
    ut = u0 * np.clip(1 - d / h, 0, 1) ** 2
    ft = -c * d
    return X, Z, {"phi": phi, "U": ut * ca, "W": -ut * sa, "sigma_xx": sxx, "sigma_zz": szz,
                  "sigma_xz": sxz, "wall_tx": ft * B / 2 * ca, "wall_tz": -ft * B / 2 * sa,
                  "wall_sn": wall_normal * snn}
