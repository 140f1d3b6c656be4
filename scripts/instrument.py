"""The instrument's measured bias: K / K_true and Q / Q_true of synthetic dumps with a known
flow at every geometry and setting of analysis.instrument (seed 20261214),
and the scatter of K over 16 realisations with DEM-sized noise against the quoted error.

    python scripts/instrument.py [--realisations 16]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from analysis.instrument import SETTINGS, geometries, measure
from analysis.synthetic import DEM_NOISE
from model import calibrate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=16)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print("default settings (Gaussian D/2, cell D):")
        GEOMETRIES = geometries()
        for i, geo in enumerate(GEOMETRIES):
            g = geo[1]
            d = tmp / f"g{i}"
            d.mkdir()
            fit, Q = measure(d, np.random.default_rng(20261214), **g)
            print(f"  {geo[0]:16s} K/K_true = {fit['K'] / g['K']:.4f} +- "
                  f"{fit['K_se'] * calibrate.INSTRUMENT_SE_FACTOR / g['K']:.4f}, Q/Q_true = {Q / g['Q']:.4f}")
        g = GEOMETRIES[0][1]
        print(f"settings at the {GEOMETRIES[0][0]} geometry:")
        Ks = []
        for j, (kernel, width, cell) in enumerate(SETTINGS):
            d = tmp / f"s{j}"
            d.mkdir()
            fit, Q = measure(d, np.random.default_rng(20261214), kernel=kernel,
                             width=None if width is None else width * g["D"], cell=cell * g["D"], **g)
            Ks.append(fit["K"] / g["K"])
            print(f"  {kernel:8s} width {width} D, cell {cell} D: K/K_true = {Ks[-1]:.4f}, Q/Q_true = {Q / g['Q']:.4f}")
        print(f"  spread of K over the settings: {100 * (max(Ks) - min(Ks)):.1f} %")
        K, se = [], []
        for seed in range(a.realisations):
            d = tmp / f"n{seed}"
            d.mkdir()
            fit, _ = measure(d, np.random.default_rng(1000 + seed), noise=DEM_NOISE, **g)
            K.append(fit["K"] / g["K"])
            se.append(fit["K_se"] / g["K"])
        K, se = np.array(K), np.array(se)
        r = K.std(ddof=1) / np.sqrt(np.mean(se ** 2))
        print(f"DEM-sized noise, {a.realisations} realisations: mean K/K_true = {K.mean():.4f}, scatter "
              f"{100 * K.std(ddof=1):.2f} %, mean quoted error {100 * np.sqrt(np.mean(se ** 2)):.2f} % "
              f"(ratio {r:.2f}; INSTRUMENT_SE_FACTOR = {calibrate.INSTRUMENT_SE_FACTOR})")


if __name__ == "__main__":
    main()
