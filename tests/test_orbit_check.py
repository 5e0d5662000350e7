"""The orbit check (regsym.solution.orbit_check): a Solution's error measured by one Newton step of
orbit collocation from it, against independent truths; and the resonances it exists for."""

import numpy as np
from references import pendulum
from scipy.linalg import eig

from regsym.solution.accuracy import orbit_error
from regsym.solution.baseline.orbit import OrbitSolution, solve_orbit
from regsym.solution.orbit_check import NODES, check_orbit
from regsym.solution.pinn.row_sensitivity import zero_dynamics
from regsym.solution.pinn.solution import ORBIT_SAFETY
from regsym.solution.protocol import steady_state
from regsym.solution.steady import orbit_w, trim


def _with_nodes(sol: OrbitSolution, X: np.ndarray) -> OrbitSolution:
    """The orbit Solution ``sol`` with its nodes replaced by X (the same orbit, mu and config)."""
    return OrbitSolution(gen=sol.gen, formulation=sol.formulation, arrays={**sol.arrays, "nodes": X}, config=sol.config)


def _check_phases(r: float, om: float):
    w = orbit_w(r, 2 * np.pi * np.arange(NODES) / NODES)
    return w, np.full((NODES, 1), om)


def test_the_check_measures_a_planted_error_against_the_pendulums_closed_form(gen):
    """An orbit-collocation steady state of the pendulum with a planted error in each of its unknowns
    (a third, a second and a first harmonic of size eps): the check's error of every state and input is the one
    the closed form gives, to first order in eps; unperturbed, it is round-off."""
    g = gen("pendulum")
    r, om = 1.2, 0.9
    ref = solve_orbit(g, radius=r, mu={"Omega": om})
    X = ref.arrays["nodes"]
    theta = 2 * np.pi * np.arange(X.shape[1]) / X.shape[1]
    w, m = _check_phases(r, om)
    exact = pendulum(w, m)
    assert check_orbit(ref, r, [om]).worst < 1e-10
    for eps in (1e-6, 1e-4):
        bump = np.zeros_like(X)
        bump[0] = eps * np.cos(3 * theta)
        bump[1] = eps * np.cos(2 * theta + 0.4)
        bump[2] = eps * np.sin(theta)
        bad = _with_nodes(ref, X + bump)
        ss = steady_state(bad, w, m)
        true = {n: float(np.max(np.abs(ss[n] - v) / np.maximum(1, np.abs(v)))) for n, v in exact.items()}
        check = check_orbit(bad, r, [om])
        assert check.reason == "" and check.contraction < 1e-3
        for n, e in true.items():
            assert e > 0.1 * eps, n  # every name is perturbed: the planted error reaches it
            assert abs(check.errors[n] - e) <= 0.02 * e + 1e-12, (n, check.errors[n], e)


def test_the_helicopters_zero_dynamics_are_its_transmission_zeros_and_undamped(gen):
    """The reduced rows' pencil zeros at the trim (regsym's zero dynamics) against an independent
    computation: the invariant zeros of the full 12-state plant, linearised by central differences
    of its generated dynamics about the same trim, with outputs (px, py, pz, psi) (the three errors
    and the yaw the reduction pins): the finite generalised eigenvalues of Rosenbrock's pencil.
    They agree, and lie on the imaginary axis (+-12.1i and +-16.5i): undamped modes."""
    g = gen("helicopter")
    meta = g.meta
    t = trim(g, None, meta["default"])
    x0 = np.array([t[n] for n in meta["states"]])
    u0 = np.array([t[n] for n in meta["inputs"]])
    w0, mu0 = np.zeros((1, 2)), np.array([[t["Omega"]]])

    def f(x, u):
        return np.asarray(g.numpy.dynamics(x[None], u[None], w0, mu0), dtype=float).reshape(-1)

    n, mi, h = len(x0), len(u0), 1e-6
    A = np.column_stack([(f(x0 + h * e, u0) - f(x0 - h * e, u0)) / (2 * h) for e in np.eye(n)])
    B = np.column_stack([(f(x0, u0 + h * e) - f(x0, u0 - h * e)) / (2 * h) for e in np.eye(mi)])
    C = np.zeros((4, n))
    for row, name in enumerate(["px", "py", "pz", "psi"]):
        C[row, meta["states"].index(name)] = 1.0
    P = np.block([[A, B], [C, np.zeros((4, mi))]])
    Q = np.block([[np.eye(n), np.zeros((n, mi))], [np.zeros((4, n + mi))]])
    z_all = np.asarray(eig(P, Q, right=False), dtype=complex)
    z_plant = z_all[np.isfinite(z_all) & (np.abs(z_all) < 1e6)]
    z_plant = z_plant[np.argsort(np.imag(z_plant))]
    z_rows = np.asarray(zero_dynamics(g, meta["default"]), dtype=complex)
    z_rows = z_rows[np.argsort(np.imag(z_rows))]
    assert len(z_rows) == len(z_plant) == 4
    assert np.allclose(z_rows, z_plant, rtol=1e-6, atol=1e-6)
    im = np.imag(z_rows)
    assert np.all(np.abs(np.real(z_rows)) < 1e-9 * np.abs(z_rows))  # undamped: two pairs +-i omega_0
    assert np.allclose(im, -im[::-1]) and 0 < im[2] < im[3]


