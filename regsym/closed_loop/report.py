"""`regsym report GRID_DIR`: the paper's figures and a results table, from a grid folder.

Computation (this module) is separate from drawing (:mod:`regsym.closed_loop.plots`, which
imports matplotlib lazily). The figures need the Solution the grid ran on; its
folder is recorded in the grid's config.json. Where that Solution carries an error map (a
trained PINN, :mod:`regsym.solution.accuracy`), the report shows it: the validation, the worst error by
name, the node errors as a table and as a heat map, and the grid cells outside the validated
region.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fsutil import check_output_folder, write_tree_atomically
from ..solution.accuracy import node_errors
from ..solution.loader import load_solution
from ..solution.protocol import residual
from ..solution.steady import orbit_w
from .grid.config import GridConfig, Lqr, Sim, Stabilizer
from .simulate import solution_feedforward

ERROR_MAP_CAPTION = (
    "Error map: colour = log10 of the worst error over states and inputs at each (r, mu) node "
    "against orbit collocation; x: above tol; grey: no reference."
)


TORUS_MAP_CAPTION = (
    "Torus error map: colour = log10 of the worst error over states and inputs at each node of the two "
    "axes shown, the worst over the map's other axes, against torus collocation; x: above tol; grey: no reference."
)


def load_grid(folder: Path) -> dict:
    """A grid folder's summary, cells and config (keys "summary", "cells", "config"), and its
    grid config read back (key "grid": a GridConfig, the defaults where config.json leaves a
    section or key out); InputError for a missing or invalid file."""
    folder = Path(folder)
    out = {}
    for name in ("summary.json", "cells.json", "config.json"):
        p = folder / name
        if not p.is_file():
            raise InputError(folder, name, "missing: not a grid folder (run `regsym grid` first)")
        try:
            data = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(p, "json", f"truncated or invalid ({exc})") from None
        want = list if name == "cells.json" else dict
        if not isinstance(data, want):
            what = "a list" if want is list else "an object"
            raise InputError(p, "json", f"must be {what}, not {type(data).__name__}")
        out[name.split(".")[0]] = data
    grid = out["config"].get("grid", {})
    if not isinstance(grid, dict):
        raise InputError(folder / "config.json", "grid", f"must be an object of config sections, got {grid!r}")
    out["grid"] = GridConfig.from_mapping(grid, folder / "config.json")
    return out


def traces(sol, cells, sim: Sim, lqr: Lqr, stabilizer: Stabilizer, *, error=None):
    """Closed-loop time series for the showcase cells (w1(0), Omega) of a one-tone grid, in the
    grid's loop (:func:`traces_at`)."""
    w0 = np.array([[a, 0.0] for a, _ in cells])
    mu = np.array([[om] for _, om in cells])
    return traces_at(sol, w0, mu, sim, lqr, stabilizer, error=error)


def plant_members(cells: list[dict], params: list[str], mu: np.ndarray) -> np.ndarray | None:
    """The plant's member [n, p] of grid cells that carry ``mismatch_<p>`` columns (the regulator's
    ``mu`` plus each offset), or None where none does (the plant is the regulator's member)."""
    cols = [(k, f"mismatch_{p}") for k, p in enumerate(params) if any(f"mismatch_{p}" in c for c in cells)]
    if not cols:
        return None
    out = np.array(mu, dtype=float, copy=True)
    for k, col in cols:
        out[:, k] += [float(c.get(col) or 0.0) for c in cells]
    return out


