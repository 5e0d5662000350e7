"""`regsym report GRID_DIR`: the paper's figures and a results table, from a grid folder.

Computation (this module) is separate from drawing (:mod:`regsym.plots`, which
imports matplotlib lazily). The figures need the Solution the grid ran on; its
folder is recorded in the grid's config.json. Where that Solution carries an error map (a
trained PINN, :mod:`regsym.accuracy`), the report shows it: the validation, the worst error by
name, the node errors as a table and as a heat map, and the grid cells outside the validated
region.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from .accuracy import node_errors
from .errors import InputError
from .fsutil import check_output_folder, write_tree_atomically
from .sim import lqr_gain, simulate, solution_feedforward
from .solution import load_solution, residual

PAPER_MEDIAN = 1e-2   # the paper's median of the mean absolute vertical error (m)
ERROR_MAP_CAPTION = ("Error map: colour = log10 of the worst error over states and inputs at each (r, mu) node "
                     "against orbit collocation; x: above tol; grey: no reference.")


def load_grid(folder: Path) -> dict:
    folder = Path(folder)
    out = {}
    for name in ("summary.json", "cells.json", "config.json"):
        p = folder / name
        if not p.is_file():
            raise InputError(folder, name, "missing: not a grid folder (run `regsym grid` first)")
        try:
            out[name.split(".")[0]] = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(p, "json", f"truncated or invalid ({exc})") from None
    return out


def traces(sol, cells, *, T=30.0, dt=0.01):
    """Closed-loop time series for the paper's two showcase cells."""
    L = lqr_gain(sol.gen)
    w0 = np.array([[a, 0.0] for a, _ in cells])
    mu = np.array([[om] for _, om in cells])
    res = simulate(sol.gen, solution_feedforward(sol), L.K, w0, mu, T=T, dt=dt, record_every=1)
    z = sol.gen.meta["errors"] - 1
    return {"t": res.times, "w1": res.traces["w1"], "ez": res.traces["e"][:, :, z], "diverged": res.diverged}


def learned_maps(sol, w1s, omega, T=30.0, n=600):
    """sigma along the orbits that start at (w1, 0), against time."""
    t = np.linspace(0, T, n)
    out = {"t": t, "w1s": list(w1s), "sigma": sol.gen.formulation(sol.formulation)["sigma"], "values": []}
    for a in w1s:
        w = np.column_stack([a * np.cos(omega * t), -a * np.sin(omega * t)])
        out["values"].append(sol.jet(w, np.full((n, 1), omega))[0])
    return out


def loss_landscape(sol, omega, radius, n=61):
    """|residual| (2-norm over rows) of a Solution on a square of (w1, w2)."""
    g = np.linspace(-radius, radius, n)
    W1, W2 = np.meshgrid(g, g)
    w = np.column_stack([W1.ravel(), W2.ravel()])
    inside = np.hypot(w[:, 0], w[:, 1]) <= radius
    val = np.full(len(w), np.nan)
    with np.errstate(all="ignore"):
        r = residual(sol, w[inside], np.full((inside.sum(), 1), omega))
    val[inside] = np.linalg.norm(r, axis=1)
    return {"w1": W1, "w2": W2, "residual": val.reshape(W1.shape), "omega": omega}


def error_map_table(sol) -> dict | None:
    """The Solution's error map as a table: rows the radii, columns the mu nodes (every
    combination of the mu axes, in the map's order), entries the node error (nan: no reference);
    None for a Solution without an error map."""
    import itertools

    emap = getattr(sol, "error_map", None)
    if emap is None:
        return None
    validation = sol.metrics.get("validation", {})
    tol = validation.get("tol")
    mu_nodes = [list(p) for p in itertools.product(*emap["mu_axes"])]
    return {"radii": [float(r) for r in emap["radii"]], "mu_names": list(sol.gen.meta["exo_params"]),
            "mu_nodes": mu_nodes, "errors": node_errors(emap), "worst_name": emap.get("worst_name"),
            "worst_by_name": emap.get("worst_by_name") or validation.get("worst_by_name") or {},
            "tol": None if tol is None else float(tol), "status": validation.get("status", "not recorded"),
            "validation": validation, "safety": emap.get("safety"), "metric": emap.get("metric", "")}


