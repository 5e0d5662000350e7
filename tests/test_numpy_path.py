"""Evaluating a trained network without torch: the generated NumPy module against the torch one
(every function of every shipped model), the NumPy jet of a network against the torch network's
(float32 and float64, linear skip, logarithmic inputs, the min-norm anchor), and `regsym eval` of a
PINN computing its answer without importing torch."""

import copy
import inspect
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from regsym.paths import GENERATED_DIR
from regsym.solution.pinn.arrays import NetworkArrays
from regsym.solution.pinn.network import RegulatorNet
from regsym.solution.protocol import apply_to_jet, steady_state

MODELS = sorted(p.name for p in GENERATED_DIR.iterdir() if (p / "manifest.json").is_file())


def _arguments(fn, meta, rng):
    """Random float64 arguments for a generated function, by its arguments' names."""
    name = fn.__name__
    form = name.rsplit("_", 1)[0] if name.endswith(("_residual", "_reconstruct")) else None
    dims = {
        "w": len(meta["exo_states"]),
        "mu": len(meta["exo_params"]),
        "x": len(meta["states"]),
        "u": len(meta["inputs"]),
    }
    if form is not None:
        dims.update(dict.fromkeys(("sig", "d1", "d2"), len(meta["formulations"][form]["sigma"])))
    args = []
    for a in inspect.signature(fn).parameters:
        v = rng.normal(scale=0.3, size=(64, dims[a]))
        if a == "mu":  # inside the declared ranges (a frequency of 0 is no exosystem)
            lo, hi = np.array([meta["exo_param_ranges"][n] for n in meta["exo_params"]]).T
            v = lo + (hi - lo) * rng.random((64, dims[a]))
        args.append(v)
    return args


@pytest.mark.parametrize("model", MODELS)
def test_generated_numpy_functions_equal_the_torch_ones(gen, model):
    """Every function the NumPy module defines computes what the torch module's computes, at random
    points, to round-off (relative to the output's scale), and is non-finite exactly where it is."""
    g = gen(model)
    assert g.numpy is not None, "the shipped code has a NumPy module"
    names = [n for n, f in inspect.getmembers(g.torch, inspect.isfunction) if not n.startswith("_")]
    assert {"exo_jet", "dynamics", "output", f"{g.meta['default']}_reconstruct"} <= set(names)
    rng = np.random.default_rng(7)
    for name in names:
        tfn, nfn = getattr(g.torch, name), getattr(g.numpy, name)
        args = _arguments(tfn, g.meta, rng)
        with torch.no_grad():
            ref = tfn(*(torch.as_tensor(a) for a in args))
        with np.errstate(all="ignore"):
            got = nfn(*args)
        ref = ref if isinstance(ref, tuple) else (ref,)
        got = got if isinstance(got, tuple) else (got,)
        assert len(ref) == len(got), name
        for r, o in zip(ref, got):
            r = r.numpy()
            assert o.shape == r.shape and o.dtype == np.float64, name
            fin = np.isfinite(r)
            assert np.array_equal(fin, np.isfinite(o)), name
            assert fin.mean() > 0.5, f"{name}: the test's points should mostly be regular"
            scale = np.maximum(1.0, np.abs(np.where(fin, r, 0)).max(axis=0))
            assert np.all(np.abs(np.where(fin, o - r, 0)) <= 1e-11 * scale), name


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_numpy_network_jet_equals_the_torch_networks(dtype):
    """NetworkArrays.forward_jet (NumPy) against RegulatorNet.forward_jet (torch) on one random network
    with two tanh layers, a linear skip path and a logarithmic input, in the network's dtype."""
    torch.manual_seed(3)
    tdt = getattr(torch, dtype)
    net = RegulatorNet(
        3,
        4,
        [12, 9],
        in_shift=[0.1, -0.2, -0.5],
        in_scale=[2.0, 2.0, 0.9],
        out_offset=[0.3, -1.0, 0.0, 2.0],
        out_scale=[1.0, 0.5, 2.0, 0.1],
        skip_init=np.random.default_rng(0).normal(size=(4, 3)),
        in_log=[0, 0, 1],
        dtype=tdt,
    )
    arrays = {"net." + k: v.detach().numpy() for k, v in net.state_dict().items()}
    data = NetworkArrays.from_arrays(arrays)
    assert data.skip is not None and data.in_log is not None
    rng = np.random.default_rng(1)
    w, dw, ddw = (rng.normal(size=(50, 2)) for _ in range(3))
    mu = rng.uniform(0.3, 2.0, size=(50, 1))
    with torch.no_grad():
        ref = net.forward_jet(*(torch.as_tensor(a, dtype=tdt) for a in (w, mu, dw, ddw)))
    got = data.forward_jet(w, mu, dw, ddw, dtype=np.dtype(dtype))
    tol = 1e-12 if dtype == "float64" else 2e-5
    for r, o in zip(ref, got):
        assert o.dtype == np.dtype(dtype)
        r = r.numpy().astype(float)
        assert np.abs(o - r).max() <= tol * max(1.0, np.abs(r).max())
    # and the log input matters: the same network read without it differs
    plain = NetworkArrays(**{**data.__dict__, "in_log": None})
    assert np.abs(plain.forward_jet(w, mu, dw, ddw)[0] - got[0]).max() > 1e-3


