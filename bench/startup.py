"""Start-up: `regsym --help` and a one-point `regsym eval` of a helicopter PINN, as whole processes.

Usage: python bench/startup.py [--reps 5] [--out FILE.json]

The PINN is a tiny one trained here (its size does not matter: what is timed is importing
torch and regsym, loading and checking the Solution and the generated code, and one jet). Also
timed in the same run: torch.broadcast_shapes' first call, which the generated residuals made
until 2026-12-20 (it imports torch's symbolic-shape machinery). Medians of --reps runs.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TINY = (
    '[network]\nhidden = [16]\n[sampling]\nkind = "polar"\nn_samples = 100\n'
    "[optim]\nepochs = 1\nlm_iterations = 0\n[validation]\nenabled = false\n"
)
BROADCAST = (
    "import time, torch\nt = time.perf_counter()\ntorch.broadcast_shapes((2, 1), (1, 3))\n"
    "print(time.perf_counter() - t)"
)


def wall(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description="Start-up of regsym --help and a one-point PINN eval")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out")
    args = ap.parse_args()
    regsym = [sys.executable, "-m", "regsym"]
    with tempfile.TemporaryDirectory() as d:
        cfg, sol, pts = Path(d) / "tiny.toml", Path(d) / "pinn", Path(d) / "one.csv"
        cfg.write_text(TINY)
        pts.write_text("w1,w2,Omega\n1,0,0.75\n")
        subprocess.run([*regsym, "train", "helicopter", "--config", cfg, "--out", sol], check=True, capture_output=True)
        help_s = [wall([*regsym, "--help"]) for _ in range(args.reps)]
        eval_s = [wall([*regsym, "eval", sol, "--points", pts]) for _ in range(args.reps)]
        bcast = [
            float(subprocess.run([sys.executable, "-c", BROADCAST], capture_output=True, text=True).stdout)
            for _ in range(args.reps)
        ]
    result = {
        "help_median_s": statistics.median(help_s),
        "eval_one_point_median_s": statistics.median(eval_s),
        "broadcast_shapes_first_call_median_s": statistics.median(bcast),
        "runs": {"help": help_s, "eval": eval_s, "broadcast_shapes": bcast},
        "floors": {"help_s": 0.5, "eval_one_point_s": 1.5},
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
