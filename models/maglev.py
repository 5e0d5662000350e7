"""Magnetic levitation: a steel ball of position x_m (downwards from the magnet) under gravity
and the pull k_m i_c^2 / x_m^2 of a coil's current i_c, tracking a reference 1 + w1.

    x_m' = v_m
    v_m' = g - k_m i_c^2 / x_m^2,        i_c > 0
    e    = x_m - (1 + w1),               w' = (Omega w2, -Omega w1)

Steady state, by hand: pi_x_m = 1 + w1, pi_v_m = Omega w2 and, from v_m' = L_s^2 w1 = -Omega^2 w1,

    c_i_c = (1 + w1) sqrt(g + Omega^2 w1)      (the positive root)

which exists while g + Omega^2 w1 > 0 and x_m = 1 + w1 > 0: on orbits of radius below 1
(and below g / Omega^2). The residual's 1 / x_m^2 has a pole at w1 = -1, on the unit circle of
complex w: the Taylor series' Cauchy integral must run inside it (tests/test_taylor_cauchy.py
holds the series to this closed form degree by degree).
"""
import sympy as sp

x, v = sp.symbols("x_m v_m", real=True)
i = sp.Symbol("i_c", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
g, k_m = sp.symbols("g k_m", positive=True)
states = [x, v]
inputs = [i]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.5)}
exo_radius = 0.5
params = {g: 9.81, k_m: 1.0}
f = [v, g - k_m * i**2 / x**2]
h = [x - (1 + w1)]
s = [Omega * w2, -Omega * w1]
input_bounds = {i: (0, None)}
