"""Coverage of a Solution's certificate over a grid's cells: where it says valid, is it right, and
where it is right, does it say valid?

Usage: python bench/error_map_coverage.py SOLUTION_DIR [--tol 1e-4] [--phases 32] [--remap N]
       [--member NAME=V1,V2,...] [--every K] [--estimator orbit|map] [--random N] [--resonant N]
       [--output refined|network] [--seed S] [--out FILE.json]

--estimator: what a PINN's estimate uses (its ``estimator``): "orbit" (the default: the orbit check
of regsym.solution.orbit_check, the error map where it does not apply) or "map" (the map alone).
--output: a PINN's values (its ``output``): "refined" (the default: Newton's refinement on each
orbit, with its own estimate) or "network" (the network's, the check's estimate of them); with
"refined" measure against a finer reference than its 65 nodes (--phases 96 or more).
--random N adds N cells drawn uniformly in (w1(0), Omega) over the grid's box, --resonant N cells
at the resonances of the plant's undamped zero dynamics (Omega within 0.5 % of omega_0 / k for a
zero i omega_0 of the linearised rows, k <= 16; w1(0) uniform): between any map's nodes, where a
grid's cells may never fall. Each set is counted apart (``random``, ``resonant``).

--remap N measures a PINN's error map again before classifying, refined up to N nodes (0: the
coarse grid alone, as regsym made it before refinement), with the validation's own settings:
the same network judged by two maps in one run.

Every cell (w1(0), Omega) of the model's default grid (for the helicopter the paper's 264) is an
orbit of radius w1(0). Orbit collocation solves it (the reference); the Solution is evaluated on
``--phases`` points of that orbit, and its error is the worst over every state and input of
|value - ref| / max(1, |ref|). Each cell is one of:

  valid_accurate     the Solution calls it valid and is within tol
  valid_wrong        valid, but off by more than tol (must be 0)
  refused_wrong      not valid, and indeed off by more than tol (a right refusal)
  refused_accurate   not valid, though within tol (what the certificate loses)
  no_steady_state    orbit collocation finds none

``coverage`` = valid_accurate / (valid_accurate + refused_accurate): the share of the accurate
cells the Solution certifies. The JSON lists every cell too.

A model with a family (its parameters columns of mu after Omega): the cells are the one-tone
grid's (w1(0) = R/24 .. R, Omega over its range, 11 values) at each member ``--member m=4.2,5.0``
gives (default: the nominal one); ``--every K`` keeps every K-th value of each axis (a coarser
grid: K^2 fewer orbit solves).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from regsym.closed_loop.grid.run import one_tone_axes  # noqa: E402
from regsym.solution.accuracy import orbit_error  # noqa: E402
from regsym.solution.loader import load_solution  # noqa: E402
from regsym.solution.pinn.config import TrainConfig  # noqa: E402
from regsym.solution.pinn.solution import PINNSolution, choose_output  # noqa: E402
from regsym.solution.pinn.validation import map_of, one_thread  # noqa: E402
from regsym.solution.steady import orbit_w  # noqa: E402

KINDS = ("valid_accurate", "valid_wrong", "refused_wrong", "refused_accurate", "no_steady_state")


def classify(sol, r: float, om: float, tol: float, n_phase: int, member=()) -> dict:
    """One cell's entry: its error against orbit collocation, the Solution's estimate and verdict
    (``member``: the family parameters' values, after Omega in mu)."""
    mu = np.array([[om, *member]])
    e = orbit_error(sol, r, mu[0], n_phase)
    w = orbit_w(r, np.array([0.0]))
    valid = bool(sol.valid(w, mu)[0])
    est = sol.error_estimate(w, mu)
    cell = {"w1": r, "Omega": om, **dict(zip(sol.gen.family, member)), "valid": valid, "error": e["worst"]}
    cell["estimate"] = None if est is None or not np.isfinite(est[0]) else float(est[0])
    if e["error"] is None:
        cell["kind"] = "no_steady_state"
    else:
        right = e["worst"] <= tol
        cell["kind"] = ("valid_" if valid else "refused_") + ("accurate" if right else "wrong")
        cell["worst_name"] = e["where"]["name"]
    return cell


def family_axes(gen, sol) -> tuple[np.ndarray, np.ndarray]:
    """(w1 values, Omega values) of a family model's cells: R/24 .. R and 11 values of Omega's
    range, within the Solution's region."""
    reg = sol.region()
    R = min(float(gen.meta["exo_radius"]), reg.radius or np.inf)
    lo, hi = (
        max(gen.meta["exo_param_ranges"]["Omega"][0], reg.mu_lo[0]),
        min(gen.meta["exo_param_ranges"]["Omega"][1], reg.mu_hi[0]),
    )
    return R * np.arange(1, 25) / 24, np.linspace(lo, hi, 11)


def measure(sol, tol: float = 1e-4, n_phase: int = 32, members=None, every: int = 1) -> dict:
    """Every cell of the model's default grid classified (see the module's docstring): the counts,
    the coverage, the refused-though-accurate and valid-though-wrong cells, every cell."""
    if sol.gen.family:
        w1s, oms = family_axes(sol.gen, sol)
        members = members or [tuple(sol.gen.family.values())]
    else:
        axes = one_tone_axes(sol.gen, sol)
        w1s, oms, members = axes["w1"].values(), axes["Omega"].values(), [()]
    t0 = time.perf_counter()
    cells = [
        classify(sol, float(r), float(om), tol, n_phase, m)
        for m in members
        for om in oms[::every]
        for r in w1s[::every]
    ]
    counts = {k: sum(c["kind"] == k for c in cells) for k in KINDS}
    accurate = counts["valid_accurate"] + counts["refused_accurate"]

    def listed(kind):
        fam = list(sol.gen.family)
        return [
            (c["w1"], c["Omega"], *(c[n] for n in fam), c["error"], c["estimate"]) for c in cells if c["kind"] == kind
        ]

    emap = sol.metrics.get("error_map") or {}
    return {
        "model": sol.gen.name,
        "tol": tol,
        "phases": n_phase,
        "cells": len(cells),
        "counts": counts,
        "coverage": counts["valid_accurate"] / accurate if accurate else None,
        "seconds": time.perf_counter() - t0,
        "safety": emap.get("safety"),
        "map": {k: emap.get(k) for k in ("refined", "kink_indicator_max", "kinks")},
        "refused_accurate": listed("refused_accurate"),
        "valid_wrong": listed("valid_wrong"),
        "cell_list": cells,
    }


def resonant_omegas(sol, lo: float, hi: float, k_max: int = 16) -> list[float]:
    """omega_0 / k within [lo, hi] for each undamped zero of the rows' pencil at the trim (i omega_0,
    omega_0 > 0; in discrete time e^{i omega_0}: bench/resonant_error.py's ``undamped``), k = 1..k_max."""
    sys.path.insert(0, str(ROOT / "bench"))
    from resonant_error import undamped

    freqs = undamped(sol)
    return [f / k for f in freqs for k in range(1, k_max + 1) if lo <= f / k <= hi]


def extra_cells(sol, kind: str, n: int, seed: int, tol: float, n_phase: int) -> dict:
    """``n`` cells off the grid (``kind`` "random" or "resonant", see the docstring), classified and
    counted like the grid's."""
    axes = one_tone_axes(sol.gen, sol)
    w1s, oms = np.asarray(list(axes["w1"].values())), np.asarray(list(axes["Omega"].values()))
    lo, hi, R = float(oms.min()), float(oms.max()), float(w1s.max())
    rng = np.random.default_rng(seed)
    if kind == "random":
        pairs = [(R * (1 - rng.random()), lo + (hi - lo) * rng.random()) for _ in range(n)]
    else:
        lines = resonant_omegas(sol, lo, hi)
        if not lines:
            return {"cells": 0, "note": "no undamped zero of the linearised rows resonates in the range"}
        pairs = []
        for _ in range(n):
            om = float(np.clip(lines[rng.integers(len(lines))] * (1 + 0.005 * (2 * rng.random() - 1)), lo, hi))
            pairs.append((R * (1 - rng.random()), om))
    cells = [classify(sol, r, om, tol, n_phase) for r, om in pairs]
    counts = {k: sum(c["kind"] == k for c in cells) for k in KINDS}
    accurate = counts["valid_accurate"] + counts["refused_accurate"]
    return {
        "cells": len(cells),
        "seed": seed,
        "counts": counts,
        "coverage": counts["valid_accurate"] / accurate if accurate else None,
        "valid_wrong": [(c["w1"], c["Omega"], c["error"], c["estimate"]) for c in cells if c["kind"] == "valid_wrong"],
        **({"lines": resonant_omegas(sol, lo, hi)} if kind == "resonant" else {}),
        "cell_list": cells,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="Coverage of a Solution's certificate over a grid's cells")
    ap.add_argument("solution", help="a Solution folder (e.g. runs/pinn)")
    ap.add_argument("--tol", type=float, default=1e-4, help="the accuracy a cell must reach (default 1e-4)")
    ap.add_argument("--phases", type=int, default=32, help="points per orbit (default 32)")
    ap.add_argument("--remap", type=int, help="measure the error map again, refined up to this many nodes")
    ap.add_argument("--safety", type=float, help="with --remap: the map's safety factor (default regsym's)")
    ap.add_argument("--member", help="a family's members: NAME=V1,V2,... (one family parameter)")
    ap.add_argument("--every", type=int, default=1, help="keep every K-th value of each axis (default 1)")
    ap.add_argument("--estimator", choices=("orbit", "map"), default="orbit", help="a PINN's estimate (default orbit)")
    ap.add_argument(
        "--output",
        choices=("refined", "network"),
        help="a PINN's values (default: refined, network with --estimator map)",
    )
    ap.add_argument("--random", type=int, default=0, help="add this many cells drawn uniformly off the grid")
    ap.add_argument("--resonant", type=int, default=0, help="add this many cells at the zero dynamics' resonances")
    ap.add_argument("--seed", type=int, default=0, help="of the --random and --resonant draws (default 0)")
    ap.add_argument("--out", help="write the JSON here (default: print it)")
    args = ap.parse_args(argv)
    sol = load_solution(args.solution)
    if isinstance(sol, PINNSolution):
        sol.estimator = args.estimator
    elif args.estimator != "orbit":
        sys.exit(f"--estimator: {args.solution} is not a PINN (its estimate is its own)")
    choose_output(sol, args.output, "--output", args.solution)  # refined needs the check: refused with --estimator map
    members = None
    if args.member:
        name, _, vals = args.member.partition("=")
        if list(sol.gen.family) != [name]:
            sys.exit(f"--member: {name} is not the family parameter of {sol.gen.name} ({', '.join(sol.gen.family)})")
        members = [(float(v),) for v in vals.split(",")]
    remap_seconds = None
    if args.remap is not None:
        if not isinstance(sol, PINNSolution):
            sys.exit(f"--remap: {args.solution} is not a PINN (no error map to measure again)")
        saved = sol.config["train"]
        cfg = TrainConfig.from_mapping(
            {**saved, "validation": {**saved["validation"], "max_nodes": args.remap}}, "--remap"
        )
        t = time.perf_counter()
        with one_thread():  # as the training's validation measures it
            sol.metrics["error_map"] = map_of(sol, cfg.validation, refine=True)
        remap_seconds = time.perf_counter() - t
        if args.safety is not None:
            sol.metrics["error_map"]["safety"] = args.safety
    result = {"solution": str(args.solution), **measure(sol, args.tol, args.phases, members, args.every)}
    result.update(remap=args.remap, remap_seconds=remap_seconds, estimator=args.estimator)
    result["output"] = getattr(sol, "output", None)
    for kind in ("random", "resonant"):
        n = getattr(args, kind)
        if n:
            if sol.gen.family or not sol.gen.one_tone:
                sys.exit(f"--{kind}: cells off the grid are drawn for a one-tone model without a family")
            result[kind] = extra_cells(sol, kind, n, args.seed, args.tol, args.phases)
    text = json.dumps(result, indent=1) + "\n"
    if args.out:
        Path(args.out).write_text(text)
    keys = ("model", "cells", "counts", "coverage", "seconds", "remap_seconds", "safety", "map", "estimator", "output")
    summary = {k: result[k] for k in keys}
    for kind in ("random", "resonant"):
        if kind in result:
            summary[kind] = {k: v for k, v in result[kind].items() if k != "cell_list"}
    print(json.dumps(summary, indent=1))
    return result


if __name__ == "__main__":
    main()
