"""Ball and beam (the classic benchmark of output regulation): a ball rolls on a beam whose
angle th is driven by the torque tau; the ball's position r_b must track w1.

    r_b''  = B (r_b th'^2 - g sin th),          B = M / (J_b / R_b^2 + M)
    (M r_b^2 + J + J_b) th'' + 2 M r_b r_b' th' + M g r_b cos th = tau
    e      = r_b - w1,        w' = (Omega w2, -Omega w1)

Steady state. The output fixes pi_r_b = w1 and pi_rd_b = Omega w2; the ball's equation
leaves one relation for th along the exosystem,

    -Omega^2 w1 = B (w1 (L_s th)^2 - g sin th)

(to first order th = Omega^2 w1 / (B g)), and the beam's gives the torque
tau = (M w1^2 + J + J_b) L_s^2 th + 2 M w1 Omega w2 L_s th + M g w1 cos th. The input gain
1 / (M r_b^2 + J + J_b) depends on the state the output fixes: as a function of complex w it
has poles at w1 = +-i sqrt((J + J_b) / M) = +-0.632i, inside the unit circle. A Taylor series
whose Cauchy integral ran on |w| = 1 picked up their residues (the input wrong from degree 3
on while calling itself valid); tests/test_taylor_cauchy.py holds the series to an independent
recursion and to orbit collocation, whose steady state it checks against this file's
equations along the exosystem's flow.
"""
import sympy as sp

r, rd, th, thd = sp.symbols("r_b rd_b th thd", real=True)
tau = sp.Symbol("tau", real=True)
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)
M, R_b, J_b, J, g = sp.symbols("M R_b J_b J g", positive=True)
B = M / (J_b / R_b**2 + M)
states = [r, rd, th, thd]
inputs = [tau]
exo_states = [w1, w2]
exo_params = {Omega: (0.5, 1.5)}
exo_radius = 0.4
params = {M: 0.05, R_b: 0.01, J_b: 2e-6, J: 0.02, g: 9.81}
f = [rd, B * (r * thd**2 - g * sp.sin(th)), thd,
     (tau - 2 * M * r * rd * thd - M * g * r * sp.cos(th)) / (M * r**2 + J + J_b)]
h = [r - w1]
s = [Omega * w2, -Omega * w1]
