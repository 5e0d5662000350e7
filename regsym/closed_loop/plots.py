"""Figures for the report; matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# the helicopter's error, the labels' default (grids written before the error was named)
HELI_LABEL = {"column": "mean_abs_ez", "symbol": "|e_z|", "unit": " (m)", "what": "vertical error"}


def grid_heatmap(cells, path, *, title, label=None, x="w1", y="Omega", x_label="w1(0)", y_label="Omega (rad/s)"):
    """log10 of each cell's ``label`` column (default the helicopter's mean |e_z|) as a heat map over
    the cells' keys (x, y) (default (w1, Omega)), marking the cells outside the valid region and
    the bounded ones; saved to ``path``, which is returned."""
    label = label or HELI_LABEL
    col = label["column"]
    plt = _plt()
    w1s = sorted({c[x] for c in cells})
    oms = sorted({c[y] for c in cells})
    Z = np.full((len(oms), len(w1s)), np.nan)
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for c in cells:
        if c.get(col) is not None:
            Z[oms.index(c[y]), w1s.index(c[x])] = np.log10(max(c[col], 1e-16))
    dw = (w1s[1] - w1s[0]) / 2 if len(w1s) > 1 else 0.5
    do = (oms[1] - oms[0]) / 2 if len(oms) > 1 else 0.5
    ax.set_facecolor("0.75")
    im = ax.imshow(
        Z, origin="lower", aspect="auto", cmap="viridis", extent=(w1s[0] - dw, w1s[-1] + dw, oms[0] - do, oms[-1] + do)
    )
    fig.colorbar(im, ax=ax, label=f"log10 mean {label['symbol']}{label['unit']}")
    outside = bounded = False
    for c in cells:
        if c.get("bounded"):  # no feasible steady state: the best bounded trajectory
            ax.plot(c[x], c[y], "^", mfc="none", mec="white", ms=7, mew=1.2)
            bounded = True
        if c.get("valid") is False:  # outside the region where the Solution is valid
            ax.plot(c[x], c[y], "s", mfc="none", mec="black", ms=8, mew=0.8)
            outside = True
        if c["training"]:
            ax.plot(c[x], c[y], "o", color="white", ms=4)
        if c["diverged"]:
            ax.plot(c[x], c[y], "x", color="red", ms=7, mew=2)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(
        title
        + "  (grey: no feasible steady state, x: diverged, o: training"
        + (", square: not valid" if outside else "")
        + (",\ntriangle: no feasible steady state, best bounded trajectory (--bounded)" if bounded else "")
        + ")"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _clock(series: dict) -> tuple[str, str]:
    """(the time axis' label, the unit after a time span) of a series: seconds, or the samples
    of a discrete-time run (``series["samples"]``)."""
    return ("k (samples)", "") if series.get("samples") else ("t (s)", " s")


def histogram(cells, path, *, label=None, T=30.0, horizon: str | None = None):
    """A histogram of the cells' ``label`` column on log bins, with its mean and median; saved to
    ``path``, which is returned."""
    label = label or HELI_LABEL
    col, unit = label["column"], label["unit"].strip(" ()")
    unit = f" {unit}" if unit else ""
    plt = _plt()
    vals = np.array([c[col] for c in cells if c.get(col) is not None])
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.logspace(np.log10(max(vals.min(), 1e-16)), np.log10(vals.max()) + 1e-9, 30)
    ax.hist(vals, bins=bins, color="tab:blue", alpha=0.8)
    ax.axvline(vals.mean(), color="red", ls="--", label=f"mean {vals.mean():.2e}{unit}")
    ax.axvline(np.median(vals), color="black", ls="--", label=f"median {np.median(vals):.2e}{unit}")
    ax.set_xscale("log")
    ax.set_xlabel(f"mean {label['symbol']} over {horizon or f'{T:g} s'}{label['unit']}")
    ax.set_ylabel("cells")
    ax.legend()
    ax.set_title(f"{label['what'][:1].upper()}{label['what'][1:]} over {len(vals)} grid experiments")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trace(tr, k, path, *, title, label=None):
    """Row ``k`` of a trace: the reference w1 (several tones: each tone's first state) and the error
    over time, and the error magnified 100x on the window [2/3, 0.8] of the run; saved to
    ``path``, which is returned."""
    label = label or HELI_LABEL
    sym, unit = label["symbol"], label["unit"]
    sym = sym[1:-1] if sym.startswith("|") and sym.endswith("|") else sym
    plt = _plt()
    t, w1, ez = tr["t"], tr["w1"][k], tr["ez"][k]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5))
    if tr.get("w_lines"):  # several tones: each tone's first state and each bias
        for name, v in tr["w_lines"].items():
            a1.plot(t, v[k], label=f"exosystem {name}", lw=0.9)
    else:
        a1.plot(t, w1, label=f"reference w1{unit}")
    a1.plot(t, ez, label=f"{label['what']} {sym}{unit}")
    lo, hi = t[-1] * 2 / 3, t[-1] * 0.8  # [20, 24] s of a 30 s run
    a1.axvspan(lo, hi, color="0.85")
    clock, t_unit = _clock(tr)
    a1.set_xlabel(clock)
    a1.legend(loc="upper right")
    a1.set_title(title)
    sel = (t >= lo) & (t <= hi)
    if not sel.any():  # a run of a few steps: all of it
        sel = np.ones(len(t), dtype=bool)
    a2.plot(t[sel], 100 * ez[sel], color="tab:orange")
    a2.set_xlabel(clock)
    a2.set_ylabel(f"100 x {sym}{unit}")
    a2.set_title(
        f"error magnified 100x on [{lo:g}, {hi:g}]{t_unit} (max |{sym}| there {np.abs(ez[sel]).max():.2e}"
        f"{unit.strip(' ()') and ' ' + unit.strip(' ()')})"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def maps(m, path):
    """Each unknown sigma over time, one curve per w1(0) (or per ``labels`` entry), one panel per unknown; saved to
    ``path``, which is returned."""
    plt = _plt()
    K = len(m["sigma"])
    fig, axes = plt.subplots(K, 1, figsize=(8, 2.4 * K), sharex=True)
    labels = m.get("labels") or [f"w1(0) = {a:g}" for a in m["w1s"]]
    for j, ax in enumerate(np.atleast_1d(axes)):
        for text, vals in zip(labels, m["values"]):
            ax.plot(m["t"], vals[:, j], label=text)
        ax.set_ylabel(m["sigma"][j])
    np.atleast_1d(axes)[0].legend(ncol=5, fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel(_clock(m)[0])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def landscape(ls, path):
    """The log10 regulator-equation residual over (w1, w2) at one Omega; saved to ``path``, which
    is returned."""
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


def _edges(v):
    """Cell edges around sorted node values: midway between nodes and half a step beyond the
    ends, so each node sits at the centre of its cell; +-0.5 around a single node."""
    v = np.asarray(v, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def error_map_heatmap(table, path, *, title):
    """log10 of the node errors of an error map over (r, mu node); x: above tol, grey: no reference."""
    plt = _plt()
    radii, mus, E = np.asarray(table["radii"]), table["mu_nodes"], np.asarray(table["errors"], dtype=float)
    tol = table["tol"]
    one_mu = len(table["mu_names"]) == 1
    x = np.array([m[0] for m in mus], dtype=float) if one_mu else np.arange(len(mus), dtype=float)
    with np.errstate(all="ignore"):
        Z = np.log10(np.maximum(E, 1e-16))
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.set_facecolor("0.75")
    im = ax.pcolormesh(_edges(x), _edges(radii), np.ma.masked_invalid(Z), shading="flat", cmap="viridis")
    fig.colorbar(im, ax=ax, label="log10 worst error over states and inputs")
    if tol is not None:
        above = np.isfinite(E) & (E > tol)
        ii, jj = np.nonzero(above)
        ax.plot(x[jj], radii[ii], "x", color="red", ms=7, mew=2, ls="none")
    if E.size <= 150:  # small maps: the numbers as well
        for i, j in np.ndindex(E.shape):
            ax.annotate(
                "-" if not np.isfinite(E[i, j]) else f"{E[i, j]:.1e}",
                (x[j], radii[i]),
                xytext=(0, 5),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=7,
                color="white",
            )
    if one_mu:
        ax.set_xlabel(table["mu_names"][0])
    else:
        ax.set_xticks(x)
        ax.set_xticklabels([", ".join(f"{v:g}" for v in m) for m in mus], rotation=90, fontsize=6)
        ax.set_xlabel("(" + ", ".join(table["mu_names"]) + ")" if table["mu_names"] else "mu (none)")
    ax.set_ylabel(table.get("row_name", "r = |w|"))
    tol_text = "" if tol is None else f", x: above tol = {tol:g}"
    ax.set_title(f"{title}\n(status {table['status']}{tol_text}, grey: no reference)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def estimator_trace(tr, k, path, *, title, label=None):
    """Omega unknown: the estimate Omega_hat(t) against the true Omega, and the error e(t)."""
    label = label or HELI_LABEL
    sym = label["symbol"]
    sym = sym[1:-1] if sym.startswith("|") and sym.endswith("|") else sym
    plt = _plt()
    t = tr["t"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(t, tr["omega_hat"][k], label="Omega_hat")
    a1.axhline(tr["omega"][k], color="black", ls="--", lw=0.8, label=f"Omega = {tr['omega'][k]:g}")
    lo, hi = tr["omega_range"]
    a1.axhspan(lo, hi, color="0.92", zorder=0, label="the Solution's range")
    tc = tr["t_converged"][k]
    if np.isfinite(tc):
        a1.axvline(tc, color="tab:green", lw=0.8, label=f"within 1e-3 from t = {tc:.1f} s")
    a1.set_ylabel("Omega (rad/s)")
    a1.legend(loc="upper right", fontsize=8)
    a1.set_title(title)
    a2.semilogy(t, np.maximum(np.abs(tr["e"][k]), 1e-16), color="tab:orange")
    a2.axvspan(t[-1] * 2 / 3, t[-1], color="0.9", zorder=0)
    a2.set_xlabel("t (s)")
    a2.set_ylabel(f"|{sym}|{label['unit']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def robustness(table: dict, path, *, title: str, unit: str = ""):
    """The robustness map: per error, the median (line) and the range (band) over the cells of
    its mean |e| against the plant's member minus the regulator's (``table``:
    :func:`regsym.closed_loop.report.robustness_table`); saved to ``path``, which is returned."""
    plt = _plt()
    x = np.asarray(table["offsets"], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, v in table["errors"].items():
        med, lo, hi = (np.maximum(np.asarray(v[k], dtype=float), 1e-16) for k in ("median", "min", "max"))
        (line,) = ax.semilogy(x, med, marker="o", label=f"mean |{name}|")
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
    ax.set_xlabel(f"{table['offset']} (the plant's member minus the regulator's)")
    ax.set_ylabel(f"mean |e| over the run{unit}")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
