"""The table in docs/baselines.md: Taylor (orders 3..9) against orbit collocation, by radius."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from regsym.baseline.orbit import solve_orbit  # noqa: E402
from regsym.baseline.taylor import solve_taylor  # noqa: E402
from regsym.generated import load_generated  # noqa: E402

g = load_generated("helicopter")
om = float(sys.argv[1]) if len(sys.argv) > 1 else 0.5
orders = (3, 5, 7, 9)
tays = {n: solve_taylor(g, order=n, mu={"Omega": om}, radius=6) for n in orders}
print("| r | " + " | ".join(f"order {n}" for n in orders) + " | orbit harmonics |")
print("|---|" + "---|" * (len(orders) + 1))
th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
for r in (0.5, 1, 2, 3, 4, 5, 6):
    orb = solve_orbit(g, radius=r, mu={"Omega": om})
    w = np.column_stack([r * np.cos(th), -r * np.sin(th)])
    mu = np.full((len(th), 1), om)
    ref = orb.jet(w, mu)[0]
    cells = [f"{np.abs(tays[n].jet(w, mu)[0] - ref).max():.2e}" for n in orders]
    print(f"| {r} | " + " | ".join(cells) + f" | {orb.metrics['harmonics']} |")
