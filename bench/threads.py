"""Training-step time under load: torch's OpenMP threads spinning (OMP_WAIT_POLICY=ACTIVE, libgomp's
default) or sleeping (PASSIVE, regsym's default, set in regsym/__init__.py), with 1 and 2 threads,
on a quiet machine and beside N busy processes (default 2, as a user's other jobs).

Usage: python bench/threads.py [--busy 2] [--reps 3] [--out FILE.json]

Each figure is one process timing 60 Adam steps of a 3-256-256-16 tanh network on 3000 points
(float64, the PINN's dtype); medians of --reps runs, each configuration in turn within one run.
"""

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import time

STEP = r"""
import sys, time, torch
torch.set_num_threads(int(sys.argv[1]))
torch.manual_seed(0)
L = torch.nn.Linear
net = torch.nn.Sequential(L(3, 256), torch.nn.Tanh(), L(256, 256), torch.nn.Tanh(), L(256, 16)).double()
x = torch.randn(3000, 3, dtype=torch.float64)
opt = torch.optim.Adam(net.parameters())
t = time.perf_counter()
for _ in range(60):
    opt.zero_grad()
    net(x).pow(2).mean().backward()
    opt.step()
print(time.perf_counter() - t)
"""


def spin(stop):
    x = 0
    while not stop.is_set():
        x += 1


def timed(threads: int, policy: str) -> float:
    env = dict(os.environ, OMP_WAIT_POLICY=policy)
    out = subprocess.run([sys.executable, "-c", STEP, str(threads)], env=env, capture_output=True, text=True)
    return float(out.stdout.strip())


def measure(reps: int) -> dict:
    runs = {f"{p.lower()}_{t}": [] for p in ("ACTIVE", "PASSIVE") for t in (1, 2)}
    for _ in range(reps):
        for p in ("ACTIVE", "PASSIVE"):
            for t in (1, 2):
                runs[f"{p.lower()}_{t}"].append(timed(t, p))
    out = {k: statistics.median(v) for k, v in runs.items()}
    out["active_2_over_passive_2"] = out["active_2"] / out["passive_2"]
    return out


def main():
    ap = argparse.ArgumentParser(description="Training-step time under load, OpenMP threads spinning or sleeping")
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the timed one (default 2)")
    ap.add_argument("--reps", type=int, default=3, help="runs per configuration (default 3)")
    ap.add_argument("--out", help="write the JSON here")
    args = ap.parse_args()
    result: dict = {"quiet": measure(args.reps), "cpus": os.cpu_count()}
    stop = mp.Event()
    busy = [mp.Process(target=spin, args=(stop,)) for _ in range(args.busy)]
    for p in busy:
        p.start()
    time.sleep(1)
    try:
        result[f"busy_{args.busy}"] = measure(args.reps)
    finally:
        stop.set()
        for p in busy:
            p.join()
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
