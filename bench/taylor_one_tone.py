"""The one-tone Taylor series before and after a change: the same `regsym baseline --method taylor`
on every shipped one-tone model by this checkout's code and by a git revision's, in one run.

Usage: python bench/taylor_one_tone.py --baseline REV [--reps 3] [--out FILE.json]

For each model (its parameters at mid-range, the order and radius below): the largest difference
of the two codes' coefficient arrays (every degree, sigma and its Lie derivatives, relative to the
largest coefficient), the figures each reports (valid and decay radius, the truncation estimate at
the radius, the residual on the circles) and the solve's wall time (median of --reps runs, the two
codes alternating; the process start and imports included). The revision runs from a git worktree
in a temporary folder (bench/startup.py's ``code_env``: its package first, its own generated code).
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from startup import code_env

ROOT = Path(__file__).resolve().parent.parent
CASES = [  # model, order, radius (None: the model's exo_radius)
    ("helicopter", 9, 6.0),
    ("pendulum", 9, None),
    ("ball_beam", 9, 0.4),
    ("maglev", 9, 1.2),
    ("poly_cascade", 7, 1.5),
    ("nmp_scalar", 7, None),
]


def solve(model: str, order: int, radius, out: Path, code: Path | None) -> tuple[float, dict]:
    meta = json.loads((ROOT / "generated" / model / "manifest.json").read_text())["meta"]
    cmd = [sys.executable, "-m", "regsym", "baseline", model, "--method", "taylor", "--order", str(order)]
    for p in meta["exo_params"]:
        lo, hi = meta["exo_param_ranges"][p]
        cmd += ["--set", f"{p}={(lo + hi) / 2!r}"]
    if radius is not None:
        cmd += ["--radius", str(radius)]
    t = time.perf_counter()
    run = subprocess.run(
        cmd + ["--out", str(out)], capture_output=True, text=True, cwd=code or ROOT, env=code_env(code)
    )
    if run.returncode != 0:
        raise SystemExit(f"{model} ({code or 'current'}): {run.stderr}")
    return time.perf_counter() - t, json.loads(run.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description="One-tone Taylor series: this code against a revision's")
    ap.add_argument("--baseline", required=True, help="the git revision to compare with")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        base = work / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline], cwd=ROOT, check=True)
        try:
            for model, order, radius in CASES:
                times: dict[str, list[float]] = {"current": [], "baseline": []}
                printed = {}
                for rep in range(args.reps):  # alternating: the same machine state for both codes
                    for name, code in (("current", None), ("baseline", base)):
                        sec, out = solve(model, order, radius, work / f"{model}-{name}-{rep}", code)
                        times[name].append(sec)
                        printed[name] = out
                a, b = (np.load(work / f"{model}-{n}-0" / "arrays.npz") for n in ("current", "baseline"))
                coef = [k for k in b.files if k.split("_")[0] in ("sig", "d1", "d2")]
                big = max(float(np.abs(b[k]).max()) for k in coef)
                diff = max(float(np.abs(a[k] - b[k]).max()) for k in coef) / max(big, 1e-300)
                metrics = {
                    n: {
                        k: json.loads((work / f"{model}-{n}-0" / "solution.json").read_text())["metrics"][k]
                        for k in ("valid_radius", "decay_radius", "truncation_estimate_at_radius")
                    }
                    for n in ("current", "baseline")
                }
                row = {
                    "model": model,
                    "order": order,
                    "radius": radius,
                    "coefficients_max_relative_difference": diff,
                    "metrics": metrics,
                    "residual_on_circles": {n: printed[n]["residual_on_circles"] for n in printed},
                    "seconds_median": {n: statistics.median(v) for n, v in times.items()},
                }
                rows.append(row)
                print(json.dumps(row))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, check=False)
    result = {"baseline": args.baseline, "reps": args.reps, "cases": rows}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