def traces_at(sol, w0, mu, sim: Sim, lqr: Lqr, stabilizer: Stabilizer, *, error=None, plant_mu=None):
    """Closed-loop time series of the runs from w0 [n, nw] at mu [n, p], in the grid's loop: its
    horizon, RK4 step and state bound (``sim``), its LQR weights and stabilizer; ``error`` names
    the error traced (default: the grid's headline error; ``worst``: the largest |e_k| at each
    time); ``plant_mu`` [n, p]: the plant's member where a grid's [mismatch] ran it at another
    than the regulator's (None: the same)."""
    from ..symbolic.generated import error_names
    from .grid.run import headline_error, simulate_in_grid_loop

    if sol.gen.discrete:  # the grid's loop in discrete time: its samples, the discrete-time LQR
        from .discrete import simulate_discrete
        from .simulate import lqr_gain

        K = lqr_gain(sol.gen, q=lqr.q, r=lqr.r).K
        steps = sim.check_time(True, sol.gen.name)
        assert steps is not None  # discrete time
        res = simulate_discrete(sol, K, w0, mu, steps=steps, state_bound=sim.state_bound)
    else:
        res = simulate_in_grid_loop(
            sol.gen, solution_feedforward(sol), w0, mu, sim, lqr, stabilizer, record_every=1, plant_mu=plant_mu
        )
    error = error or headline_error(sol.gen.meta)
    names = error_names(sol.gen.meta)
    e = res.traces["e"]
    ez = np.abs(e).max(axis=2) if error not in names else e[:, :, names.index(error)]
    out = {"t": res.times, "w1": res.traces["w1"], "ez": ez, "diverged": res.diverged, "error": error}
    out["samples"] = sol.gen.discrete
    if not sol.gen.one_tone:  # each tone's first state and each bias, by name
        names = sol.gen.meta["exo_states"]
        idx = [i for i, _ in sol.gen.tones] + list(sol.gen.biases)
        out["w_lines"] = {names[i]: res.traces["w"][:, :, i] for i in idx}
    return out


def learned_maps(sol, w1s, omega, T=30.0, n=600):
    """sigma along the orbits that start at (w1, 0), against time (in discrete time: at the n
    samples from there)."""
    from ..solution.baseline.common import exo_flow

    disc = sol.gen.discrete
    t = np.arange(n, dtype=float) if disc else np.linspace(0, T, n)
    out = {"t": t, "w1s": list(w1s), "sigma": sol.gen.formulation(sol.formulation)["sigma"], "values": []}
    out["samples"] = disc
    for a in w1s:
        w = exo_flow(sol.gen, [a, 0.0], [omega], t) if disc else orbit_w(a, omega * t)
        out["values"].append(sol.jet(w, np.full((n, 1), omega))[0])
    return out


def maps_along(sol, w0, mu, labels, T=30.0, n=600):
    """sigma along the exosystem's flow from each w0 [k, nw] at mu [k, p] (several tones: the
    torus through w0, :func:`regsym.solution.baseline.common.exo_flow`), against time; one curve
    per ``labels`` entry."""
    from ..solution.baseline.common import exo_flow

    t = np.arange(n, dtype=float) if sol.gen.discrete else np.linspace(0, T, n)  # discrete time: n samples
    out = {"t": t, "labels": list(labels), "sigma": sol.gen.formulation(sol.formulation)["sigma"], "values": []}
    out["samples"] = sol.gen.discrete
    for w, m in zip(np.atleast_2d(w0), np.atleast_2d(mu)):
        out["values"].append(sol.jet(exo_flow(sol.gen, w, m, t), np.repeat(m[None], n, 0))[0])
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

    emap = sol.error_map
    if emap is None:
        return None
    mu_nodes = [list(p) for p in itertools.product(*emap["mu_axes"])]
    return {
        "radii": [float(r) for r in emap["radii"]],
        "mu_names": list(sol.gen.meta["exo_params"]),
        "mu_nodes": mu_nodes,
        "errors": node_errors(emap),
        "worst_name": emap.get("worst_name"),
        **_map_validation(sol, emap),
    }


def _map_validation(sol, emap: dict) -> dict:
    """What an error map's table says of its validation: the worst error by name, tol, status,
    the validation record, the safety factor and the metric."""
    validation = sol.metrics.get("validation", {})
    tol = validation.get("tol")
    return {
        "worst_by_name": emap.get("worst_by_name") or validation.get("worst_by_name") or {},
        "tol": None if tol is None else float(tol),
        "status": validation.get("status", "not recorded"),
        "validation": validation,
        "safety": emap.get("safety"),
        "metric": emap.get("metric", ""),
        "orbit_check": _orbit_check_factor(sol),
    }


