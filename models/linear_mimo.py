"""Linear MIMO plant (4 states, 2 inputs, 2 errors) driven by a harmonic exosystem.

    x' = A x + B u + P w,   e = C x + Q w,   w' = S(Omega) w

Its regulator equations are Francis' equations  Pi S = A Pi + B Gamma + P,
0 = C Pi + Q, which the tests solve independently by linear algebra.
"""
import sympy as sp

x1, x2, x3, x4 = sp.symbols("x1 x2 x3 x4", real=True)
u1, u2 = sp.symbols("u1 u2", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
k1, k2, d1_, d2_ = sp.symbols("k1 k2 zeta1 zeta2", positive=True)

states = [x1, x2, x3, x4]
inputs = [u1, u2]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 2.0
params = {k1: 2.0, k2: 3.0, d1_: 0.5, d2_: 0.4}

A = sp.Matrix([[0, 1, 0, 0], [-k1, -d1_, 1, 0], [0, 0, 0, 1], [1, 0, -k2, -d2_]])
B = sp.Matrix([[0, 0], [1, 0], [0, 0], [0.5, 1]])
P = sp.Matrix([[0, 0], [0.5, 0], [0, 0], [0, 0.3]])
C = sp.Matrix([[1, 0, 0, 0], [0, 0, 1, 0]])
Q = sp.Matrix([[-1, 0], [0, -0.5]])
x = sp.Matrix(states)
u = sp.Matrix(inputs)
w = sp.Matrix(exo_states)

f = list(A * x + B * u + P * w)
h = list(C * x + Q * w)
s = [Omega * w2, -Omega * w1]
