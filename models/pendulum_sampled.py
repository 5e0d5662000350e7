"""The damped pendulum of models/pendulum.py, sampled: a controller that runs every h = 0.05 s.

The plant is the pendulum's explicit Euler step of length h (the stated integrator), and the
exosystem the tone sampled exactly, a rotation by Omega h per step:

    theta+ = theta + h omega
    omega+ = omega + h (-(g/l) sin(theta) - (b/(M l^2)) omega + u/(M l^2))
    e      = theta - w1,        w+ = R(Omega h) w,  R(a) = [[cos a, sin a], [-sin a, cos a]]

Closed-form steady state (regulator equations pi(s(w)) = f(pi(w), c(w), w), h(pi(w), w) = 0):

    pi_theta = w1,    pi_omega(w) = ((R w)_1 - w1) / h,
    c_u(w) = M l^2 ((pi_omega(R w) - pi_omega(w)) / h + (g/l) sin(w1)) + b pi_omega(w).

As h -> 0 it tends to the continuous pendulum's, pi_omega = Omega w2 and
c_u = M l^2 (-Omega^2 w1 + (g/l) sin w1) + b Omega w2 (to O(h)). The tests check every solver
against these formulas.
"""
import sympy as sp

theta, omega = sp.symbols("theta omega", real=True)
u = sp.Symbol("u_tau", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, l, M, b, h_s = sp.symbols("g l M b h_s", positive=True)

time = "discrete"
states = [theta, omega]
inputs = [u]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {g: 9.81, l: 0.5, M: 1.2, b: 0.3, h_s: 0.05}

f = [
    theta + h_s * omega,
    omega + h_s * (-(g / l) * sp.sin(theta) - b / (M * l**2) * omega + u / (M * l**2)),
]
h = [theta - w1]
s = [sp.cos(Omega * h_s) * w1 + sp.sin(Omega * h_s) * w2, -sp.sin(Omega * h_s) * w1 + sp.cos(Omega * h_s) * w2]
input_bounds = {u: (-60.0, 60.0)}
