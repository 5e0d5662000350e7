"""How much of a Solution's error is resonant: per grid cell, the error against orbit collocation
split by harmonic into the part near a resonance of the plant's undamped zero dynamics and the rest.

Usage: python bench/resonant_error.py SOLUTION_DIR [--max-accel 4.905] [--band 0.05] [--phases 64]
       [--output refined|network] [--out FILE.json]

A zero i omega_0 of the linearised rows' pencil at the trim (an undamped mode of the zero dynamics,
:func:`regsym.solution.pinn.row_sensitivity.zero_dynamics`) makes the steady state's k-th harmonic
resonant where k Omega is near omega_0. On each cell (w1(0), Omega) of the model's default grid
whose peak acceleration w1(0) Omega^2 is below ``--max-accel`` (default 0.5 g = 4.905: the
helicopter's cells off its singular band, r Omega^2 / g < 0.5), the error e(theta) = v - ref of
every state and input over ``--phases`` phases of the orbit is split by its Fourier harmonics:
those k with |k Omega - omega_0| <= band x omega_0 for some omega_0 are the resonant part, the
others the rest. Each part's worst over the names, scaled as the accuracy metric scales (max(1,
|ref|) per point), is recorded beside the total; the summary gives the median, 90th percentile
and worst of each over the cells.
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
from regsym.errors import NumericalError  # noqa: E402
from regsym.solution.accuracy import reference_on_orbit, steady_state_names  # noqa: E402
from regsym.solution.loader import load_solution  # noqa: E402
from regsym.solution.pinn.row_sensitivity import zero_dynamics  # noqa: E402
from regsym.solution.pinn.solution import choose_output  # noqa: E402
from regsym.solution.protocol import steady_state  # noqa: E402


def undamped(sol) -> list[float]:
    """omega_0 > 0 of each undamped zero of the rows' pencil at the trim: on the imaginary axis, i
    omega_0 (in discrete time on the unit circle, e^{i omega_0}: omega_0 an angle per step, as the
    tone's)."""
    z = zero_dynamics(sol.gen, sol.formulation)
    if sol.gen.discrete:
        return sorted({round(float(np.angle(v)), 9) for v in z if abs(abs(v) - 1) <= 1e-9 and np.angle(v) > 0})
    return sorted({round(float(v.imag), 9) for v in z if abs(v.real) <= 1e-9 * abs(v) and v.imag > 0})


def split(err: np.ndarray, scale: np.ndarray, omega: float, freqs: list[float], band: float) -> tuple[float, float]:
    """(resonant, rest): the worst of each part of err [P] over the phases, divided by scale [P]."""
    P = len(err)
    c = np.fft.fft(err)
    k = np.abs(np.fft.fftfreq(P, d=1.0 / P))
    near = np.zeros(P, dtype=bool)
    for f in freqs:
        near |= np.abs(k * omega - f) <= band * f
    res = np.real(np.fft.ifft(np.where(near, c, 0)))
    rest = np.real(np.fft.ifft(np.where(near, 0, c)))
    return float(np.max(np.abs(res) / scale)), float(np.max(np.abs(rest) / scale))


def measure(sol, max_accel: float, band: float, n_phase: int) -> dict:
    gen = sol.gen
    freqs = undamped(sol)
    axes = one_tone_axes(gen, sol)
    names = steady_state_names(sol)
    sol.valid = lambda w, mu: np.ones(len(w), dtype=bool)  # every cell's values, valid or not
    cells = []
    t0 = time.perf_counter()
    for om in axes["Omega"].values():
        for r in axes["w1"].values():
            a = float(r) * float(om) ** 2
            if a >= max_accel:
                continue
            try:
                w, m, ref = reference_on_orbit(gen, sol.formulation, float(r), np.array([om]), n_phase)
            except NumericalError:
                continue
            ss = steady_state(sol, w, m)
            total, resonant, rest = 0.0, 0.0, 0.0
            for n in names:
                e = np.asarray(ss[n], dtype=float) - ref[n]
                scale = np.maximum(1.0, np.abs(ref[n]))
                total = max(total, float(np.max(np.abs(e) / scale)))
                a_res, a_rest = split(e, scale, float(om), freqs, band)
                resonant, rest = max(resonant, a_res), max(rest, a_rest)
            cell = {"w1": float(r), "Omega": float(om), "accel": a}
            cells.append({**cell, "total": total, "resonant": resonant, "rest": rest})

    def stats(key):
        v = np.array([c[key] for c in cells])
        return {"median": float(np.median(v)), "p90": float(np.quantile(v, 0.9)), "worst": float(v.max())}

    return {
        "model": gen.name,
        "undamped_frequencies": freqs,
        "band": band,
        "max_accel": max_accel,
        "phases": n_phase,
        "cells": len(cells),
        "seconds": time.perf_counter() - t0,
        "total": stats("total"),
        "resonant": stats("resonant"),
        "rest": stats("rest"),
        "within_1e-6": {k: sum(c[k] <= 1e-6 for c in cells) for k in ("total", "rest")},
        "cell_list": cells,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="A Solution's error split into its resonant harmonics and the rest")
    ap.add_argument("solution", help="a Solution folder (e.g. runs/pinn)")
    ap.add_argument("--max-accel", type=float, default=4.905, help="w1(0) Omega^2 below this (4.905)")
    ap.add_argument("--band", type=float, default=0.05, help="|k Omega - omega_0| <= band omega_0 is resonant")
    ap.add_argument("--phases", type=int, default=64, help="phases per orbit (default 64)")
    ap.add_argument("--output", choices=("refined", "network"), help="a PINN's values (default: refined)")
    ap.add_argument("--out", help="write the JSON here (default: print it)")
    args = ap.parse_args(argv)
    sol = load_solution(args.solution)
    choose_output(sol, args.output, "--output", args.solution)
    result = {"solution": str(args.solution), "output": getattr(sol, "output", None)}
    result.update(measure(sol, args.max_accel, args.band, args.phases))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "cell_list"}, indent=1))
    return result


if __name__ == "__main__":
    main()
