"""Non-minimum-phase plant: a forced pendulum-like loop with an unstable scalar internal state.

    x1' = x2
    x2' = -k_g sin(x1) - b_d x2 + (g_1 x1 + g_0) z + u
    z'  = a_z z + q_0 + q_1 x1 + q_2 x1 x2 + q_3 x1^3          (a_z > 0)
    e   = x1 - w1,        w' = (Omega w2, -Omega w1)

With e = 0 the zero dynamics are z' = a_z z + q_0: hyperbolic and unstable, so the
plant is non-minimum-phase and the steady state of z is the unique *bounded*
solution of an unstable linear ODE forced along the orbit (integrating forward in
time diverges from it). The output forces pi_x1 = w1, pi_x2 = Omega w2, and

    L_s pi_z = a_z pi_z + g(w),   g = q_0 + q_1 w1 + q_2 Omega w1 w2 + q_3 w1^3,

    c_u = -Omega^2 w1 + k_g sin(w1) + b_d Omega w2 - (g_1 w1 + g_0) pi_z.

Closed form (the tests' referee, tests/references.py, written without regsym):
with zeta = w1 - i w2 (so zeta = R e^{i theta} on an orbit and L_s zeta = i Omega zeta,
L_s |zeta|^2 = 0), g is a polynomial in zeta, conj(zeta); every monomial
zeta^j conj(zeta)^l is an eigenfunction of L_s with eigenvalue i (j - l) Omega,
so each coefficient of pi_z is g_jl / (i (j - l) Omega - a_z). The denominator
never vanishes (a_z != 0): the bounded steady state exists and is unique for
every Omega. At w = 0 (trim): z = -q_0/a_z, u = g_0 q_0 / a_z.

This is harmonic balance done exactly in the complex monomial basis; regsym
instead solves a real collocation problem by Newton on CasADi-generated
residuals, so agreement checks the derivation, code generation and solver.

Reduction: the error row gives x1 = w1, the first kinematic row x2 = L_s x1 and the
second the input, so one unknown function is left, sigma = pi_z, with the one row
L_s pi_z = a_z pi_z + g (regsym derives and checks each step). The general
formulation (every state and input an unknown) is kept for the classical solvers.
"""
import sympy as sp

from regsym.model import Reduction, Solve

x1, x2, z = sp.symbols("x1 x2 z", real=True)
u = sp.Symbol("u_f", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
k_g, b_d, a_z = sp.symbols("k_g b_d a_z", positive=True)
g_0, g_1, q_0, q_1, q_2, q_3 = sp.symbols("g_0 g_1 q_0 q_1 q_2 q_3", real=True)

states = [x1, x2, z]
inputs = [u]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.8
params = {k_g: 2.0, b_d: 0.4, a_z: 0.5, g_0: 0.8, g_1: 0.6,
          q_0: 0.2, q_1: 1.0, q_2: 0.5, q_3: -0.3}

f = [x2,
     -k_g * sp.sin(x1) - b_d * x2 + (g_1 * x1 + g_0) * z + u,
     a_z * z + q_0 + q_1 * x1 + q_2 * x1 * x2 + q_3 * x1**3]
h = [x1 - w1]
s = [Omega * w2, -Omega * w1]

reduction = Reduction(
    unknowns=[z],
    steps=[Solve(["h1"], [x1]),            # zero error
           Solve(["dot_x1"], [x2]),        # kinematics
           Solve(["dot_x2"], [u])],        # the input from the force row
)
