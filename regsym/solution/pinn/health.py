"""Checks of a finished training that the trainer does not make itself: did it diverge?

A training diverged when its network solves the equations far worse than not training at
all: its mean |residual| on the training points is more than DIVERGED times that of the
trim held constant (sigma = trim, jets zero) on the domain's outer circle. A sane training,
even a short one, stays well below that (the untrained network starts near the trim); a
learning rate far too large (``optim.lr_init = 1e8``) ends 1e8 or more above it.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ...errors import InputError, NumericalError

DIVERGED = 1e3


def trim_residual(gen, formulation: str, radius, n: int = 32) -> float | None:
    """Mean |residual| of the trim held constant, on the circle |w| = radius at mid-range mu (several
    tones: ``radius`` one per tone, on that torus with the biases at their ranges' upper ends)."""
    from ..steady import orbit_w, trim

    meta = gen.meta
    mu = [(lo + hi) / 2 for lo, hi in (meta["exo_param_ranges"][p] for p in meta["exo_params"])]
    try:
        t = trim(gen, dict(zip(meta["exo_params"], mu)), formulation, anchor="min-norm")  # any member serves
    except (InputError, NumericalError):
        return None
    form = gen.formulation(formulation)
    th = 2 * np.pi * np.arange(n) / n
    if gen.one_tone:
        w = torch.as_tensor(orbit_w(float(np.asarray(radius)), th))
    else:  # the torus' phase lattice: its own number of points
        from ..torus_map import torus_points

        hi = [h for _, h in gen.bias_ranges]
        w = torch.as_tensor(torus_points(gen, np.atleast_1d(radius), hi, mu, n)[0])
    n = len(w)
    sig = torch.tensor([t[k] for k in form["sigma"]], dtype=torch.float64).expand(n, -1)
    m = torch.tensor(mu, dtype=torch.float64).expand(n, -1)
    z = torch.zeros_like(sig)
    with torch.no_grad():  # held constant: no Lie derivative; in discrete time, the same one step ahead
        r = gen.residual_fn(form["name"])(sig, sig if gen.discrete else z, z, w, m)
    v = float(r.abs().mean())
    return v if math.isfinite(v) and v > 0 else None


def divergence(sol) -> str | None:
    """Why the training that made ``sol`` diverged, or None."""
    hist = sol.stats.get("history", [])
    final = sol.metrics.get("final_loss")
    if final is not None and not math.isfinite(final):
        return f"the final loss is {final}"
    mean = sol.metrics.get("train_residual_mean")
    ref = trim_residual(sol.gen, sol.formulation, sol.arrays["radius"])
    if mean is not None and ref is not None and not mean <= DIVERGED * ref:
        return (
            f"the mean |residual| on the training points is {mean:.3g}, {mean / ref:.3g} times that of the "
            f"untrained trim ({ref:.3g}; final loss {final:.3g})"
        )
    adam = [h["loss"] for h in hist if h.get("phase") == "adam"]
    if len(adam) >= 2 and not adam[-1] <= DIVERGED * adam[0]:
        return f"the loss grew from {adam[0]:.3g} (epoch 1) to {adam[-1]:.3g} (epoch {len(adam)})"
    return None


def mark_diverged(sol, folder) -> str | None:
    """Why the training that made ``sol`` diverged (:func:`divergence`), then also recorded as its
    ``metrics.diverged`` and saved to ``folder``, so that loading the folder is refused (it is never
    used by mistake); None where it did not diverge."""
    why = divergence(sol)
    if why is not None:
        sol.metrics["diverged"] = why
        sol.save(folder)
    return why