def _points(n, seed):
    rng = np.random.default_rng(seed)
    r, th = 5.5 * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    return np.column_stack([r * np.cos(th), r * np.sin(th)]), rng.uniform(0.25, 1.5, size=(n, 1))


@pytest.mark.parametrize("anchor", ["refuse", "min-norm"])
def test_pinn_numpy_jet_and_steady_state_equal_the_torch_path(short_helicopter_pinn, anchor):
    """A trained PINN's numpy_jet equals its tensor_jet, and the steady state it gives (NumPy jet,
    NumPy reconstruction) equals the torch path's, every state and input; with the min-norm anchor
    (a made-up null direction) the orbit mean is removed alike."""
    sol = short_helicopter_pinn
    if anchor == "min-norm":
        sol = copy.copy(sol)
        sol.config = copy.deepcopy(sol.config)
        null = np.array([[0.6], [0.0], [0.8]])  # [K, dim of the null space]
        sol.config["anchor"] = {"rule": "min-norm", "null": null.tolist(), "unknowns": ["mixed"]}
    w, mu = _points(40, 5)
    got = sol.numpy_jet(w, mu)
    assert got is not None
    ref = sol.jet(w, mu)
    for r, o in zip(ref, got):
        assert np.abs(o - r).max() <= 1e-12 * max(1.0, np.abs(r).max())
    if anchor == "min-norm":  # the projection did something: the raw network differs along the null
        raw = sol._arrays_net.forward_jet(w, mu, *sol.gen.numpy.exo_jet(w, mu))[0]
        assert np.abs((raw - got[0]) @ null).max() > 1e-6
    pi, c = (a.numpy() for a in apply_to_jet(sol, sol.gen.reconstruct_fn(sol.formulation), w, mu))
    ss = steady_state(sol, w, mu)
    meta = sol.gen.meta
    for k, n in enumerate(meta["states"]):
        assert np.abs(ss[n] - pi[:, k]).max() <= 1e-11 * max(1.0, np.abs(pi[:, k]).max()), n
    for k, n in enumerate(meta["inputs"]):
        assert np.abs(ss[n] - c[:, k]).max() <= 1e-11 * max(1.0, np.abs(c[:, k]).max()), n


EVAL_WITHOUT_TORCH = """
import json, sys
import regsym.cli.main as cli
try:
    cli.main(["eval", sys.argv[1], "--points", sys.argv[2], "--json"])
except SystemExit as exc:
    assert not exc.code, exc.code
print(json.dumps({"torch_imported": "torch" in sys.modules}), file=sys.stderr)
"""


