"""The error map in the grid and the report (issue 10, item 4).

A small PINN of the pendulum is trained once (a few seconds; its error map is far above the
default tolerance, which is what the bookkeeping needs). The grid's per-cell error estimate is
checked against the Solution's own ``error_estimate`` on each cell's orbit, computed here
independently, and the cells above tol or unknown are counted as outside the validated region.
The report's error-map section is checked against the numbers stored in solution.json.
"""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from regsym.cli.main import main
from regsym.closed_loop.grid.config import load_grid_config
from regsym.closed_loop.grid.run import run_grid
from regsym.solution.loader import load_solution
from regsym.solution.protocol import Region, Solution

TRAIN = {
    "network.hidden": [8],
    "sampling.n_samples": 200,
    "optim.epochs": 2,
    "optim.lm_iterations": 20,
    "optim.lm_polish_iterations": 0,
    "validation.n_radius": 2,
    "validation.n_mu": 2,
}
# w1 = 2.0 lies beyond the pendulum's domain radius 1.5: off the map, its estimate is unknown
GRID_TOML = "[w1]\nstart = 0.5\nstop = 2.0\nstep = 0.5\n[Omega]\nstart = 0.5\nstop = 1.0\nstep = 0.5\n[sim]\nT = 1.0\n"


@pytest.fixture(scope="module")
def pinn(gen, tmp_path_factory):
    from seeded import seeded_train

    from regsym.solution.pinn.config import load_config

    folder = tmp_path_factory.mktemp("pinn") / "pinn"
    extra = {"optim.method": "mlp"}  # a plain network, not features
    seeded_train(gen("pendulum"), load_config(None, **TRAIN, **extra), out=folder)
    return folder