def _orbit_check_factor(sol) -> float | None:
    """The factor on the orbit check's error where a PINN's estimate is the check's, else None."""
    from ..solution.pinn.solution import ORBIT_SAFETY, PINNSolution

    return ORBIT_SAFETY if isinstance(sol, PINNSolution) and sol.checks_orbits else None


def torus_map_table(sol) -> dict | None:
    """A several-tone Solution's torus error map (:mod:`regsym.solution.torus_map`) as a table in
    :func:`error_map_table`'s form: rows and columns two of its axes (the first two parameters
    with more than one node, else the tones' radii), each entry the worst node error over every
    other axis (``reduced_over``); None for a Solution without such a map."""
    emap = sol.error_map
    if emap is None or emap.get("kind") != "torus":
        return None
    from ..solution.torus_map import node_errors as torus_node_errors

    axes = [np.asarray(a, dtype=float) for a in emap["axes"]]
    names = list(emap["axis_names"])
    n_inv = int(emap["tones"]) + int(emap["biases"])
    live = [k for k in range(len(axes)) if len(axes[k]) > 1]
    order = [k for k in live if k >= n_inv] + [k for k in live if k < n_inv]
    order += [k for k in range(len(axes)) if k not in order]
    r_ax, c_ax = order[0], order[1]
    E = torus_node_errors(emap).reshape([len(a) for a in axes])
    rest = tuple(k for k in range(len(axes)) if k not in (r_ax, c_ax))
    with np.errstate(all="ignore"):
        finite = np.where(np.isfinite(E), E, -np.inf)
        R = np.max(finite, axis=rest) if rest else finite
        R = np.where(np.isfinite(R), R, np.nan)
    if r_ax > c_ax:
        R = R.T
    return {
        "radii": axes[r_ax].tolist(),
        "row_name": names[r_ax],
        "mu_names": [names[c_ax]],
        "mu_nodes": [[float(v)] for v in axes[c_ax]],
        "errors": R,
        "reduced_over": [names[k] for k in rest],
        "worst_name": None,
        **_map_validation(sol, emap),
        "nodes": int(E.size),
    }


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
    torus = "row_name" in table
    lines = [
        "## Error map of the PINN",
        "",
        f"Validation against {'torus' if torus else 'orbit'} collocation: status **{table['status']}**, "
        f"tol = {tol_text}.",
    ]
    if "nodes_with_reference" in v:
        lines.append(
            f"{v.get('nodes_within_tol')} of the {v['nodes_with_reference']} nodes with a reference "
            f"({v.get('nodes')} nodes in all) are within tol."
        )
    if table["metric"]:
        lines.append(f"Error: {table['metric']}.")
    if table.get("orbit_check") is not None:
        lines.append(
            f"The error estimate at a point is {table['orbit_check']:g} x the error the orbit check measures "
            "on its orbit (one Newton step of orbit collocation from the network); the map below is the "
            "training's record, and decides where a cell has a kink."
        )
    elif table["safety"] is not None:
        cell = "(tones' radii, biases, mu) cell" if torus else "(r, mu) cell"
        lines.append(
            f"The error estimate at a point is {table['safety']:g} x the largest node error at the "
            f"corners of its {cell}."
        )
    lines.append("")
    lines += ["| name | worst error |", "|---|---|"]
    for name, worst in table["worst_by_name"].items():
        lines.append(f"| {name} | {'-' if worst is None else _fmt_error(float(worst), tol)} |")
    lines.append("")
    names = table["mu_names"]
    label = lambda m: ", ".join(f"{x:g}" for x in m)  # noqa: E731
    head = names[0] if len(names) == 1 else "(" + ", ".join(names) + ")" if names else "mu (none)"
    if torus:
        lines.append(
            f"Node errors of the {table['nodes']} tori (rows: {table['row_name']}, columns: {head}; each the worst "
            f"over {', '.join(table['reduced_over']) or 'no other axis'}; bold: above tol, -: no reference):"
        )
    else:
        lines.append(f"Node errors (rows: radius r, columns: {head}; bold: above tol, -: no reference):")
    lines += [
        "",
        f"| {table.get('row_name', 'r')} | " + " | ".join(label(m) for m in table["mu_nodes"]) + " |",
        "|---|" + "---|" * len(table["mu_nodes"]),
    ]
    for r, row in zip(table["radii"], table["errors"]):
        lines.append(f"| {r:g} | " + " | ".join(_fmt_error(x, tol) for x in row) + " |")
    lines.append("")
    if validated is not None:
        vt = "not recorded" if validated.get("tol") is None else f"{validated['tol']:g}"
        lines.append(
            f"Grid cells outside the validated region (estimate above tol = {vt} or "
            f"unknown): {validated['outside_validated']} of {validated['cells']} "
            f"({validated['above_tol']} above tol, {validated['unknown']} unknown)."
        )
        lines.append("")
    return lines


