"""Figures for the report; matplotlib is imported only when a figure is drawn."""
from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def grid_heatmap(cells, path, *, title):
    plt = _plt()
    w1s = sorted({c["w1"] for c in cells})
    oms = sorted({c["Omega"] for c in cells})
    Z = np.full((len(oms), len(w1s)), np.nan)
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for c in cells:
        if c["mean_abs_ez"] is not None:
            Z[oms.index(c["Omega"]), w1s.index(c["w1"])] = np.log10(max(c["mean_abs_ez"], 1e-16))
    dw = (w1s[1] - w1s[0]) / 2 if len(w1s) > 1 else 0.5
    do = (oms[1] - oms[0]) / 2 if len(oms) > 1 else 0.5
    ax.set_facecolor("0.75")
    im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis",
                   extent=[w1s[0] - dw, w1s[-1] + dw, oms[0] - do, oms[-1] + do])
    fig.colorbar(im, ax=ax, label="log10 mean |e_z| (m)")
    for c in cells:
        if c["training"]:
            ax.plot(c["w1"], c["Omega"], "o", color="white", ms=4)
        if c["diverged"]:
            ax.plot(c["w1"], c["Omega"], "x", color="red", ms=7, mew=2)
    ax.set_xlabel("w1(0) (m)")
    ax.set_ylabel("Omega (rad/s)")
    ax.set_title(title + "  (grey: no feasible steady state, x: diverged, o: training)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def histogram(cells, path):
    plt = _plt()
    vals = np.array([c["mean_abs_ez"] for c in cells if c["mean_abs_ez"] is not None])
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.logspace(np.log10(max(vals.min(), 1e-16)), np.log10(vals.max()) + 1e-9, 30)
    ax.hist(vals, bins=bins, color="tab:blue", alpha=0.8)
    ax.axvline(vals.mean(), color="red", ls="--", label=f"mean {vals.mean():.2e} m")
    ax.axvline(np.median(vals), color="black", ls="--", label=f"median {np.median(vals):.2e} m")
    ax.set_xscale("log")
    ax.set_xlabel("mean |e_z| over 30 s (m)")
    ax.set_ylabel("cells")
    ax.legend()
    ax.set_title(f"Vertical tracking error over {len(vals)} grid experiments")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trace(tr, k, path, *, title):
    plt = _plt()
    t, w1, ez = tr["t"], tr["w1"][k], tr["ez"][k]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5))
    a1.plot(t, w1, label="reference w1 (m)")
    a1.plot(t, ez, label="vertical error e_z (m)")
    lo, hi = 20.0, 24.0
    a1.axvspan(lo, hi, color="0.85")
    a1.set_xlabel("t (s)")
    a1.legend(loc="upper right")
    a1.set_title(title)
    sel = (t >= lo) & (t <= hi)
    a2.plot(t[sel], 100 * ez[sel], color="tab:orange")
    a2.set_xlabel("t (s)")
    a2.set_ylabel("100 x e_z (m)")
    a2.set_title(f"error magnified 100x on [{lo:g}, {hi:g}] s (max |e_z| there {np.abs(ez[sel]).max():.2e} m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def maps(m, path):
    plt = _plt()
    K = len(m["sigma"])
    fig, axes = plt.subplots(K, 1, figsize=(8, 2.4 * K), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        for a, vals in zip(m["w1s"], m["values"]):
            ax.plot(m["t"], vals[:, j], label=f"w1(0) = {a:g}")
        ax.set_ylabel(m["sigma"][j])
    np.atleast_1d(axes)[0].legend(ncol=5, fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def landscape(ls, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    Z = np.log10(np.maximum(ls["residual"], 1e-16))
    im = ax.pcolormesh(ls["w1"], ls["w2"], Z, shading="auto", cmap="magma")
    fig.colorbar(im, ax=ax, label="log10 |residual|")
    ax.set_xlabel("w1")
    ax.set_ylabel("w2")
    ax.set_aspect("equal")
    ax.set_title(f"Regulator-equation residual, Omega = {ls['omega']:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
