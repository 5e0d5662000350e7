"""Exports (C, torch.export, CasADi) agree with the torch Solution they came from."""

import casadi as ca
import numpy as np
import pytest
import torch
from seeded import seeded_train

from regsym.closed_loop.simulate import lqr_gain, simulate, solution_feedforward
from regsym.errors import InputError
from regsym.export import export
from regsym.export.c_library import CRegulator, build_shared_library
from regsym.solution.loader import load_solution
from regsym.solution.pinn.config import load_config
from regsym.solution.protocol import steady_state


@pytest.fixture(scope="module")
def pinn(short_helicopter_pinn):
    return short_helicopter_pinn  # conftest.py: one short training, shared with the other module


def _points(n, seed=0):
    rng = np.random.default_rng(seed)
    r, a = rng.uniform(0, 6, n), rng.uniform(0, 2 * np.pi, n)
    w = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    return w, rng.uniform(0.25, 1.5, (n, 1)), rng


def _reference(sol, w, mu):
    ss = steady_state(sol, w, mu)
    meta = sol.gen.meta
    return (np.stack([ss[k] for k in meta["states"]], 1), np.stack([ss[k] for k in meta["inputs"]], 1))


def _close(a, b, tol):
    return np.abs(a - b).max() <= tol * (1 + np.abs(b).max())


def test_c_export_matches_torch_solution(pinn, tmp_path):
    out = export(pinn, tmp_path / "exp", "c")
    build_shared_library(out, flags=("-O2",))  # portable flags: no -march=native needed
    lib = CRegulator(out)
    w, mu, rng = _points(25)
    pi_t, c_t = _reference(pinn, w, mu)
    pi_c, c_c, bad = lib.regulator(w, mu)
    assert bad == 0 and _close(pi_c, pi_t, 1e-12) and _close(c_c, c_t, 1e-12)
    K = lqr_gain(pinn.gen).K
    x = pi_t + rng.normal(scale=0.01, size=pi_t.shape)
    u, bad = lib.controller(x, w, mu)
    assert bad == 0 and _close(u, c_t + (x - pi_t) @ K.T, 1e-12)
    # a non-finite input is reported, not hidden
    w[3, 0] = np.nan
    assert lib.regulator(w, mu)[2] == 1


def test_c_float32_network_is_within_its_rounding_of_float64(pinn, tmp_path):
    libs = {}
    for prec in ("float64", "float32"):
        out = export(pinn, tmp_path / prec, "c", precision=prec)
        build_shared_library(out, flags=("-O2",))
        libs[prec] = CRegulator(out)
    w, mu, rng = _points(200, seed=5)
    (p64, c64, bad64), (p32, c32, bad32) = libs["float64"].regulator(w, mu), libs["float32"].regulator(w, mu)
    assert bad64 == bad32 == 0
    rel = max(np.max(np.abs(a - b) / np.maximum(1, np.abs(b))) for a, b in ((p32, p64), (c32, c64)))
    assert 1e-12 < rel < 1e-5  # float32 arithmetic, to its rounding (measured: 2e-9 here)
    with pytest.raises(InputError, match="float32"):
        export(pinn, tmp_path / "t", "torch", precision="float32")


def test_c_and_casadi_exports_take_log_omega_like_the_network(gen, tmp_path):
    """A network whose Omega enters as log(Omega) (network.mu_input = "log"): the C kernel and the
    CasADi Function apply the same logarithm (a missing one would be off by far more than 1e-12)."""
    sol = seeded_train(
        gen("helicopter"),
        load_config(
            None,
            **{
                "network.hidden": [12],
                "sampling.n_samples": 200,
                "optim.epochs": 1,
                "optim.method": "mlp",
                "optim.lm_iterations": 0,
                "network.mu_input": "log",
                "validation.enabled": False,
            },
        ),
    )
    assert sol.arrays["net.in_log"].tolist() == [0, 0, 1]
    w, mu, _ = _points(25, seed=4)
    pi_t, c_t = _reference(sol, w, mu)
    sol.save(tmp_path / "sol")  # and it loads as the same network
    again = _reference(load_solution(tmp_path / "sol"), w, mu)
    assert np.array_equal(again[0], pi_t) and np.array_equal(again[1], c_t)
    out = export(sol, tmp_path / "c", "c")
    build_shared_library(out, flags=("-O2",))
    pi_c, c_c, bad = CRegulator(out).regulator(w, mu)
    assert bad == 0 and _close(pi_c, pi_t, 1e-12) and _close(c_c, c_t, 1e-12)
    reg = ca.Function.deserialize((export(sol, tmp_path / "ca", "casadi") / "regulator.casadi").read_text())
    for k in range(3):
        pi_k, c_k = (np.array(v).ravel() for v in reg(w[k], mu[k]))
        assert _close(pi_k, pi_t[k], 1e-12) and _close(c_k, c_t[k], 1e-12)


