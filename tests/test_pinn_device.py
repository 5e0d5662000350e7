"""train --device cpu|cuda|auto (issue 14, item 4).

This machine has no GPU. The CPU path is checked bit for bit: a training with ``--device cpu`` or
``auto`` (no CUDA device here: the CPU) has the arrays of one without the option. That the device
reaches every tensor is checked on torch's meta device, which holds no data and, like CUDA, refuses
an operation that mixes its tensors with the CPU's: a whole short training (Adam, L-BFGS,
Levenberg-Marquardt, the features' Gauss-Newton fit) runs on it, under a torch function mode that
answers the few questions that need a value (a loss as a float, a finite check) with made-up numbers
and records every tensor that an operation of the training's code (regsym/solution/pinn/, the generated
residuals) leaves on the CPU; only the seeded draws, made on the CPU on purpose and then moved, and
the Solution's CPU copies may be there. The features' least squares (one damped QR on every device)
is checked against the damped solution written by numpy's SVD.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from seeded import seeded_train
from torch.overrides import TorchFunctionMode

import regsym.cli.main as cli
from regsym.solution.pinn.config import load_config
from regsym.solution.pinn.solution import PINNSolution

TINY = {
    "network.hidden": [8, 8],
    "sampling.n_samples": 120,
    "optim.epochs": 2,
    "optim.batch_size": 64,
    "optim.method": "mlp",
    "optim.threads": 1,
    "optim.lbfgs_iterations": 3,
    "optim.lbfgs_batch": 100,
    "optim.lm_iterations": 2,
    "optim.lm_polish_iterations": 2,
    "loss.row_scaling": "initial",
    "loss.row_weights": [1.0, 2.0, 1.0],
    "validation.enabled": False,
}
FEATURES = {
    **TINY,
    "optim.method": "features",
    "network.features": 40,
    "optim.feature_iterations": 2,
    "optim.lie": "jvp",
}
# where the training's code may leave a tensor on the CPU: the seeded draws (made on the CPU for the
# same draws on every device, then moved), the network's initialisation before it is moved, and the
# Solution's arrays and optimizer state (saved as the CPU's)
CPU_BY_DESIGN = {
    ("optimizers.py", "seeded_permutation", "randperm"),
    ("optimizers.py", "seeded_permutation", "__getitem__"),  # the randperm's first m, before .to(device)
    ("features.py", "randomize_hidden_layer", "randn"),
    ("features.py", "randomize_hidden_layer", "rand"),
    ("features.py", "randomize_hidden_layer", "mul"),  # the draws scaled, before .to(device)
    ("features.py", "randomize_hidden_layer", "sub"),
    ("network.py", "__init__", None),
    ("train.py", "_solution", "cpu"),
    ("train.py", "_cpu", "cpu"),
}
WRAPPERS = ("torch/overrides.py", "torch/_tensor.py", "torch/functional.py")
VALUES = {"__bool__": True, "__float__": 1.0, "__int__": 0, "item": 1.0}


def _training_code(filename: str) -> bool:
    return "/regsym/solution/pinn/" in filename or filename.endswith("residuals_torch.py")


def _preparing(f) -> bool:
    """Whether the frame f is under what prepares a training, numpy in and out, the CPU's on every
    device: the training set's screen, the trim, the Taylor steady state that scales the network."""
    while f is not None:
        if f.f_code.co_filename.endswith(
            (
                "/regsym/solution/pinn/sampling.py",
                "/regsym/solution/steady.py",
                "/regsym/solution/baseline/taylor.py",
                "/regsym/solution/pinn/row_sensitivity.py",
            )
        ):
            return True
        f = f.f_back
    return False


class OnMeta(TorchFunctionMode):
    """Made-up values for what a meta tensor cannot give, and the tensors the training's own code
    (the frame that calls torch) leaves on the CPU or makes from a CPU scalar and a meta tensor."""

    def __init__(self):
        super().__init__()
        self.on_cpu, self.mixed, self.seen = set(), set(), set()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        meta_arg = bool(args) and isinstance(args[0], torch.Tensor) and args[0].is_meta
        if meta_arg and name in VALUES:
            return VALUES[name]
        if meta_arg and name == "cpu":  # meta holds no data: ones of its shape
            self.note(func, name, [torch.ones(args[0].shape, dtype=args[0].dtype)])
            return torch.ones(args[0].shape, dtype=args[0].dtype)
        out = func(*args, **kwargs)
        flat = [v for a in (*args, *kwargs.values()) for v in (a if isinstance(a, (list, tuple)) else [a])]
        tensors = [t for t in flat if isinstance(t, torch.Tensor)]
        if any(t.is_meta for t in tensors) and any(t.device.type == "cpu" for t in tensors):
            self.note(func, name, None, mixed=True)
        self.note(func, name, out if isinstance(out, (tuple, list)) else [out])
        return out

    def note(self, func, name, outs, mixed=False):
        f = sys._getframe(2)
        while f is not None and f.f_code.co_filename.endswith(WRAPPERS):  # torch's dispatch to the mode
            f = f.f_back
        if f is None or not _training_code(f.f_code.co_filename) or _preparing(f):
            return  # inside torch (its optimizers' step counts are the CPU's by design), or not training
        name_of = f.f_back if f.f_code.co_name.startswith("<") else f  # a comprehension: its function
        where = (Path(f.f_code.co_filename).name, name_of.f_code.co_name)
        self.seen.add(where)
        if mixed:
            self.mixed.add((*where, f.f_lineno, name))
        elif any(isinstance(t, torch.Tensor) and t.device.type == "cpu" for t in outs):
            if (*where, name) not in CPU_BY_DESIGN and (*where, None) not in CPU_BY_DESIGN:
                self.on_cpu.add((*where, f.f_lineno, name))


