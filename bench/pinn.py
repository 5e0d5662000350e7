"""PINN benchmark: train with a config, then compare against orbit collocation inside and
outside the training set. Usage: python bench/pinn.py [configs/paper.toml] [--out runs/bench_pinn]"""

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from regsym.solution.baseline.methods import method  # noqa: E402
from regsym.solution.compare import compare  # noqa: E402
from regsym.solution.pinn.config import load_config, torch_settings  # noqa: E402
from regsym.solution.pinn.train import train  # noqa: E402
from regsym.symbolic.generated import load_generated  # noqa: E402

cfg_path = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "configs" / "paper.toml")
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else ROOT / "runs" / "bench_pinn"
g = load_generated("helicopter")
cfg = load_config(cfg_path)
t0 = time.perf_counter()
with torch_settings(cfg.optim):
    sol = train(g, cfg, out=out)
wall = time.perf_counter() - t0
result = {
    "config": cfg_path,
    "train_seconds": wall,
    "metrics": sol.metrics,
    "final": sol.stats["history"][-1],
    "orbits": [],
}
# trained Omega values: 0.25, 0.5, 1.0, 1.25, 1.5; held out: 0.75 and radii between grid circles
for r, om, seen in (
    (1.0, 0.5, True),
    (5.0, 1.0, True),
    (3.0, 0.25, True),
    (2.25, 0.75, False),
    (4.75, 0.75, False),
    (1.75, 1.25, False),
    (5.5, 0.9, False),
):
    orb = method("orbit").solve(g, {"Omega": om}, radius=r)
    c = compare(sol, orb)
    result["orbits"].append(
        {
            "radius": r,
            "Omega": om,
            "in_training_set": seen,
            "max_abs_error": {k: v["max"] for k, v in c["error"].items()},
            "pinn_residual_max": c["residual_solution"]["max"],
        }
    )
inside = max(max(o["max_abs_error"].values()) for o in result["orbits"] if o["in_training_set"])
outside = max(max(o["max_abs_error"].values()) for o in result["orbits"] if not o["in_training_set"])
result["max_abs_error_seen"] = inside
result["max_abs_error_unseen"] = outside
(ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
name = Path(cfg_path).stem
(ROOT / "bench" / "results" / f"pinn_{name}_{time.strftime('%Y-%m-%d')}.json").write_text(
    json.dumps(result, indent=2) + "\n"
)
print(json.dumps(result, indent=2))
