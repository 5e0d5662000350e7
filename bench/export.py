"""Regulator/controller evaluation: latency of one sample and throughput of a batch, in
torch eager, torch.export and the exported C in float64 and float32 (ctypes for batches and for
Python's one sample; a C timing loop, bench/latency.c, for one sample without Python in the way),
the C regulator's GFLOP/s against the machine's peak (bench/peak.c) and float32's error. The C
timing loops and the peak run LATENCY_RUNS times in turn, so that they see the same load.

Usage: python bench/export.py [SOLUTION_DIR]  (default: a paper-size network trained for
one epoch -- evaluation cost does not depend on the weights' values). Prints JSON.
Also imported by bench/run.py.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BATCH = 1000


def _per_call(fn, calls: int, rounds: int = 15, warmup: int = 3) -> dict:
    """Microseconds per call: median (and min, max) over rounds of the mean over `calls` calls, in
    this thread's CPU time (torch runs on this one thread), so other jobs on a shared machine do
    not count."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(rounds):
        t0 = time.thread_time()
        for _ in range(calls):
            fn()
        times.append((time.thread_time() - t0) / calls)
    return {
        "median_us": 1e6 * statistics.median(times),
        "min_us": 1e6 * min(times),
        "max_us": 1e6 * max(times),
        "rounds": rounds,
        "calls_per_round": calls,
    }


LATENCY_RUNS = 5


def _pooled(rs: list, key: str) -> dict:
    """One figure of several runs' JSON: the median of the runs' medians, the least minimum, the
    greatest maximum and each run's median."""
    return {
        "median": statistics.median(r[key]["median"] for r in rs),
        "min": min(r[key]["min"] for r in rs),
        "max": max(r[key]["max"] for r in rs),
        "run_medians": [r[key]["median"] for r in rs],
        "runs": len(rs),
    }


def latency_program(export_dir: Path, exe: Path) -> Path:
    """bench/latency.c built on the C export in export_dir (its regsym_export.c), as exe."""
    from regsym.export.c_library import DEFAULT_FLAGS

    subprocess.run(
        [
            "cc",
            *DEFAULT_FLAGS,
            "-I",
            str(export_dir),
            str(ROOT / "bench" / "latency.c"),
            str(export_dir / "regsym_export.c"),
            "-lm",
            "-o",
            str(exe),
        ],
        check=True,
    )
    return exe


def _runs_in_turn(exes: dict) -> dict:
    """Each executable (bench/latency.c of an export, bench/peak.c) run LATENCY_RUNS times in turn,
    so that every variant and the peak see the same load on a shared machine: {name: [JSON, ...]}."""
    runs = {k: [] for k in exes}
    for _ in range(LATENCY_RUNS):
        for k, exe in exes.items():
            runs[k].append(json.loads(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout))
    return runs


def paper_size_solution():
    from regsym.solution.pinn.config import load_config, torch_settings
    from regsym.solution.pinn.train import train
    from regsym.symbolic.generated import load_generated

    cfg = load_config(
        ROOT / "configs" / "paper.toml",
        **{"optim.epochs": 1, "sampling.n_samples": 500, "optim.lbfgs_iterations": 0, "validation.enabled": False},
    )
    with torch_settings(cfg.optim):
        return train(load_generated("helicopter"), cfg)