def test_a_steady_state_without_its_resonant_harmonics_is_wrong_only_near_resonance_and_the_check_sees_it(gen):
    """On the helicopter's orbit r = 4 at Omega = 1.172, 14 Omega is near the undamped zero 16.46 (the
    operating point shifts it): the steady state's 13th to 15th harmonics are resonant. Orbit
    collocation's steady state with its harmonics from the 12th on removed (what an approximant
    smooth in Omega leaves out) is off by more than 1e-4 there, but not at Omega = 1.15, away from
    the resonance; the check's error is that one at both, to -2 % / +15 % (it adds the harmonics above
    M / 4 of its corrected steady state: conservative where the resonant harmonic is high)."""
    g = gen("helicopter")
    r = 4.0
    errors = {}
    for om in (1.172, 1.15):
        ref = solve_orbit(g, radius=r, mu={"Omega": om})
        X = ref.arrays["nodes"]
        M = X.shape[1]
        C = np.fft.fft(X, axis=1)
        k = np.fft.fftfreq(M, d=1.0 / M)
        C[:, np.abs(k) >= 12] = 0
        smooth = _with_nodes(ref, np.real(np.fft.ifft(C, axis=1)))
        w, m = _check_phases(r, om)
        a, b = steady_state(smooth, w, m), steady_state(ref, w, m)
        names = g.meta["states"] + g.meta["inputs"]
        true = max(float(np.max(np.abs(a[n] - b[n]) / np.maximum(1, np.abs(b[n])))) for n in names)
        check = check_orbit(smooth, r, [om])
        assert check.reason == ""
        assert 0.98 * true <= check.worst <= 1.15 * true  # above by the unresolved tail it adds
        errors[om] = true
    assert errors[1.172] > 1e-4 > 10 * errors[1.15]


def test_the_check_overrides_an_optimistic_map_and_its_estimate_bounds_the_error(short_helicopter_pinn):
    """A short, inaccurate helicopter PINN given a stand-in error map that calls it accurate
    everywhere (1e-6 at every node: a map wrong between or at its nodes, as the resonances make a
    real one): by the map alone (estimator "map") every point is valid; by the orbit check (the
    default) each point's estimate is ORBIT_SAFETY times the check's, above the error measured
    against orbit collocation on the same orbit (96 phases) and below twice the safety times it,
    and a point is valid exactly where that estimate is within tol, its reason naming the check
    where it is not. Without a map the network is valid nowhere, by either estimator."""
    sol = short_helicopter_pinn
    pts = [(0.5, 0.5), (1.5, 1.0), (3.0, 0.75)]
    w = np.array([[r, 0.0] for r, _ in pts])
    mu = np.array([[om] for _, om in pts])
    assert sol.error_map is None and sol.error_estimate(w, mu) is None and not sol.valid(w, mu).any()
    radii, oms = [0.0, 1.5, 3.0, 4.5, 6.0], [0.25, 0.875, 1.5]
    stand_in = {"radii": radii, "mu_axes": [oms], "worst": [[1e-6] * 3 for _ in radii], "safety": 2.0}
    sol.metrics["error_map"] = stand_in
    try:
        sol.estimator = "map"
        assert sol.valid(w, mu).all()
        sol.estimator = "orbit"
        est = sol.error_estimate(w, mu)
        for i, (r, om) in enumerate(pts):
            true = orbit_error(sol, r, [om])["worst"]
            assert true <= est[i] <= 2 * ORBIT_SAFETY * true, (r, om, true, est[i])
        sol.tol = float(np.median(est))
        assert np.array_equal(sol.valid(w, mu), est <= sol.tol) and 0 < sol.valid(w, mu).sum() < len(pts)
        reasons = sol.invalid_reason(w, mu)
        assert all(("the orbit check" in why) == (e > sol.tol) for why, e in zip(reasons, est))
    finally:
        del sol.metrics["error_map"]
        sol.estimator = "orbit"
        sol._tol = None


