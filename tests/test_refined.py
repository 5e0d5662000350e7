"""The refined steady state (regsym.solution.orbit_check's refinement, a PINN's ``output`` "refined"):
Newton from a Solution on its orbit to the collocation's solution, against independent truths (the
pendulum's closed form, orbit collocation solved by itself, the closed loop on the orbit Solution's
feedforward)."""

import json

import numpy as np
import pytest
import torch
from references import pendulum

from regsym.closed_loop.grid.config import GridConfig, OmegaAxis, Sim, W1Axis
from regsym.closed_loop.grid.run import run_grid
from regsym.solution.accuracy import orbit_error
from regsym.solution.baseline.orbit import OrbitSolution, solve_orbit
from regsym.solution.orbit_check import check_orbit
from regsym.solution.protocol import reconstructed_from_jet, steady_state
from regsym.solution.steady import orbit_w

STAND_IN = {  # an error map that calls the network accurate everywhere: validity is then the check's
    "radii": [0.0, 1.5, 3.0, 4.5, 6.0],
    "mu_axes": [[0.25, 0.875, 1.5]],
    "worst": [[1e-6] * 3 for _ in range(5)],
    "safety": 2.0,
}


@pytest.fixture
def pinn(short_helicopter_pinn):
    """The session's short helicopter PINN with the stand-in map, its output and cache restored after."""
    sol = short_helicopter_pinn
    sol.metrics["error_map"] = STAND_IN
    try:
        yield sol
    finally:
        del sol.metrics["error_map"]
        sol.output, sol.estimator, sol._orbit_cache, sol._tol = "network", "orbit", None, None


def test_the_refinement_of_a_planted_error_is_the_pendulums_closed_form_between_the_nodes(gen):
    """The pendulum's orbit-collocation steady state with a planted error of 1e-3 in every unknown:
    the check's refinement, evaluated at phases between its nodes, is the closed form's steady
    state to 1e-11 (the planted error was 1e-3 there), and its estimated error bounds that."""
    g = gen("pendulum")
    r, om = 1.2, 0.9
    ref = solve_orbit(g, radius=r, mu={"Omega": om})
    X = ref.arrays["nodes"]
    theta = 2 * np.pi * np.arange(X.shape[1]) / X.shape[1]
    bump = 1e-3 * np.vstack([np.cos(3 * theta), np.sin(theta + 0.3), np.cos(2 * theta)])[: X.shape[0]]
    bad = OrbitSolution(gen=g, formulation=ref.formulation, arrays={**ref.arrays, "nodes": X + bump}, config=ref.config)
    check = check_orbit(bad, r, [om])
    assert check.refined is not None and check.reason == ""
    between = 2 * np.pi * (np.arange(50) + 0.37) / 50
    w, m = orbit_w(r, between), np.full((50, 1), om)
    pi, c = reconstructed_from_jet(bad, check.refined_jet(between), w, m)
    exact = pendulum(w, m)
    got = {"theta": pi[:, 0], "omega": pi[:, 1], "u_tau": c[:, 0]}
    planted = {n: v for n, v in steady_state(bad, w, m, validity=False).items() if n in exact}
    for n, v in exact.items():
        true = float(np.max(np.abs(got[n] - v) / np.maximum(1, np.abs(v))))
        assert true <= 1e-11, (n, true)
        assert float(np.max(np.abs(planted[n] - v))) > 1e-4, n  # the planted error reached every name
        assert true <= check.refined_errors[n] <= 1e-9, (n, true, check.refined_errors[n])


def test_the_refinement_of_a_sampled_plant_is_its_collocation_between_the_nodes(gen):
    """Discrete time (pendulum_sampled: d1 is sigma one step ahead, the interpolant shifted by the
    tone's angle): a planted error of 1e-3 in its orbit-collocation steady state (solved on its own,
    at its own node count) is refined back to that steady state within 1e-10 at phases between the
    nodes, with an estimate that bounds the difference."""
    g = gen("pendulum_sampled")
    r, om = 0.8, 0.6
    ref = solve_orbit(g, radius=r, mu={"Omega": om})
    X = ref.arrays["nodes"]
    theta = 2 * np.pi * np.arange(X.shape[1]) / X.shape[1]
    bump = 1e-3 * np.vstack([np.cos(2 * theta + 0.2), np.sin(theta), np.cos(3 * theta)])[: X.shape[0]]
    bad = OrbitSolution(gen=g, formulation=ref.formulation, arrays={**ref.arrays, "nodes": X + bump}, config=ref.config)
    check = check_orbit(bad, r, [om])
    assert check.refined is not None and check.discrete
    between = 2 * np.pi * (np.arange(40) + 0.41) / 40
    w, m = orbit_w(r, between), np.full((40, 1), om)
    pi, c = reconstructed_from_jet(bad, check.refined_jet(between), w, m)
    truth = steady_state(ref, w, m, validity=False)
    planted = steady_state(bad, w, m, validity=False)
    names = list(g.meta["states"]) + list(g.meta["inputs"])
    got = dict(zip(names, np.concatenate([pi, c], axis=1).T))
    for n in names:
        diff = float(np.max(np.abs(got[n] - truth[n]) / np.maximum(1, np.abs(truth[n]))))
        assert diff <= 1e-10 and diff <= check.refined_errors[n], (n, diff, check.refined_errors[n])
        assert float(np.max(np.abs(planted[n] - truth[n]))) > 1e-5, n  # the planted error reached it


