"""What a model file imports: ``from regsym.model import Pin, Reduction, Solve`` (docs/new-model.md).

The vocabulary of model files, kept at this address for them; the model's loading and checks are
:mod:`regsym.symbolic.model`."""

from .symbolic.model import Pin, Reduction, Solve

__all__ = ["Pin", "Reduction", "Solve"]
