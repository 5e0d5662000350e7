"""A family of plants with a closed-form steady state rational in its parameter (issue 27's check).

    x1' = a u1 + sin(x1),  z' = -a z + x1,  e = x1 - w1,  w' = Omega (w2, -w1),  a in [0.5, 2]

    pi_x1 = w1,  c = (Omega w2 - sin w1) / a,  pi_z = (a w1 - Omega w2) / (a^2 + Omega^2)

The reduction eliminates what the output fixes: x1 from the error row and u1 from x1's row (both
functions of w and a alone), leaving pi_z and its one linear row. tests/test_family.py checks
every solver against the closed form; bench/pinn_closed_form.py measures a PINN over the family
against it at random points of (w, Omega, a).
"""
import sympy as sp

from regsym.model import Reduction, Solve

x1, z = sp.symbols("x1 z", real=True)
u1 = sp.Symbol("u1", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
a = sp.Symbol("a", positive=True)
states = [x1, z]
inputs = [u1]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.5)}
exo_radius = 1.0
params = {a: 1.0}
family = {a: (0.5, 2.0)}
f = [a * u1 + sp.sin(x1), -a * z + x1]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]

reduction = Reduction(
    unknowns=[z],
    steps=[Solve(["h1"], [x1]),       # zero error
           Solve(["dot_x1"], [u1])],  # the input from x1's row
)