def make_report(grid_dir: Path, *, reference_grid: Path | None = None) -> Path:
    """Write ``GRID_DIR/report/`` (figures and report.md) atomically; returns report.md's path."""
    grid_dir = Path(grid_dir)
    grid = load_grid(grid_dir)
    sol = load_solution(grid["config"]["solution"])
    output = grid["summary"].get("solution_output")  # a PINN's values as the grid had them (before: the network's)
    if output is not None:
        from ..solution.pinn.solution import choose_output

        choose_output(sol, output, grid_dir / "summary.json", "solution_output")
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


def headline(grid: dict, meta: dict) -> dict:
    """What the report says about the grid's summarised error: its name, cell column, a label
    and, where the model declares reference figures about this error, those figures."""
    from .grid.run import headline_error

    s = grid["summary"]
    name = s.get("error") or (
        "ez" if "mean_abs_ez" in (grid["cells"][0] if grid["cells"] else {}) else headline_error(meta)
    )
    column = s.get("column") or f"mean_abs_{name}"
    fig = meta.get("reference_figures")
    if fig is not None and fig.get("error") != name:
        fig = None
    unit = f" ({fig['unit']})" if fig and fig.get("unit") else ""
    what = fig.get("quantity", f"error {name}") if fig else ("largest error" if name == "worst" else f"error {name}")
    return {
        "name": name,
        "column": column,
        "what": what,
        "unit": unit,
        "figures": fig,
        "symbol": "max_k |e_k|" if name == "worst" else f"|{name}|",
    }


def _showcase(grid: dict, hl: dict) -> list:
    """The (w1(0), Omega) cells of the trace figures: the reference figures', else the cells with
    the median and the largest error among those simulated."""
    fig = hl["figures"]
    if fig and fig.get("showcase"):
        return [tuple(c) for c in fig["showcase"]]
    out = []
    for c in _median_and_worst(grid, hl):
        if (c["w1"], c["Omega"]) not in out:
            out.append((c["w1"], c["Omega"]))
    return out


