"""Exported C regulator and controller agree with the torch Solution to 1e-12."""
import subprocess

import casadi as ca
import numpy as np
import pytest

from regsym.errors import InputError
from regsym.export import export
from regsym.pinn.config import load_config
from regsym.pinn.train import train
from regsym.sim import lqr_gain
from regsym.solution import steady_state


def test_c_export_matches_torch_solution(gen, tmp_path):
    g = gen("helicopter")
    sol = train(g, load_config(None, **{"network.hidden": [16, 16], "sampling.n_samples": 300,
                                        "optim.epochs": 2, "network.linear_skip": True}))
    out = export(sol, tmp_path / "exp", "c")
    so = tmp_path / "libreg.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(out / "regsym_export.c"), "-o", str(so), "-lm"], check=True)
    reg = ca.external("regulator", str(so))
    ctl = ca.external("controller", str(so))
    rng = np.random.default_rng(0)
    K = lqr_gain(g).K
    meta = g.meta
    for _ in range(10):
        r = rng.uniform(0, 6)
        a = rng.uniform(0, 2 * np.pi)
        w = np.array([r * np.cos(a), r * np.sin(a)])
        mu = np.array([rng.uniform(0.25, 1.5)])
        ss = steady_state(sol, w[None], mu[None])
        pi_t = np.array([ss[n][0] for n in meta["states"]])
        c_t = np.array([ss[n][0] for n in meta["inputs"]])
        pi_c, c_c = (np.array(v).ravel() for v in reg(w, mu))
        assert np.abs(pi_c - pi_t).max() < 1e-12 * (1 + np.abs(pi_t).max())
        assert np.abs(c_c - c_t).max() < 1e-12 * (1 + np.abs(c_t).max())
        x = pi_t + rng.normal(scale=0.01, size=len(pi_t))
        u = np.array(ctl(x, w, mu)).ravel()
        assert np.abs(u - (c_t + K @ (x - pi_t))).max() < 1e-11 * (1 + np.abs(c_t).max())


def test_export_refuses_a_baseline(gen, tmp_path):
    from regsym.baseline.orbit import solve_orbit

    with pytest.raises(InputError, match="only PINN"):
        export(solve_orbit(gen("helicopter"), radius=1.0, mu={"Omega": 0.5}), tmp_path / "x", "c")
