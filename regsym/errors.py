"""Errors that carry what a user needs to fix a problem: where, which item, what is wrong.

:class:`InputError` is a ``ValueError`` (bad input) and :class:`NumericalError` a
``RuntimeError`` (a computation that did not succeed); the CLI maps them to exit status 2 and
3. Library code raises them and never exits, and names no command-line flag: a bad argument of a
library function is an :class:`OptionError` naming the option, and an error that an option would
let through says so in ``remedy`` ({option: value}); a front end names its own flags for them.
"""

from __future__ import annotations

from os import PathLike


class InputError(ValueError):
    """Bad input: a model file, a Solution folder, a config item or a function's argument.

    ``remedy``: the library options (name: value) that would let the call through, e.g.
    ``{"force": True}`` for a folder regsym does not replace unless forced."""

    def __init__(self, where: str | PathLike[str], item: str, problem: str, *, remedy: dict | None = None):
        self.where, self.item, self.problem = str(where), str(item), str(problem)
        self.remedy = dict(remedy or {})
        super().__init__(f"{self.where}: {self.item}: {self.problem}")


class OptionError(InputError):
    """A bad value of the library option (a function's argument) ``option``, which is the error's
    ``where`` (e.g. "radius", "mu", "anchor"); the CLI names its flag there instead."""

    def __init__(self, option: str, item: str, problem: str, *, remedy: dict | None = None):
        super().__init__(option, item, problem, remedy=remedy)
        self.option = str(option)


class ModelError(InputError):
    """A model file that does not describe a valid plant/exosystem pair."""


class NumericalError(RuntimeError):
    """A computation that did not succeed: infeasible, diverged, not converged. ``remedy`` as for
    :class:`InputError` (e.g. ``{"anchor": "min-norm"}`` for a steady state that is not unique)."""

    def __init__(self, message: str = "", *, remedy: dict | None = None):
        super().__init__(message)
        self.remedy = dict(remedy or {})


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (KeyboardInterrupt) while regsym was doing something it can name."""


class RangeWarning(UserWarning):
    """A value outside the range the model declares (computed, but outside the model's domain)."""


class SeriesWarning(RangeWarning):
    """A series solution that does not converge (or not to its tolerance) on all of the requested
    domain: computed, and the points where it does not are marked invalid."""