def measure(sol, workdir: Path) -> dict:
    from regsym.closed_loop.simulate import lqr_gain, solution_feedforward
    from regsym.export import export
    from regsym.export.c_library import DEFAULT_FLAGS, CRegulator, build_shared_library
    from regsym.solution.pinn.arrays import NetworkArrays

    torch.set_num_threads(1)
    g = sol.gen
    K = lqr_gain(g).K
    Kt = torch.tensor(K)
    rng = np.random.default_rng(0)
    r, a = rng.uniform(0, 6, BATCH), rng.uniform(0, 2 * np.pi, BATCH)
    w = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    mu = rng.uniform(0.25, 1.5, (BATCH, 1))
    ff = solution_feedforward(sol)
    pi0, _ = ff(torch.tensor(w), torch.tensor(mu))
    x = pi0.numpy() + 1e-3
    tw, tmu, tx = torch.tensor(w), torch.tensor(mu), torch.tensor(x)
    layers = NetworkArrays.from_arrays(sol.arrays).layers
    n_params = sum(W.size + b.size for W, b in layers)
    out: dict = {"network_parameters": int(n_params), "batch": BATCH, "torch_threads": torch.get_num_threads()}

    def eager(xx, ww, mm):
        pi, c = ff(ww, mm)
        return c + (xx - pi) @ Kt.T

    t_exp = export(sol, workdir / "torch", "torch")
    ctl_export = torch.export.load(t_exp / "controller.pt2").module()
    with torch.no_grad():
        for name, fn in (("torch_eager", eager), ("torch_export", ctl_export)):
            one = _per_call(lambda fn=fn: fn(tx[:1], tw[:1], tmu[:1]), calls=50)
            batch = _per_call(lambda fn=fn: fn(tx, tw, tmu), calls=3, rounds=7)
            out[name] = {
                "controller_one_sample": one,
                "controller_batch_per_sample_us": batch["median_us"] / BATCH,
                "controller_batch_throughput_per_s": BATCH / (1e-6 * batch["median_us"]),
            }
        u_ref = eager(tx, tw, tmu).numpy()
        out["torch_export"]["max_abs_diff_vs_eager"] = float(np.abs(ctl_export(tx, tw, tmu).numpy() - u_ref).max())

    # the orbit series simulate uses (grid.orbit_feedforward): one sample on the first point's circle
    from regsym.closed_loop.orbit_feedforward import orbit_feedforward

    orb, _ = orbit_feedforward(sol, w[:1], mu[:1], 30.0, 0.01)
    with torch.no_grad():
        one = _per_call(lambda: (lambda p: p[1] + (tx[:1] - p[0]) @ Kt.T)(orb(tw[:1], tmu[:1])), calls=50)
        out["orbit_series"] = {"controller_one_sample": one}
    # the machine's peak multiply-add rate (bench/peak.c), against which the C network is rated
    peak_exe = workdir / "peak"
    subprocess.run(["cc", "-O2", "-march=native", str(ROOT / "bench" / "peak.c"), "-o", str(peak_exe)], check=True)
    macs = sum(W.size for W, _ in layers)
    jet_flops = 2 * 3 * macs  # value and two derivatives: one multiply-add each per weight
    libs, u_c, exes = {}, {}, {}
    for prec in ("float64", "float32"):
        c_dir = export(sol, workdir / f"c_{prec}", "c", precision=prec)
        build_shared_library(c_dir)
        libs[prec] = CRegulator(c_dir)
        exes[prec] = latency_program(c_dir, workdir / f"latency_{prec}")
    runs = _runs_in_turn({**exes, "peak": peak_exe})
    peak = {f"{p}_gflops": _pooled(runs["peak"], f"{p}_gflops") for p in ("float64", "float32")}
    peak["chains"] = runs["peak"][0]["chains"]
    for prec in ("float64", "float32"):
        lib, rs = libs[prec], runs[prec]
        loop = {
            k: {**_pooled(rs, k), "rounds_per_run": rs[0]["rounds"], "calls_per_round": rs[0]["calls_per_round"]}
            for k in ("controller_us", "regulator_us")
        }
        one = _per_call(lambda lib=lib: lib.controller(x[:1], w[:1], mu[:1]), calls=200)
        batch = _per_call(lambda lib=lib: lib.controller(x, w, mu), calls=5, rounds=9)
        u_c[prec], bad = lib.controller(x, w, mu)
        reg_us = loop["regulator_us"]["median"]
        peak_g = peak[f"{prec}_gflops"]["median"]
        gflops = jet_flops / reg_us * 1e-3  # the whole regulator's time, the jet's flops
        out["c" if prec == "float64" else "c_float32"] = {
            "flags": " ".join(DEFAULT_FLAGS),
            "precision": prec,
            "timer": "thread CPU time",
            "controller_one_sample_in_c": loop["controller_us"],
            "regulator_one_sample_in_c": loop["regulator_us"],
            "controller_one_sample_via_ctypes": one,
            "controller_batch_per_sample_us": batch["median_us"] / BATCH,
            "controller_batch_throughput_per_s": BATCH / (1e-6 * batch["median_us"]),
            "network_jet_flops": jet_flops,
            "regulator_gflops": gflops,
            "regulator_gflops_at_min": jet_flops / loop["regulator_us"]["min"] * 1e-3,
            "peak_gflops": peak_g,
            "share_of_peak": gflops / peak_g,
            "share_of_peak_at_min": jet_flops / loop["regulator_us"]["min"] * 1e-3 / peak_g,
            "max_abs_diff_vs_torch": float(np.abs(u_c[prec] - u_ref).max()),
            "non_finite_rows": bad,
            "floor_us": 5,
            "aim_us": 4,
        }
    # float32's error, against float64, over every state and input of the regulator
    (p64, c64, _), (p32, c32, _) = libs["float64"].regulator(w, mu), libs["float32"].regulator(w, mu)
    out["c_float32"]["max_rel_error_vs_float64"] = float(
        max(np.max(np.abs(a - b) / np.maximum(1, np.abs(b))) for a, b in ((p32, p64), (c32, c64)))
    )
    out["peak"] = peak
    c_us = out["c"]["controller_one_sample_in_c"]["median"]
    out["ratios_one_sample"] = {
        "torch_eager_over_c": out["torch_eager"]["controller_one_sample"]["median_us"] / c_us,
        "torch_export_over_c": out["torch_export"]["controller_one_sample"]["median_us"] / c_us,
        "c_float64_over_float32": c_us / out["c_float32"]["controller_one_sample_in_c"]["median"],
        "torch_eager_over_c_via_ctypes": out["torch_eager"]["controller_one_sample"]["median_us"]
        / out["c"]["controller_one_sample_via_ctypes"]["median_us"],
    }
    return out


def main() -> int:
    if len(sys.argv) > 1:
        from regsym.solution.loader import load_solution

        sol = load_solution(sys.argv[1])
    else:
        sol = paper_size_solution()
    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(measure(sol, Path(d)), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
