"""`make bench`: every budget of docs/budgets.md, measured on this machine
(the PINN with the default training; `--full`: configs/paper.toml, `--quick`: configs/quick.toml).

Prints one JSON object and writes it to bench/results/<date>.json, with a Markdown
summary beside it (<date>.md). Timings are medians of repeated runs after a warm-up,
with min and max beside them; ratios come from the same run.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


# held-out helicopter orbits (r, Omega): between the training values, and (4, 1.5) next to the
# singular band Omega^2 r -> g, where the main-rotor thrust vanishes
HELD_OUT = [
    (1.0, 0.5),
    (2.25, 0.75),
    (5.0, 1.0),
    (6.0, 0.8),
    (3.0, 1.25),
    (4.0, 1.5),
    (5.5, 0.4),
    (3.75, 1.1),
    (0.6, 1.4),
]


def timed(fn, repeats: int, warmup: int = 1):
    for _ in range(warmup):
        out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "runs": repeats}


def main() -> int:
    from regsym.solution.baseline.methods import method
    from regsym.symbolic.generated import load_generated

    torch.set_num_threads(1)
    out = {
        "date": datetime.date.today().isoformat(),
        "machine": {
            "cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "platform": platform.platform(),
        },
    }
    derive_times = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "regsym", "derive", "helicopter"], check=True, capture_output=True)
        derive_times.append(time.perf_counter() - t0)
    out["derive_helicopter"] = {
        "median_s": statistics.median(derive_times),
        "min_s": min(derive_times),
        "max_s": max(derive_times),
        "runs": 3,
        "floor_s": 60,
        "aim_s": 10,
    }
    g = load_generated("helicopter")
    for R, om in ((2.25, 0.75), (4.0, 1.5)):
        sol, t = timed(lambda R=R, om=om: method("orbit").solve(g, {"Omega": om}, radius=R), repeats=5)
        out[f"orbit_r{R}_Omega{om}"] = {
            **t,
            "residual_nodes": sol.metrics["residual_nodes"],
            "residual_offgrid": sol.metrics["residual_offgrid"],
            "harmonics": sol.metrics["harmonics"],
            "floor_s": 5,
            "aim_s": 0.5,
        }
    sol, t = timed(lambda: method("disc").solve(g, {"Omega": 1.0}, radius=6.0), repeats=3)
    out["disc_R6_Omega1"] = {
        **t,
        "interpolation_error": sol.metrics["interpolation_error"],
        "max_orbit_residual": sol.metrics["max_orbit_residual"],
        "floor_s": 120,
    }
    sol, t = timed(lambda: method("taylor", order=9).solve(g, {"Omega": 0.5}), repeats=3)
    out["taylor_order9_Omega0.5"] = {**t, "residual_on_circles": sol.metrics["residual_on_circles"]["9"]}
    from bench.solvers import measure_solvers  # Newton and Ipopt on the same orbits, in this run

    out["orbit_newton_vs_ipopt"] = measure_solvers()

    # PINN: the default training (no config) unless --full (the paper's) or --quick; every state
    # and input against orbit collocation on held-out orbits; then its grid
    from regsym.solution.accuracy import orbit_error
    from regsym.solution.pinn.config import load_config, torch_settings
    from regsym.solution.pinn.train import train

    cfg_name = "paper" if "--full" in sys.argv else "quick" if "--quick" in sys.argv else "default"
    cfg = load_config(None if cfg_name == "default" else ROOT / "configs" / f"{cfg_name}.toml")
    t0 = time.perf_counter()
    with torch_settings(cfg.optim):
        pinn = train(g, cfg)
    train_s = time.perf_counter() - t0
    orbits = [orbit_error(pinn, r, [om]) for r, om in HELD_OUT]  # the network's own values
    try:
        pinn.output = "refined"  # what eval, compare and grid give: Newton's refinement on each orbit
        refined = [orbit_error(pinn, r, [om], 128) for r, om in HELD_OUT]
    finally:
        pinn.output = "network"
    out["pinn_train"] = {
        "config": cfg_name,
        "seconds": train_s,
        "method": pinn.metrics.get("method"),
        "candidates": pinn.metrics.get("candidates"),
        "training_seconds": pinn.stats.get("training_seconds"),
        "floor_s": 600,
        "aim_s": 180,
        "metric": "|v - ref| / max(1, |ref|)",
        "validation": pinn.metrics.get("validation"),
        "held_out": [{k: e.get(k) for k in ("radius", "mu", "worst", "where", "error", "reason")} for e in orbits],
        "held_out_refined": [{k: e.get(k) for k in ("radius", "mu", "worst", "where", "reason")} for e in refined],
    }
    # the certificate: over the grid's cells, where the error map says valid, is it right, and where
    # it is right, does it say valid (against orbit collocation on each cell's orbit)
    from bench.error_map_coverage import measure as coverage

    out["coverage"] = {k: v for k, v in coverage(pinn).items() if k != "cell_list"}  # the network's values
    try:
        pinn.output = "refined"  # the refined values, against a reference finer than their 65 nodes
        out["coverage_refined"] = {k: v for k, v in coverage(pinn, n_phase=96).items() if k != "cell_list"}
    finally:
        pinn.output = "network"
    # the grid with the feedforward once per cell (the default) and, in the same run, at every RK4 stage
    from bench.grid import compare

    with torch.no_grad():
        out["grid"] = compare(pinn, repeats=1)
    out["grid"]["seconds"] = out["grid"]["fourier"]["median_s"]
    # evaluation latency and throughput: always on a paper-size network (the cost does not
    # depend on the weights' values, so the quick run uses one trained for one epoch)
    import tempfile

    from bench.export import measure, paper_size_solution

    with tempfile.TemporaryDirectory() as d:
        out["evaluation"] = measure(pinn if cfg_name == "paper" else paper_size_solution(), Path(d))
    res_dir = ROOT / "bench" / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2)
    (res_dir / f"{out['date']}.json").write_text(text + "\n")
    (res_dir / f"{out['date']}.md").write_text(summary_markdown(out))
    print(text)
    return 0


def _held_out_rows(entries: list, label: str, floor: str, aim: str) -> list[tuple]:
    """The summary's rows of held-out orbits: each one's worst error over every state and input."""
    return [
        (
            f"{label} vs orbit ({e['radius']:g}, {e['mu'][0]:g}), worst state/input",
            "no reference" if e["worst"] is None else f"{e['worst']:.1e} ({e['where']['name']})",
            floor,
            aim,
        )
        for e in entries
    ]


def _coverage_row(cov: dict, label: str) -> tuple:
    """The summary's row of a coverage count (bench/error_map_coverage.py)."""
    c = cov["counts"]
    accurate = c["valid_accurate"] + c["refused_accurate"]
    return (
        label,
        f"{c['valid_accurate']} of {accurate} ({cov['coverage']:.0%}; {c['valid_wrong']} wrong)",
        ">= 95 %, 0 wrong",
        "",
    )


