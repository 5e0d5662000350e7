"""Ipopt on the collocation systems (regsym.solution.baseline.nlp) against Newton, a closed form and the
plant integrated in time; the bounded periodic trajectory (regsym.solution.baseline.bounded)."""

import json
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from references import reference, underactuated_family
from scipy.integrate import solve_ivp

from regsym.errors import InputError, NumericalError
from regsym.solution.baseline.bounded import solve_bounded
from regsym.solution.baseline.disc import solve_disc
from regsym.solution.baseline.nlp import ipopt, solve_collocation
from regsym.solution.baseline.orbit import _Collocation, solve_orbit
from regsym.solution.loader import load_solution
from regsym.solution.protocol import steady_state


def circle(r, n=101, phase=0.1):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    return np.column_stack([r * np.cos(th), -r * np.sin(th)])


def test_helicopter_orbit_by_ipopt_from_the_cli_agrees_with_newton(gen, tmp_path):
    g = gen("helicopter")
    R, om = 2.25, 0.75
    out = tmp_path / "ipopt"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "regsym",
            "baseline",
            "helicopter",
            "--method",
            "orbit",
            "--solver",
            "ipopt",
            "--radius",
            str(R),
            "--set",
            f"Omega={om}",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["ipopt"]["return_status"] == ["Solve_Succeeded"]
    sol = load_solution(out)
    assert sol.config["solver"] == "ipopt" and sol.metrics["ipopt"]["solves"] >= 1
    newton = solve_orbit(g, radius=R, mu={"Omega": om})
    w, mu = circle(R), np.full((101, 1), om)
    a, b = steady_state(sol, w, mu), steady_state(newton, w, mu)
    for name in g.meta["states"] + g.meta["inputs"]:
        assert np.abs(a[name] - b[name]).max() < 1e-10, name


def test_pendulum_orbit_and_disc_by_ipopt_match_newton_and_the_closed_form(gen):
    g = gen("pendulum")
    om, r = 0.8, 1.2
    w, mu = circle(r), np.full((101, 1), om)
    p = {"g": 9.81, "l": 0.5, "M": 1.2, "b": 0.3}
    u = p["M"] * p["l"] ** 2 * (-(om**2) * w[:, 0] + p["g"] / p["l"] * np.sin(w[:, 0])) + p["b"] * om * w[:, 1]
    exact = np.column_stack([w[:, 0], om * w[:, 1], u])
    by_ipopt = solve_orbit(g, radius=r, mu={"Omega": om}, solver="ipopt")
    by_newton = solve_orbit(g, radius=r, mu={"Omega": om})
    assert np.abs(by_ipopt.jet(w, mu)[0] - by_newton.jet(w, mu)[0]).max() < 1e-10
    assert np.abs(by_ipopt.jet(w, mu)[0] - exact).max() < 1e-9
    disc = solve_disc(g, radius=1.5, mu={"Omega": om}, solver="ipopt")
    assert disc.metrics["ipopt"]["return_status"] == ["Solve_Succeeded"]
    assert np.abs(disc.jet(w, mu)[0] - exact).max() < 1e-9


def test_a_status_other_than_success_is_refused_with_the_status():
    x = ca.MX.sym("x")
    with pytest.raises(NumericalError, match="Infeasible_Problem_Detected"):
        ipopt(x, ca.MX(0), x**2 + 1, np.array([1.0]), what="x^2 + 1 = 0")
    with pytest.raises(NumericalError, match="Maximum_Iterations_Exceeded"):
        ipopt(x, (x - 3) ** 4, ca.MX.zeros(0), np.array([0.0]), lbg=[], ubg=[], options={"ipopt.max_iter": 1})


