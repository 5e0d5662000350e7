"""A family of helicopters (mass 4 to 6 kg) tracking the vertical motion of an oscillating platform.

models/helicopter.py's plant and exosystem (the same equations and parameters, copied: a model
file records its own hash, so an import of the other file would hide a change), with the mass a
family parameter: fuel and payload change it between 4 and 6 kg (nominal 4.9 kg, the paper's).
The inertias scale as a body of that mass with the same geometry would: J_i(m) = J_i(4.9) m / 4.9
(the mass distributed like the nominal body's, its density scaled); the rotor, the lever arms and
the torque coefficients stay. One trained operator serves every member (docs/closed-loop.md).

The original description:

Full 12-state Newton-Euler rigid-body model of section IV of Mengozzi et al.,
"Physics-Informed Neural Networks for Nonlinear Output Regulation", after Koo &
Sastry (1998) and Isidori, Marconi & Serrani (2001). Position and velocity are
inertial with z pointing down, attitude is roll-pitch-yaw (ZYX Euler angles),
angular velocity is in the body frame. The inputs are the main- and tail-rotor
thrusts and the longitudinal/lateral tilts of the main rotor's tip-path plane.

Misprint fixed here (see docs/discrepancies.md): the paper prints the rotor
torques as Q = c^Q T^(3/2) - D^Q. The profile-drag torque D^Q acts with the
induced torque, not against it (Koo & Sastry: Q = c^Q T^(3/2) + D^Q); with the
printed minus the hover trim is phi = 0.018, u_b = 0.0025 instead of the
paper's reported phi = 0.044, u_b = 0.0061.
"""
import sympy as sp

from regsym.model import Pin, Reduction, Solve

# --- symbols -------------------------------------------------------------------
px, py, pz, vx, vy, vz = sp.symbols("px py pz vx vy vz", real=True)
phi, theta, psi, wx, wy, wz = sp.symbols("phi theta psi wx wy wz", real=True)
u_TM, u_TT = sp.symbols("u_TM u_TT", positive=True)   # rotor thrusts
u_a, u_b = sp.symbols("u_a u_b", real=True)            # tip-path-plane tilts
w1, w2 = sp.symbols("w1 w2", real=True)
Omega = sp.Symbol("Omega", positive=True)

m, g = sp.symbols("m g", positive=True)
l_M, y_M, h_M, h_T, l_T = sp.symbols("l_M y_M h_M h_T l_T", real=True)
c_MQ, D_MQ, c_TQ, D_TQ = sp.symbols("c_MQ D_MQ c_TQ D_TQ", real=True)
c_bM, c_aM = sp.symbols("c_bM c_aM", real=True)

states = [px, py, pz, vx, vy, vz, phi, theta, psi, wx, wy, wz]
inputs = [u_TM, u_TT, u_a, u_b]
exo_states = [w1, w2]
exo_params = {Omega: (0.25, 1.5)}
exo_radius = 6.0
family = {m: (4.0, 6.0)}     # the mass: fuel and payload

# Appendix of the paper (Table "Helicopter Physical Parameters"), g = 9.81; the nominal member.
params = {
    m: 4.9, g: 9.81,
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
# the inertias of a body of mass m shaped like the nominal one (the paper's values at 4.9 kg)
J = sp.diag(sp.Float("0.14241"), sp.Float("0.27121"), sp.Float("0.2714")) * m / sp.Float("4.9")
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
h = [px, py, pz - w1]
s = [Omega * w2, -Omega * w1]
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