def summary_markdown(out: dict) -> str:
    from bench.solvers import markdown_rows

    ev = out["evaluation"]
    rows = [
        ("derive helicopter", f"{out['derive_helicopter']['median_s']:.2f} s", "< 60 s", "< 10 s"),
        *(
            (k, f"{v['median_s']:.3f} s (residual {v['residual_nodes']:.1e})", "< 5 s", "< 0.5 s")
            for k, v in out.items()
            if k.startswith("orbit_r")  # the timed orbits (orbit_newton_vs_ipopt has rows of its own)
        ),
        ("disc R=6, Omega=1", f"{out['disc_R6_Omega1']['median_s']:.2f} s", "", ""),
        ("Taylor order 9", f"{out['taylor_order9_Omega0.5']['median_s']:.3f} s", "", ""),
        *markdown_rows(out.get("orbit_newton_vs_ipopt", [])),
        (
            f"PINN training ({out['pinn_train']['config']}), with validation",
            f"{out['pinn_train']['seconds']:.0f} s",
            "< 600 s",
            "< 180 s",
        ),
        *_held_out_rows(out["pinn_train"]["held_out"], "PINN", "< 1e-4", "< 1e-6"),
        _coverage_row(out["coverage"], "error map: accurate cells certified (valid though wrong)"),
        *_held_out_rows(out["pinn_train"]["held_out_refined"], "refined PINN", "< 1e-6", "< 1e-8"),
        _coverage_row(out["coverage_refined"], "refined output: accurate cells certified (valid though wrong)"),
        ("grid median of mean abs e_z", f"{out['grid']['median']:.2e} m", "< 1e-2 m", "< 1e-5 m"),
        (
            "whole grid, feedforward once per cell",
            f"{out['grid']['seconds']:.1f} s wall, "
            f"{out['grid']['fourier']['cpu_median_s']:.1f} s CPU ({out['grid']['cells']} cells)",
            "< 20 s",
            "< 5 s",
        ),
        (
            "whole grid, Solution at every RK4 stage and torch plant (the earlier path)",
            f"{out['grid']['per-stage']['median_s']:.1f} s wall, {out['grid']['per-stage']['cpu_median_s']:.1f} s CPU: "
            f"{out['grid']['ratio_old_over_new']:.1f}x the new ({out['grid']['cpu_ratio_old_over_new']:.1f}x in CPU); "
            f"errors within {out['grid']['max_abs_error_difference']:.1e}",
            "",
            "",
        ),
        (
            "C controller, one evaluation (float64)",
            f"{ev['c']['controller_one_sample_in_c']['median']:.2f} us "
            f"(min {ev['c']['controller_one_sample_in_c']['min']:.2f}), "
            f"{ev['c']['regulator_gflops']:.0f} GFLOP/s = {100 * ev['c']['share_of_peak']:.0f} % of the peak "
            f"{ev['c']['peak_gflops']:.0f}",
            "< 5 us",
            "< 4 us",
        ),
        (
            "C controller, one evaluation (float32 network)",
            f"{ev['c_float32']['controller_one_sample_in_c']['median']:.2f} us "
            f"(min {ev['c_float32']['controller_one_sample_in_c']['min']:.2f}), "
            f"{ev['c_float32']['regulator_gflops']:.0f} GFLOP/s = {100 * ev['c_float32']['share_of_peak']:.0f} % of "
            f"the peak {ev['c_float32']['peak_gflops']:.0f}; error vs float64 "
            f"{ev['c_float32']['max_rel_error_vs_float64']:.1e}",
            "< 5 us",
            "< 4 us",
        ),
        (
            "C controller from Python (ctypes), one sample",
            f"{ev['c']['controller_one_sample_via_ctypes']['median_us']:.0f} us",
            "< 50 us",
            "",
        ),
        (
            "orbit series controller (simulate's, outside its batched stages), one sample",
            f"{ev['orbit_series']['controller_one_sample']['median_us']:.0f} us",
            "",
            "",
        ),
        ("C controller, batch of 1000 (ctypes)", f"{ev['c']['controller_batch_per_sample_us']:.1f} us/sample", "", ""),
        (
            "torch eager controller, one / batch",
            f"{ev['torch_eager']['controller_one_sample']['median_us']:.0f} us / "
            f"{ev['torch_eager']['controller_batch_per_sample_us']:.1f} us/sample",
            "",
            "",
        ),
        (
            "torch.export controller, one / batch",
            f"{ev['torch_export']['controller_one_sample']['median_us']:.0f} us / "
            f"{ev['torch_export']['controller_batch_per_sample_us']:.1f} us/sample",
            "",
            "",
        ),
    ]
    m = out["machine"]
    lines = [
        f"# make bench, {out['date']}",
        "",
        f"{m['cores']} cores, torch {m['torch']} with {m['torch_threads']} thread(s), "
        f"Python {m['python']}, {m['platform']}; C flags `{ev['c']['flags']}`; "
        f"network of {ev['network_parameters']} parameters for the evaluation rows.",
        "",
        "| what | measured | floor | aim |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    r = ev["ratios_one_sample"]
    lines += [
        "",
        f"One-sample ratios: torch eager / C = {r['torch_eager_over_c']:.0f}x, "
        f"torch.export / C = {r['torch_export_over_c']:.0f}x, C float64 / float32 = "
        f"{r['c_float64_over_float32']:.2f}x, torch eager / C via ctypes = "
        f"{r['torch_eager_over_c_via_ctypes']:.0f}x. Times are thread CPU time (the machine is "
        f"shared); load average {out['grid']['load_average_1min']:.1f} at the grid.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
