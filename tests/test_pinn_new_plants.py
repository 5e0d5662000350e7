"""The PINN on the two plants added for it (non-minimum-phase, polynomial), against their exact
references (tests/references.py, harmonic balance in complex monomials, no regsym code): the
Solution states its own error honestly -- every point eval would call valid is within the
tolerance, and the stored error map's estimate bounds the true error."""
from __future__ import annotations

import numpy as np
import pytest
from references import reference

from regsym.pinn.config import load_config
from regsym.pinn.train import train
from regsym.solution import steady_state

# short random-feature trainings: far from the 1e-4 the default aims at on these plants,
# which is the point -- the error they make must be stated, not hidden
SHORT = {"nmp_scalar": {"network.features": 600, "sampling.n_samples": 2000},
         "poly_cascade": {"network.features": 250, "sampling.n_samples": 1200}}


@pytest.mark.parametrize("model", sorted(SHORT))
def test_pinn_on_a_new_plant_is_never_valid_where_its_error_is_large(gen, model):
    g = gen(model)
    sol = train(g, load_config(None, **{"optim.method": "features", "validation.n_radius": 4,
                                        "validation.n_mu": 4, **SHORT[model]}))
    R = float(sol.arrays["radius"])
    lo, hi = float(sol.arrays["mu_lo"][0]), float(sol.arrays["mu_hi"][0])
    rng = np.random.default_rng(3)
    r, a = R * np.sqrt(rng.uniform(size=1500)), rng.uniform(0, 2 * np.pi, 1500)
    w = np.column_stack([r * np.cos(a), r * np.sin(a)])
    mu = rng.uniform(lo, hi, (len(w), 1))
    ss, ref = steady_state(sol, w, mu), reference(model, w, mu)
    names = g.meta["states"] + g.meta["inputs"]
    assert set(ref) == set(names)
    true = np.max([np.abs(ss[n] - ref[n]) / np.maximum(1, np.abs(ref[n])) for n in names], axis=0)
    est = sol.error_estimate(w, mu)
    valid = np.asarray(ss["valid"], dtype=bool)
    # never valid where the error is known to be large
    assert np.all(true[valid] <= sol.tol), float(true[valid].max())
    # the estimate (3 x the worst node of the point's cell) bounds the true error where it is known
    known = np.isfinite(est)
    assert known.mean() > 0.9
    assert np.mean(true[known] <= est[known]) >= 0.98, float(np.max(true[known] / est[known]))
