"""Each validation error of the model loader names the file, the item and the problem."""

import textwrap

import pytest
from sympy import Symbol as sp_symbol

from regsym.errors import ModelError
from regsym.symbolic.model import load_model

GOOD = """
import sympy as sp
from regsym.symbolic.model import Pin, Reduction, Solve
x1, x2 = sp.symbols("x1 x2")
u1 = sp.Symbol("u1")
w1, w2 = sp.symbols("w1 w2")
Omega = sp.Symbol("Omega")
a = sp.Symbol("a")
states = [x1, x2]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.0)}
params = {a: 2.0}
f = [x2, -a * x1 + u1]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]
"""


def write(tmp_path, text, name="toy"):
    p = tmp_path / f"{name}.py"
    p.write_text(textwrap.dedent(text))
    return p


def test_good_model_loads(tmp_path):
    m = load_model(write(tmp_path, GOOD))
    assert (m.n, m.m, m.p) == (2, 1, 1)
    assert [str(x) for x in m.states] == ["x1", "x2"] and m.params == {sp_symbol("a"): 2.0}
    assert [str(x) for x in m.states] == ["x1", "x2"] and m.params == {sp_symbol("a"): 2.0}


@pytest.mark.parametrize(
    "edit, item, problem",
    [
        ("f = [x2]", "f", "has 1 entries but there are 2 states"),
        ("s = [Omega * w2]", "s", "exosystem field has 1 entries"),
        ("b = sp.Symbol('b')\nf = [x2, -a * x1 + u1 + b]", "f[1]", "undeclared symbol(s) b"),
        ("params = {a: None}", "params[a]", "no value"),
        ("params = {a: 'two'}", "params[a]", "not a number"),
        ("x3 = sp.Symbol('x3')\nstates = [x1, x2, x3]\nf = [x2, -a*x1 + u1, 0*x1]", "states", "x3 appears nowhere"),
        ("u2 = sp.Symbol('u2')\ninputs = [u1, u2]", "inputs", "u2 appears nowhere"),
        ("kk = sp.Symbol('kk')\nparams = {a: 2.0, kk: 1.0}", "params", "kk is declared but appears nowhere"),
        ("s = [Omega * w2 + x1, -Omega * w1]", "s[0]", "may depend only on exosystem"),
        ("del h", "h", "is missing"),
        (
            "reduction = Reduction(unknowns=[x1], steps=[Solve(['h1'], [u1])])",
            "reduction.steps[0]",
            "does not solve for u1",
        ),
        (
            "reduction = Reduction(unknowns=[x2], steps=[Solve(['dot_x2'], [u1])])",
            "reduction.steps[0]",
            "still depends on x1",
        ),
        (
            "reduction = Reduction(unknowns=[x2], steps=[Solve(['h7'], [x1])])",
            "reduction.steps[0]",
            "row 'h7' does not exist",
        ),
        (
            "reduction = Reduction(unknowns=[x2], steps=[Solve(['h1', 'dot_x1'], [x1])])",
            "reduction.steps[0]",
            "2 row(s) for 1 unknown(s)",
        ),
        ("x = sp.Symbol('x')\nstates = [x, x2]\nf = [x2, -a*x + u1]\nh = [x - w1]", "states", "reserved"),
    ],
)
def test_bad_model_is_refused_with_file_item_problem(tmp_path, edit, item, problem):
    path = write(tmp_path, GOOD + "\n" + edit + "\n")
    with pytest.raises(ModelError) as info:
        m = load_model(path)
        # structural problems of a reduction surface when deriving
        from regsym.symbolic.derive import derive

        derive(m)
    err = info.value
    assert str(path) in str(err) and err.item == item and problem in err.problem, str(err)


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "nothing.py")


def test_file_that_raises_is_reported(tmp_path):
    with pytest.raises(ModelError, match="raised ZeroDivisionError"):
        load_model(write(tmp_path, GOOD + "\n1/0\n"))


def test_all_shipped_models_load():
    for name in ("helicopter", "pendulum", "linear_mimo"):
        m = load_model(name)
        assert len(m.f) == m.n and len(m.s) == len(m.exo_states) == 2