def test_unknown_solver_and_ipopt_for_taylor_are_input_errors(gen, tmp_path):
    with pytest.raises(InputError, match="^solver: lbfgs: unknown solver"):
        solve_orbit(gen("pendulum"), radius=1.0, mu={"Omega": 0.8}, solver="lbfgs")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "regsym",
            "baseline",
            "pendulum",
            "--method",
            "taylor",
            "--solver",
            "ipopt",
            "--set",
            "Omega=0.8",
            "--out",
            str(tmp_path / "t"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--solver" in proc.stderr


PEND = {"g": 9.81, "l": 0.5, "M": 1.2, "b": 0.3}


def _pendulum_rhs(sol, R, om):
    """The pendulum's own equations (written here, not regsym's) under u = c(w(t)) of ``sol``."""
    mu = np.array([[om]])

    def rhs(t, x):
        w = np.array([[R * np.cos(om * t), -R * np.sin(om * t)]])
        u = steady_state(sol, w, mu)["u_tau"][0]
        return [
            x[1],
            -(PEND["g"] / PEND["l"]) * np.sin(x[0])
            - PEND["b"] / (PEND["M"] * PEND["l"] ** 2) * x[1]
            + u / (PEND["M"] * PEND["l"] ** 2),
        ]

    return rhs


def test_bounded_trajectory_is_exact_regulation_where_the_bounds_do_not_bind(gen):
    g = gen("pendulum")
    om, r = 0.8, 1.2
    sol = solve_bounded(g, radius=r, mu={"Omega": om}, weight=0.0, smooth=0.0, n_harmonics=8)
    w, mu = circle(r), np.full((101, 1), om)
    u = (
        PEND["M"] * PEND["l"] ** 2 * (-(om**2) * w[:, 0] + PEND["g"] / PEND["l"] * np.sin(w[:, 0]))
        + PEND["b"] * om * w[:, 1]
    )
    ss = steady_state(sol, w, mu)
    assert np.abs(ss["theta"] - w[:, 0]).max() < 1e-8 and np.abs(ss["u_tau"] - u).max() < 1e-7
    assert sol.metrics["achievable_error"]["rms"] < 1e-8


def test_bounded_trajectory_within_tight_bounds_is_a_periodic_solution_of_the_plant(gen, tmp_path):
    g = gen("pendulum")
    om, r, cap = 1.5, 1.5, 3.0  # the exact steady state needs |u| up to about 4.9
    sol = solve_bounded(g, radius=r, mu={"Omega": om}, domain={"u_tau": (-cap, cap)})
    sol.save(tmp_path / "b")
    sol = load_solution(tmp_path / "b")
    assert sol.kind == "bounded" and "not a solution of the regulator equations" in sol.metrics["note"]
    w, mu = circle(r, 400), np.full((400, 1), om)
    ss = steady_state(sol, w, mu)
    assert ss["feasible"].all() and np.abs(ss["u_tau"]).max() <= cap
    assert np.abs(ss["u_tau"]).max() > 0.99 * cap * (1 - sol.config["margin"])  # the bound binds
    # one period of the pendulum's own equations from x(0) = pi(w(0)) follows pi and returns
    T = 2 * np.pi / om
    x0 = [float(steady_state(sol, [[r, 0.0]], [[om]])[n][0]) for n in ("theta", "omega")]
    run = solve_ivp(_pendulum_rhs(sol, r, om), (0, T), x0, rtol=1e-10, atol=1e-12, dense_output=True, method="DOP853")
    t = np.linspace(0, T, 50)
    wt = np.column_stack([r * np.cos(om * t), -r * np.sin(om * t)])
    pi_t = steady_state(sol, wt, np.full((50, 1), om))["theta"]
    assert np.abs(run.sol(t)[0] - pi_t).max() < 1e-3
    # its error is what it says, and smaller than that of the exact input clipped to the bounds
    err = run.sol(t)[0] - wt[:, 0]
    assert abs(np.sqrt(np.mean(err[:-1] ** 2)) - sol.metrics["achievable_error"]["rms"]) < 2e-3
    assert sol.metrics["achievable_error"]["rms"] > 1e-3


def test_min_norm_member_of_the_underactuated_family_equals_the_analytical_one(gen):
    """psi is fixed only up to a constant on each orbit; min-norm by Ipopt (no Newton screen: the
    NLP alone, from a member shifted by 0.4) and through solve_orbit, against the closed form
    of tests/references.py (zero mean of psi on the circle)."""
    g = gen("underactuated")
    R, om, M = 0.6, 0.5, 33
    names = g.formulation("general")["sigma_vars"]
    th = 2 * np.pi * np.arange(M) / M
    wn = np.column_stack([R * np.cos(th), -R * np.sin(th)])
    mun = np.full((M, 1), om)
    ref = reference("underactuated", wn, mun)
    shifted = underactuated_family(wn, mun, C=lambda r2: 0.4 + 0 * r2)
    coll = _Collocation(g, "general", M, R, om, np.array([om]))
    x0 = np.array([shifted[n] for n in names])  # [K, M], a member of the family
    assert np.abs(coll.fun(x0.ravel(order="F"))).max() < 1e-12  # (it is one: the rows vanish)
    x, info = solve_collocation(coll, x0.ravel(order="F"), 1e-13, "min-norm")
    X = x.reshape(x0.shape, order="F")
    assert info["return_status"] == "Solve_Succeeded" and info["dropped_rows"] == 1
    for k, n in enumerate(names):
        assert np.abs(X[k] - ref[n]).max() < 1e-8, n
    sol = solve_orbit(g, radius=R, mu={"Omega": om}, solver="ipopt", objective="min-norm")
    w, mu = circle(R), np.full((101, 1), om)
    ss, exact = steady_state(sol, w, mu), reference("underactuated", w, mu)
    for n in names:
        assert np.abs(ss[n] - exact[n]).max() < 1e-8, n


def test_grid_cells_without_a_steady_state_get_the_bounded_trajectory_simulated(gen):
    """The plumbing of grid --bounded on one pendulum cell marked infeasible: the closed loop
    (RK4 of the plant over one period, from the trajectory) gives the mean |e| that the
    trajectory promises (its regularisers, not the bounds, make it nonzero here); the feasible
    cell is left as it was."""
    from regsym.closed_loop.grid.bounded import fill_bounded_cells
    from regsym.closed_loop.grid.config import GridConfig, Sim

    g = gen("pendulum")
    cfg = GridConfig(sim=Sim(T=round(2 * np.pi / 0.8, 2)))
    base = {"diverged": False, "mean_abs_e1": None, "max_abs_e1": None, "t_end": None, "reason": ""}
    result = {
        "cells": [
            {"w1": 1.2, "Omega": 0.8, "feasible": False, **base},
            {"w1": 0.5, "Omega": 0.8, "feasible": True, **base, "mean_abs_e1": 1e-14},
        ],
        "summary": {"error": "e1", "column": "mean_abs_e1", "error_names": ["e1"]},
    }
    out = fill_bounded_cells(g, result, cfg)
    a, b = out["cells"]
    assert a["bounded"] and not b["bounded"] and b["mean_abs_e1"] == 1e-14
    assert not a["diverged"] and 0 < a["achievable_e1"] < 1e-2
    assert abs(a["mean_abs_e1"] - a["achievable_e1"]) < 0.05 * a["achievable_e1"]
    assert out["summary"]["bounded"]["finite_error"] == 1 and out["summary"]["bounded"]["infeasible_cells"] == 1