def _fmt_error(v: float, tol: float | None) -> str:
    """A node error for a table: '3.2e-06', '-' without a reference, bold above tol."""
    if not np.isfinite(v):
        return "-"
    text = f"{v:.1e}"
    return f"**{text}**" if tol is not None and v > tol else text


def error_map_lines(table: dict, validated: dict | None) -> list[str]:
    """The report's section on the error map (markdown lines)."""
    v, tol = table["validation"], table["tol"]
    tol_text = "not recorded" if tol is None else f"{tol:g}"
    lines = ["## Error map of the PINN", "",
             f"Validation against orbit collocation: status **{table['status']}**, tol = {tol_text}."]
    if "nodes_with_reference" in v:
        lines.append(f"{v.get('nodes_within_tol')} of the {v['nodes_with_reference']} nodes with a reference "
                     f"({v.get('nodes')} nodes in all) are within tol.")
    if table["metric"]:
        lines.append(f"Error: {table['metric']}.")
    if table["safety"] is not None:
        lines.append(f"The error estimate at a point is {table['safety']:g} x the largest node error at the "
                     "corners of its (r, mu) cell.")
    lines.append("")
    lines += ["| name | worst error |", "|---|---|"]
    for name, worst in table["worst_by_name"].items():
        lines.append(f"| {name} | {'-' if worst is None else _fmt_error(float(worst), tol)} |")
    lines.append("")
    names = table["mu_names"]
    label = lambda m: ", ".join(f"{x:g}" for x in m)  # noqa: E731
    head = names[0] if len(names) == 1 else "(" + ", ".join(names) + ")" if names else "mu (none)"
    lines.append(f"Node errors (rows: radius r, columns: {head}; bold: above tol, -: no reference):")
    lines += ["", "| r | " + " | ".join(label(m) for m in table["mu_nodes"]) + " |",
              "|---|" + "---|" * len(table["mu_nodes"])]
    for r, row in zip(table["radii"], table["errors"]):
        lines.append(f"| {r:g} | " + " | ".join(_fmt_error(x, tol) for x in row) + " |")
    lines.append("")
    if validated is not None:
        vt = "not recorded" if validated.get("tol") is None else f"{validated['tol']:g}"
        lines.append(f"Grid cells outside the validated region (estimate above tol = {vt} or "
                     f"unknown): {validated['outside_validated']} of {validated['cells']} "
                     f"({validated['above_tol']} above tol, {validated['unknown']} unknown).")
        lines.append("")
    return lines


def make_report(grid_dir: Path, *, reference_grid: Path | None = None) -> Path:
    """Write ``GRID_DIR/report/`` (figures and report.md) atomically; returns report.md's path."""
    grid_dir = Path(grid_dir)
    grid = load_grid(grid_dir)
    sol = load_solution(grid["config"]["solution"])
    ref = load_grid(reference_grid) if reference_grid is not None else None
    target = grid_dir / "report"
    check_output_folder(target, "report", item="report folder")
    # figures are drawn into a scratch folder and the whole report folder is swapped in at
    # the end: an error or Ctrl-C leaves the previous report (or none) as it was
    with tempfile.TemporaryDirectory(dir=grid_dir, prefix=".report.draw.") as scratch:
        out = Path(scratch)
        text = _draw(grid, sol, ref, out)
        files = {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}
    files["report.md"] = text.encode()
    write_tree_atomically(target, files, kind="report", item="report folder")
    return target / "report.md"


