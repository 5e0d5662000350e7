"""Damped pendulum, fully actuated, tracking the angle w1 of a harmonic exosystem.

    theta' = omega
    omega' = -(g/l) sin(theta) - (b/(M l^2)) omega + u/(M l^2)
    e      = theta - w1

The steady state has a closed form, which the tests use as an exact referee:
pi_theta = w1, pi_omega = Omega w2,
c_u = M l^2 (-Omega^2 w1 + (g/l) sin(w1)) + b Omega w2.
"""
import sympy as sp

theta, omega = sp.symbols("theta omega", real=True)
u = sp.Symbol("u_tau", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, l, M, b = sp.symbols("g l M b", positive=True)

states = [theta, omega]
inputs = [u]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {g: 9.81, l: 0.5, M: 1.2, b: 0.3}

f = [omega, -(g / l) * sp.sin(theta) - b / (M * l**2) * omega + u / (M * l**2)]
h = [theta - w1]
s = [Omega * w2, -Omega * w1]
input_bounds = {u: (-60.0, 60.0)}