def _arrays(folder):
    with np.load(Path(folder) / "arrays.npz") as z:
        return {k: z[k] for k in z.files}


def test_cpu_device_gives_the_arrays_of_a_training_without_the_option(gen, tmp_path, capsys):
    """train --device cpu and --device auto (no CUDA device here) give, bit for bit, the arrays and
    the losses of the training without the option (one process: runs in it are bit-identical)."""
    (tmp_path / "c.toml").write_text(
        "[network]\nhidden = [8, 8]\n[sampling]\nn_samples = 120\n[validation]\nenabled = false\n"
        '[optim]\nmethod = "mlp"\nepochs = 2\nbatch_size = 64\nthreads = 1\nlbfgs_iterations = 3\n'
        "lbfgs_batch = 100\nlm_iterations = 2\n"
    )
    base = ["train", "pendulum", "--config", str(tmp_path / "c.toml"), "--out"]
    runs = {"none": [], "cpu": ["--device", "cpu"]}
    if not torch.cuda.is_available():
        runs["auto"] = ["--device", "auto"]
    for name, extra in runs.items():
        assert cli.main([*base, str(tmp_path / name), *extra]) == 0, capsys.readouterr().err
    ref = _arrays(tmp_path / "none")
    for name in runs:
        got = _arrays(tmp_path / name)
        assert got.keys() == ref.keys() and all(np.array_equal(got[k], ref[k]) for k in ref), name
        hist = (tmp_path / name / "history.jsonl").read_text()
        assert hist.replace(" ", "").count('"phase":') == 5  # adam x2, lbfgs, lm, lm_polish
    strip = [line.split('"seconds"')[0] for line in (tmp_path / "none" / "history.jsonl").read_text().splitlines()]
    assert strip == [
        line.split('"seconds"')[0] for line in (tmp_path / "cpu" / "history.jsonl").read_text().splitlines()
    ]
    g = gen("pendulum")
    a = seeded_train(g, load_config(None, **FEATURES))
    b = seeded_train(g, load_config(None, **FEATURES), device=torch.device("cpu"))
    assert all(np.array_equal(a.arrays[k], b.arrays[k]) for k in a.arrays) and a.stats["device"] == "cpu"


@pytest.mark.parametrize("options", [TINY, FEATURES], ids=["mlp", "features"])
def test_every_tensor_of_a_training_is_on_its_device(gen, tmp_path, options):
    """A training on the meta device: nothing of the training's code is left on the CPU (but the
    seeded draws and the Solution's copies), nothing mixes the CPU's tensors with the device's, and
    the Solution it saves is the CPU's, loadable without the device."""
    from regsym.solution.loader import load_solution

    g = gen("pendulum")
    with OnMeta() as mode:
        sol = seeded_train(g, load_config(None, **options), out=tmp_path / "run", device="meta")
    assert not mode.on_cpu, f"left on the CPU: {sorted(mode.on_cpu)}"
    assert not mode.mixed, f"a CPU tensor with a device one: {sorted(mode.mixed)}"
    phases = [h["phase"] for h in sol.stats["history"]]
    expected = {"train.py", "network.py"} | ({"features.py"} if "features" in phases else set())
    assert expected <= {f for f, _ in mode.seen} and "residuals_torch.py" in {f for f, _ in mode.seen}
    if options is TINY:
        assert phases == ["adam", "adam", "lbfgs", "lm", "lm_polish"], phases
        assert {("optimizers.py", "levenberg_marquardt"), ("optimizers.py", "closure")} <= mode.seen
        assert all(
            t.device.type == "cpu"
            for s in sol.checkpoint_state["optimizer"]["state"].values()
            for t in s.values()
            if isinstance(t, torch.Tensor)
        )
    else:
        assert phases == ["features"] and ("features.py", "gauss_newton_step") in mode.seen
    assert sol.stats["device"] == "meta" and sol.net is None
    assert all(isinstance(v, np.ndarray) for v in sol.arrays.values())
    assert next(sol.network().parameters()).device.type == "cpu"
    back = load_solution(tmp_path / "run")  # on the CPU, no map_location needed
    assert isinstance(back, PINNSolution)
    assert next(back.network().parameters()).device.type == "cpu"
    if options is TINY:
        torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    s, _, _ = back.jet(np.zeros((1, 2)), np.full((1, 1), 0.75))
    assert np.all(np.isfinite(s))