def test_eval_of_a_pinn_does_not_import_torch(short_helicopter_pinn, tmp_path):
    """`regsym eval` of a PINN answers without importing torch (what makes its start-up a fraction of
    torch's import); the numbers it computes are the NumPy path's, checked above. (This network has
    no error map: eval says so for each point.)"""
    folder = short_helicopter_pinn.save(tmp_path / "pinn")
    w, mu = _points(3, 11)
    pts = tmp_path / "pts.csv"
    pts.write_text("w1,w2,Omega\n" + "".join(f"{a},{b},{m}\n" for (a, b), (m,) in zip(w, mu)))
    run = subprocess.run(
        [sys.executable, "-c", EVAL_WITHOUT_TORCH, str(folder), str(pts)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stderr.strip().splitlines()[-1]) == {"torch_imported": False}
    points = json.loads(run.stdout)["points"]
    assert len(points) == 3 and all("no error map" in p["reason"] for p in points)


@pytest.mark.parametrize("dialect", ["torch", "numpy"])
def test_printed_powers_keep_their_operands_whole(dialect):
    """(x*y)**1.5 is not x*y**1.5, 2**(y*z) not 2**y*z, (-2)**x not -(2**x): each printed power
    evaluated against sympy's value (both dialects; no shipped model holds such a power yet)."""
    import sympy as sp

    from regsym.symbolic.codegen.array_printer import NUMPY, TORCH, ArrayExpr

    x, y, z = sp.symbols("x y z", real=True)
    pr = ArrayExpr(TORCH if dialect == "torch" else NUMPY)
    values = {x: 2.0, y: 3.0, z: 1.5}
    lib = torch if dialect == "torch" else np
    env = {
        "torch": torch,
        "np": np,
        "_ref": lib.zeros(()) if dialect == "numpy" else torch.zeros((), dtype=torch.float64),
    }
    env.update(
        {
            str(k): (torch.tensor(v, dtype=torch.float64) if dialect == "torch" else np.float64(v))
            for k, v in values.items()
        }
    )
    cases = [
        (x * y) ** sp.Rational(3, 2),
        (x * y) ** sp.Float(0.7),
        x ** (y * z),
        2 ** (y * z),
        sp.Integer(-2) ** y,
        (x * y) ** (-sp.Rational(3, 2)),
        sp.sqrt(x * y) / (x + y) ** 3,
        x**y**z,
    ]
    for e in cases:
        got = float(eval(pr(e), env))
        assert abs(got - float(e.subs(values))) <= 1e-12 * abs(float(e.subs(values))), (e, pr(e))


def test_min_norm_orbit_means_are_taken_per_orbit_in_blocks(short_helicopter_pinn):
    """The min-norm projection's orbit mean, each distinct orbit once and in blocks of ORBIT_BLOCK
    orbits: many points on few orbits (a kink check's phases) and more orbits than a block give each
    point the jet it has when evaluated alone, on both paths; and the result has no mean along the
    null direction on an orbit (the projection's definition)."""
    from regsym.solution.pinn.solution import ORBIT_BLOCK

    sol = copy.copy(short_helicopter_pinn)
    sol.config = copy.deepcopy(sol.config)
    null = np.array([[0.6], [0.0], [0.8]])
    sol.config["anchor"] = {"rule": "min-norm", "null": null.tolist(), "unknowns": ["mixed"]}
    w, mu = _points(ORBIT_BLOCK + 40, 7)
    th = 2 * np.pi * (np.arange(64) + 0.5) / 64
    shared = np.column_stack([3.0 * np.cos(th), 3.0 * np.sin(th)])  # one orbit, 64 phases
    w = np.vstack([w, shared, shared])
    mu = np.vstack([mu, np.full((64, 1), 0.8), np.full((64, 1), 1.1)])
    together = (sol.numpy_jet(w, mu)[0], sol.jet(w, mu)[0])
    picks = [0, 5, ORBIT_BLOCK + 3, len(w) - 70, len(w) - 1]
    for k in picks:
        alone = (sol.numpy_jet(w[k : k + 1], mu[k : k + 1])[0], sol.jet(w[k : k + 1], mu[k : k + 1])[0])
        for t, a in zip(together, alone):
            assert np.abs(t[k] - a[0]).max() <= 1e-12 * max(1.0, np.abs(a).max()), k
    for rows in (slice(-128, -64), slice(-64, None)):
        for t in together:
            assert abs(float(np.mean(t[rows] @ null))) < 1e-12 * max(1.0, np.abs(t[rows]).max())


def test_float32_pinn_numpy_jet_follows_its_torch_jet(short_helicopter_pinn):
    """The same network stored in float32: the NumPy jet computes in float32 as the torch network
    does (the exosystem's jet included), agreeing to float32 round-off, far closer than the
    float32 network to the float64 one."""
    sol = copy.copy(short_helicopter_pinn)
    sol.config = copy.deepcopy(sol.config)
    sol.config["train"]["optim"]["dtype"] = "float32"
    sol.arrays = {k: (v.astype(np.float32) if k.startswith("net.") else v) for k, v in sol.arrays.items()}
    sol.net, sol._arrays_net = None, None
    w, mu = _points(40, 6)
    got, ref, f64 = sol.numpy_jet(w, mu), sol.jet(w, mu), short_helicopter_pinn.jet(w, mu)
    for o, r, d in zip(got, ref, f64):
        scale = max(1.0, np.abs(r).max())
        assert np.abs(o - r).max() <= 1e-5 * scale
        assert np.abs(o - r).max() < 0.1 * np.abs(d - r).max() or np.abs(d - r).max() < 1e-6 * scale