def test_torch_export_matches_with_any_batch_size(pinn, tmp_path):
    out = export(pinn, tmp_path / "exp", "torch")
    reg = torch.export.load(out / "regulator.pt2").module()
    ctl = torch.export.load(out / "controller.pt2").module()
    K = lqr_gain(pinn.gen).K
    for n in (1, 7):
        w, mu, rng = _points(n, seed=n)
        pi_t, c_t = _reference(pinn, w, mu)
        pi_e, c_e = (v.detach().numpy() for v in reg(torch.tensor(w), torch.tensor(mu)))
        assert _close(pi_e, pi_t, 1e-12) and _close(c_e, c_t, 1e-12)
        x = pi_t + rng.normal(scale=0.01, size=pi_t.shape)
        u = ctl(torch.tensor(x), torch.tensor(w), torch.tensor(mu)).detach().numpy()
        assert _close(u, c_t + (x - pi_t) @ K.T, 1e-12)


def test_casadi_export_matches(pinn, tmp_path):
    out = export(pinn, tmp_path / "exp", "casadi")
    reg = ca.Function.deserialize((out / "regulator.casadi").read_text())
    w, mu, _ = _points(5, seed=3)
    pi_t, c_t = _reference(pinn, w, mu)
    for k in range(len(w)):
        pi_c, c_c = (np.array(v).ravel() for v in reg(w[k], mu[k]))
        assert _close(pi_c, pi_t[k], 1e-12) and _close(c_c, c_t[k], 1e-12)


@pytest.mark.slow
def test_c_controller_in_the_closed_loop_gives_the_torch_error(pinn, tmp_path):
    out = export(pinn, tmp_path / "exp", "c")
    build_shared_library(out, flags=("-O2",))
    lib = CRegulator(out)
    g = pinn.gen
    K = lqr_gain(g).K

    def c_controller(x, w, mu):
        u, _ = lib.controller(x.numpy(), w.numpy(), mu.numpy())
        return torch.from_numpy(u)

    w0, mu = np.array([[2.25, 0.0]]), np.array([[0.75]])
    ff = solution_feedforward(pinn)
    with torch.no_grad():
        ref = simulate(g, ff, K, w0, mu)
        c = simulate(g, ff, K, w0, mu, controller=c_controller)
    assert not ref.diverged[0] and not c.diverged[0]
    assert np.abs(c.mean_abs_error - ref.mean_abs_error).max() < 1e-9
    assert ref.mean_abs_error[0, 2] > 1e-7  # a real, nonzero error is being compared


def test_export_refuses_a_baseline_and_bad_folders(gen, tmp_path):
    from regsym.solution.baseline.orbit import solve_orbit

    with pytest.raises(InputError, match="only PINN"):
        export(solve_orbit(gen("helicopter"), radius=1.0, mu={"Omega": 0.5}), tmp_path / "x", "c")
    with pytest.raises(InputError, match="export.json"):
        CRegulator(tmp_path)
    with pytest.raises(InputError, match="regsym_export.c"):
        build_shared_library(tmp_path)


def test_c_feedforward_is_the_torch_feedforward(pinn, tmp_path):
    from regsym.export.c_library import c_feedforward

    ff_c, ff_t = c_feedforward(pinn, tmp_path), solution_feedforward(pinn)
    for n in (1, 9):
        w, mu, _ = _points(n, seed=10 + n)
        (pi_c, c_c), (pi_t, c_t) = ff_c(torch.tensor(w), torch.tensor(mu)), ff_t(w, mu)
        assert isinstance(pi_c, torch.Tensor) and pi_c.shape == pi_t.shape and c_c.shape == c_t.shape
        assert _close(pi_c.numpy(), pi_t.numpy(), 1e-12) and _close(c_c.numpy(), c_t.numpy(), 1e-12)


def test_c_export_of_odd_widths_matches_and_regenerates_byte_identical(gen, tmp_path):
    """Widths that leave remainders in the kernel's panels, passes and interleaved input parts
    (hidden 17, 26: 17 inputs in 2 parts, 26 in 3) match torch to 1e-12 (float32 within its
    rounding), and exporting again writes the same bytes."""
    from regsym.export import export_files

    sol = seeded_train(
        gen("helicopter"),
        load_config(
            None,
            **{
                "network.hidden": [17, 26],
                "sampling.n_samples": 200,
                "optim.epochs": 1,
                "optim.method": "mlp",
                "optim.lm_iterations": 0,
                "validation.enabled": False,
            },
        ),
    )
    w, mu, _ = _points(40, seed=6)
    pi_t, c_t = _reference(sol, w, mu)
    out = {}
    for prec in ("float64", "float32"):
        files = export_files(sol, "c", precision=prec)
        assert files == export_files(sol, "c", precision=prec)
        folder = export(sol, tmp_path / prec, "c", precision=prec)
        build_shared_library(folder, flags=("-O2",))
        out[prec] = CRegulator(folder).regulator(w, mu)
    (p64, c64, bad64), (p32, c32, bad32) = out["float64"], out["float32"]
    assert bad64 == bad32 == 0 and _close(p64, pi_t, 1e-12) and _close(c64, c_t, 1e-12)
    assert max(np.max(np.abs(a - b) / np.maximum(1, np.abs(b))) for a, b in ((p32, p64), (c32, c64))) < 1e-5
