"""Pendulum with two actuators, a motor and a thruster, tracking the angle w1 of a harmonic exosystem.

A pendulum (mass M at length l, damping b) is turned by a motor at its pivot (torque u_m) and by
a thruster at distance r_t from the pivot (force u_t, so torque r_t u_t):

    theta' = omega
    omega' = (-(g/l) sin(theta) - (b/(M l^2)) omega) + (u_m + r_t u_t) / (M l^2)
    e      = theta - w1,        w' = (Omega w2, -Omega w1)

Two inputs for one output: the steady state is a family. The output fixes the states,
pi_theta = w1 and pi_omega = Omega w2, and the inputs only through their joint torque:

    c_m + r_t c_t = g(w) = M l^2 (-Omega^2 w1 + (g/l) sin(w1)) + b Omega w2.

regsym's least-norm member (`--anchor min-norm`) minimises the mean over each orbit of
theta^2 + omega^2 + W_m u_m^2 + W_t u_t^2, with the weights of ``input_weights`` (the thruster's
force costs four times the motor's torque here). The states are fixed, so it is the pointwise
least-norm split of g:

    c_m = g / (W_m D),    c_t = r_t g / (W_t D),    D = 1 / W_m + r_t^2 / W_t.

The reduction pins the states the output fixes (theta from the error row, omega from the
kinematic row), so one row is left for the two inputs: its least-norm equations (the min_norm
formulation) are then the row and the pointwise split, with one multiplier, and no L_s terms.
The tests check every solver against these formulas.
"""
import sympy as sp

from regsym.model import Reduction, Solve

theta, omega = sp.symbols("theta omega", real=True)
u_m, u_t = sp.symbols("u_m u_t", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, l, M, b, r_t = sp.symbols("g l M b r_t", positive=True)

states = [theta, omega]
inputs = [u_m, u_t]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {g: 9.81, l: 0.5, M: 1.2, b: 0.3, r_t: 0.4}
input_weights = {u_m: 1.0, u_t: 4.0}

f = [omega, -(g / l) * sp.sin(theta) - b / (M * l**2) * omega + (u_m + r_t * u_t) / (M * l**2)]
h = [theta - w1]
s = [Omega * w2, -Omega * w1]

reduction = Reduction(
    unknowns=[u_m, u_t],
    steps=[Solve(["h1"], [theta]),          # zero error
           Solve(["dot_theta"], [omega])],  # kinematics; the force row is left for the two inputs
)