def _draw(grid, sol, ref, out: Path) -> str:
    """Draw the figures into ``out``; the text of report.md."""
    from . import plots

    files = {}
    files["grid"] = plots.grid_heatmap(grid["cells"], out / "grid.png", title=f"{sol.kind}: mean |e_z| over 30 s")
    files["histogram"] = plots.histogram(grid["cells"], out / "histogram.png")
    showcase = [(5.0, 1.0), (2.25, 0.75)]
    tr = traces(sol, showcase)
    for k, (a, om) in enumerate(showcase):
        files[f"trace_{a}_{om}"] = plots.trace(tr, k, out / f"trace_w1_{a}_Omega_{om}.png",
                                               title=f"(w1(0), Omega) = ({a}, {om})")
    maps = learned_maps(sol, [1.0, 2.0, 3.0, 4.0, 5.0], 1.0)
    files["maps"] = plots.maps(maps, out / "learned_maps.png")
    radius = float(sol.arrays["radius"]) if "radius" in sol.arrays else 6.0
    files["landscape"] = plots.landscape(loss_landscape(sol, 1.0, radius), out / "loss_landscape.png")
    table = error_map_table(sol)
    if table is not None:
        files["error_map"] = plots.error_map_heatmap(table, out / "error_map.png",
                                                     title=f"{sol.gen.name} PINN: error map vs orbit collocation")
    s = grid["summary"]
    lines = [f"# regsym report: {sol.gen.name}, {sol.kind} Solution", "",
             f"Grid: {s['cells']} cells (w1(0) x Omega), {s['feasible']} with a feasible steady state; "
             f"T = {grid['config']['grid']['sim']['T']} s, dt = {grid['config']['grid']['sim']['dt']} s, "
             f"LQR stabilizer (q = {s['lqr']['q']}, r = {s['lqr']['r']}).", "",
             "| | median of mean abs vertical error (m) | mean (m) | max (m) | diverged | infeasible |",
             "|---|---|---|---|---|---|"]

    def row(label, sm):
        fmt = lambda v: "n/a" if v is None else f"{v:.2e}"  # noqa: E731
        lines.append(f"| {label} | {fmt(sm['median'])} | {fmt(sm['mean'])} | {fmt(sm['max'])} | "
                     f"{sm['share_diverged']:.1%} | {sm['share_infeasible']:.1%} |")

    row(sol.kind, s)
    if ref is not None:
        row("orbit collocation (exact reference)", ref["summary"])
    lines.append(f"| paper (PINN, PD stabilizer) | about {PAPER_MEDIAN:.0e} | | | | |")
    lines.append("")
    if s["median"] is not None:
        ratio = PAPER_MEDIAN / s["median"]
        lines.append(f"The median is {ratio:.0f} times below the paper's." if ratio >= 1 else
                     f"The median is {1 / ratio:.1f} times above the paper's.")
        if ref is not None and ref["summary"]["median"]:
            lines.append(f"With the exact reference the median is {s['median'] / ref['summary']['median']:.1e} "
                         "times smaller: the limit that the simulation itself imposes.")
    lines.append("")
    if table is not None:
        lines += error_map_lines(table, s.get("validated_region"))
        lines += [f"![error_map]({Path(files.pop('error_map')).name})", "", f"*{ERROR_MAP_CAPTION}*", ""]
    captions = {
        "grid": "Grid of experiments: colour = log10 mean |e_z| over 30 s; white dots: training configurations; "
                "x: diverged; grey: no feasible steady state"
                + ("; black squares: cells where the Solution is not valid (outside its region, or its "
                   "estimated error above tol or unknown)." if any(c.get("valid") is False for c in grid["cells"])
                   else "."),
        "histogram": "Histogram of the cells' mean |e_z| with mean (red) and median (black) lines.",
        "maps": "Learned maps along orbits starting at w1(0) = 1..5, Omega = 1.",
        "landscape": "Residual norm of the Solution over (w1, w2) at Omega = 1.",
    }
    for key, path in files.items():
        cap = captions.get(key, "Reference w1 and vertical error e_z; bottom: the error x100 over a window.")
        lines += [f"![{key}]({Path(path).name})", "", f"*{cap}*", ""]
    return "\n".join(lines)
