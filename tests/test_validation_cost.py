"""What the training spends less on, without changing what it computes: the orbit references
computed once per training (accuracy.cached_references), only the kept candidate's map refined,
and LM's J^T J by block rows of its triangle (optimizers.gram)."""

import numpy as np
import pytest
import torch
from seeded import seeded_train

import regsym.solution.accuracy as accuracy
import regsym.solution.baseline.orbit as orbit
import regsym.solution.baseline.orbit_rows as orbit_rows
from regsym.errors import NumericalError
from regsym.solution.pinn.config import load_config
from regsym.solution.pinn.optimizers import gram


@pytest.mark.parametrize("shape", [(37, 23), (5, 3), (200, 1), (64, 64)])
def test_gram_is_the_full_product_to_round_off(shape):
    g = torch.Generator().manual_seed(1)
    J = torch.randn(shape, generator=g, dtype=torch.float64)
    A = gram(J)
    full = J.T @ J
    assert torch.allclose(A, full, rtol=0, atol=1e-12 * float(full.abs().max()))
    assert torch.allclose(A, A.T, rtol=0, atol=1e-12 * float(full.abs().max()))


def _counting(monkeypatch, fail_at=None):
    calls = []
    real = orbit.solve_orbit

    def counted(gen, radius, mu, **kw):
        calls.append((float(radius), tuple(mu.values())))
        if fail_at is not None and abs(radius - fail_at) < 1e-12:
            raise NumericalError("planted: no steady state on this orbit")
        return real(gen, radius=radius, mu=mu, **kw)

    monkeypatch.setattr(orbit, "solve_orbit", counted)
    return calls


def test_references_are_computed_once_within_the_block_and_every_time_outside(gen, monkeypatch):
    g = gen("pendulum")
    calls = _counting(monkeypatch, fail_at=0.3)
    mu = np.array([1.0])
    a = accuracy.reference_on_orbit(g, "general", 0.2, mu)
    accuracy.reference_on_orbit(g, "general", 0.2, mu)
    assert len(calls) == 2  # no block: no cache
    with accuracy.cached_references():
        b = accuracy.reference_on_orbit(g, "general", 0.2, mu)
        b[2][next(iter(b[2]))][:] = 123.0  # a caller's change does not reach the next caller
        c = accuracy.reference_on_orbit(g, "general", 0.2, mu)
        for _ in range(2):
            with pytest.raises(NumericalError, match="planted"):
                accuracy.reference_on_orbit(g, "general", 0.3, mu)
        accuracy.reference_on_orbit(g, "general", 0.2, np.array([1.25]))  # another orbit: computed
    assert len(calls) == 2 + 3
    for k in a[2]:
        np.testing.assert_array_equal(a[2][k], c[2][k])
    accuracy.reference_on_orbit(g, "general", 0.2, mu)
    assert len(calls) == 6  # the block's cache is gone after it


@pytest.mark.slow
def test_only_the_kept_candidate_is_refined_and_each_orbit_is_solved_once(gen, monkeypatch):
    """Method auto on the pendulum with too few features to be within tol: the features and the
    mlp are validated on the coarse grid, the kept one's map is refined, and no orbit's reference
    is computed twice in the training."""
    g = gen("pendulum")
    calls = _counting(monkeypatch)
    cfg = load_config(
        None,
        **{
            "network.hidden": [8],
            "network.features": 3,
            "network.mu_input": "linear",
            "optim.feature_iterations": 1,
            "sampling.n_samples": 200,
            "sampling.extend": 0.0,  # the network the tol below was chosen for
            "optim.epochs": 2,
            "optim.lm_iterations": 20,
            "optim.lm_polish_iterations": 0,
            "validation.tol": 0.15,  # the kept network (worst node 0.06 to 0.2) straddles tol / 2: refined
            "validation.n_radius": 2,
            "validation.n_mu": 2,
            "validation.max_nodes": 12,
        },
    )
    sol = seeded_train(g, cfg)
    assert [c["method"] for c in sol.metrics["candidates"]] != []
    refined = sol.metrics["error_map"]["refined"]
    assert refined["nodes"] > refined["base_nodes"]  # the kept map was refined
    assert len(calls) == len(set(calls))  # every orbit solved once, the candidates' shared nodes too
    # every node with r > 0 solved once: the coarse ones before the refinement, for both candidates
    assert len(calls) == sum(1 for node in sol.metrics["error_map"]["nodes"] if node[0] > 0)