def test_a_refined_pinn_is_orbit_collocation_where_its_network_is_not(pinn):
    """The short (inaccurate) helicopter PINN at three cells: its network's error against orbit
    collocation (96 phases, solved on its own) is above 1e-5; refined, every state and input is
    within 1e-9, its estimate bounds that error and lies within tol, and the points are valid; the
    network's own jet is the same whatever the output, and the torch jet is the NumPy one."""
    pts = [(0.5, 0.5), (1.5, 1.0), (3.0, 0.75)]
    for r, om in pts:
        pinn.output = "network"
        net = orbit_error(pinn, r, [om], 96)["worst"]
        pinn.output = "refined"
        refined = orbit_error(pinn, r, [om], 96)["worst"]
        assert net > 1e-5 and refined < 1e-9, (r, om, net, refined)
        w, mu = orbit_w(r, np.linspace(0, 2 * np.pi, 7)[:-1]), np.full((6, 1), om)
        est = pinn.error_estimate(w, mu)
        assert np.all(refined <= est) and np.all(est <= 1e-8), (r, om, refined, est)
        assert pinn.valid(w, mu).all()
        # with an orbit the check cannot refine in the same batch (beyond the band): its rows are
        # the network's, the others the refined ones, alike by torch and NumPy
        wb, mb = np.vstack([w, orbit_w(6.0, np.array([0.3]))]), np.vstack([mu, [[1.45]]])
        s_num = pinn.numpy_jet(wb, mb)[0]
        s_torch = pinn.tensor_jet(torch.as_tensor(wb), torch.as_tensor(mb))[0].numpy()
        net_torch = pinn.network_tensor_jet(torch.as_tensor(wb), torch.as_tensor(mb))[0].numpy()
        assert np.allclose(s_torch, s_num, rtol=0, atol=1e-13)
        assert np.allclose(s_num[-1], net_torch[-1], rtol=0, atol=1e-12)  # not refined: the network
        assert np.allclose(pinn.network_jet(wb, mb)[0], net_torch, rtol=0, atol=1e-12)  # whatever the output
        assert float(np.max(np.abs(net_torch[:-1] - s_num[:-1]))) > 1e-6  # refined is not the network


def test_just_beyond_the_trained_disc_values_are_refined_but_not_valid(pinn):
    """A point 1e-4 of the radius past the trained disc (where a closed loop's RK4 stages on its edge
    step): the refined values are orbit collocation's there (within 1e-9), and not valid."""
    R = float(pinn.arrays["radius"])
    r, om = R * (1 + 1e-4), 0.5
    pinn.output = "refined"
    w, mu = orbit_w(r, np.linspace(0, 2 * np.pi, 5)[:-1]), np.full((4, 1), om)
    assert not pinn.valid(w, mu).any() and not pinn.in_domain(w, mu).any()
    assert orbit_error(pinn, r, [om], 96)["worst"] < 1e-9
    pinn.output = "network"
    assert orbit_error(pinn, r, [om], 96)["worst"] > 1e-5


def test_where_no_steady_state_exists_the_refined_output_is_the_networks_and_not_valid(pinn):
    """Beyond the singular band (r Omega^2 / g > 1) Newton from the network does not contract: there
    is no refinement, the refined output gives the network's values, and they are not valid."""
    w, mu = orbit_w(6.0, np.array([0.0, 1.0])), np.full((2, 1), 1.45)
    pinn.output = "refined"
    assert pinn.orbit_checks(w, mu)[0].refined is None
    assert np.array_equal(pinn.numpy_jet(w, mu)[0], pinn.network_jet(w, mu)[0])
    assert not pinn.valid(w, mu).any()


