"""Whole-grid benchmark: python bench/grid.py SOLUTION_DIR  (default: runs/bench_pinn from bench/pinn.py).
Times the default 264-cell grid (3000 RK4 steps each) on one thread and writes bench/results/grid_<date>.json."""
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from regsym.grid import load_grid_config, run_grid  # noqa: E402
from regsym.solution import load_solution  # noqa: E402

torch.set_num_threads(1)
folder = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "runs" / "bench_pinn"
sol = load_solution(folder)
t0 = time.perf_counter()
out = run_grid(sol.gen, sol, load_grid_config(None))
wall = time.perf_counter() - t0
result = {"solution": str(folder), "kind": sol.kind, "wall_s": wall, "floor_s": 120, "aim_s": 15,
          "threads": torch.get_num_threads(), **out["summary"]}
(ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
(ROOT / "bench" / "results" / f"grid_{time.strftime('%Y-%m-%d')}.json").write_text(json.dumps(result, indent=2) + "\n")
print(json.dumps(result, indent=2))