@pytest.fixture(scope="module")
def grid_cfg(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "grid.toml"
    path.write_text(GRID_TOML)
    return path


@pytest.fixture(scope="module")
def grid_dir(pinn, grid_cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("grid") / "grid"
    # the tiny PINN's network is above tol everywhere and w1 = 2.0 is off its domain: simulated only
    # on request (its network's values: the refined ones would be valid)
    argv = ["grid", str(pinn), "--config", str(grid_cfg), "--allow-invalid", "--output", "network", "--out", str(out)]
    assert main(argv) == 0
    return out


def _metrics(pinn):
    return json.loads((pinn / "solution.json").read_text())["metrics"]


def _expected_estimate(sol, w1, omega):
    """The Solution's estimate on the circle |w| = w1 (a cell's orbit): max over 37 phases,
    None where it is unknown at any of them."""
    th = np.linspace(0.1, 2 * np.pi + 0.1, 37)
    w = np.column_stack([w1 * np.cos(th), w1 * np.sin(th)])
    mu = np.full((len(th), 1), omega)
    est = sol.error_estimate(w, mu)
    return (float(est.max()) if np.all(np.isfinite(est)) else None), bool(np.all(sol.valid(w, mu)))


def _outside(estimates, tol):
    return sum(1 for e in estimates if e is None or e > tol)


def test_grid_cells_record_the_solutions_error_estimate(pinn, grid_dir):
    sol = load_solution(pinn)
    cells = json.loads((grid_dir / "cells.json").read_text())
    rows = list(csv.DictReader((grid_dir / "cells.csv").read_text().splitlines()))
    assert len(cells) == len(rows) == 8
    seen = []
    for c, row in zip(cells, rows):
        est, valid = _expected_estimate(sol, c["w1"], c["Omega"])
        seen.append(est)
        if est is None:
            assert c["error_estimate"] is None and row["error_estimate"] == ""
        else:
            assert c["error_estimate"] == pytest.approx(est, rel=1e-12)
            assert float(row["error_estimate"]) == pytest.approx(est, rel=1e-12)
        assert c["valid"] is valid and row["valid"] == str(valid)
    assert [c["error_estimate"] is None for c in cells] == [c["w1"] > 1.5 for c in cells]
    tol = _metrics(pinn)["validation"]["tol"]
    vr = json.loads((grid_dir / "summary.json").read_text())["validated_region"]
    assert vr["tol"] == tol and vr["cells"] == 8
    assert vr["unknown"] == sum(e is None for e in seen) == 2
    assert vr["above_tol"] == sum(e is not None and e > tol for e in seen)
    assert vr["outside_validated"] == _outside(seen, tol) == vr["above_tol"] + vr["unknown"]
    assert vr["worst"] == pytest.approx(max(e for e in seen if e is not None), rel=1e-12)


def test_cells_above_tol_are_outside_the_validated_region(pinn, grid_cfg):
    """With tol between the cells' estimates, exactly the cells above it (and the unknown ones)
    are counted outside, and marked not valid."""
    sol = load_solution(pinn)
    cfg = load_grid_config(grid_cfg)
    cfg = replace(cfg, sim=replace(cfg.sim, T=0.1))
    pts = [(a, om) for om in (0.5, 1.0) for a in (0.5, 1.0, 1.5, 2.0)]
    seen = [_expected_estimate(sol, a, om)[0] for a, om in pts]
    finite = sorted({e for e in seen if e is not None})
    assert len(finite) >= 2, "the map should give the cells different estimates"
    sol.tol = finite[0]  # the smallest cells are within, the others above
    res = run_grid(sol.gen, sol, cfg)
    vr = res["summary"]["validated_region"]
    n_above = sum(e is not None and e > finite[0] for e in seen)
    assert 0 < n_above < len(seen) - 2
    assert vr["tol"] == finite[0] and vr["above_tol"] == n_above and vr["unknown"] == 2
    assert vr["outside_validated"] == _outside(seen, finite[0])
    for c, e in zip(res["cells"], seen):
        assert (c["w1"], c["Omega"]) in pts
        assert c["valid"] is (e is not None and e <= finite[0])
    assert vr["not_valid"] == vr["outside_validated"]


class Exact(Solution):
    """The pendulum's closed-form steady state: a Solution without an error estimate."""

    kind = "closed-form"

    def tensor_jet(self, w, mu):
        P = {"g": 9.81, "l": 0.5, "M": 1.2, "b": 0.3}
        w1, w2, om = w[:, 0], w[:, 1], mu[:, 0]
        ml2 = P["M"] * P["l"] ** 2
        u = ml2 * (-(om**2) * w1 + P["g"] / P["l"] * torch.sin(w1)) + P["b"] * om * w2
        return (
            torch.stack([w1, om * w2, u], dim=1),
            torch.stack([om * w2, -(om**2) * w1, 0 * u], dim=1),
            torch.stack([-(om**2) * w1, -(om**3) * w2, 0 * u], dim=1),
        )

    def region(self):  # any w, the Omega range the model declares
        lo, hi = self.gen.meta["exo_param_ranges"]["Omega"]
        return Region(None, False, np.array([float(lo)]), np.array([float(hi)]))

    def valid(self, w, mu):
        return np.ones(len(w), dtype=bool)


def test_a_solution_without_an_estimate_gets_empty_values(gen, grid_cfg):
    from regsym.closed_loop.report import error_map_table

    sol = Exact(gen=gen("pendulum"), formulation="general", arrays={})
    cfg = load_grid_config(grid_cfg)
    cfg = replace(cfg, sim=replace(cfg.sim, T=0.1))
    res = run_grid(sol.gen, sol, cfg)
    assert all(c["error_estimate"] is None and c["valid"] is True for c in res["cells"])
    assert "validated_region" not in res["summary"]
    assert error_map_table(sol) is None


def test_report_shows_the_stored_error_map(pinn, grid_dir):
    assert main(["report", str(grid_dir)]) == 0
    rep = grid_dir / "report"
    text = (rep / "report.md").read_text()
    m = _metrics(pinn)
    emap, v = m["error_map"], m["validation"]
    tol = v["tol"]
    assert "## Error map of the PINN" in text
    assert f"status **{v['status']}**, tol = {tol:g}" in text
    assert f"{v['nodes_within_tol']} of the {v['nodes_with_reference']} nodes" in text

    def cell(x):
        if x is None:
            return "-"
        return f"**{x:.1e}**" if x > tol else f"{x:.1e}"

    for name, worst in v["worst_by_name"].items():
        assert f"| {name} | {cell(worst)} |" in text
    assert "| r | " + " | ".join(f"{x:g}" for x in emap["mu_axes"][0]) + " |" in text
    for r, row in zip(emap["radii"], emap["worst"]):
        assert f"| {r:g} | " + " | ".join(cell(x) for x in row) + " |" in text
    vr = json.loads((grid_dir / "summary.json").read_text())["validated_region"]
    assert f"{vr['outside_validated']} of {vr['cells']} ({vr['above_tol']} above tol, {vr['unknown']} unknown)" in text
    png = rep / "error_map.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 1000
    assert "](error_map.png)" in text
    assert not any(p.name.startswith(".report.draw.") for p in grid_dir.iterdir())


def test_error_map_table_marks_unknown_nodes_and_nodes_above_tol(pinn, tmp_path):
    """An in-memory map with one node without a reference and a tol between the others."""
    from regsym.closed_loop import plots
    from regsym.closed_loop.report import error_map_lines, error_map_table

    sol = load_solution(pinn)
    emap = sol.metrics["error_map"]
    emap["worst"][0][0] = None
    vals = sorted(x for row in emap["worst"] for x in row if x is not None)
    tol = (vals[0] + vals[1]) / 2
    sol.metrics["validation"]["tol"] = tol
    table = error_map_table(sol)
    assert table is not None
    lines = error_map_lines(table, None)
    body = [ln for ln in lines if ln.startswith(f"| {emap['radii'][0]:g} |")]
    assert body and body[0].split(" | ")[1] == "-"
    flat = " ".join(lines)
    assert f" {vals[0]:.1e} " in flat and f"**{vals[0]:.1e}**" not in flat
    assert all(f"**{x:.1e}**" in flat for x in vals[1:])
    path = plots.error_map_heatmap(table, tmp_path / "m.png", title="t")
    assert path.stat().st_size > 1000
