"""Whole-grid benchmark: python bench/grid.py [SOLUTION_DIR] [--repeats N] [--no-old]
(default: runs/bench_pinn from bench/pinn.py). Times the default 264-cell grid (3000 RK4 steps
each) on one thread with the feedforward computed once per cell (fourier, the default) and, in the
same run, with the Solution evaluated at every RK4 stage and the plant in torch (per-stage, the
earlier path): wall and CPU-time medians over the repeats, their ratios and the largest difference
between the two grids' errors. Writes
bench/results/grid_<date>.json."""

import json
import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from regsym.closed_loop.grid.config import load_grid_config  # noqa: E402
from regsym.closed_loop.grid.run import run_grid  # noqa: E402
from regsym.solution.loader import load_solution  # noqa: E402


def grid_errors_diff(a: dict, b: dict) -> float:
    """The largest |difference| of any cell's mean_abs_/max_abs_ error between two grids."""
    diff = 0.0
    for x, y in zip(a["cells"], b["cells"]):
        for k in x:
            if not k.startswith(("mean_abs_", "max_abs_")):
                continue
            if (x[k] is None) != (y[k] is None):
                return float("inf")
            if x[k] is not None:
                diff = max(diff, abs(x[k] - y[k]))
    return diff


def compare(sol, repeats: int = 1, old: bool = True) -> dict:
    """Both feedforward paths on the default grid, alternated (old, new, old, new, ...)."""
    cfg = load_grid_config(None)
    runs = {"per-stage": [], "fourier": []}
    cpu = {"per-stage": [], "fourier": []}
    last = {}
    for _ in range(repeats):
        for kind in ("per-stage", "fourier") if old else ("fourier",):
            t0, c0 = time.perf_counter(), time.thread_time()
            last[kind] = run_grid(sol.gen, sol, cfg, feedforward=kind)
            runs[kind].append(time.perf_counter() - t0)
            cpu[kind].append(time.thread_time() - c0)
    out = {}
    for kind, t in runs.items():
        if t:
            out[kind] = {
                "median_s": statistics.median(t),
                "min_s": min(t),
                "max_s": max(t),
                "runs": len(t),
                "cpu_median_s": statistics.median(cpu[kind]),  # this thread's CPU time
                "seconds": last[kind]["summary"]["seconds"],
            }
    new = last["fourier"]["summary"]
    out["fourier"]["feedforward"] = new["feedforward"]
    out.update({k: new[k] for k in ("cells", "feasible", "median", "mean", "max", "share_diverged")})
    if old:
        out["ratio_old_over_new"] = out["per-stage"]["median_s"] / out["fourier"]["median_s"]
        out["cpu_ratio_old_over_new"] = out["per-stage"]["cpu_median_s"] / out["fourier"]["cpu_median_s"]
        out["max_abs_error_difference"] = grid_errors_diff(last["per-stage"], last["fourier"])
    out.update({"floor_s": 20, "aim_s": 5, "load_average_1min": os.getloadavg()[0]})
    return out


def main() -> int:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 1
    if "--repeats" in sys.argv:
        args.remove(str(repeats))
    torch.set_num_threads(1)
    folder = Path(args[0]) if args else ROOT / "runs" / "bench_pinn"
    sol = load_solution(folder)
    with torch.no_grad():
        result = {
            "solution": str(folder),
            "kind": sol.kind,
            "threads": torch.get_num_threads(),
            **compare(sol, repeats, old="--no-old" not in sys.argv),
        }
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "bench" / "results" / f"grid_{time.strftime('%Y-%m-%d')}.json").write_text(
        json.dumps(result, indent=2) + "\n"
    )
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
