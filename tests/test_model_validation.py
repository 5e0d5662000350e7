"""Each validation error of the model loader names the file, the item and the problem."""

import textwrap

import pytest
from sympy import Symbol as sp_symbol

from regsym.errors import ModelError
from regsym.model import load_model

GOOD = """
import sympy as sp
from regsym.model import Pin, Reduction, Solve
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
        from regsym.derive import derive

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
    from regsym.codegen import generate
    from regsym.derive import derive

    path = write(tmp_path, GOOD + "\nf = [x2, sp.Piecewise((u1, x1 > 0), (-u1, True)) - a * x1]\n")
    with pytest.raises(ModelError) as info:
        generate(derive(load_model(path)))
    assert info.value.item == "expressions" and "Piecewise" in info.value.problem
