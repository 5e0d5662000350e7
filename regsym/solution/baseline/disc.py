"""Disc collocation: one Solution over |w| <= R at one mu.

The unknowns are represented as a Fourier series in the phase times Chebyshev
polynomials in the radius, collocated on a tensor grid (Chebyshev-Lobatto radii
on [0, R] x equispaced phases). For a harmonic exosystem ``L_s = omega d/dtheta``
acts along circles only, so the collocation system is block-diagonal by radius:
each block is exactly the orbit problem of :mod:`.orbit`, solved there by Newton
on CasADi's exact Jacobian (no objective, square blocks: Ipopt would add nothing).
The radial resolution is raised until orbit solutions at test radii between the
nodes agree with the interpolant to ``tol``. Points whose steady state breaks an
input bound are reported infeasible by :func:`regsym.solution.protocol.steady_state`.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ...errors import OptionError
from ...symbolic.generated import Generated
from ..protocol import Solution, array_error, check_shape, close, layout_dims, register, residual, steady_state
from ..steady import mu_vector, orbit_phase, orbit_w, trim
from .common import DiscValidity, check_baseline_arrays, check_mu_arrays, check_radius, check_square, harmonic_frequency
from .orbit import MAX_CONTINUATION_STEPS, OrbitSolution, interpolate, interpolate_tensor, solve_orbit, step_jet

ORBIT_STEP = 0.5  # solve_orbit's default radius_step, which the disc's orbits use


def lobatto(n: int, R: float) -> np.ndarray:
    """n + 1 Chebyshev-Lobatto radii on [0, R], ascending."""
    return R * (1 - np.cos(np.pi * np.arange(n + 1) / n)) / 2


def _bary_weights(n: int) -> np.ndarray:
    wts = np.ones(n + 1)
    wts[1::2] = -1
    wts[0] *= 0.5
    wts[-1] *= 0.5
    return wts


def radial_interpolation_matrix(nodes: np.ndarray, r: torch.Tensor) -> torch.Tensor:
    """[len(r), len(nodes)] barycentric interpolation on Chebyshev-Lobatto nodes at radii r
    (float64 tensors)."""
    x = torch.as_tensor(np.asarray(nodes, dtype=float))
    wts = torch.as_tensor(_bary_weights(len(nodes) - 1))
    diff = r[:, None] - x[None, :]
    exact = diff.abs() <= 1e-15
    C = wts[None, :] / diff
    C = C / C.sum(dim=1, keepdim=True)
    rows = exact.any(dim=1)
    C[rows] = exact[rows].to(torch.float64)
    return C


@register("disc")
class DiscSolution(DiscValidity, Solution):
    required_arrays = ("radii", "nodes", "omega", "mu", "radius")

    def tensor_jet(self, w, mu):
        """(sigma, d1, d2) [N, K] at w, mu: each ring's Fourier interpolation in the phase, the rings
        interpolated in the radius; d1, d2 the derivatives along the flow (phase derivatives times
        Omega, Omega^2); in discrete time d1 the interpolation one step ahead (the phase plus the
        step's angle) and d2 zero."""
        r = torch.hypot(w[:, 0], w[:, 1])
        om = float(self.arrays["omega"])
        C = radial_interpolation_matrix(self.arrays["radii"], r)  # [P, n_r]
        if self.gen.discrete:  # d1: one step ahead, the same ring at the phase turned by om
            vals, factors = step_jet(self.arrays["nodes"], orbit_phase(w), om), [1.0, 1.0, 0.0]
        else:
            vals = interpolate_tensor(self.arrays["nodes"], orbit_phase(w))  # value, d/dtheta, d2/dtheta2: [n_r, P, K]
            factors = [om**k for k in range(3)]
        out = [torch.zeros(len(r), vals[0].shape[-1], dtype=torch.float64) for _ in range(3)]
        for i in range(C.shape[1]):
            for k in range(3):
                out[k] += C[:, i : i + 1] * vals[k][i] * factors[k]
        return tuple(out)

    def check_layout(self, where) -> None:
        """Refuse radii that are not rising from 0 to the radius, and nodes not of shape [n_r, K, M]."""
        K, _, _ = layout_dims(self)
        radii = self.arrays["radii"]
        if radii.ndim != 1 or len(radii) < 2:
            raise array_error(where, "radii", f"shape {radii.shape}: expected at least two radial nodes")
        nodes = self.arrays["nodes"]
        M = nodes.shape[-1] if nodes.ndim == 3 else 0
        check_shape(self, where, "nodes", (len(radii), K, M))
        check_baseline_arrays(self, where)
        if not (np.all(np.diff(radii) > 0) and close(radii[0] + 1.0, 1.0) and close(radii[-1], self.arrays["radius"])):
            raise array_error(where, "radii", f"must rise from 0 to the radius {float(self.arrays['radius']):g}")
        check_mu_arrays(self, where)


def _trim_orbit(gen: Generated, form: str, mu_v: np.ndarray, omega: float, anchor: str) -> OrbitSolution:
    """The r = 0 node: the trim itself (every phase the same point w = 0, jets zero), solved at
    r = 0 exactly, not on a small circle whose values differ from the trim by O(r)."""
    sig = np.array([trim(gen, mu_v, form, anchor=anchor)[n] for n in gen.formulation(form)["sigma"]])
    sol = OrbitSolution(
        gen=gen,
        formulation=form,
        arrays={
            "nodes": np.repeat(sig[:, None], 3, axis=1),
            "radius": np.array(0.0),
            "omega": np.array(omega),
            "mu": mu_v,
        },
    )
    r0 = float(np.max(np.abs(residual(sol, np.zeros((1, 2)), mu_v[None])))) if sig.size else 0.0
    sol.metrics = {"harmonics": 1, "nodes": 3, "residual_nodes": r0, "residual_offgrid": r0}
    return sol


def solve_disc(
    gen: Generated,
    *,
    radius: float,
    mu: dict | None = None,
    formulation: str | None = None,
    tol: float = 1e-9,
    n_start: int = 12,
    n_max: int = 48,
    solver: str = "newton",
    anchor: str = "refuse",
) -> DiscSolution:
    """``solver``: how each radius' orbit is solved ("newton" or "ipopt", :func:`.orbit.solve_orbit`).
    ``anchor``: what every orbit (and the trim at r = 0) does where the steady state is a family
    (:mod:`regsym.solution.solvability`): "refuse" (NotUnique) or "min-norm" (each orbit's minimum-norm member)."""
    t0 = time.perf_counter()
    radius = check_radius(radius)
    if radius / ORBIT_STEP > MAX_CONTINUATION_STEPS:  # the outermost orbit would be refused: say so first
        raise OptionError(
            "radius",
            "radius",
            f"{radius:g} is too large: its outermost orbit needs more than "
            f"{MAX_CONTINUATION_STEPS} continuation steps of {ORBIT_STEP:g}",
        )
    form = check_square(gen, formulation, anchor)["name"]
    mu_v = mu_vector(gen, mu)
    mu_d = dict(zip(gen.meta["exo_params"], mu_v.tolist()))
    omega = harmonic_frequency(gen, mu_v, "the disc collocation")
    cache: dict = {}

    def orbit(r):
        key = round(float(r), 14)
        if key not in cache:
            cache[key] = (
                _trim_orbit(gen, form, mu_v, omega, anchor)
                if float(r) == 0.0
                else solve_orbit(gen, radius=float(r), mu=mu_d, formulation=form, solver=solver, anchor=anchor)
            )
        return cache[key]

    n = n_start
    history = []
    while True:
        radii = lobatto(n, radius)
        sols = [orbit(r) for r in radii]
        M = max(s.arrays["nodes"].shape[1] for s in sols)
        theta = 2 * np.pi * np.arange(M) / M
        nodes = np.stack([interpolate(s.arrays["nodes"], theta, 0)[0].T for s in sols])
        sol = DiscSolution(
            gen=gen,
            formulation=form,
            arrays={"radii": radii, "nodes": nodes, "omega": np.array(omega), "mu": mu_v, "radius": np.array(radius)},
            config={
                "method": "disc",
                "radius": radius,
                "mu": mu_d,
                "tol": tol,
                "n_start": n_start,
                "solver": solver,
                "anchor": anchor,
            },
        )
        test_r = (radii[:-1] + radii[1:]) / 2
        test_r = test_r[:: max(1, len(test_r) // 4)]
        err = 0.0
        for r in test_r:
            ref = orbit(r)
            th = np.linspace(0, 2 * np.pi, 33)[:-1]
            w = orbit_w(r, th)
            mus = np.repeat(mu_v[None], len(th), 0)
            err = max(err, float(np.max(np.abs(sol.jet(w, mus)[0] - ref.jet(w, mus)[0]))))
        history.append([n, err])
        if err < tol or 2 * n > n_max:
            break
        n *= 2
    th = np.linspace(0, 2 * np.pi, 65)[:-1]
    rr = np.linspace(0, radius, 25)
    W = orbit_w(rr[:, None], th).reshape(-1, 2)
    ss = steady_state(sol, W, np.repeat(mu_v[None], len(W), 0))
    sol.metrics = {
        "radial_nodes": n + 1,
        "harmonics": (nodes.shape[2] - 1) // 2,
        "radial_convergence": history,
        "interpolation_error": history[-1][1],
        "converged": history[-1][1] < tol,
        "feasible_fraction": float(np.mean(ss["feasible"])),
        "max_orbit_residual": max(s.metrics["residual_offgrid"] for s in cache.values()),
    }
    sol.stats = {"seconds": time.perf_counter() - t0, "orbit_solves": len(cache)}
    if solver == "ipopt":  # Ipopt's statuses over every orbit (another status is refused)
        runs = [s.metrics["ipopt"] for s in cache.values() if "ipopt" in s.metrics]
        sol.metrics["ipopt"] = {
            "return_status": sorted({st for r in runs for st in r["return_status"]}),
            "iterations": sum(r["iterations"] for r in runs),
            "solves": sum(r["solves"] for r in runs),
        }
    return sol
