"""The PINN on the two plants added for it (non-minimum-phase, polynomial), against their exact
references (tests/references.py, harmonic balance in complex monomials, no regsym code): the
Solution states its own error honestly -- every point eval would call valid is within the
tolerance, and the stored error map's estimate bounds the true error."""

from __future__ import annotations

import numpy as np
import pytest
from references import reference
from seeded import seeded_train

from regsym.solution.pinn.config import load_config
from regsym.solution.protocol import steady_state

# short random-feature trainings of the general formulation (every state and input an unknown):
# far from the 1e-4 the default reaches on these plants with their reductions, which is the
# point -- the error they make must be stated, not hidden
SHORT = {
    "nmp_scalar": {"network.features": 600, "sampling.n_samples": 2000},
    "poly_cascade": {"network.features": 250, "sampling.n_samples": 1200},
}


ORBIT_POINTS = 300  # held-out points whose validity the orbit check decides (one check an orbit)


def held_out_error(sol, g, model, n=1500):
    """Worst |v - ref| / max(1, |ref|) over every state and input at n random (w, Omega) of the
    trained domain, point by point, and the Solution's steady state there (its validity is asked
    by the tests, per estimator)."""
    R = float(sol.arrays["radius"])
    lo, hi = float(sol.arrays["mu_lo"][0]), float(sol.arrays["mu_hi"][0])
    rng = np.random.default_rng(3)
    r, a = R * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    w = np.column_stack([r * np.cos(a), r * np.sin(a)])
    mu = rng.uniform(lo, hi, (len(w), 1))
    ss, ref = steady_state(sol, w, mu, validity=False), reference(model, w, mu)
    names = g.meta["states"] + g.meta["inputs"]
    assert set(ref) == set(names)
    true = np.max([np.abs(ss[n] - ref[n]) / np.maximum(1, np.abs(ref[n])) for n in names], axis=0)
    return true, ss, w, mu


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(SHORT))
def test_pinn_on_a_new_plant_is_never_valid_where_its_error_is_large(gen, model):
    g = gen(model)
    sol = seeded_train(
        g,
        load_config(
            None,
            **{
                "optim.method": "features",
                "network.mu_input": "linear",
                "validation.n_radius": 4,
                "validation.n_mu": 4,
                **SHORT[model],
            },
        ),
        formulation="general",
    )
    true, _, w, mu = held_out_error(sol, g, model)
    assert true.max() > sol.tol  # the case this test is about: a network that is off somewhere
    # the error map's estimate on every point, the orbit check's (about 10 ms an orbit here) on
    # ORBIT_POINTS of them
    for estimator, k in (("map", len(w)), ("orbit", ORBIT_POINTS)):
        sol.estimator = estimator
        est = sol.error_estimate(w[:k], mu[:k])
        assert est is not None  # a PINN's error map
        valid = np.asarray(sol.valid(w[:k], mu[:k]), dtype=bool)
        # never valid where the error is known to be large
        assert np.all(true[:k][valid] <= sol.tol), (estimator, float(true[:k][valid].max()))
        # the estimate bounds the true error where it is known (the map: 2 x the worst node of
        # the point's cell; the check: 1.25 x its first-order error)
        known = np.isfinite(est)
        assert known.mean() > 0.9, estimator
        assert np.mean(true[:k][known] <= est[known]) >= 0.98, (estimator, float(np.max(true[:k][known] / est[known])))
    sol.estimator = "orbit"


@pytest.mark.slow
def test_default_training_reaches_the_tolerance_on_the_non_minimum_phase_plant(gen):
    """The default (random features with the linear and the log Omega input, the validation
    keeping the better) on nmp_scalar's reduction: every state and input within 1e-4 of the
    exact solution at held-out (w, Omega), and every such point valid. The unstable internal
    state's coefficients 1 / (i k Omega - a_z) favour the log input, which the validation finds."""
    g = gen("nmp_scalar")
    sol = seeded_train(g, load_config(None, **{"validation.n_radius": 4, "validation.n_mu": 4}))
    true, _, w, mu = held_out_error(sol, g, "nmp_scalar")
    assert sol.metrics["method"] == "features" and sol.config["train"]["network"]["mu_input"] == "log"
    assert [c["mu_input"] for c in sol.metrics["candidates"]] == ["linear"]
    assert true.max() <= 1e-4, float(true.max())
    assert sol.valid(w[:ORBIT_POINTS], mu[:ORBIT_POINTS]).all()  # by the orbit check, the default
    sol.estimator = "map"
    assert sol.valid(w, mu).all()
    sol.estimator = "orbit"
