"""Start-up: `regsym --help` and a one-point `regsym eval` of a helicopter PINN, as whole processes.

Usage: python bench/startup.py [--reps 5] [--baseline REV] [--out FILE.json]

The PINN is a tiny one trained here (its size does not matter: what is timed is importing
torch and regsym, loading and checking the Solution and the generated code, and one jet). Also
timed in the same run: torch.broadcast_shapes' first call, which the generated residuals made
until 2026-12-20 (it imports torch's symbolic-shape machinery). Medians of --reps runs.

With ``--baseline REV`` (a git revision) the same commands run with REV's code too (a git worktree
in a temporary folder, its package first on PYTHONPATH, its own generated code), the two
alternating run by run, so that the ratio is measured in one run on the same machine state.
"""

import argparse
import json
import os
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


def wall(cmd, code: Path | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=code or ROOT, env=code_env(code))
    return time.perf_counter() - t


def code_env(code: Path | None) -> dict:
    """The environment that runs ``python -m regsym`` from ``code`` (None: this checkout); run it
    with ``cwd=code`` too: ``python -m`` puts the working directory first on sys.path, before
    PYTHONPATH, so from this checkout it would import this checkout's package."""
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(code), env.get("PYTHONPATH", "")])
    return env


def main():
    ap = argparse.ArgumentParser(description="Start-up of regsym --help and a one-point PINN eval")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--baseline", help="a git revision whose code is timed too, in the same run")
    ap.add_argument("--out")
    args = ap.parse_args()
    regsym = [sys.executable, "-m", "regsym"]
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        codes: dict[str, Path | None] = {"current": None}
        if args.baseline:
            codes["baseline"] = work / "baseline"
            add = ["git", "worktree", "add", "--detach", str(codes["baseline"]), args.baseline]
            subprocess.run(add, cwd=ROOT, check=True)
        try:
            cfg, pts = work / "tiny.toml", work / "one.csv"
            cfg.write_text(TINY)
            pts.write_text("w1,w2,Omega\n1,0,0.75\n")
            runs: dict = {name: {"help": [], "eval": []} for name in codes}
            for name, code in codes.items():
                sol = work / f"pinn-{name}"
                subprocess.run(
                    [*regsym, "train", "helicopter", "--config", cfg, "--out", sol],
                    check=True,
                    capture_output=True,
                    cwd=code or ROOT,
                    env=code_env(code),
                )
            for _ in range(args.reps):  # alternating: the same machine state for both codes
                for name, code in codes.items():
                    runs[name]["help"].append(wall([*regsym, "--help"], code))
                    runs[name]["eval"].append(wall([*regsym, "eval", work / f"pinn-{name}", "--points", pts], code))
            bcast = [
                float(subprocess.run([sys.executable, "-c", BROADCAST], capture_output=True, text=True).stdout)
                for _ in range(args.reps)
            ]
        finally:
            if args.baseline:
                subprocess.run(["git", "worktree", "remove", "--force", str(codes["baseline"])], cwd=ROOT)
    result = {
        "help_median_s": statistics.median(runs["current"]["help"]),
        "eval_one_point_median_s": statistics.median(runs["current"]["eval"]),
        "broadcast_shapes_first_call_median_s": statistics.median(bcast),
        "runs": {"help": runs["current"]["help"], "eval": runs["current"]["eval"], "broadcast_shapes": bcast},
        "floors": {"help_s": 0.5, "eval_one_point_s": 1.5},
    }
    if args.baseline:
        rev = subprocess.run(["git", "rev-parse", args.baseline], cwd=ROOT, capture_output=True, text=True, check=True)
        base = runs["baseline"]
        result["baseline"] = {
            "commit": rev.stdout.strip(),
            "help_median_s": statistics.median(base["help"]),
            "eval_one_point_median_s": statistics.median(base["eval"]),
            "runs": base,
            "eval_baseline_over_current": statistics.median(base["eval"]) / result["eval_one_point_median_s"],
        }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