def test_the_closed_loop_on_the_refined_pinn_is_the_closed_loop_on_orbit_collocation(pinn):
    """A grid of four cells simulated with the refined PINN's feedforward and with orbit
    collocation's (reference "orbit", each cell's orbit Solution solved on its own): their errors
    agree to 1e-10, where the network's own differ by more than 1e-7."""
    cfg = GridConfig(
        w1=W1Axis(start=1.5, stop=4.5, step=3.0), Omega=OmegaAxis(start=0.5, stop=1.25, step=0.75), sim=Sim(T=2.0)
    )
    runs = {}
    with torch.no_grad():
        for output in ("network", "refined"):
            pinn.output = output
            runs[output] = run_grid(pinn.gen, pinn, cfg)
        runs["orbit"] = run_grid(pinn.gen, pinn, cfg, reference="orbit")
    assert runs["refined"]["summary"]["solution_output"] == "refined"
    assert runs["refined"]["summary"]["feedforward"]["rows_direct"] == 0
    compared = 0
    for net, ref, orb in zip(runs["network"]["cells"], runs["refined"]["cells"], runs["orbit"]["cells"]):
        if orb.get("mean_abs_ez") is None:
            continue
        for k in ("mean_abs_ex", "mean_abs_ey", "mean_abs_ez", "max_abs_ez"):
            assert abs(ref[k] - orb[k]) <= 1e-10, (k, ref[k], orb[k])
        compared += abs(net["mean_abs_ez"] - orb["mean_abs_ez"]) > 1e-7
    assert compared >= 2


def test_a_report_draws_the_values_its_grid_simulated(pinn, tmp_path, monkeypatch):
    """`regsym report` of a grid of the refined output draws the refined values (its summary records
    them), of a grid of the network's the network's."""
    import regsym.closed_loop.report as report
    from regsym.cli.common import write_results
    from regsym.closed_loop.grid.output import grid_files

    folder = pinn.save(tmp_path / "pinn")
    cfg = GridConfig(
        w1=W1Axis(start=1.5, stop=1.5, step=1.0), Omega=OmegaAxis(start=0.5, stop=0.5, step=1.0), sim=Sim(T=0.5)
    )
    drawn = []
    monkeypatch.setattr(report, "_draw", lambda grid, sol, ref, out: drawn.append(sol.output) or "")
    for output in ("refined", "network"):
        pinn.output = output
        with torch.no_grad():
            result = run_grid(pinn.gen, pinn, cfg)
        write_results(tmp_path / output, grid_files(result, cfg, str(folder), None, False))
        report.make_report(tmp_path / output)
    assert drawn == ["refined", "network"]


def test_eval_output_option(pinn, tmp_path, capsys):
    """`regsym eval --output network` prints the network's values, the default the refined ones (the
    JSON names which; tol 1: valid either way); a refined output by the map alone, and --output for
    a kind that is not a PINN, are refused with the flag named."""
    import regsym.cli.main as cli

    pinn.save(tmp_path / "pinn")
    (tmp_path / "p.csv").write_text("w1,w2,Omega\n1.5,0,1.0\n")
    w, mu = np.array([[1.5, 0.0]]), np.array([[1.0]])
    argv = ["eval", str(tmp_path / "pinn"), "--points", str(tmp_path / "p.csv"), "--json", "--tol", "1"]
    got = {}
    for extra in ([], ["--output", "network"]):
        assert cli.main([*argv, *extra]) == 0
        out = json.loads(capsys.readouterr().out)
        got[out["output"]] = out["points"][0]["u_TT"]
    pinn.output = "refined"
    assert got["refined"] == pytest.approx(float(steady_state(pinn, w, mu)["u_TT"][0]), rel=1e-12)
    pinn.output = "network"
    assert got["network"] == pytest.approx(float(steady_state(pinn, w, mu)["u_TT"][0]), rel=1e-12)
    assert got["network"] != got["refined"]
    assert cli.main([*argv, "--output", "refined", "--estimator", "map"]) == 2
    assert "--output" in capsys.readouterr().err
    orbit = solve_orbit(pinn.gen, radius=1.5, mu={"Omega": 1.0})
    orbit.save(tmp_path / "orbit")
    assert cli.main(["eval", str(tmp_path / "orbit"), "--points", str(tmp_path / "p.csv"), "--output", "network"]) == 2
    assert "a PINN's choice" in capsys.readouterr().err
