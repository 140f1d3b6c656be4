"""Model figures: equivalents of figures 2 and 4 of the reference paper.

    python scripts/model_figures.py reports/model

figure2.png: deep-flow profiles of U^0 and W^0 at several heights Z^ and the streamlines
Psi^0 = const (section 2.1). figure4.png: imposed basal velocity w^0 = dq^/dx^ and the
avalanche discharge q^ (a), the phase plane with the solution h^(x^) of (2.37) and the
inertialess curve (2.36) (b), and the basal interface with streamlines in the descending
frame (c), for the paper's run 3 parameters.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scripts.silo_io import save_figure

from model import avalanche, calibrate, kinematic  # noqa: E402


def figure2(path):
    X = np.linspace(-1, 0, 401)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    for Z in (0.005, 0.02, 0.05, 0.1, 0.2, 0.4):
        axes[0].plot(X, kinematic.horizontal_velocity(X, Z), label=rf"$\hat Z$ = {Z}")
        axes[1].plot(X, kinematic.vertical_velocity(X, Z))
    axes[0].set_xlabel(r"$\hat X$")
    axes[0].set_ylabel(r"$\hat U_0$")
    axes[0].set_title("(a) horizontal velocity")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel(r"$\hat X$")
    axes[1].set_ylabel(r"$\hat W_0$")
    axes[1].set_ylim(-6, 0.2)
    axes[1].set_title("(b) vertical velocity")
    XX, ZZ = np.meshgrid(X, np.linspace(1e-4, 0.5, 300))
    axes[2].contour(XX, ZZ, kinematic.streamfunction(XX, ZZ), levels=np.linspace(-1, 0, 11)[1:-1],
                    colors="k", linewidths=0.8, linestyles="solid")
    axes[2].set_xlabel(r"$\hat X$")
    axes[2].set_ylabel(r"$\hat Z$")
    axes[2].set_title(r"(c) streamlines $\hat\Psi_0$ = -0.1, ..., -0.9")
    fig.suptitle("Kinematic deep flow, mirrored Green functions / cosine series (paper figure 2)")
    save_figure(fig, path)


def figure4(path):
    # run 3 of Table 1: B = 3.5 mm, D = 0.5 mm, Q = 680 mm^2/s, L = 60 mm, K = 0.26 B
    m = avalanche.AvalancheModel(L=0.06, K=calibrate.PAPER_LAMBDA * 3.5e-3, Q=680e-6, B=3.5e-3, D=5e-4,
                                 mu_w=math.tan(math.radians(13.1)), mu0=0.38, chi=1.21)
    H = 0.1
    sol = m.solve(H, n=401)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    axes[0].plot(sol.xhat, sol.dq, "k--", label=r"$\hat w_0 = d\hat q/d\hat x$")
    axes[0].plot(sol.xhat, sol.q, "k-", label=r"$\hat q$")
    axes[0].set_xlabel(r"$\hat x$")
    axes[0].set_title(f"(a) basal forcing, H = {H * 1e3:.0f} mm")
    axes[0].legend(fontsize=7)
    axes[1].plot(sol.path_x, sol.path_h, "k-", label=rf"(2.37), $\hat Q$ = {m.Qhat:.2f}")
    axes[1].plot(sol.xhat, sol.inertialess, "b--", label="inertialess (2.36)")
    axes[1].set_xlabel(r"$\hat x$")
    axes[1].set_ylabel(r"$\hat h$")
    axes[1].set_title("(b) phase plane")
    axes[1].legend(fontsize=7)
    d = m.dimensional(sol)
    XX, ZZ = np.meshgrid(np.linspace(-m.L, 0, 240), H + np.linspace(-0.03, 0.02, 200))
    psi = m.streamfunction(XX, ZZ, H, sol) + m.deep.hdot * XX   # descending frame
    axes[2].contour(XX * 1e3, (ZZ - H) * 1e3, psi, levels=np.linspace(-m.Q, 0, 11)[1:-1] * 0.3,
                    colors="k", linewidths=0.7, linestyles="solid")
    ca, sa = math.cos(m.alpha), math.sin(m.alpha)
    zb = d["z"] - d["h"]
    axes[2].plot((-m.L / 2 + d["x"] * ca + zb * sa) * 1e3, (-d["x"] * sa + zb * ca) * 1e3, "r--",
                 label="basal interface")
    axes[2].plot((-m.L / 2 + d["x"] * ca + d["z"] * sa) * 1e3, (-d["x"] * sa + d["z"] * ca) * 1e3, "b-",
                 label="free surface")
    axes[2].set_xlabel("X (mm)")
    axes[2].set_ylabel("Z - H (mm)")
    axes[2].set_aspect("equal")
    axes[2].set_title("(c) streamlines, descending frame")
    axes[2].legend(fontsize=7)
    fig.suptitle("Avalanching layer for run 3 of Table 1 (paper figure 4)")
    save_figure(fig, path)


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "reports/model")
    out.mkdir(parents=True, exist_ok=True)
    figure2(out / "figure2.png")
    figure4(out / "figure4.png")
    print(f"model figures: {out / 'figure2.png'}, {out / 'figure4.png'}")


if __name__ == "__main__":
    main()
