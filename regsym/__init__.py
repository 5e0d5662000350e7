"""regsym: nonlinear output regulation from symbolic models.

The handful of things a user calls (imported lazily, so `import regsym` stays cheap)::

    from regsym import load_model, derive, load_generated, trim
    from regsym import method, solve_taylor, solve_orbit, solve_disc, load_solution, steady_state
    from regsym import load_config, torch_settings, train  # with torch_settings(cfg.optim): train(gen, cfg)
"""

import os

__version__ = "0.1.0"

# torch's CPU threads wait for work in OpenMP barriers; by default they spin. Beside other busy
# processes on 2 cores, spinning threads take each other's core: a training step took 4x as long
# with 2 threads as with 1 (bench/threads.py). Sleeping waiters keep 2 threads faster than 1 under
# load. libgomp reads this once, when torch is first imported, so it is set before any regsym
# module imports torch; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_PUBLIC = {
    "load_model": "regsym.symbolic.model",
    "derive": "regsym.symbolic.derive",
    "load_generated": "regsym.symbolic.generated",
    "trim": "regsym.solution.steady",
    "method": "regsym.solution.baseline.methods",
    "solve_taylor": "regsym.solution.baseline.taylor",
    "solve_orbit": "regsym.solution.baseline.orbit",
    "solve_disc": "regsym.solution.baseline.disc",
    "train": "regsym.solution.pinn.train",
    "load_config": "regsym.solution.pinn.config",
    "torch_settings": "regsym.solution.pinn.config",
    "load_solution": "regsym.solution.loader",
    "steady_state": "regsym.solution.protocol",
    "simulate": "regsym.closed_loop.simulate",
    "lqr_gain": "regsym.closed_loop.simulate",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        import importlib

        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'regsym' has no attribute {name!r}")