@pytest.mark.parametrize("model", ["pendulum", "pendulum_sampled"])
def test_the_collocation_template_gives_the_system_built_for_one_orbit(model):
    """An orbit's collocation rows and Jacobian from the template built once per (model, M) are those
    of the system built with the orbit's radius, mu and derivative matrices as constants (how each
    orbit was built before the template), at a random point of the nodes, on two orbits in turn."""
    import casadi as ca

    from regsym.solution.steady import orbit_w
    from regsym.symbolic.generated import load_generated

    gen = load_generated(model)
    form = gen.meta["default"]
    M, K = 17, len(gen.formulation(form)["sigma"])
    rng = np.random.default_rng(3)
    before = len(orbit_rows._TEMPLATES)
    for R, om in [(0.7, 0.9), (1.3, 1.4)]:
        mu = np.array([om])
        coll = orbit_rows.OrbitRows(gen, form, M, R, om, mu)
        theta = 2 * np.pi * np.arange(M) / M
        X = ca.MX.sym("X", K * M)
        Xm = ca.reshape(X, K, M)
        if gen.discrete:
            d1, d2 = ca.mtimes(Xm, ca.DM(orbit_rows.shift_matrix(M, om).T)), ca.MX.zeros(K, M)
        else:
            D = orbit_rows.diff_matrix(M)
            d1, d2 = om * ca.mtimes(Xm, ca.DM(D.T)), om * om * ca.mtimes(Xm, ca.DM((D @ D).T))
        W, MU = ca.DM(orbit_w(R, theta).T), ca.DM(np.repeat(mu[:, None], M, axis=1))
        r = ca.vec(gen.casadi(f"{form}_residual").map(M)(Xm, d1, d2, W, MU))
        x = rng.normal(size=K * M)
        rows = np.array(ca.Function("g", [X], [r])(x)).ravel()
        jac = np.array(ca.Function("j", [X], [ca.jacobian(r, X)])(x))
        assert np.allclose(coll.fun(x), rows, rtol=1e-13, atol=1e-13)
        assert np.allclose(np.array(coll.f(x)).ravel(), rows, rtol=1e-13, atol=1e-13)
        assert np.allclose(coll.jac(x), jac, rtol=1e-12, atol=1e-12)
    assert len(orbit_rows._TEMPLATES) <= before + 1  # the second orbit reused the first one's template


def test_the_validation_runs_torch_and_blas_on_one_thread_and_restores_the_counts(monkeypatch):
    """validate() measures the map with one torch thread and one BLAS thread (beside busy
    processes a second one only waits for a core), and gives the caller its thread counts back,
    also when the map fails."""
    from types import SimpleNamespace
    from typing import Any, cast

    from threadpoolctl import threadpool_info, threadpool_limits

    import regsym.solution.pinn.validation as validation
    from regsym.errors import InputError
    from regsym.solution.pinn.config import TrainConfig

    seen = []

    def blas_threads():
        return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})

    def planted(sol, cfg, refine):
        seen.append((torch.get_num_threads(), blas_threads()))
        raise InputError("planted", "exosystem", "no circular orbits")

    monkeypatch.setattr(validation, "map_of", planted)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with threadpool_limits(limits=2, user_api="blas"):
            assert blas_threads() == [2]  # numpy's BLAS is loaded and was set to 2
            sol = cast(Any, SimpleNamespace(gen=SimpleNamespace(one_tone=True), metrics={}))
            assert validation.validate(sol, TrainConfig().validation) == "not validated"
            assert seen == [(1, [1])] and torch.get_num_threads() == 2 and blas_threads() == [2]
    finally:
        torch.set_num_threads(before)
