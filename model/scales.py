"""Scales and dimensionless numbers of the avalanching layer (sections 2.3 and 3 of the
reference paper). SI units throughout; alpha = atan(mu0) and g_perp = g cos(alpha)."""
from __future__ import annotations

import math

import numpy as np

from .kinematic import check_positive

G = 9.81



def sphere_volume(radius):
    """Volume of a grain of the given radius (m): 4/3 pi r^3, arrays elementwise."""
    return 4.0 / 3.0 * math.pi * radius ** 3

def _pos(**kw):
    for k, v in kw.items():
        check_positive(k, v)


def _nonneg(name, v):
    a = np.asarray(v, dtype=float)
    if np.isnan(a).any() or (a < 0).any():
        raise ValueError(f"{name} = {v!r}: must be >= 0")


def repose_angle(mu0: float) -> float:
    """alpha = atan(mu0): the angle of repose of the linearised rheology (2.14)."""
    _pos(mu0=mu0)
    return math.atan(mu0)


def g_perp(mu0: float, g: float = G) -> float:
    return g * math.cos(repose_angle(mu0))


def characteristic_depth(Q, B, D, mu_w, mu0, chi, g: float = G):
    """h_a = (chi D Q / (g_perp^1/2 mu_w / B))^(2/7), eq. (2.32a)."""
    _pos(Q=Q, B=B, D=D, mu_w=mu_w, mu0=mu0, chi=chi, g=g)
    return (chi * D * Q / (math.sqrt(g_perp(mu0, g)) * mu_w / B)) ** (2.0 / 7.0)


def characteristic_slope(Q, B, D, mu_w, mu0, chi, g: float = G):
    """S_a = (mu_w / B) h_a, eq. (2.32b): excess surface inclination at equilibrium."""
    return mu_w / B * characteristic_depth(Q, B, D, mu_w, mu0, chi, g)


def dimensionless_discharge(Q, B, D, L, mu_w, mu0, chi, g: float = G):
    """Q^ = Q / ((mu_w/B)^1/8 g_perp^1/2 (chi D)^3/4 (L / cos alpha)^7/8), eq. (2.35)."""
    _pos(Q=Q, B=B, D=D, L=L, mu_w=mu_w, mu0=mu0, chi=chi, g=g)
    a = repose_angle(mu0)
    return Q / ((mu_w / B) ** 0.125 * math.sqrt(g * math.cos(a)) * (chi * D) ** 0.75
                * (L / math.cos(a)) ** 0.875)


def depth_averaged_inertia(ubar, h, D, c0, mu0, g: float = G):
    """I-bar = (35/8) u-bar D / (c0 g_perp h^3)^1/2, eq. (3.2)."""
    _pos(h=h, D=D, c0=c0, mu0=mu0, g=g)
    _nonneg("ubar", ubar)
    return 35.0 / 8.0 * np.asarray(ubar) * D / np.sqrt(c0 * g_perp(mu0, g) * np.asarray(h) ** 3)


def max_inertia_number(Q, B, D, mu_w, mu0, chi, c0, g: float = G):
    """I-bar_max = (1/2)(35/4)^(2/7) Q D / (c0 g_perp h_a^5)^1/2, eq. (3.3)."""
    _pos(c0=c0)
    ha = characteristic_depth(Q, B, D, mu_w, mu0, chi, g)
    return 0.5 * (35.0 / 4.0) ** (2.0 / 7.0) * Q * D / math.sqrt(c0 * g_perp(mu0, g) * ha ** 5)


def submergence(H, B, L):
    """H^ = H B / L^2 (section 4.1): with K = lambda B, Z^ = lambda H^."""
    _pos(B=B, L=L)
    _nonneg("H", H)
    return np.asarray(H) * B / L ** 2


def chi_from_mu_i(mu_s, mu_2, I0, c0):
    """chi = (mu_2 - mu_s) / (I0 c0^1/2): Taylor expansion of (3.1) about I = 0."""
    _pos(I0=I0, c0=c0)
    if not mu_2 > mu_s:
        raise ValueError(f"mu_2 = {mu_2!r}: must exceed mu_s = {mu_s!r}")
    return (mu_2 - mu_s) / (I0 * math.sqrt(c0))


def mu_of_inertia(I, mu_s, mu_2, I0):
    """mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1), eq. (3.1)."""
    I = np.asarray(I, dtype=float)
    return mu_s + (mu_2 - mu_s) * I / (I0 + I)
