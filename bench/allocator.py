"""The training's two heaviest phases under three memory set-ups: glibc's default allocator; regsym's
(regsym/allocator.py: large blocks from the heap, freed memory kept for reuse); and that plus
torch's transparent huge pages (``THP_MEM_ALLOC_ENABLE=1``: tried, not regsym's default, see
docs/pinn.md). With 1 and 2 threads, on a quiet machine and beside N busy processes (default 2,
as a user's other jobs).

Usage: python bench/allocator.py [--model helicopter] [--phase lm|features] [--iterations 10]
                                 [--threads 1 2] [--busy 2] [--reps 3] [--out FILE.json]

Each figure is one fresh process timing, on the default training points, either ``--iterations``
iterations of the training's own Levenberg-Marquardt (regsym.solution.pinn.optimizers) from the
default network after its 10 Adam epochs (``--phase lm``), or the default random-feature fit
(regsym.solution.pinn.train._random_features: its Gauss-Newton least-squares solves, ``--phase
features``): wall seconds, user and system seconds and minor page faults; medians of --reps runs,
the configurations interleaved. Each configuration's losses are listed: the memory set-up changes
no number (the thread count changes the round-off).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.threads import spin  # noqa: E402 (after the path)

CHILD = r"""
import json, resource, sys, time
from dataclasses import replace
import regsym  # before torch: its OpenMP threads then sleep while they wait (regsym/__init__.py)
import torch
model, phase, iterations, threads = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
keep = sys.argv[5] == "1"
if keep:
    from regsym.allocator import keep_freed_memory
    assert keep_freed_memory()
from regsym.solution.baseline.common import check_square
from regsym.solution.pinn.config import TrainConfig
from regsym.solution.pinn.loss import Loss
from regsym.solution.pinn.optimizers import adam_epoch, levenberg_marquardt
from regsym.solution.pinn.sampling import training_set
from regsym.solution.pinn.train import _random_features, build_network
from regsym.symbolic.generated import load_generated

gen, cfg = load_generated(model), TrainConfig()
form = check_square(gen, None, cfg.validation.anchor)["name"]
torch.manual_seed(cfg.optim.seed)
torch.set_num_threads(threads)
w, mu, info = training_set(gen, form, cfg.sampling, cfg.optim.seed)
loss = Loss(gen, form, cfg.loss, cfg.optim.lie, "cpu")
W, MU = torch.as_tensor(w), torch.as_tensor(mu)
if phase == "lm":
    net = build_network(gen, form, cfg.network, torch.float64, info["radius"])
    adam = torch.optim.Adam(net.parameters(), lr=cfg.optim.lr_init)
    for epoch in range(cfg.optim.epochs):
        adam_epoch(net, loss, W, MU, cfg.optim, 0.0, adam=adam, epoch=epoch)
ru0, t = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
if phase == "lm":
    entry = levenberg_marquardt(net, loss, W, MU, replace(cfg.optim, lm_iterations=iterations), 0.0)
else:
    entry = _random_features(gen, form, cfg.network, cfg.optim, info["radius"], loss, W, MU, 0.0, None)[1][0]
wall, ru1 = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"wall": wall, "user": ru1.ru_utime - ru0.ru_utime, "sys": ru1.ru_stime - ru0.ru_stime,
                  "minflt": ru1.ru_minflt - ru0.ru_minflt, "loss": entry["loss"]}))
"""

SETUPS = {"default": (False, "0"), "keep": (True, "0"), "keep_thp": (True, "1")}  # name: (keep, THP_MEM_ALLOC_ENABLE)


def timed(model: str, phase: str, iterations: int, threads: int, setup: str) -> dict:
    keep, thp = SETUPS[setup]
    out = subprocess.run(
        [sys.executable, "-c", CHILD, model, phase, str(iterations), str(threads), "1" if keep else "0"],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT), THP_MEM_ALLOC_ENABLE=thp),
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(model: str, phase: str, iterations: int, threads: list[int], reps: int) -> dict:
    configs = [(a, t) for a in SETUPS for t in threads]
    runs: dict[str, list[dict]] = {f"{a}_{t}": [] for a, t in configs}
    for _ in range(reps):
        for a, t in configs:
            runs[f"{a}_{t}"].append(timed(model, phase, iterations, t, a))
    out: dict = {
        k: {f: statistics.median(r[f] for r in v) for f in ("wall", "user", "sys", "minflt")} for k, v in runs.items()
    }
    out["losses"] = {k: sorted({r["loss"] for r in v}) for k, v in runs.items()}
    for t in threads:
        out[f"default_over_keep_thp_{t}"] = out[f"default_{t}"]["wall"] / out[f"keep_thp_{t}"]["wall"]
    return out


def main():
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--model", default="helicopter")
    ap.add_argument("--phase", choices=["lm", "features"], default="lm")
    ap.add_argument("--iterations", type=int, default=10, help="LM iterations (--phase lm)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the loaded runs (default 2)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", help="write the JSON here (default: print it)")
    args = ap.parse_args()
    result = {
        "model": args.model,
        "phase": args.phase,
        "iterations": args.iterations if args.phase == "lm" else None,
        "cpus": os.cpu_count(),
        "quiet": measure(args.model, args.phase, args.iterations, args.threads, args.reps),
    }
    stop = mp.Event()
    busy = [mp.Process(target=spin, args=(stop,), daemon=True) for _ in range(args.busy)]
    for p in busy:
        p.start()
    try:
        result[f"beside_{args.busy}_busy"] = measure(args.model, args.phase, args.iterations, args.threads, args.reps)
    finally:
        stop.set()
        for p in busy:
            p.join()
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
