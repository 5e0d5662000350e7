"""Orbit-wise periodic collocation: the steady state on one circle |w| = R at one mu.

On a harmonic exosystem's orbit ``w(theta) = R (cos theta, -sin theta)`` the Lie
derivative is ``omega d/dtheta``, so the regulator equations become a periodic
boundary-value problem in the phase. The unknowns are the values of sigma at
``M = 2N + 1`` equispaced phases (a trigonometric interpolant of degree N);
derivatives come from the spectral differentiation matrix, exact for that
interpolant. CasADi maps the generated residual over the nodes and gives the
exact Jacobian by AD; the square system is solved by damped Newton (there is no
objective to optimise, so Ipopt would only add overhead; Newton converges
quadratically to ~1e-14). The radius is reached by continuation from the trim,
and N is doubled until the interpolant changes by less than ``tol`` relative to
each unknown's size (max(1, max |sigma_k|) on the orbit). Where round-off, amplified
by the spectral derivatives, grows faster than the truncation error falls (a deep
chain of derivatives in the general formulation), the changes stop falling before
``tol``: up to ``n_max`` the best-resolved N is kept if its change is below
``NOISE_TOL_FACTOR * tol`` (metrics ``noise_limited``, ``relative_change``), else it
is refused.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from ...errors import NumericalError, OptionError
from ...symbolic.generated import Generated
from ..fourier import fourier_coefficients, fourier_derivative, fourier_series, real_fourier_coefficients
from ..protocol import Region, Solution, array_error, check_shape, layout_dims, register, residual, steady_state
from ..solvability import NotUnique, anchored, check_anchor, involved, norm_weights, not_unique, null_space
from ..steady import mu_vector, orbit_phase, orbit_w, trim
from .common import (
    at_mu,
    check_baseline_arrays,
    check_mu_arrays,
    check_radius,
    check_square,
    harmonic_frequency,
    newton_solve,
)
from .orbit_rows import OrbitRows

MAX_CONTINUATION_STEPS = 1000  # radius / radius_step: the orbit's radius is reached in at most this many steps
NOISE_TOL_FACTOR = 1000  # a noise-limited orbit is accepted if its best relative change is below this x tol
FAMILY_REFINEMENTS = 2  # a family's continuation step retried on a grid twice, then four times as fine
SOLVERS = ("newton", "ipopt")  # of the square collocation system (regsym.solution.baseline.nlp for Ipopt)


def interpolate_tensor(X: np.ndarray, theta: torch.Tensor, order: int = 2) -> list[torch.Tensor]:
    """Values and first ``order`` theta-derivatives of the interpolant of the nodes X [..., K, M]
    at phases theta [P] (a float64 tensor): a list of ``order + 1`` tensors [..., P, K]. The series
    of :func:`regsym.solution.fourier.real_fourier_coefficients` and their phase derivatives, all of them
    (over X's leading axes too) evaluated by one call of :func:`regsym.solution.fourier.fourier_series`."""
    A = real_fourier_coefficients(X)  # [..., K, 2N + 1]
    C = np.stack([A] + [fourier_derivative(A, d) for d in range(1, order + 1)], axis=-3)  # [..., order + 1, K, 2N + 1]
    V = fourier_series(theta, torch.as_tensor(C.reshape(-1, C.shape[-1]).T))  # [P, every series]
    V = V.reshape(len(theta), *C.shape[:-1])  # [P, ..., order + 1, K]
    return [torch.movedim(V[..., d, :], 0, -2) for d in range(order + 1)]


def step_jet(X: np.ndarray, theta: torch.Tensor, angle: float) -> tuple[torch.Tensor, ...]:
    """Discrete time's jet of the interpolant of the nodes X [..., K, M] at phases theta: its value,
    its value one step ahead (the phase plus the step's ``angle``) and zero, each [..., P, K]."""
    now, ahead = (interpolate_tensor(X, theta + a, order=0)[0] for a in (0.0, angle))
    return now, ahead, torch.zeros_like(now)


def interpolate(X: np.ndarray, theta: np.ndarray, order: int = 2) -> list[np.ndarray]:
    """:func:`interpolate_tensor` at numpy phases, as numpy arrays."""
    return [v.numpy() for v in interpolate_tensor(X, torch.as_tensor(np.asarray(theta, dtype=float)), order)]


@register("orbit")
class OrbitSolution(Solution):
    required_arrays = ("nodes", "radius", "omega", "mu")

    @property
    def radius(self) -> float:
        """The orbit's radius |w|."""
        return float(self.arrays["radius"])

    def valid(self, w, mu):
        """[N] bool: on the orbit |w| = radius (to 1e-9 relative) at the Solution's mu."""
        r = np.hypot(w[:, 0], w[:, 1])
        ok_r = np.abs(r - self.radius) <= 1e-9 * max(1.0, self.radius)
        return ok_r & at_mu(self.arrays, mu)

    def describe_validity(self):
        """The orbit and mu the Solution is valid on, in words."""
        return f"the orbit |w| = {self.radius:g} at mu = {self.arrays['mu'].tolist()}"

    def region(self) -> Region:
        """The orbit |w| = radius at the Solution's mu."""
        mu = np.asarray(self.arrays["mu"], dtype=float)
        return Region(self.radius, True, mu, mu)

    def tensor_jet(self, w, mu):
        """(sigma, d1, d2) [N, K] at w: the Fourier interpolation of the nodes at the points' phase;
        d1, d2 the phase derivatives times Omega, Omega^2."""
        om = float(self.arrays["omega"])
        if self.gen.discrete:  # d1 is the steady state one step ahead: the phase turned by om
            return step_jet(self.arrays["nodes"], orbit_phase(w), om)
        s, ds, dds = interpolate_tensor(self.arrays["nodes"], orbit_phase(w))
        return s, om * ds, om * om * dds

    def check_layout(self, where) -> None:
        """Refuse nodes that are not [K, M] with at least one collocation node."""
        K, _, _ = layout_dims(self)
        M = self.arrays["nodes"].shape[-1] if self.arrays["nodes"].ndim else 0
        check_shape(self, where, "nodes", (K, M))
        if M < 1:
            raise array_error(where, "nodes", "has no collocation nodes")
        check_baseline_arrays(self, where)
        check_mu_arrays(self, where)


class _Collocation(OrbitRows):
    """The collocation system on one orbit (:class:`.orbit_rows.OrbitRows`) with its solves: Newton,
    Ipopt, and the solvability screen."""

    def __init__(self, gen: Generated, form: str, M: int, R: float, omega: float, mu: np.ndarray):
        super().__init__(gen, form, M, R, omega, mu)
        self.weights = norm_weights(gen, gen.formulation(form))  # [K] of the least-norm objective

    def solve(
        self,
        X0: np.ndarray,
        tol: float,
        solver: str = "newton",
        objective: str = "none",
        min_norm: bool = False,
        null_dim: int = 0,
    ):
        """(X, iterations, residual); ``solver`` "ipopt" poses the rows as an NLP (:mod:`.nlp`)
        and leaves Ipopt's status in ``self.info``; ``min_norm``: Newton's minimum-norm steps
        (with ``null_dim`` > 0, the family's dimension: steps that follow its turning null space)."""
        if solver == "ipopt":
            from .nlp import solve_collocation

            x, self.info = solve_collocation(self, X0.ravel(order="F"), tol, objective)
            its, res = self.info["iterations"], self.info["residual"]
        else:
            try:
                x, its, res = newton_solve(
                    self.fun, self.jac, X0.ravel(order="F"), tol=tol, min_norm=min_norm, null_dim=null_dim
                )
            except NumericalError:
                if not null_dim:
                    raise
                # the family's dimension came from another solve (the trim's): this orbit may be regular
                x, its, res = newton_solve(self.fun, self.jac, X0.ravel(order="F"), tol=tol, min_norm=min_norm)
        return x.reshape((self.K, self.M), order="F"), its, res

    def _check_every_row(self, x, res: float, tol: float, where: str) -> None:
        """NumericalError unless every collocation row (those the NLP dropped as dependent too) is
        below ``tol`` or at its round-off level: Ipopt only enforces the rows it kept."""
        from .nlp import at_roundoff

        if not (res < tol or at_roundoff(self.fun(x), self.jac(x), x)):
            raise NumericalError(f"Ipopt's least-norm point does not solve every row ({where}): residual {res:.3g}")

    def screened_solve(self, X0, tol, solver, objective, anchor, names, where, null_dim: int = 0):
        """:meth:`solve`, then the solvability screen (:mod:`regsym.solution.solvability`) on the solution's
        Jacobian (on X0's if Newton fails there): NotUnique or the ``anchor``'s member. The screen's
        findings are left in ``self.screen``."""
        mn = anchor == "min-norm"
        if solver == "ipopt" and objective == "min-norm":
            # the NLP is the least norm subject to the rows: Ipopt's KKT point is the member, to its
            # optimality tolerance; projecting and re-solving would not settle where the null space turns
            X, its, res = self.solve(X0, tol, solver, objective)
            x = X.ravel(order="F")
            self._check_every_row(x, res, tol, where)
            self.screen: dict = {"anchor": "min-norm", "objective": "min-norm"}
            if self.rows < self.K * self.M:  # more inputs than outputs: the objective picks the member
                self.screen["null_dim"] = self.K * self.M - self.rows
                return X, its, res
            N = null_space(self.jac(x))
            comp = float(np.max(np.abs(N.T @ x), initial=0.0))
            if comp > 1e-8 * max(1.0, float(np.max(np.abs(x)))):
                raise NumericalError(
                    f"Ipopt's least-norm member is not orthogonal to the family ({where}): component {comp:.2e}"
                )
            self.screen["null_dim"] = int(N.shape[1])
            if N.shape[1]:
                self.screen.update({"null_unknowns": involved(N, names, "node-major"), "null_component": comp})
            return X, its, res
        try:
            X, its, res = self.solve(X0, tol, solver, objective, mn, null_dim if mn else 0)
        except NumericalError:
            J0 = self.jac(X0.ravel(order="F"))  # non-finite where the start leaves the model's domain
            N = null_space(J0) if np.all(np.isfinite(J0)) else np.zeros((J0.shape[1], 0))
            if N.shape[1] and not mn:
                raise not_unique(where, N, names, "node-major", " (Newton did not converge)") from None
            raise

        def again(x):
            return self.solve(x.reshape((self.K, self.M), order="F"), tol, solver, objective, mn)[0].ravel(order="F")

        x, self.screen = anchored(again, self.jac, X.ravel(order="F"), anchor, where, names, "node-major")
        if self.screen["null_dim"]:
            res = float(np.max(np.abs(self.fun(x))))
        return x.reshape((self.K, self.M), order="F"), its, res


def relative_change(new: np.ndarray, old: np.ndarray) -> float:
    """max over unknowns (columns) of max |new - old| / max(1, max |new|): each unknown's change
    relative to its size, so an input of size 10^4 is judged like one of size 1."""
    size = np.maximum(1.0, np.max(np.abs(new), axis=0))
    return float(np.max(np.max(np.abs(new - old), axis=0) / size))


def _resample(X: np.ndarray, M: int) -> np.ndarray:
    theta = 2 * np.pi * np.arange(M) / M
    return interpolate(X, theta, order=0)[0].T


def solve_orbit(
    gen: Generated,
    *,
    radius: float,
    mu: dict | None = None,
    formulation: str | None = None,
    tol: float = 1e-11,
    newton_tol: float = 1e-13,
    n_start: int = 8,
    n_max: int = 256,
    radius_step: float = 0.5,
    solver: str = "newton",
    objective: str = "none",
    anchor: str = "refuse",
) -> OrbitSolution:
    """Periodic steady state on the orbit |w| = radius at the given exosystem parameters.

    ``solver``: "newton" (damped Newton on the square system) or "ipopt" (the same rows as the
    equality constraints of an NLP, :mod:`.nlp`; ``objective`` "min-norm" picks the member of
    least mean square where the steady state is a family). Ipopt's status is in the metrics.

    Every collocation solve is screened for a singular linearisation (a steady state that is a
    family): ``anchor`` "refuse" raises NotUnique naming its null space's unknowns, "min-norm"
    (also implied by ``objective`` "min-norm") takes the member of least sum of squares of the node
    values (metrics ``null_dim``, ``null_unknowns``, ``anchor``).

    Raises InputError for a non-harmonic exosystem or radius <= 0 and NumericalError
    when Newton or the harmonic refinement does not converge.
    """
    t0 = time.perf_counter()
    radius = check_radius(radius)
    if radius / radius_step > MAX_CONTINUATION_STEPS:
        raise OptionError(
            "radius",
            "radius",
            f"{radius:g} is too large: the continuation from the trim in "
            f"steps of {radius_step:g} would take more than "
            f"{MAX_CONTINUATION_STEPS} steps",
        )
    if solver not in SOLVERS:
        raise OptionError("solver", solver, f"unknown solver (choose from {', '.join(SOLVERS)})")
    rule = "min-norm" if objective == "min-norm" else check_anchor(anchor)
    if solver == "ipopt" and rule == "min-norm":  # Ipopt poses the least norm itself: the NLP's objective
        objective = "min-norm"
    form = check_square(gen, formulation, rule)["name"]
    if solver == "ipopt" and form == "min_norm" and formulation != "min_norm":
        # more inputs than outputs, by Ipopt: least mean square subject to the rows themselves (the
        # NLP the min_norm rows are the first-order conditions of: a second method for them); the
        # default's rows where the min_norm rows are built on them, else the general ones (a
        # reduction whose eliminated quantities depend on its unknowns leaves them out of its norm)
        asked = gen.formulation(formulation)["name"]
        base = gen.meta["formulations"]["min_norm"].get("base", "general")
        form, objective = (asked if asked in (base, "general") else "general"), "min-norm"
    mu_v = mu_vector(gen, mu)
    omega = harmonic_frequency(gen, mu_v, "the orbit collocation")
    ipopt_runs = []  # Ipopt's info of every collocation solve (solver "ipopt")
    names = gen.formulation(form)["sigma"]
    screens = []

    def family_dim() -> int:
        """A family's dimension, from the last solve (the trim's first): 0 for a unique steady state."""
        return int(screens[-1].get("null_dim", 0) if screens else at_trim.get("null_dim", 0))

    def collocate(X0, M_, r_):
        coll = _Collocation(gen, form, M_, r_, omega, mu_v)
        where = f"orbit collocation on r = {r_:g} at mu = {mu_v.tolist()}, {M_} nodes"
        # Newton follows a family of that dimension
        out = coll.screened_solve(X0, newton_tol, solver, objective, rule, names, where, family_dim())
        screens.append(coll.screen)
        if solver == "ipopt":
            ipopt_runs.append(coll.info)
        return out

    at_trim = trim(gen, mu_v, form, anchor=rule)
    sig_trim = np.array([at_trim[n] for n in names])
    N = n_start
    M = 2 * N + 1
    X = np.repeat(sig_trim[:, None], M, axis=1)
    steps = max(1, math.ceil(radius / radius_step))
    newton_its = 0
    last_r = 0.0
    refined = 0  # the grid's refinements for a family's residual floor (at most FAMILY_REFINEMENTS)
    for i in range(1, steps + 1):
        r_i = radius * i / steps
        while True:
            try:
                X, its, res = collocate(X, M, r_i)
                break
            except NotUnique:
                raise
            except NumericalError as exc:
                # a family: its collocation rows are consistent only to the discretisation's accuracy
                # (the solvability condition holds for the functions, not for M nodes), so a coarse
                # grid can leave a residual floor; refine the grid and take the same step again (twice at
                # most: where a steady state ends, e.g. an existence limit, refining does not help)
                if family_dim() and rule == "min-norm" and 2 * N <= n_max and refined < FAMILY_REFINEMENTS:
                    refined += 1
                    N *= 2
                    M = 2 * N + 1
                    X = _resample(X, M)
                    continue
                raise NumericalError(_continuation_failure(gen, form, X, last_r, r_i, omega, mu_v, exc)) from None
        newton_its += its
        last_r = r_i
    history = []
    fine = np.linspace(0, 2 * np.pi, 257)[:-1] + 0.0123
    best = None  # (relative change, N, X) of the best-resolved pair: for a noise-limited orbit
    noise_limited = False
    while True:
        N2 = 2 * N
        if N2 > n_max:
            if best is not None and best[0] < NOISE_TOL_FACTOR * tol:
                noise_limited = True  # refining only added round-off (amplified by derivatives): keep the best
                _, N, X, res = best
                break
            raise NumericalError(
                f"harmonics did not converge by N = {n_max} on the orbit r = {radius}, "
                f"mu = {mu_v.tolist()} (last change {history[-1][1] if history else 'n/a'}, "
                f"relative to each unknown's size; best "
                f"{best[0] if best else 'n/a'}); the steady state may be nearly resonant"
            )
        M2 = 2 * N2 + 1
        X2, its, res = collocate(_resample(X, M2), M2, radius)
        newton_its += its
        change = relative_change(interpolate(X2, fine, 0)[0], interpolate(X, fine, 0)[0])
        history.append([N2, change])
        if best is None or change < best[0]:
            best = (change, N2, X2, res)
        X, N, M = X2, N2, M2
        if change < tol:
            break
    M = 2 * N + 1
    sol = OrbitSolution(
        gen=gen,
        formulation=form,
        arrays={"nodes": X, "radius": np.array(radius), "omega": np.array(omega), "mu": mu_v},
        config={
            "method": "orbit",
            "radius": radius,
            "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist())),
            "tol": tol,
            "newton_tol": newton_tol,
            "n_start": n_start,
            "radius_step": radius_step,
            "solver": solver,
            "objective": objective,
            "anchor": rule,
        },
    )
    # quality: residual at the nodes and off the grid, spectrum, feasibility along the orbit
    theta_off = np.linspace(0, 2 * np.pi, 4 * M + 3)[:-1] + 0.5 * np.pi / M
    w_off = orbit_w(radius, theta_off)
    mus = np.repeat(mu_v[None, :], len(theta_off), axis=0)
    r_off = float(np.max(np.abs(residual(sol, w_off, mus))))
    k, c = fourier_coefficients(X)
    amp = np.zeros((X.shape[0], N + 1))
    for kk, col in zip(k.astype(int), c.T):
        amp[:, abs(kk)] += np.abs(col)
    ss = steady_state(sol, w_off, mus)
    feasible = bool(np.all(ss["feasible"]))
    sol.metrics = {
        "harmonics": N,
        "nodes": M,
        "residual_nodes": float(res),
        "residual_offgrid": r_off,
        "convergence": history,
        "feasible": feasible,
        "noise_limited": noise_limited,
        "relative_change": best[0] if noise_limited else history[-1][1],
        "amplitude_by_harmonic": {name: amp[i].tolist() for i, name in enumerate(gen.formulation(form)["sigma"])},
        "input_ranges": {u: [float(np.min(ss[u])), float(np.max(ss[u]))] for u in gen.meta["inputs"]},
    }
    if screens[-1]["null_dim"]:
        sol.metrics.update(screens[-1])
    else:  # s_min / s_max of the final collocation Jacobian: small means nearly not unique
        sol.metrics["conditioning"] = screens[-1].get("conditioning")
    if not feasible:
        sol.metrics["infeasible_reason"] = _infeasibility_reason(gen, ss)
    sol.stats = {"seconds": time.perf_counter() - t0, "newton_iterations": newton_its, "continuation_steps": steps}
    if solver == "ipopt":  # every solve succeeded (another status is refused): the statuses, iterations, solves
        sol.metrics["ipopt"] = {
            "return_status": sorted({r["return_status"] for r in ipopt_runs}),
            "iterations": newton_its,
            "solves": len(ipopt_runs),
        }
        sol.stats["ipopt_iterations"] = sol.stats.pop("newton_iterations")
    return sol


def _continuation_failure(gen, form, X, last_r, r_i, omega, mu_v, exc) -> str:
    """Why continuation in the radius stopped, with the input ranges on the last orbit that converged."""
    msg = f"no steady state found on the orbit r = {r_i:g} ({exc})"
    if last_r > 0:
        sol = OrbitSolution(
            gen=gen,
            formulation=form,
            arrays={"nodes": X, "radius": np.array(last_r), "omega": np.array(omega), "mu": mu_v},
        )
        th = np.linspace(0, 2 * np.pi, 4 * X.shape[1], endpoint=False)
        w = orbit_w(last_r, th)
        ss = steady_state(sol, w, np.repeat(mu_v[None], len(th), 0))
        ranges = ", ".join(f"{u} in [{np.min(ss[u]):.4g}, {np.max(ss[u]):.4g}]" for u in gen.meta["input_bounds"])
        msg += f"; the last converged orbit is r = {last_r:g}" + (f": {ranges}" if ranges else "")
        if not ranges:
            msg += (
                " (no input is bounded: the steady state itself may end between the two radii, "
                "e.g. at an existence limit or a fold)"
            )
        elif not np.all(ss["feasible"]):
            msg += f" (already infeasible: {_infeasibility_reason(gen, ss)})"
        else:
            msg += " (a bounded input is heading out of its domain)"
    return msg


def _infeasibility_reason(gen: Generated, ss: dict) -> str:
    reasons = []
    for u, (lo, hi) in gen.meta["input_bounds"].items():
        vmin, vmax = float(np.min(ss[u])), float(np.max(ss[u]))
        if lo is not None and (vmin < lo or (lo == 0.0 and vmin <= 0)):
            reasons.append(f"{u} reaches {vmin:.4g} below its bound {lo:g}")
        if hi is not None and vmax > hi:
            reasons.append(f"{u} reaches {vmax:.4g} above its bound {hi:g}")
    return "; ".join(reasons) or "non-finite steady state along the orbit"
