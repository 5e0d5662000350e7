"""train --device cpu|cuda|auto (issue 14, item 4).

This machine has no GPU. The CPU path is checked bit for bit: a training with ``--device cpu`` or
``auto`` (no CUDA device here: the CPU) has the arrays of one without the option. That the device
reaches every tensor is checked on torch's meta device, which holds no data and, like CUDA, refuses
an operation that mixes its tensors with the CPU's: a whole short training (Adam, L-BFGS,
Levenberg-Marquardt, the features' Gauss-Newton fit) runs on it, under a torch function mode that
answers the few questions that need a value (a loss as a float, a finite check) with made-up numbers
and records every tensor that an operation of the training's code (regsym/solution/pinn/, the generated
residuals) leaves on the CPU; only the seeded draws, made on the CPU on purpose and then moved, and
the Solution's CPU copies may be there. The features' least squares off the CPU (through the SVD:
CUDA's lstsq has no rank-revealing driver) is checked against gelsd on the CPU.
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
            ("/regsym/solution/pinn/sampling.py", "/regsym/solution/steady.py", "/regsym/solution/baseline/taylor.py")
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
        assert hist.replace(" ", "").count('"phase":') == 4  # adam x2, lbfgs, lm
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
        assert phases == ["adam", "adam", "lbfgs", "lm"], phases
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


def test_features_least_squares_off_the_cpu_is_gelsd_through_the_svd():
    """svd_lstsq (what a GPU runs) and the CPU's gelsd: the same truncated solution on columns that
    are dependent (rank 5 of 9) and one that does not act (norm 1e-20, left out: x = 0 there)."""
    from regsym.solution.pinn.features import scaled_lstsq, svd_lstsq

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
    x = scaled_lstsq(J, b)
    norms = torch.linalg.norm(J, dim=0)
    y = svd_lstsq(J, b, norms > 1e-12 * norms.max(), norms, 1e-13)
    assert x[7] == 0 and y[7] == 0
    assert torch.allclose(x, y, rtol=1e-9, atol=1e-12), (x, y)
    assert torch.linalg.norm(J @ x - b) <= torch.linalg.norm(J @ torch.linalg.pinv(J) @ b - b) * (1 + 1e-12)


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
