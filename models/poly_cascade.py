"""Polynomial two-input plant: cubic spring, bilinear input coupling, a nonlinear internal cascade.

    x1' = x2
    x2' = -x1 - beta x1^3 + x1 z1 + (2 + x1^2) u1 + x3 u2
    x3' = x4
    x4' = -x3 - delta x4 + x1 x3 + gam z2 - x3 u1 + u2
    z1' = -lam_1 z1 + x1^2 + x3
    z2' = -lam_2 z2 + z1^2 + x1 z1 + x4
    e1  = x1 - w1
    e2  = x3 - (q_0 + q_1 w2 + q_2 w1^2),     w' = (Omega w2, -Omega w1)

The input matrix B(x) = [[2 + x1^2, x3], [-x3, 1]] has det = 2 + x1^2 + x3^2 > 0, so
both inputs are defined everywhere (no bounds). The zero dynamics z1' = -lam_1 z1,
z2' = -lam_2 z2 + z1^2 are nonlinear and hyperbolically stable, so the steady state is
unique. The outputs force pi_x1 = w1, pi_x2 = Omega w2, pi_x3 = q(w), pi_x4 = L_s q;
the internal states solve L_s pi_z1 = -lam_1 pi_z1 + w1^2 + q and
L_s pi_z2 = -lam_2 pi_z2 + pi_z1^2 + w1 pi_z1 + L_s q, each a stable linear ODE
with a polynomial forcing (pi_z1 of degree 2, pi_z2 of degree 4 in w); the inputs
solve the 2x2 system B(pi_x) c = (L_s pi_x2 + x1 + beta x1^3 - x1 z1,
L_s pi_x4 + x3 + delta x4 - x1 x3 - gam z2).

Closed form (tests/references.py, no regsym): in zeta = w1 - i w2 each monomial
zeta^j conj(zeta)^l is an eigenfunction of L_s (eigenvalue i (j - l) Omega), so each
cascade stage divides its forcing's coefficients by i (j - l) Omega + lam_k, the
product z1^2 being an exact polynomial product; the inputs by Cramer's rule.
Trim (w = 0): x3 = q_0, z1 = q_0/lam_1, z2 = z1^2/lam_2, and the 2x2 solve.

Reduction: the error rows give x1 and x3, the kinematic rows x2 and x4, and the two force
rows the inputs (the 2x2 system above); the unknown functions left are sigma = (pi_z1,
pi_z2), with the cascade's two rows. The general formulation is kept for the classical
solvers.
"""
import sympy as sp

from regsym.model import Reduction, Solve

x1, x2, x3, x4, z1, z2 = sp.symbols("x1 x2 x3 x4 z1 z2", real=True)
u1, u2 = sp.symbols("u1 u2", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
beta, delta, gam, lam_1, lam_2 = sp.symbols("beta delta gam lam_1 lam_2", positive=True)
q_0, q_1, q_2 = sp.symbols("q_0 q_1 q_2", real=True)

states = [x1, x2, x3, x4, z1, z2]
inputs = [u1, u2]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 1.5
params = {beta: 0.5, delta: 0.3, gam: 0.7, lam_1: 1.0, lam_2: 2.0, q_0: 0.3, q_1: 0.5, q_2: 0.25}

f = [x2,
     -x1 - beta * x1**3 + x1 * z1 + (2 + x1**2) * u1 + x3 * u2,
     x4,
     -x3 - delta * x4 + x1 * x3 + gam * z2 - x3 * u1 + u2,
     -lam_1 * z1 + x1**2 + x3,
     -lam_2 * z2 + z1**2 + x1 * z1 + x4]
h = [x1 - w1, x3 - (q_0 + q_1 * w2 + q_2 * w1**2)]
s = [Omega * w2, -Omega * w1]

reduction = Reduction(
    unknowns=[z1, z2],
    steps=[Solve(["h1", "h2"], [x1, x3]),              # zero error
           Solve(["dot_x1", "dot_x3"], [x2, x4]),      # kinematics
           Solve(["dot_x2", "dot_x4"], [u1, u2])],     # the inputs from the force rows (det B > 0)
)
