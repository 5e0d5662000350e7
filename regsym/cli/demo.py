"""`make demo`: what regsym can do end to end on the helicopter today, with defaults.

derive -> trim -> orbit, Taylor and disc baselines -> a short PINN training
(configs/quick.toml) -> compare -> the closed-loop grid -> report.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from .main import main as cli

OUT = Path("runs/demo")


def main() -> int:
    """Run the demo's regsym commands in turn into runs/demo/ and write headline.json; the first
    nonzero exit status, else 0."""
    steps = [
        ["derive", "helicopter"],
        ["trim", "helicopter", "--json"],
        [
            "baseline",
            "helicopter",
            "--method",
            "orbit",
            "--radius",
            "2.25",
            "--set",
            "Omega=0.75",
            "--out",
            str(OUT / "orbit"),
        ],
        [
            "baseline",
            "helicopter",
            "--method",
            "taylor",
            "--order",
            "9",
            "--set",
            "Omega=0.75",
            "--out",
            str(OUT / "taylor"),
        ],
        [
            "baseline",
            "helicopter",
            "--method",
            "disc",
            "--radius",
            "6",
            "--set",
            "Omega=0.75",
            "--out",
            str(OUT / "disc"),
        ],
        ["train", "helicopter", "--config", "configs/quick.toml", "--out", str(OUT / "pinn")],
        ["compare", str(OUT / "pinn"), "--reference", str(OUT / "orbit")],
        # the whole domain, the cells where the short training's error map is above its tol too
        # (warned about, marked valid: false and outlined in the report)
        ["grid", str(OUT / "pinn"), "--allow-invalid", "--out", str(OUT / "grid")],
        ["report", str(OUT / "grid")],
    ]
    from ..errors import InputError
    from ..solution.loader import load_solution

    for argv in steps:
        print(f"$ regsym {' '.join(argv)}", flush=True)
        rc = cli(argv)
        if rc == 3 and argv[0] == "train":
            # above its tolerance over part of the domain: the Solution is saved whole, with those
            # regions invalid (a diverged or unfinished one does not load); the short training's
            # node count is near the verdict's share and varies with the CPU's arithmetic
            try:
                load_solution(OUT / "pinn")
            except (InputError, OSError):
                return rc
            print("(the short training is above its tolerance in part of the domain: those regions are marked invalid;")
            print(" the demo goes on, and its grid runs them too, with --allow-invalid)", flush=True)
            continue
        if rc != 0:
            return rc
    from ..solution.steady import orbit_w

    orbit = load_solution(OUT / "orbit")
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    w = orbit_w(2.25, th)
    mu = np.full((len(th), 1), 0.75)
    ref = orbit.jet(w, mu)[0]
    headline = {"orbit_residual_offgrid": orbit.metrics["residual_offgrid"]}
    from ..solution.pinn.solution import PINNSolution

    for kind in ("taylor", "disc", "pinn"):
        sol = load_solution(OUT / kind)
        headline[f"max_abs_{kind}_minus_orbit_on_r2.25"] = float(np.abs(sol.jet(w, mu)[0] - ref).max())
        if isinstance(sol, PINNSolution) and sol.checks_orbits:  # what eval, compare and grid give it
            sol.output = "refined"
            headline["max_abs_refined_pinn_minus_orbit_on_r2.25"] = float(np.abs(sol.jet(w, mu)[0] - ref).max())
    grid = json.loads((OUT / "grid" / "summary.json").read_text())
    headline.update(
        {
            "grid_median_mean_abs_ez_m": grid["median"],
            "grid_mean_m": grid["mean"],
            "grid_share_diverged": grid["share_diverged"],
            "grid_share_infeasible": grid["share_infeasible"],
            "paper_median_m": 1e-2,
        }
    )
    (OUT / "headline.json").write_text(json.dumps(headline, indent=2) + "\n")
    print(f"\nreport: {OUT / 'grid' / 'report' / 'report.md'}")
    print(f"results in {OUT}/ ; headline figures ({OUT / 'headline.json'}):")
    print(json.dumps(headline, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
