"""Errors that carry what a user needs to fix a problem: where, which item, what is wrong.

The CLI maps :class:`InputError` to exit status 2 and :class:`NumericalError`
to exit status 3; library code raises them and never exits.
"""
from __future__ import annotations


class InputError(Exception):
    """Bad input: a model file, a Solution folder, a flag or a config item."""

    def __init__(self, where: str, item: str, problem: str):
        self.where, self.item, self.problem = str(where), str(item), str(problem)
        super().__init__(f"{self.where}: {self.item}: {self.problem}")


class ModelError(InputError):
    """A model file that does not describe a valid plant/exosystem pair."""


class NumericalError(Exception):
    """A computation that did not succeed: infeasible, diverged, not converged."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (KeyboardInterrupt) while regsym was doing something it can name."""


class RangeWarning(UserWarning):
    """A value outside the range the model declares (computed, but outside the model's domain)."""


class SeriesWarning(RangeWarning):
    """A series solution that does not converge (or not to its tolerance) on all of the requested
    domain: computed, and the points where it does not are marked invalid."""