def test_the_check_does_not_trust_an_orbit_beyond_the_steady_states_existence(short_helicopter_pinn):
    """Beyond the helicopter's singular band (r Omega^2 / g > 1: the main rotor would have to pull
    down) no steady state exists; the network still gives numbers there, and the check refuses
    them with its reason instead of an estimate."""
    sol = short_helicopter_pinn
    check = check_orbit(sol, 6.0, [1.45])
    assert check.applies and check.reason and np.isnan(check.worst)  # not trusted, not a fallback
    assert "not finite" in check.reason or "does not contract" in check.reason


def test_eval_estimator_option_takes_the_check_or_the_map(short_helicopter_pinn, tmp_path, capsys):
    """`regsym eval --estimator map` reports the map's estimate (here a stand-in map's: 2 x its
    nodes' 1e-6), `--output network` the orbit check's of the network (ORBIT_SAFETY x check_orbit on
    the point's orbit, to round-off: the CLI's BLAS on one thread), the default the check's of its
    refinement."""
    import json

    import regsym.cli.main as cli

    sol = short_helicopter_pinn
    radii, oms = [0.0, 1.5, 3.0, 4.5, 6.0], [0.25, 0.875, 1.5]
    sol.metrics["error_map"] = {"radii": radii, "mu_axes": [oms], "worst": [[1e-6] * 3 for _ in radii], "safety": 2.0}
    try:
        sol.save(tmp_path / "pinn")
    finally:
        del sol.metrics["error_map"]
    (tmp_path / "p.csv").write_text("w1,w2,Omega\n1.5,0,1.0\n")
    got = {}
    for flags in (["--estimator", "map"], ["--output", "network"], []):
        argv = ["eval", str(tmp_path / "pinn"), "--points", str(tmp_path / "p.csv"), "--json", "--tol", "1"]
        assert cli.main([*argv, *flags]) == 0
        got[" ".join(flags)] = json.loads(capsys.readouterr().out)["points"][0]["error_estimate"]
    assert got["--estimator map"] == 2e-6
    check = check_orbit(sol, 1.5, [1.0])
    assert abs(got["--output network"] - ORBIT_SAFETY * check.worst) <= 1e-9 * got["--output network"]
    assert abs(got[""] - ORBIT_SAFETY * check.refined_worst) <= 1e-9 * got[""]  # the refined values' (the default)


def test_the_maps_kink_flag_wins_the_cache_checks_each_orbit_once_and_a_family_falls_back(
    short_helicopter_pinn, monkeypatch
):
    """Three rules of PINNSolution.error_estimate with the orbit check: a map cell with a kink (+inf,
    a defect narrower than any check's phases) stays +inf however small the check's error; the
    points of one orbit share one check, which later calls reuse; a Solution anchored on the
    minimum-norm member of a family gets the map's estimate (Newton would land on the member
    nearest the network, not the anchor's)."""
    import regsym.solution.orbit_check as oc

    sol = short_helicopter_pinn
    radii, oms = [0.0, 1.5, 3.0, 4.5, 6.0], [0.25, 0.875, 1.5]
    worst = [[1e-6] * 3 for _ in radii]
    worst[1][1] = float("inf")  # a kink at the node (1.5, 0.875)
    sol.metrics["error_map"] = {"radii": radii, "mu_axes": [oms], "worst": worst, "safety": 2.0}
    calls = []
    real = oc.check_orbit
    monkeypatch.setattr(oc, "check_orbit", lambda *a, **k: calls.append(a[1:]) or real(*a, **k))
    sol._orbit_cache = None
    try:
        theta = np.linspace(0, 2 * np.pi, 9)[:-1]
        w = np.vstack([orbit_w(1.0, theta), orbit_w(4.0, theta)])  # two orbits; r = 1 touches the kink
        mu = np.full((len(w), 1), 0.6)
        est = sol.error_estimate(w, mu)
        assert len(calls) == 2
        assert np.all(np.isposinf(est[:8])) and np.all(np.isfinite(est[8:]))
        assert np.allclose(est[8:], est[8])  # one orbit, one estimate
        sol.error_estimate(w[8:], mu[8:])
        assert len(calls) == 2  # kept
        sol.config["anchor"] = {"rule": "min-norm"}  # (the map alone: its null space is never read)
        by_map = sol.error_estimate(w[8:], mu[8:])
        assert np.allclose(by_map, 2e-6) and len(calls) == 2
    finally:
        sol.config.pop("anchor", None)
        del sol.metrics["error_map"]
        sol._orbit_cache = None
