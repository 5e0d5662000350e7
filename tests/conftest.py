import functools

import pytest
import torch

torch.set_num_threads(1)


@functools.cache
def _eqs(name):
    from regsym.derive import derive
    from regsym.model import load_model

    return derive(load_model(name))


@pytest.fixture(scope="session")
def derived():
    """Derived (sympy) regulator equations of a model, computed once per session."""
    return _eqs


@pytest.fixture(scope="session")
def gen():
    from regsym.generated import load_generated

    return functools.lru_cache(maxsize=None)(load_generated)
