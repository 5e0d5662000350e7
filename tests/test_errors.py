"""Errors in library terms (issue 16, item 4): InputError is a ValueError and NumericalError a
RuntimeError; the library names options, not command-line flags, and the CLI names its flags."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from regsym.cli.common import cli_message
from regsym.cli.main import main
from regsym.errors import InputError, ModelError, NumericalError, OptionError

ROOT = Path(__file__).resolve().parents[1] / "regsym"
ERRORS = {"InputError", "OptionError", "ModelError", "NumericalError", "NotUnique", "warn"}


def test_the_errors_are_value_and_runtime_errors():
    assert issubclass(InputError, ValueError) and issubclass(OptionError, InputError)
    assert issubclass(ModelError, InputError) and issubclass(NumericalError, RuntimeError)
    assert not issubclass(InputError, RuntimeError) and not issubclass(NumericalError, ValueError)
    exc = OptionError("radius", "radius", "must be positive")
    assert str(exc) == "radius: radius: must be positive" and exc.option == "radius" and exc.remedy == {}


def test_no_error_or_warning_of_the_library_names_a_flag():
    """Every string in the arguments of an error or a warning raised in regsym/ outside the CLI's
    package (regsym/cli/) is free of '--name'."""
    found = []
    for path in sorted(ROOT.rglob("*.py")):
        if (ROOT / "cli") in path.parents:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            name = getattr(node, "func", None)
            name = getattr(name, "id", None) or getattr(name, "attr", None)
            if isinstance(node, ast.Call) and name in ERRORS:
                for s in ast.walk(node):
                    if isinstance(s, ast.Constant) and isinstance(s.value, str) and re.search(r"--[a-z]", s.value):
                        found.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}: {s.value!r}")
    assert not found, "\n".join(found)


def test_an_option_error_names_the_option_and_the_cli_its_flag(gen, tmp_path, capsys):
    from regsym.solution.baseline.orbit import solve_orbit
    from regsym.solution.solvability import not_unique

    with pytest.raises(OptionError, match=r"^radius: radius: must be a finite positive number") as info:
        solve_orbit(gen("pendulum"), radius=float("inf"), mu={"Omega": 0.8})
    assert cli_message(info.value).startswith("--radius: radius: must be a finite positive number")
    exc = not_unique("trim", np.eye(2)[:, :1], ["a", "b"])
    assert exc.remedy == {"anchor": "min-norm"} and "--" not in str(exc)
    assert cli_message(exc).endswith("(on the command line: --anchor min-norm)")
    code = main(["trim", "pendulum", "--set", "Omega=0.8", "--set", "nu=1"])
    assert code == 2 and "regsym: error: --set: nu: not an exosystem parameter of pendulum" in capsys.readouterr().err
