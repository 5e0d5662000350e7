"""Helicopter landing on a deck that heaves with two wave components.

The plant is models/helicopter.py's (the same equations and parameters, copied: a model file
records its own hash, so the generated code goes stale when this file changes, which an import
of the other file would hide); only the exosystem differs. The deck's vertical position is the
sum of two tones, w1 (Om1, radius up to 2 m) and w3 (Om2, radius up to 1 m): a sea of a long swell
and a shorter wave. The paper's one tone is the case w3 = w4 = 0.

Misprint fixed as in models/helicopter.py (docs/discrepancies.md): Q = c^Q T^(3/2) + D^Q.
"""
import sympy as sp

from regsym.model import Pin, Reduction, Solve

# --- symbols -------------------------------------------------------------------
px, py, pz, vx, vy, vz = sp.symbols("px py pz vx vy vz", real=True)
phi, theta, psi, wx, wy, wz = sp.symbols("phi theta psi wx wy wz", real=True)
u_TM, u_TT = sp.symbols("u_TM u_TT", positive=True)   # rotor thrusts
u_a, u_b = sp.symbols("u_a u_b", real=True)            # tip-path-plane tilts
w1, w2, w3, w4 = sp.symbols("w1 w2 w3 w4", real=True)
Om1, Om2 = sp.symbols("Om1 Om2", positive=True)

m, g = sp.symbols("m g", positive=True)
J_x, J_y, J_z = sp.symbols("J_x J_y J_z", positive=True)
l_M, y_M, h_M, h_T, l_T = sp.symbols("l_M y_M h_M h_T l_T", real=True)
c_MQ, D_MQ, c_TQ, D_TQ = sp.symbols("c_MQ D_MQ c_TQ D_TQ", real=True)
c_bM, c_aM = sp.symbols("c_bM c_aM", real=True)

states = [px, py, pz, vx, vy, vz, phi, theta, psi, wx, wy, wz]
inputs = [u_TM, u_TT, u_a, u_b]
exo_states = [w1, w2, w3, w4]
exo_params = {Om1: (0.4, 0.8), Om2: (0.9, 1.3)}
exo_radius = [2.0, 1.0]

# Appendix of the paper (Table "Helicopter Physical Parameters"), g = 9.81.
params = {
    m: 4.9, g: 9.81,
    J_x: 0.14241, J_y: 0.27121, J_z: 0.2714,
    l_M: -0.015, y_M: 0.0, h_M: 0.2943, h_T: 0.1154, l_T: 0.8715,
    c_MQ: 0.00445, D_MQ: 0.6304, c_TQ: 0.00506, D_TQ: 0.00848,
    c_bM: 25.23, c_aM: 25.23,
}

# --- kinematics ----------------------------------------------------------------
def _rx(a):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def _ry(a):
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def _rz(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


R = _rz(psi) * _ry(theta) * _rx(phi)                      # body -> inertial, ZYX
D = sp.Matrix([                                            # (phi, theta, psi)' = D omega
    [1, sp.sin(phi) * sp.tan(theta), sp.cos(phi) * sp.tan(theta)],
    [0, sp.cos(phi), -sp.sin(phi)],
    [0, sp.sin(phi) / sp.cos(theta), sp.cos(phi) / sp.cos(theta)],
])
J = sp.diag(J_x, J_y, J_z)
omega = sp.Matrix([wx, wy, wz])

# --- forces and torques (body frame) ---------------------------------------------
f_rotor = sp.Matrix([
    -u_TM * sp.sin(u_a),
    u_TM * sp.sin(u_b) - u_TT,
    -u_TM * sp.cos(u_a) * sp.cos(u_b),
])
gravity = sp.Matrix([0, 0, m * g])
Q_M = c_MQ * u_TM ** sp.Rational(3, 2) + D_MQ     # paper prints "- D_MQ": misprint
Q_T = c_TQ * u_TT ** sp.Rational(3, 2) + D_TQ     # paper prints "- D_TQ": misprint
tau_rotor = sp.Matrix([
    c_bM * u_b - Q_M * sp.sin(u_a),
    c_aM * u_a + Q_M * sp.sin(u_b) - Q_T,
    -Q_M * sp.cos(u_a) * sp.cos(u_b),
])
tau_force = sp.Matrix([
    u_TM * sp.sin(u_b) * h_M - u_TM * sp.cos(u_a) * sp.cos(u_b) * y_M - u_TT * h_T,
    u_TM * sp.sin(u_a) * h_M - u_TM * sp.cos(u_a) * sp.cos(u_b) * l_M,
    -u_TM * sp.sin(u_b) * l_M + u_TT * l_T,
])
tau = tau_rotor + tau_force

# f^B = f_rotor + R^T (0, 0, m g), so m v' = R f^B = R f_rotor + (R R^T)(0, 0, m g).
# R R^T is the identity; trigsimp proves it here rather than assuming it.
RRt = sp.trigsimp(R * R.T)
assert RRt == sp.eye(3)
v_dot = (R * f_rotor + RRt * gravity) / m
q_dot = D * omega
omega_dot = J.inv() * (tau - omega.cross(J * omega))

f = [vx, vy, vz, *v_dot, *q_dot, *omega_dot]
h = [px, py, pz - (w1 + w3)]
s = [Om1 * w2, -Om1 * w1, Om2 * w4, -Om2 * w3]
error_names = ["ex", "ey", "ez"]          # the rows of h; ez is the vertical error the paper reports

# |u_b| <= 0.3491 (paper, eq. boundary); thrusts positive (the model's T^(3/2) needs it).
input_bounds = {u_b: (-0.3491, 0.3491), u_TM: (0.0, None), u_TT: (0.0, None)}

# --- reduced formulation (paper, eqs. (c) and (reheli)) ------------------------------
reduction = Reduction(
    unknowns=[phi, theta, u_b],
    steps=[
        Pin(psi, 0),                                                   # yaw held at zero
        Solve(["h1", "h2", "h3"], [px, py, pz]),                       # zero error
        Solve(["dot_px", "dot_py", "dot_pz"], [vx, vy, vz]),           # translational kinematics
        Solve(["dot_phi", "dot_theta", "dot_psi"], [wx, wy, wz]),      # attitude kinematics
        Solve(["dot_vx", "dot_vy", "dot_vz"], [u_TM, u_TT, u_a],       # force rows -> eq. (c)
              near={u_TM: 48.0, u_TT: 2.4, u_a: 0.0}),
        Solve(["dot_wx", "dot_wy"], ["Ls2_phi", "Ls2_theta"]),         # F1, F2; dot_wz is F3
    ],
)
