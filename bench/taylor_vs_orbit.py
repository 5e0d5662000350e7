"""The table in docs/baselines.md: Taylor (orders 3..9) against orbit collocation, by radius."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from regsym.solution.baseline.methods import method  # noqa: E402
from regsym.solution.steady import orbit_w  # noqa: E402
from regsym.symbolic.generated import load_generated  # noqa: E402

g = load_generated("helicopter")
om = float(sys.argv[1]) if len(sys.argv) > 1 else 0.5
orders = (3, 5, 7, 9)
tays = {n: method("taylor", order=n).solve(g, {"Omega": om}, radius=6) for n in orders}
print("| r | " + " | ".join(f"order {n}" for n in orders) + " | orbit harmonics |")
print("|---|" + "---|" * (len(orders) + 1))
th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
for r in (0.5, 1, 2, 3, 4, 5, 6):
    orb = method("orbit").solve(g, {"Omega": om}, radius=r)
    w = orbit_w(r, th)
    mu = np.full((len(th), 1), om)
    ref = orb.jet(w, mu)[0]
    cells = [f"{np.abs(tays[n].jet(w, mu)[0] - ref).max():.2e}" for n in orders]
    print(f"| {r} | " + " | ".join(cells) + f" | {orb.metrics['harmonics']} |")
