"""Newton against Ipopt on the same orbit collocation, measured in one run (`make bench`)."""

from __future__ import annotations

import statistics
import time

import numpy as np

ORBITS = [("helicopter", 2.25, 0.75), ("helicopter", 4.0, 1.5), ("pendulum", 1.2, 0.8)]


def measure_solvers(repeats: int = 3) -> list[dict]:
    """Per orbit and solver: median seconds (after a warm-up), iterations (summed over the
    continuation and harmonic refinement), collocation solves, Ipopt's statuses, and the largest
    difference between the two solutions over the orbit."""
    from regsym.solution.baseline.methods import method
    from regsym.solution.steady import orbit_w
    from regsym.symbolic.generated import load_generated

    rows = []
    for model, R, om in ORBITS:
        g = load_generated(model)
        sols, row = {}, {"model": model, "radius": R, "Omega": om}
        for solver in ("newton", "ipopt"):
            orbit = method("orbit", solver=solver)
            orbit.solve(g, {"Omega": om}, radius=R)  # warm-up
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                sol = orbit.solve(g, {"Omega": om}, radius=R)
                times.append(time.perf_counter() - t0)
            sols[solver] = sol
            its = sol.stats.get("newton_iterations", sol.stats.get("ipopt_iterations"))
            row[solver] = {
                "median_s": statistics.median(times),
                "min_s": min(times),
                "max_s": max(times),
                "runs": repeats,
                "iterations": its,
                "harmonics": sol.metrics["harmonics"],
                "residual_nodes": sol.metrics["residual_nodes"],
            }
            if solver == "ipopt":
                row[solver].update(
                    solves=sol.metrics["ipopt"]["solves"], return_status=sol.metrics["ipopt"]["return_status"]
                )
        th = np.linspace(0, 2 * np.pi, 257)[:-1] + 0.01
        w = orbit_w(R, th)
        mu = np.full((len(th), 1), om)
        row["max_difference"] = float(np.max(np.abs(sols["newton"].jet(w, mu)[0] - sols["ipopt"].jet(w, mu)[0])))
        rows.append(row)
    return rows


def markdown_rows(rows: list[dict]) -> list[tuple]:
    return [
        (
            f"orbit {r['model']} ({r['radius']:g}, {r['Omega']:g}): Newton / Ipopt",
            f"{r['newton']['median_s']:.2f} s, {r['newton']['iterations']} it / {r['ipopt']['median_s']:.2f} s, "
            f"{r['ipopt']['iterations']} it (difference {r['max_difference']:.1e})",
            "",
            "",
        )
        for r in rows
    ]


if __name__ == "__main__":
    import json

    print(json.dumps(measure_solvers(), indent=2))