def test_expression_without_printing_rule_is_a_model_error(tmp_path):
    from regsym.symbolic.codegen import generate
    from regsym.symbolic.derive import derive

    path = write(tmp_path, GOOD + "\nf = [x2, sp.Piecewise((u1, x1 > 0), (-u1, True)) - a * x1]\n")
    with pytest.raises(ModelError) as info:
        generate(derive(load_model(path)))
    assert info.value.item == "expressions" and "Piecewise" in info.value.problem


# --- names regsym does not read, and the exosystem it supports (issue 23, item 2) ------------------------


@pytest.mark.parametrize(
    "edit, names",
    [
        ('tme = "discrete"', "tme"),
        ("families = {Omega: [0.5, 1.0]}", "families"),
        ("input_weight = {u1: 1.0}\nL = 0.5", "L, input_weight"),
        ("outputs = [x1, 2.0]", "outputs"),
        ("sampling_time = sp.Symbol('T_s')\nsampling_time = 0.01", "sampling_time"),
    ],
)
def test_a_name_regsym_does_not_read_is_refused_naming_it(tmp_path, edit, names):
    path = write(tmp_path, GOOD + "\n" + edit + "\n")
    with pytest.raises(ModelError) as info:
        load_model(path)
    err = info.value
    assert str(path) in str(err) and err.item == names, str(err)
    assert "not" in err.problem and "leading underscore" in err.problem and "reference_figures" in err.problem


def test_helpers_of_every_kind_a_model_file_defines_are_accepted(tmp_path):
    helpers = """
import math
from math import pi
import numpy as np
from sympy import *
B = a / (1 + a)                      # an intermediate expression (models/ball_beam.py)
A = sp.Matrix([[0, 1], [-a, 0]])      # matrices (models/linear_mimo.py)
xs = sp.symbols("y1:3")               # a tuple of symbols
pair = [x1 + x2, x1 * x2]             # a list of expressions
G = sp.Function("G")                  # an undefined function: a class
half = sp.Rational(1, 2)
def helper(z):
    return 2 * z
for k in range(2):
    pass
_table = {"anything": 1}              # any value, with a leading underscore
_L = 0.5
exo_radius = 1.0
error_names = ["err"]
"""
    m = load_model(write(tmp_path, GOOD + helpers))
    assert m.exo_radius == 1.0 and m.error_names == ("err",)


def test_every_shipped_model_loads():
    from regsym.paths import MODELS_DIR

    names = sorted(p.stem for p in MODELS_DIR.glob("*.py"))
    assert {"ball_beam", "helicopter", "maglev", "pendulum"} <= set(names)
    for name in names:
        m = load_model(name)
        assert len(m.exo_states) == 2 * len(m.exo_tones) + len(m.exo_biases) and m.name == name
    assert len(load_model("helicopter_sea").exo_tones) == 2


@pytest.mark.parametrize(
    "edit, item",
    [
        (
            "w3 = sp.Symbol('w3')\nexo_states = [w1, w2, w3]\n"
            "s = [Omega * w2, -Omega * w1, 0 * w3]\nh = [x1 - w1 - w3]",
            "exo_bias",
        ),
        ("s = [w2, 0 * w1]", "s"),  # a ramp
        ("s = [Omega * w2 + 1, -Omega * w1]", "s"),  # a bias in the field
        ("s = [Omega * w2, -2 * Omega * w1]", "s"),  # not skew-symmetric: an ellipse
        ("s = [Omega * w1 * w2, -Omega * w1]", "s"),  # not linear
        ("s = [0 * w2, 0 * w1]\nexo_params = {}", "s"),  # no tone at all
    ],
    ids=["tone-and-bias", "ramp", "biased-field", "ellipse", "nonlinear", "constant"],
)
def test_an_exosystem_other_than_tones_and_biases_is_refused_at_load(tmp_path, edit, item):
    """Not tones and biases, or a bias without its range: refused naming the item."""
    path = write(tmp_path, GOOD + "\n" + edit + "\n")
    with pytest.raises(ModelError) as info:
        load_model(path)
    err = info.value
    why = "needs its range" if item == "exo_bias" else "s must be tones and constant biases"
    assert str(path) in str(err) and err.item == item and why in err.problem, str(err)


@pytest.mark.parametrize("s", ["[2 * Omega * w2, -2 * Omega * w1]", "[-Omega * w2, Omega * w1]"])
def test_one_tone_of_any_frequency_expression_loads(tmp_path, s):
    assert len(load_model(write(tmp_path, GOOD + f"\ns = {s}\n")).s) == 2
