"""--device cpu|cuda|auto of simulate and grid (issue 14, item 4).

This machine has no GPU, so the check that the device reaches every tensor is a mock: a torch
function mode sees every tensor factory (torch.tensor, zeros, arange, ...) called from the closed
loop's code (regsym/closed_loop/simulate.py, the grid's Fourier feedforward) while a simulation and a grid run, and
each must name the chosen device (a factory without one would put its tensor on the CPU whatever
the device). The Solution's own evaluation is the CPU's by design (regsym.device) and is not
counted. The flag itself: cuda without a CUDA device, or an unknown name, is refused (exit 2);
auto falls back to the CPU, with the same figures as cpu.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch
from torch.overrides import TorchFunctionMode

import regsym.cli.main as cli

FACTORIES = {
    torch.tensor,
    torch.as_tensor,
    torch.zeros,
    torch.ones,
    torch.empty,
    torch.full,
    torch.arange,
    torch.eye,
    torch.linspace,
    torch.rand,
    torch.randn,
}
LOOP_CODE = {
    ("simulate.py", None),
    ("orbit_feedforward.py", "along"),
    ("fourier.py", "fourier_basis"),
    ("orbit_feedforward.py", "to"),
    ("device.py", None),
}


class Factories(TorchFunctionMode):
    """Records (file, function, device asked for) of each factory called from the loop's code."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES and not (func is torch.as_tensor and args and isinstance(args[0], torch.Tensor)):
            f = sys._getframe(1)
            while f is not None and "/torch/" in f.f_code.co_filename:
                f = f.f_back
            name, fn = Path(f.f_code.co_filename).name, f.f_code.co_name
            if f.f_code.co_filename.find("/regsym/") >= 0 and ((name, None) in LOOP_CODE or (name, fn) in LOOP_CODE):
                self.calls.append((name, fn, f.f_lineno, kwargs.get("device")))
        return func(*args, **kwargs)


@pytest.fixture(scope="module")
def orbit(tmp_path_factory):
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.symbolic.generated import load_generated

    folder = tmp_path_factory.mktemp("dev") / "orbit"
    solve_orbit(load_generated("pendulum"), radius=1.0, mu={"Omega": 0.75}).save(folder)
    return folder


def test_every_tensor_of_simulate_and_grid_is_made_on_the_chosen_device(orbit):
    from regsym.closed_loop.grid.config import GridConfig, OmegaAxis, Sim, W1Axis
    from regsym.closed_loop.grid.run import run_grid
    from regsym.closed_loop.orbit_feedforward import orbit_feedforward
    from regsym.closed_loop.simulate import lqr_gain, simulate
    from regsym.solution.feedforward import feedforward_on
    from regsym.solution.loader import load_solution

    sol = load_solution(orbit)
    dev = torch.device("cpu")
    ff, _ = orbit_feedforward(sol, [[1.0, 0.0]], [[0.75]], 0.5, 0.01)
    ff = feedforward_on(ff, dev)
    L = lqr_gain(sol.gen)
    with Factories() as mode:
        res = simulate(sol.gen, ff, L.K, [[1.0, 0.0]], [[0.75]], T=0.5, dt=0.01, record_every=5, device=dev)
    assert not res.diverged[0] and res.mean_abs_error[0, 0] < 1e-8
    files = {c[0] for c in mode.calls}
    assert "simulate.py" in files and len(mode.calls) >= 5, mode.calls  # the mode saw the loop's factories
    missing = sorted({c for c in mode.calls if c[3] is None})
    assert not missing, f"factories without a device: {missing}"
    assert all(torch.device(c[3]) == dev for c in mode.calls), mode.calls

    cfg = GridConfig(
        w1=W1Axis(start=1.0, stop=1.0, step=1.0), Omega=OmegaAxis(start=0.75, stop=0.75, step=1.0), sim=Sim(T=0.5)
    )
    with Factories() as mode:
        out = run_grid(sol.gen, sol, cfg, device=dev)
    assert out["summary"]["simulated_ok"] == 1 and out["summary"]["median"] < 1e-8
    seen = {c[:2] for c in mode.calls}
    assert {("orbit_feedforward.py", "along"), ("fourier.py", "fourier_basis")} <= seen, mode.calls
    missing = sorted({c for c in mode.calls if c[3] is None})
    assert not missing, f"factories without a device: {missing}"


def test_the_fourier_feedforward_moves_every_tensor():
    """StackedFourierFeedforward.to: every tensor attribute on the device asked for (the meta
    device, which needs no GPU), the original untouched."""
    from regsym.closed_loop.orbit_feedforward import StackedFourierFeedforward

    C = torch.zeros(2, 3, 4, 5).numpy()
    ff = StackedFourierFeedforward(
        [([0, 1], C)],
        4,
        lambda v, w, m: (v, v),
        radii=[1.0, 2.0],
        band=[[-1e-3, 1e-3]] * 2,
        direct=[1],
        direct_fn=lambda w, m: (w, w),
    )
    moved = ff.to("meta")
    tensors = [*[t for g in moved.groups for t in g[:2]], moved.radii, moved.mid, moved.half, moved.direct]
    assert all(t.device.type == "meta" for t in tensors)
    assert all(t.device.type == "cpu" for g in ff.groups for t in g[:2]) and ff.radii.device.type == "cpu"
    pi, c = moved.direct_fn(torch.zeros(1, 2), torch.zeros(1, 1))  # (meta tensors hold no data to send)
    assert pi.device.type == "meta" and c.device.type == "meta"  # the Solution's values come back on the device


def run(args, capsys):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal where there is no CUDA device")
def test_device_flag(orbit, tmp_path, capsys):
    sim = ["simulate", orbit, "--set", "w1=1", "--set", "Omega=0.75", "--T", "0.5", "--json"]
    code, out, err = run(sim + ["--device", "cuda", "--out", tmp_path / "c"], capsys)
    assert code == 2 and "regsym: error: --device: cuda: no CUDA device here" in err, err
    assert not (tmp_path / "c").exists()
    code, out, err = run(sim + ["--device", "tpu", "--out", tmp_path / "t"], capsys)
    assert code == 2 and "--device: tpu: unknown device (choose from cpu, cuda, auto)" in err, err
    code, out_cpu, err = run(sim + ["--out", tmp_path / "cpu"], capsys)
    assert code == 0, err
    code, out_auto, err = run(sim + ["--device", "auto", "--out", tmp_path / "auto"], capsys)
    assert code == 0, err
    assert json.loads(out_auto)["mean_abs_error"] == json.loads(out_cpu)["mean_abs_error"]
    assert (tmp_path / "auto" / "trace.csv").read_bytes() == (tmp_path / "cpu" / "trace.csv").read_bytes()
    (tmp_path / "short.toml").write_text("[sim]\nT = 0.5\n")
    code, out, err = run(
        ["grid", orbit, "--config", tmp_path / "short.toml", "--device", "cuda", "--out", tmp_path / "g"], capsys
    )
    assert code == 2 and "--device: cuda: no CUDA device here" in err, err
