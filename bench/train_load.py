"""Default training time beside busy processes: `regsym train MODEL` (no config) as a whole process,
with N other processes spinning on the cores (default 2: a user's other jobs on a 2-core laptop),
optionally beside the same training of an earlier revision in the same run.

Usage: python bench/train_load.py [--models helicopter,maglev | all] [--busy 2]
                                  [--baseline REV] [--out FILE.json]

With ``--baseline REV`` (a git revision) each model is trained by REV's code too (a git worktree
in a temporary folder, its package first on PYTHONPATH, with its own models and generated code), one
after the other under the same load; the JSON gives both times and their ratio. Each training
runs once: a default training takes minutes, and the figure asked of it is a ceiling (floors:
every shipped model within 600 s, the helicopter within 300 s, with two busy processes).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.threads import spin  # noqa: E402 (after the path)

FLOORS_S = {"helicopter": 300.0}
FLOOR_S = 600.0


def shipped_models() -> list[str]:
    """The shipped models the PINN trains on: one tone (the training refuses several so far)."""
    out = []
    for p in sorted((ROOT / "models").glob("*.py")):
        manifest = ROOT / "generated" / p.stem / "manifest.json"
        if not p.stem.startswith("_") and "exo_tones" not in json.loads(manifest.read_text())["meta"]:
            out.append(p.stem)
    return out


def train_once(model: str, code: Path | None, work: Path, extra: list[str] | None = None) -> dict:
    """One default training of ``model`` by this checkout's code, or by the package in ``code``
    (``extra``: further arguments of `regsym train`, e.g. an anchor); wall seconds, and what the
    Solution says of itself."""
    out = work / f"{model}-{'baseline' if code else 'current'}"
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(code), env.get("PYTHONPATH", "")])
    t = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "regsym", "train", model, "--out", str(out), *(extra or [])],
        cwd=code or ROOT,  # python -m puts the working directory first on sys.path, before PYTHONPATH
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t
    entry: dict = {"seconds": wall, "exit": run.returncode}
    sol = out / "solution.json"
    if sol.is_file():
        d = json.loads(sol.read_text())
        v = d["metrics"].get("validation", {})
        phases = {}
        for h in d["stats"].get("history", []):
            phases[h["phase"]] = h["seconds"]  # the phase's end, in seconds from the start
        node_errors = [e for row in d["metrics"].get("error_map", {}).get("worst", []) for e in row if e is not None]
        entry.update(
            method=d["metrics"].get("method"),
            median_node_error=float(np.median(node_errors)) if node_errors else None,
            nodes_within_tol=v.get("nodes_within_tol"),
            nodes_with_reference=v.get("nodes_with_reference"),
            worst=v.get("worst"),
            validation_seconds=v.get("seconds"),
            phase_ends_s=phases,
        )
    else:
        entry["stderr_tail"] = run.stderr[-2000:]
    return entry


def main():
    ap = argparse.ArgumentParser(description="Default training time beside busy processes")
    ap.add_argument("--models", default="helicopter", help="comma-separated model names, or all (default helicopter)")
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the training (default 2)")
    ap.add_argument("--baseline", help="a git revision whose code is timed too, in the same run")
    ap.add_argument("--train-args", default="", help='further arguments of every training, e.g. "--anchor min-norm"')
    ap.add_argument("--out", help="write the JSON here")
    args = ap.parse_args()
    extra = args.train_args.split()
    models = shipped_models() if args.models == "all" else args.models.split(",")
    result: dict = {
        "busy": args.busy,
        "cpus": os.cpu_count(),
        "baseline": args.baseline,
        "train_args": extra,
        "models": {},
    }
    if args.baseline:
        rev = subprocess.run(["git", "rev-parse", args.baseline], cwd=ROOT, capture_output=True, text=True, check=True)
        result["baseline_commit"] = rev.stdout.strip()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    result["commit"] = head.stdout.strip()
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True
    )
    result["uncommitted_changes"] = bool(dirty.stdout.strip())  # "current" is the working tree, not the commit
    stop = mp.Event()
    busy = [mp.Process(target=spin, args=(stop,)) for _ in range(args.busy)]
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        code = None
        if args.baseline:
            code = work / "baseline"
            subprocess.run(["git", "worktree", "add", "--detach", str(code), args.baseline], cwd=ROOT, check=True)
        for p in busy:
            p.start()
        try:
            for m in models:
                entry: dict = {"current": train_once(m, None, work, extra)}
                if code is not None:
                    entry["baseline"] = train_once(m, code, work, extra)
                    entry["baseline_over_current"] = entry["baseline"]["seconds"] / entry["current"]["seconds"]
                entry["floor_s"] = FLOORS_S.get(m, FLOOR_S)
                now = entry["current"]
                entry["within_floor"] = now["exit"] == 0 and now["seconds"] <= entry["floor_s"]
                result["models"][m] = entry
                print(m, json.dumps(entry), flush=True)
        finally:
            stop.set()
            for p in busy:
                p.join()
            if code is not None:
                subprocess.run(["git", "worktree", "remove", "--force", str(code)], cwd=ROOT)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