def _median_and_worst(grid: dict, hl: dict) -> list[dict]:
    """The simulated cells with the median and the largest error (the showcase where no reference
    figures name one)."""
    ok = sorted((c for c in grid["cells"] if c.get(hl["column"]) is not None), key=lambda c: c[hl["column"]])
    picks = [ok[len(ok) // 2], ok[-1]] if ok else []
    return [c for k, c in enumerate(picks) if c not in picks[:k]]


def heatmap_cells(cells: list[dict], x: str, y: str, column: str) -> list[dict]:
    """The cells of a heat map over (x, y): one per (x, y) value, its ``column`` the largest over
    the cells that share them (a grid of more than two axes), diverged or not valid where any is."""
    out: dict[tuple, dict] = {}
    for c in cells:
        key = (c[x], c[y])
        d = out.setdefault(
            key, {"x": c[x], "y": c[y], column: None, "diverged": False, "training": False, "valid": True}
        )
        if c.get(column) is not None:
            d[column] = c[column] if d[column] is None else max(d[column], c[column])
        d["diverged"] |= bool(c.get("diverged"))
        d["valid"] = d["valid"] and c.get("valid") is not False
        d["bounded"] = d.get("bounded", False) or bool(c.get("bounded"))
    return list(out.values())


def _heatmap_axes(grid: dict) -> tuple[str, str, list[str]]:
    """(x, y, the other varying axes) of a grid's heat map: its first two varying axes (padded by
    its other columns where fewer vary); a one-tone grid's (w1, Omega)."""
    s = grid["summary"]
    varying = list(s.get("axes") or ["w1", "Omega"])
    columns = list(s.get("columns") or ["w1", "Omega"])
    picked = (varying + [c for c in columns if c not in varying])[:2]
    return picked[0], picked[1], [a for a in varying if a not in picked]


def _cell_text(cell: dict, names: list[str]) -> str:
    return ", ".join(f"{n} = {cell[n]:g}" for n in names)


def _figure_omega(sol, grid: dict, hl: dict) -> float:
    """Omega of the learned-maps and residual figures: the reference figures', else the
    Solution's own mu, else the grid's Omega nearest the middle of its axis."""
    fig = hl["figures"]
    if fig and "maps_Omega" in fig:
        return float(fig["maps_Omega"])
    reg = sol.region()
    if reg.single_mu:
        return float(reg.mu_lo[0])
    oms = sorted({c["Omega"] for c in grid["cells"]}) or [1.0]
    mid = (oms[0] + oms[-1]) / 2
    return float(min(oms, key=lambda v: abs(v - mid)))


def _maps_w1(sol, grid: dict, hl: dict) -> list:
    fig = hl["figures"]
    if fig and fig.get("maps_w1"):
        return list(fig["maps_w1"])
    w1s = sorted({c["w1"] for c in grid["cells"]})
    R = sol.region().radius
    if R is not None:
        w1s = [a for a in w1s if a <= R * (1 + 1e-12)] or w1s
    if len(w1s) <= 5:
        return w1s
    return [w1s[int(round(k))] for k in np.linspace(0, len(w1s) - 1, 5)]


def robustness_table(grid: dict) -> dict | None:
    """The robustness map of a grid with a [mismatch]: for each value of its first offset column,
    the cells run there and, per error, the median, smallest and largest mean |e| over them (the
    cells that did not run, or diverged, left out; their count in ``lost``). None without one."""
    cols = grid["summary"].get("mismatch")
    if not cols:
        return None
    col = cols[0]
    names = grid["summary"].get("error_names") or []
    offsets = sorted({c[col] for c in grid["cells"]})
    out = {"offset": col, "offsets": offsets, "cells": [], "lost": [], "errors": {n: {} for n in names}}
    for n in names:
        out["errors"][n] = {"median": [], "min": [], "max": []}
    for o in offsets:
        at = [c for c in grid["cells"] if c[col] == o]
        ran = [c for c in at if not c["diverged"] and c.get(f"mean_abs_{names[0]}") is not None] if names else []
        out["cells"].append(len(ran))
        out["lost"].append(len(at) - len(ran))
        for n in names:
            v = [c[f"mean_abs_{n}"] for c in ran]
            for key, f in (("median", np.median), ("min", np.min), ("max", np.max)):
                out["errors"][n][key].append(float(f(v)) if v else float("nan"))
    return out


def robustness_lines(table: dict, unit: str) -> list[str]:
    """The robustness map as a Markdown table: per offset, the cells and each error's median (max)."""
    names = list(table["errors"])
    lines = [
        f"Robustness map: the plant at another member than the regulator assumes ({table['offset']} = "
        "the plant's member minus the regulator's); each cell's error is then the mismatch's, not the "
        "regulator's.",
        "",
        f"| {table['offset']} | cells (lost) | "
        + " | ".join(f"median (max) of mean abs {n}{unit}" for n in names)
        + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for k, o in enumerate(table["offsets"]):
        vals = [f"{table['errors'][n]['median'][k]:.2e} ({table['errors'][n]['max'][k]:.2e})" for n in names]
        lines.append(f"| {o:g} | {table['cells'][k]} ({table['lost'][k]}) | " + " | ".join(vals) + " |")
    return [*lines, ""]


def _horizon(cfg: GridConfig, gen) -> str:
    """A run's length in words: its horizon in seconds, or its samples in discrete time."""
    steps = cfg.sim.check_time(gen.discrete, gen.name)
    return f"{steps} samples" if steps is not None else f"{cfg.sim.T:g} s"


def _run_text(cfg: GridConfig, gen) -> str:
    """How each cell ran: the horizon and the RK4 step, or the samples of a discrete-time plant."""
    if gen.discrete:
        return f"{_horizon(cfg, gen)} per run of the plant's map (discrete time)"
    return f"T = {cfg.sim.T} s, dt = {cfg.sim.dt} s"


def _draw(grid, sol, ref, out: Path) -> str:
    """Draw the figures into ``out``; the text of report.md."""
    hl = headline(grid, sol.gen.meta)
    fig = hl["figures"]
    cfg: GridConfig = grid["grid"]
    over = _horizon(cfg, sol.gen)
    label = {"column": hl["column"], "symbol": hl["symbol"], "unit": hl["unit"], "what": hl["what"]}
    if grid["summary"].get("axes") is not None:  # an [axes] grid: several tones, or a family
        files, table, text = _draw_axes_table(grid, sol, out, hl, label)
    else:
        files, table, text = _draw_one_tone(grid, sol, ref, out, hl, label)
    s = grid["summary"]
    stab = s.get("stabilizer", "lqr")
    stab_text = f"LQR stabilizer (q = {s['lqr']['q']}, r = {s['lqr']['r']})" if stab == "lqr" else f"stabilizer {stab}"
    lines = [
        f"# regsym report: {sol.gen.name}, {sol.kind} Solution",
        "",
        f"Grid: {s['cells']} cells ({text['cells']}), {s['feasible']} with a feasible steady state; "
        f"{_run_text(cfg, sol.gen)}, {stab_text}.",
        "",
        f"| | median of mean abs {hl['what']}{hl['unit']} | mean{hl['unit']} | max{hl['unit']} | diverged | "
        "infeasible |",
        "|---|---|---|---|---|---|",
    ]

    def row(label, sm):
        fmt = lambda v: "n/a" if v is None else f"{v:.2e}"  # noqa: E731
        pct = lambda v: "n/a" if v is None else f"{v:.1%}"  # noqa: E731
        lines.append(
            f"| {label} | {fmt(sm['median'])} | {fmt(sm['mean'])} | {fmt(sm['max'])} | "
            f"{pct(sm['share_diverged'])} | {pct(sm['share_infeasible'])} |"
        )

    # a [mismatch] grid's figures pool every offset: the robustness map below gives each offset's own
    row(f"{sol.kind}, every mismatch pooled" if s.get("mismatch") else sol.kind, s)
    if ref is not None:
        row(f"{'orbit' if sol.gen.one_tone else 'torus'} collocation (exact reference)", ref["summary"])
    if fig is not None:
        ref_median = float(fig["median_mean_abs_error"])
        source = fig.get("source", "the reference")
        lines.append(f"| {fig.get('label', source)} | about {ref_median:.0e} | | | | |")
    lines.append("")
    b = ref["summary"].get("bounded") if ref is not None else None
    if b:
        fmt = lambda v: "n/a" if v is None else f"{v:.2e}{hl['unit']}"  # noqa: E731
        lines += [
            f"Without a feasible steady state: {b['infeasible_cells']} cells of the reference grid; with "
            f"--bounded, {b['finite_error']} of them get a finite error from the best bounded trajectory "
            f"(closed-loop median of mean abs {hl['what']} {fmt(b['median'])}, the trajectories' own "
            f"{fmt(b['median_achievable'])}; triangles in grid_reference.png), {b['diverged']} diverged, "
            f"{b['failed']} without a trajectory. They are not in the table's median.",
            "",
        ]
    if s["median"] is not None:
        if fig is not None:
            ratio = ref_median / s["median"]
            lines.append(
                f"The median is {ratio:.0f} times below {source}'s."
                if ratio >= 1
                else f"The median is {1 / ratio:.1f} times above {source}'s."
            )
        if ref is not None and ref["summary"]["median"]:
            lines.append(
                f"With the exact reference the median is {s['median'] / ref['summary']['median']:.1e} "
                "times smaller: the limit that the simulation itself imposes."
            )
    lines.append("")
    rob = robustness_table(grid)
    if rob is not None:
        from . import plots

        lines += robustness_lines(rob, hl["unit"])
        files["robustness"] = plots.robustness(
            rob,
            out / "robustness.png",
            title=f"{sol.kind}: the closed loop against the plant's member",
            unit=hl["unit"],
        )
    if s.get("estimator"):
        from .grid.estimated import report_lines

        lines += report_lines(s["estimator"], hl["unit"])
    if table is not None:
        lines += error_map_lines(table, s.get("validated_region"))
        caption = ERROR_MAP_CAPTION if "row_name" not in table else TORUS_MAP_CAPTION
        lines += [f"![error_map]({Path(files.pop('error_map')).name})", "", f"*{caption}*", ""]
    sym = hl["symbol"]
    captions = {
        "grid": f"Grid of experiments: colour = log10 mean {sym} over {over}; white dots: training configurations; "
        "x: diverged; grey: no feasible steady state"
        + (
            "; black squares: cells where the Solution is not valid (outside its region, or its "
            "estimated error above tol or unknown)."
            if any(c.get("valid") is False for c in grid["cells"])
            else "."
        ),
        "histogram": f"Histogram of the cells' mean {sym} with mean (red) and median (black) lines.",
        "maps": text["maps"],
        "landscape": text.get("landscape", ""),
        "robustness": "Robustness map: the median (line) and range (band) over the cells of each error's mean |e|, "
        "against the plant's member minus the regulator's.",
    }
    captions.update(
        {
            k: f"Omega unknown: the estimate Omega_hat(t) (top; grey: the Solution's range) and "
            f"{sym} (bottom, log scale; grey: the last third, where mean_abs_error_last is measured)."
            for k in files
            if k.startswith("estimate_")
        }
    )
    for key, path in files.items():
        cap = captions.get(key, f"Reference w1 and the {hl['what']} {sym}; bottom: the error x100 over a window.")
        lines += [f"![{key}]({Path(path).name})", "", f"*{cap}*", ""]
    return "\n".join(lines)


def _draw_one_tone(grid, sol, ref, out: Path, hl: dict, label: dict):
    """The figures of a one-tone grid (files by key), its error map's table, the captions' words."""
    from . import plots

    cfg: GridConfig = grid["grid"]
    over = _horizon(cfg, sol.gen)
    files = {}
    files["grid"] = plots.grid_heatmap(
        grid["cells"], out / "grid.png", title=f"{sol.kind}: mean {hl['symbol']} over {over}", label=label
    )
    if ref is not None and ref["summary"].get("bounded"):  # a reference grid made with --bounded
        files["grid_reference"] = plots.grid_heatmap(
            ref["cells"],
            out / "grid_reference.png",
            label=label,
            title=f"orbit collocation, --bounded: mean {hl['symbol']}",
        )
    if any(c.get(hl["column"]) is not None for c in grid["cells"]):
        files["histogram"] = plots.histogram(grid["cells"], out / "histogram.png", label=label, horizon=over)
    showcase = _showcase(grid, hl)
    if showcase:
        tr = traces(sol, showcase, cfg.sim, cfg.lqr, cfg.stabilizer, error=hl["name"])
        for k, (a, om) in enumerate(showcase):
            files[f"trace_{a}_{om}"] = plots.trace(
                tr, k, out / f"trace_w1_{a}_Omega_{om}.png", title=f"(w1(0), Omega) = ({a}, {om})", label=label
            )
    if showcase and cfg.estimator.enabled:  # Omega unknown
        from ..symbolic.generated import error_names
        from .grid.estimated import traces as estimator_traces

        names = error_names(sol.gen.meta)
        et = estimator_traces(
            sol,
            showcase,
            cfg.sim,
            cfg.lqr,
            cfg.stabilizer,
            cfg.estimator,
            error=names.index(hl["name"]) if hl["name"] in names else None,
        )
        for k, (a, om) in enumerate(showcase):
            files[f"estimate_{a}_{om}"] = plots.estimator_trace(
                et,
                k,
                out / f"estimate_w1_{a}_Omega_{om}.png",
                title=f"Omega unknown: (w1(0), Omega) = ({a}, {om})",
                label=label,
            )
    omega = _figure_omega(sol, grid, hl)
    maps = learned_maps(sol, _maps_w1(sol, grid, hl), omega)
    files["maps"] = plots.maps(maps, out / "learned_maps.png")
    radius = sol.region().radius or max(c["w1"] for c in grid["cells"])
    files["landscape"] = plots.landscape(loss_landscape(sol, omega, radius), out / "loss_landscape.png")
    table = error_map_table(sol)
    if table is not None:
        files["error_map"] = plots.error_map_heatmap(
            table, out / "error_map.png", title=f"{sol.gen.name} PINN: error map vs orbit collocation"
        )
    text = {
        "cells": "w1(0) x Omega",
        "maps": f"Learned maps along orbits starting at w1(0) = {', '.join(f'{a:g}' for a in maps['w1s'])}, "
        f"Omega = {omega:g}.",
        "landscape": f"Residual norm of the Solution over (w1, w2) at Omega = {omega:g}.",
    }
    return files, table, text


def _draw_axes_table(grid, sol, out: Path, hl: dict, label: dict):
    """The figures of an [axes] grid (a model of several tones, or of a family): the heat map over
    its first two varying axes (the worst over any further one), the histogram, the traces and the
    learned maps along the runs of its median and worst cells, the error map's table (a torus map's
    reduced to two axes; no loss landscape: no one (w1, w2) plane holds a torus)."""
    from . import plots

    cfg: GridConfig = grid["grid"]
    T = cfg.sim.T
    over = _horizon(cfg, sol.gen)
    meta = sol.gen.meta
    x, y, others = _heatmap_axes(grid)
    col = hl["column"]
    title = f"{sol.kind}: mean {hl['symbol']} over {over}" + (f" (worst over {', '.join(others)})" if others else "")
    files = {
        "grid": plots.grid_heatmap(
            heatmap_cells(grid["cells"], x, y, col),
            out / "grid.png",
            title=title,
            label=label,
            x="x",
            y="y",
            x_label=x,
            y_label=y,
        )
    }
    if any(c.get(col) is not None for c in grid["cells"]):
        files["histogram"] = plots.histogram(grid["cells"], out / "histogram.png", label=label, horizon=over)
    varying = list(grid["summary"].get("axes") or [])
    show = _median_and_worst(grid, hl)
    labels = []
    if show:
        w0 = np.array([[c[n] for n in meta["exo_states"]] for c in show])
        mu = np.array([[c[n] for n in meta["exo_params"]] for c in show])
        plant_mu = plant_members(show, meta["exo_params"], mu)
        tr = traces_at(sol, w0, mu, cfg.sim, cfg.lqr, cfg.stabilizer, error=hl["name"], plant_mu=plant_mu)
        for k, c in enumerate(show):
            name = "_".join(f"{n}_{c[n]:g}" for n in varying) or str(k)
            labels.append(_cell_text(c, varying or meta["exo_params"]))
            files[f"trace_{name}"] = plots.trace(
                tr,
                k,
                out / f"trace_{name}.png",
                title=f"({_cell_text(c, meta['exo_states'] + meta['exo_params'])})",
                label=label,
            )
        files["maps"] = plots.maps(maps_along(sol, w0, mu, labels, T=T), out / "learned_maps.png")
    table = torus_map_table(sol) if not sol.gen.one_tone else error_map_table(sol)
    if table is not None:
        what = "torus error map vs torus collocation" if "row_name" in table else "error map vs orbit collocation"
        files["error_map"] = plots.error_map_heatmap(table, out / "error_map.png", title=f"{sol.gen.name} PINN: {what}")
    text = {
        "cells": " x ".join(varying or ["one cell"])
        + (
            f"; {_cell_text(grid['cells'][0], [n for n in grid['summary']['columns'] if n not in varying])}"
            if grid["cells"]
            else ""
        ),
        "maps": f"Learned maps along the runs of the median and worst cells ({'; '.join(labels)}).",
    }
    return files, table, text
