import functools

import pytest
import torch

torch.set_num_threads(1)


@functools.cache
def _eqs(name):
    from regsym.symbolic.derive import derive
    from regsym.symbolic.model import load_model

    return derive(load_model(name))


@pytest.fixture(scope="session")
def derived():
    """Derived (sympy) regulator equations of a model, computed once per session."""
    return _eqs


@pytest.fixture(scope="session")
def gen():
    from regsym.symbolic.generated import load_generated

    return functools.lru_cache(maxsize=None)(load_generated)


@pytest.fixture(scope="session")
def short_helicopter_pinn(gen):
    """A short, inaccurate helicopter PINN ([16, 24] with a linear skip, 300 polar points, 2 Adam
    epochs, no LM, no validation), trained once per session: what the export and grid-feedforward
    tests compare is two ways of evaluating one network, not its accuracy."""
    from seeded import seeded_train

    from regsym.solution.pinn.config import load_config

    overrides = {
        "network.hidden": [16, 24],
        "sampling.n_samples": 300,
        "optim.epochs": 2,
        "network.linear_skip": True,
        "sampling.kind": "polar",
        "loss.kind": "norm",
        "optim.lm_iterations": 0,
        "validation.enabled": False,
    }
    return seeded_train(gen("helicopter"), load_config(None, **overrides))
