"""How far each residual row moves the reported steady state: the weights of the Levenberg-Marquardt
polish (``optim.lm_polish_iterations``).

At the trim (w = 0, the parameters at mid-range or their nominal values) the rows, linearised in the
unknowns' jet, are ``e = A0 d + A1 d' + A2 d''`` and every state and input is ``y = C0 d + C1 d' +
C2 d''``. A perturbation at angular frequency omega (d = v e^{i omega t}) that leaves the residual
``e`` moves y by ``C(omega) A(omega)^+ e``, A(omega) = A0 + i omega A1 - omega^2 A2 and C(omega) alike
(discrete time: the jet is (sigma(w), sigma(s(w)), 0), and z = e^{i omega} replaces i omega, A0 + z A1).
Divided by max(1, |y|) at the trim, the accuracy's own scale, the largest entry of column j over the
states and inputs and over the frequencies the exosystem excites (0 and k |arg| of the eigenvalues of
ds/dw at w = 0, k = 1..HARMONICS, at each parameter's range ends and middle) is row j's weight:
the error a unit residual of that row makes. The weights are scaled so that the smallest is 1,
and capped at CAP (a near-singular A(omega) would otherwise give one row all the loss). They
multiply whatever the loss already applies (``loss.row_scaling``, ``loss.row_weights``; the
default applies neither). Several tones: each tone's harmonics, not their combinations, at the
parameters' nominal values (a family's too).

The helicopter's: F1 1, F2 2.0, F3 7.2. F3 is the yaw balance, wz' = (l_T u_TT - Q_M - ...) / J_z:
its residual is u_TT's error times J_z / l_T; at omega = 0 that is 35 times the largest error a
residual of F1 makes, but F1's grows with omega (through wx), so that over the frequencies (up to
3 x 1.5) F3's weight is 7.2 times F1's. u_TT was the worst state or input at 207 of the 208 cells off
the singular band, 10-20x the network's own outputs' errors (docs/pinn.md).
"""

from __future__ import annotations

import numpy as np
import torch

from ...symbolic.generated import Generated
from ..steady import mu_vector, trim

HARMONICS = 3
CAP = 100.0


def excited_frequencies(gen: Generated) -> list[float]:
    """0 and k times the angle (discrete time) or the imaginary part (continuous) of each eigenvalue
    of the exosystem's linearisation at w = 0, at each parameter's range ends and at mid-range."""
    meta = gen.meta
    nw = len(meta["exo_states"])
    mid = mu_vector(gen, None)
    mus = [mid]
    for j, p in enumerate(meta["exo_params"]):
        for v in meta["exo_param_ranges"][p]:
            mu = mid.copy()
            mu[j] = v
            mus.append(mu)
    w0 = torch.zeros(nw, dtype=torch.float64)
    freqs = {0.0}
    for mu in mus if nw else []:
        m = torch.as_tensor(mu, dtype=torch.float64)
        S = torch.func.jacrev(lambda w, m=m: gen.torch.exo_field(w[None], m[None])[0])(w0).numpy()
        lam = np.linalg.eigvals(S)
        base = np.abs(np.angle(lam)) if gen.discrete else np.abs(np.imag(lam))
        freqs.update(float(k * b) for b in base for k in range(1, HARMONICS + 1) if b > 0)
    return sorted(freqs)


def linearised(gen: Generated, formulation: str):
    """(A, C, scale): the rows' and the states' and inputs' Jacobians [A0, A1, A2], [C0, C1, C2] in
    the unknowns' jet at the trim, and max(1, |y|) there."""
    form = gen.formulation(formulation)
    t = trim(gen, None, formulation, anchor="min-norm")
    s0 = torch.tensor([t[n] for n in form["sigma"]], dtype=torch.float64)
    mu0 = torch.as_tensor(mu_vector(gen, None), dtype=torch.float64)[None]
    w0 = torch.zeros((1, len(gen.meta["exo_states"])), dtype=torch.float64)
    res, rec = gen.residual_fn(formulation), gen.reconstruct_fn(formulation)

    def rows(s, d1, d2):
        return res(s[None], d1[None], d2[None], w0, mu0)[0]

    def outputs(s, d1, d2):
        pi, c = rec(s[None], d1[None], d2[None], w0, mu0)
        return torch.cat([pi[0], c[0]])

    z = torch.zeros_like(s0)
    d1 = s0 if gen.discrete else z  # the trim's jet: (sigma, sigma one step ahead, 0) in discrete time
    A = [torch.func.jacrev(rows, argnums=i)(s0, d1, z).numpy() for i in range(3)]
    C = [torch.func.jacrev(outputs, argnums=i)(s0, d1, z).numpy() for i in range(3)]
    return A, C, np.maximum(1.0, np.abs(outputs(s0, d1, z).numpy()))


def error_per_residual(gen: Generated, formulation: str, omega: float, lin=None) -> np.ndarray:
    """|C(omega) A(omega)^+| / max(1, |y|) [states and inputs, rows]: the error each state and input
    takes from a unit residual of each row at angular frequency ``omega`` (module docstring)."""
    A, C, scale = lin or linearised(gen, formulation)
    if gen.discrete:
        z = np.exp(1j * omega)
        Aw, Cw = A[0] + z * A[1], C[0] + z * C[1]
    else:
        Aw = A[0] + 1j * omega * A[1] - omega**2 * A[2]
        Cw = C[0] + 1j * omega * C[1] - omega**2 * C[2]
    return np.abs(Cw @ np.linalg.pinv(Aw, rcond=1e-12)) / scale[:, None]


def row_weights(gen: Generated, formulation: str) -> list[float]:
    """One weight per row of ``formulation``: the largest error a unit residual of it makes over the
    states and inputs and the excited frequencies, scaled so that the smallest is 1 (at most CAP)."""
    lin = linearised(gen, formulation)
    per_frequency = [error_per_residual(gen, formulation, om, lin).max(axis=0) for om in excited_frequencies(gen)]
    worst = np.max(per_frequency, axis=0)
    if not np.all(np.isfinite(worst)) or worst.max() <= 0:
        return [1.0] * len(worst)
    floor = max(float(worst.min()), float(worst.max()) / CAP)
    return [float(v) for v in np.clip(worst / floor, 1.0, CAP)]


def zero_dynamics(gen: Generated, formulation: str) -> np.ndarray:
    """The finite zeros z of the rows' pencil A0 + z A1 + z^2 A2 at the trim, sorted by |z|: in continuous
    time the eigenvalues of the linearised zero dynamics (the plant's transmission zeros). A zero on
    the imaginary axis at i omega_0 is an undamped mode: the steady state's k-th harmonic is resonant
    where k Omega = omega_0 (the helicopter: +-12.1i and +-16.5i, docs/pinn.md)."""
    from ..baseline.resonance import pencil_zeros

    A, _, _ = linearised(gen, formulation)
    z = pencil_zeros(A)
    return z[np.argsort(np.abs(z), kind="stable")]