def test_features_least_squares_is_the_damped_solution_of_the_scaled_columns():
    """scaled_lstsq (the features' Gauss-Newton solve, on every device) against the Tikhonov solution
    written by numpy's SVD, x = D V diag(s / (s^2 + delta^2)) U^T b on the scaled columns kept,
    delta = rcond sqrt(columns kept): where the damping acts (rcond 1e-3) on columns that are
    dependent (rank 5 of 8 acting) and one that does not act (norm 1e-20, left out: x = 0 there);
    and at the default damping on random tanh features (full rank, condition about 1e9, as the
    features' Jacobians: rank 3996 to 4002 of 4002 at 1e-13, docs/pinn.md): numpy's least-squares
    solution's fitted values, and a solution no longer than it."""
    from regsym.solution.pinn.features import scaled_lstsq

    g = torch.Generator().manual_seed(3)
    A = torch.randn(40, 5, generator=g, dtype=torch.float64)
    J = torch.cat(
        [
            A,
            A[:, :2] @ torch.randn(2, 2, generator=g, dtype=torch.float64) * 1e3,
            A[:, :1] * 1e-20,
            A[:, 2:3] - A[:, 3:4],
        ],
        dim=1,
    )
    b = torch.randn(40, generator=g, dtype=torch.float64)
    Jn, bn = J.numpy(), b.numpy()
    norms = np.linalg.norm(Jn, axis=0)
    kept = norms > 1e-12 * norms.max()
    assert kept.sum() == 8
    U, s, Vt = np.linalg.svd(Jn[:, kept] / norms[kept], full_matrices=False)
    delta = 1e-3 * np.sqrt(kept.sum())
    want = np.zeros(9)
    want[kept] = Vt.T @ (s / (s**2 + delta**2) * (U.T @ bn)) / norms[kept]
    x = scaled_lstsq(J, b, rcond=1e-3).numpy()
    assert x[7] == 0 and np.allclose(x, want, rtol=1e-10, atol=1e-12), (x, want)

    t = torch.rand(300, 1, generator=g, dtype=torch.float64) * 2 - 1
    F = torch.tanh(t * torch.randn(1, 10, generator=g, dtype=torch.float64) + torch.rand(10, generator=g) * 2 - 1)
    Fn, bn = F.numpy(), torch.sin(3 * t[:, 0]).numpy()
    cond = np.linalg.cond(Fn / np.linalg.norm(Fn, axis=0))
    assert 1e7 < cond < 1e12, cond
    ls = np.linalg.lstsq(Fn, bn, rcond=None)[0]
    x = scaled_lstsq(F, torch.as_tensor(bn)).numpy()
    assert np.linalg.norm(Fn @ (x - ls)) <= 1e-10 * np.linalg.norm(bn), np.linalg.norm(Fn @ (x - ls))
    scaled = np.linalg.norm(Fn, axis=0)
    assert np.linalg.norm(x * scaled) <= np.linalg.norm(ls * scaled) * (1 + 1e-9)
    # no column acts: zero, not 0 / 0
    none = scaled_lstsq(torch.zeros(5, 3, dtype=torch.float64), torch.ones(5, dtype=torch.float64))
    assert torch.equal(none, torch.zeros(3, dtype=torch.float64))


def _run(args, capsys):
    code = cli.main([str(a) for a in args])
    return code, *capsys.readouterr()


def test_device_flag_of_train(tmp_path, capsys, monkeypatch):
    """cuda without a CUDA device and an unknown name are refused (exit 2) before anything is
    written; with a CUDA device (mocked) the flag reaches train as torch.device("cuda")."""
    base = ["train", "pendulum", "--epochs", "1", "--out"]
    if not torch.cuda.is_available():
        code, out, err = _run([*base, tmp_path / "c", "--device", "cuda"], capsys)
        assert code == 2 and "regsym: error: --device: cuda: no CUDA device here" in err, err
        assert not (tmp_path / "c").exists()
    code, out, err = _run([*base, tmp_path / "t", "--device", "tpu"], capsys)
    assert code == 2 and "--device: tpu: unknown device (choose from cpu, cuda, auto)" in err, err
    assert not (tmp_path / "t").exists()

    import regsym.solution.pinn.train as pinn_train

    asked = []

    def fake_train(gen, cfg, **kw):
        asked.append(kw["device"])
        raise KeyboardInterrupt

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(pinn_train, "train", fake_train)
    for name in ("cuda", "auto"):
        code, out, err = _run([*base, tmp_path / name, "--device", name], capsys)
        assert code == 130 and "nothing was saved" in err, err
    assert asked == [torch.device("cuda")] * 2
