"""A Solution's error on the orbit through a point, measured when it is asked: one Newton step of
orbit collocation started from the Solution itself.

On the harmonic exosystem's orbit of radius r at mu, the Solution's sigma at M equispaced phases
is a point x of the collocation system F(x) = 0 that orbit collocation solves
(:class:`.baseline.orbit_rows.OrbitRows`: the same generated rows, spectral derivatives, exact
Jacobian J). Newton's step d = -J^{-1} F(x) moves x to first order onto the collocation's
solution, so the states and inputs reconstructed from x + d, against the Solution's own (from its
exact jet at the same phases), are each name's error to first order: the error metric of
:mod:`.accuracy`, |v - ref| / max(1, |ref|), with the corrected values in place of ref. Two checks
keep it honest:

- **contraction**: a second step d2 from x + d (a chord step, with the first step's Jacobian: F(x +
  d) is of second order where the linearisation holds). Newton contracts only near a regular
  solution; |d2| <= CONTRACTION |d| (each unknown on its own scale, max(1, |sigma_k|)) says the
  linearisation holds, and the estimate's own error is of the order of |d2| / |d| of it (a second step at
  round-off, ROUNDOFF, passes whatever the first: the Solution is the solution). Otherwise, no
  steady state lies near the Solution on this orbit (beyond an existence limit, or one it is far
  from) and the check says so: not trusted.
- **resolution**: the corrected states' and inputs' harmonics above M / 4 (of M / 2) are added to
  the estimate: what M phases do not resolve shows in them first (the refinement's estimate adds
  those above 3 M / 8: the collocation's own truncation, below the last resolved harmonics' size
  where the spectrum decays).

The error is compared at OVERSAMPLE x M phases: the corrected steady state's trigonometric
interpolant between the nodes against the Solution's exact jet there, so that a maximum between
two nodes is not missed.

**Refinement.** Where the check is trusted, Newton's chord steps go on from x + d + d2 (the same
factored Jacobian; at most REFINE_STEPS, each shrinking by the contraction) until they stop
shrinking at round-off: the orbit's collocation solution, reached from the Solution in a few
milliseconds. :attr:`OrbitCheck.refined` keeps its nodes and
:meth:`OrbitCheck.refined_jet` its trigonometric interpolant at any phase of the orbit, the
Newton-refined steady state a PINN gives with ``output = "refined"``. Its own estimated error
(:attr:`OrbitCheck.refined_errors`) is what the last step changed in every state and input (an upper
bound of the refined values' error: each chord step is at most REFINE_CONTRACTION of the one
before, else there is no refinement) plus the harmonics above
3 M / 8, and at least FLOOR (round-off); where Newton does not reach
round-off, there is no refinement (None) and the Solution's own values stand, with the check's
estimate.

Where the rows' Jacobian is singular (a family of steady states: every member solves the rows, and
which one a Solution picks is its anchor's business), where the Solution is anchored on a family's
minimum-norm member (Newton would find the member nearest the Solution, not that one), or where the
exosystem has several tones (tori, no single orbit), the check does not apply and the caller
falls back to its error map.

Why it is needed: the error map measures the error at nodes of (r, mu), and between them assumes
it varies as the nodes say. Where the plant's zero dynamics have an undamped mode at omega_0, the
steady state's k-th harmonic is resonant at k Omega = omega_0, a peak in Omega far narrower than
any map's cells: the helicopter's, at 12.1 and 16.5 rad/s, put peaks of 1e-3 between nodes of a
map that estimated 6e-5 (docs/pinn.md, "Resonances of the zero dynamics"). The check sees them,
because it solves the orbit's own linearised rows. Cost: one Jacobian, its LU factors and their
condition estimate, and a residual and a solve per step, on K M unknowns (the helicopter: 3 x 65;
a few milliseconds an orbit). Numerics only."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.linalg import lu_solve

from ..errors import InputError
from .baseline.common import tone_frequencies
from .baseline.orbit_rows import OrbitRows
from .protocol import Solution, reconstructed_from_jet
from .steady import orbit_w

JetFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]

NODES = 65  # phases of the orbit (2 x 32 + 1): harmonics up to 32; the helicopter's resonant ones are 8 to 16
OVERSAMPLE = 4  # the error is compared at this many phases per node (the interpolant between nodes)
CONTRACTION = 0.1  # the second Newton step at most this fraction of the first, else not trusted
REFINE_STEPS = 12  # chord steps after the check's two, at most, for the refinement
# each above round-off at most this fraction of the one before (the last step then bounds the error
# left: at most q / (1 - q) of it), else no refinement
REFINE_CONTRACTION = 0.5
ROUNDOFF = 1e-11  # a step below this (each unknown on its own scale) is round-off: its ratio to the first means nothing
# no refined estimate below this: round-off (the inputs carry the nodes' times (k omega)^2; two
# collocations of one orbit at 65 and 96 nodes differ by up to 1.5e-11: the helicopter's wx)
FLOOR = 1e-10
SINGULAR = 1e-12  # the Jacobian's reciprocal condition number (1-norm) below this: a family, not applicable


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class OrbitCheck:
    """One orbit's check: ``applies`` False where the check does not apply (the caller's map decides
    there), ``reason`` why it does not apply or is not trusted ('' where trusted), ``contraction``
    |d2| / |d|; ``errors`` by state and input name (the first-order error plus the unresolved tail;
    empty where not trusted). ``refined`` [K, M]: the orbit's collocation solution reached by Newton
    from the Solution, at the phases 2 pi j / M (None where Newton did not reach round-off or the
    check is not trusted), ``refined_errors`` its estimated error by name, ``omega`` the tone's
    frequency and ``discrete`` whether the plant is sampled (the interpolant's derivatives).
    ``errors`` and ``refined_errors`` are measured when first asked (``measure``): values alone (a
    closed loop's feedforward on the refined output) do not pay for them."""

    applies: bool = True
    reason: str = ""
    contraction: float = float("nan")
    refined: np.ndarray | None = None
    omega: float = float("nan")
    discrete: bool = False
    measure: Callable[[], tuple[dict[str, float], dict[str, float]]] | None = field(
        default=None, repr=False, compare=False
    )

    @cached_property
    def _measured(self) -> tuple[dict[str, float], dict[str, float]]:
        return ({}, {}) if self.measure is None else self.measure()

    @property
    def errors(self) -> dict[str, float]:
        """The Solution's error by name (the first order plus the tail); empty where not trusted."""
        return self._measured[0]

    @property
    def refined_errors(self) -> dict[str, float]:
        """The refined steady state's estimated error by name; empty without a refinement."""
        return self._measured[1] if self.refined is not None else {}

    @property
    def worst(self) -> float:
        """The largest error over the states and inputs; nan where not trusted or not applicable."""
        return max(self.errors.values()) if self.errors and not self.reason else float("nan")

    @property
    def refined_worst(self) -> float:
        """The refined steady state's largest estimated error; nan where there is no refinement."""
        return max(self.refined_errors.values()) if self.refined is not None else float("nan")

    def refined_jet(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sigma, d1, d2) [P, K] of the refined steady state at the orbit's phases ``theta`` [P]
        (:func:`regsym.solution.steady.orbit_phase` of the points): its trigonometric interpolant."""
        if self.refined is None:
            raise ValueError("this orbit has no refined steady state (Newton did not reach round-off)")
        return _interpolant(self.refined, np.asarray(theta, dtype=float), self.omega, self.discrete)


def not_applicable(sol: Solution) -> str | None:
    """Why the check cannot apply to this Solution's model at all, or None."""
    if not sol.gen.one_tone:
        return "the exosystem has several tones (no single orbit through a point)"
    if sol.anchor == "min-norm":  # Newton would land on the member nearest the Solution, not the anchor's
        return "the steady state is a family (the minimum-norm member): the error map decides"
    return None


def check_orbit(sol: Solution, radius: float, mu, nodes: int = NODES, jet: JetFn | None = None) -> OrbitCheck:
    """The Solution's error on the orbit of ``radius`` at ``mu``, and its refinement (module
    docstring). ``jet(w, mu) -> (sigma, d1, d2)`` NumPy arrays [N, K]: the values to check (default:
    the Solution's own, its NumPy path where it has one)."""
    jet = jet or (lambda w, m: _jet(sol, w, m))
    gen, form = sol.gen, sol.formulation
    if nodes < 3 or nodes % 2 == 0:
        raise ValueError(f"the orbit check needs an odd number of nodes (at least 3), got {nodes}")
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    why = not_applicable(sol)
    if why is not None:
        return OrbitCheck(applies=False, reason=why)
    try:
        omega = float(tone_frequencies(gen, mu)[0])
    except InputError as exc:
        return OrbitCheck(applies=False, reason=f"no harmonic orbit at this mu ({exc.problem})")
    try:
        rows = OrbitRows(gen, form, nodes, float(radius), omega, mu)
    except InputError as exc:  # generated code without the CasADi rows (derived before they were)
        return OrbitCheck(applies=False, reason=f"no collocation rows: {exc.problem}")
    if rows.rows != rows.K * nodes:
        return OrbitCheck(applies=False, reason="the rows are not square (a family of steady states)")
    w = orbit_w(float(radius), rows.theta)
    m = np.repeat(mu[None], nodes, 0)
    X = jet(w, m)[0].T  # [K, M]
    x = X.ravel(order="F")
    with np.errstate(all="ignore"):
        F, J = rows.fun(x), rows.jac(x)
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(J)) and np.all(np.isfinite(x))):
            return OrbitCheck(reason="the Solution or its rows are not finite on this orbit")
        lu, rcond = _factor(J)
        if lu is None or not np.isfinite(rcond):
            return OrbitCheck(reason="the rows' Jacobian could not be factored on this orbit")
        if not rcond > SINGULAR:
            return OrbitCheck(applies=False, reason="the rows' Jacobian is singular there (a family of steady states)")
        d = lu_solve(lu, -F, check_finite=False)
        x1 = x + d
        d2 = lu_solve(lu, -rows.fun(x1), check_finite=False)  # the chord step: J(x) again
    X1 = x1.reshape(X.shape, order="F")
    step, step2 = _scaled(d, x1, X.shape), _scaled(d2, x1, X.shape)
    q = step2 / step if step > 0 else 0.0
    if not np.isfinite(q) or (q > CONTRACTION and step2 > ROUNDOFF):
        return OrbitCheck(
            reason=(
                f"Newton from the Solution does not contract on this orbit (its second step is {q:.2g} of the "
                "first): no steady state near the Solution there"
            ),
            contraction=q,
        )
    # the error between the nodes too: the corrected steady state (its trigonometric interpolant)
    # and the Solution's exact jet at OVERSAMPLE x M phases, the nodes' among them
    fine = 2 * np.pi * np.arange(OVERSAMPLE * nodes) / (OVERSAMPLE * nodes)  # _fine_interpolant's phases
    wf, mf = orbit_w(float(radius), fine), np.repeat(mu[None], len(fine), 0)

    def on_fine(nodes_values):  # states and inputs of the interpolant of node values [K, M] at the fine phases
        return _states_and_inputs(
            reconstructed_from_jet(sol, _fine_interpolant(nodes_values, omega, gen.discrete), wf, mf)
        )

    names = list(gen.meta["states"]) + list(gen.meta["inputs"])
    corrected = on_fine(X1)
    if not np.all(np.isfinite(corrected)):
        return OrbitCheck(reason="the corrected steady state is not finite on this orbit", contraction=q)
    with np.errstate(all="ignore"):
        refined = _refine(rows, lu, x1 + d2, d2, X.shape)
    X_last = last_step = after = None
    if refined is not None:
        X_last, last_step = (v.reshape(X.shape, order="F") for v in refined)
        after = on_fine(X_last)
        if not np.all(np.isfinite(after)):
            X_last = None

    def measure() -> tuple[dict[str, float], dict[str, float]]:
        """The Solution's errors by name against the corrected steady state, and the refined one's
        (what the last step changed, at least FLOOR); a non-finite error is +inf."""
        with np.errstate(all="ignore"):
            own = _states_and_inputs(reconstructed_from_jet(sol, jet(wf, mf), wf, mf))
            errors = _errors(names, own, corrected, nodes // 4)
            refined_errors = {}
            if X_last is not None and last_step is not None and after is not None:
                found = _errors(names, on_fine(X_last - last_step), after, (3 * nodes) // 8)
                refined_errors = {n: max(FLOOR, v) if np.isfinite(v) else v for n, v in found.items()}
        return _finite_or_inf(errors), _finite_or_inf(refined_errors)

    return OrbitCheck(contraction=q, refined=X_last, omega=omega, discrete=gen.discrete, measure=measure)


def _finite_or_inf(errors: dict[str, float]) -> dict[str, float]:
    """The errors with every non-finite one +inf (unknown: never within a tolerance)."""
    return {n: (v if np.isfinite(v) else float("inf")) for n, v in errors.items()}


def _errors(names: list, values: np.ndarray, ref: np.ndarray, tail_from: int) -> dict[str, float]:
    """By name: max |values - ref| / max(1, |ref|) over the fine phases [OVERSAMPLE M, n + m], plus
    the summed amplitude of ref's harmonics above ``tail_from`` at the nodes (every OVERSAMPLE-th
    phase), relative to max(1, max |ref|)."""
    at_nodes = ref[::OVERSAMPLE]
    amplitude = np.abs(np.fft.rfft(at_nodes, axis=0)) * 2.0 / len(at_nodes)  # [harmonics, n + m]
    tail = np.sum(amplitude[tail_from + 1 :], axis=0) / np.maximum(1.0, np.max(np.abs(ref), axis=0))
    err = np.max(np.abs(values - ref) / np.maximum(1.0, np.abs(ref)), axis=0) + tail
    return {n: float(e) for n, e in zip(names, err)}


def _factor(J: np.ndarray):
    """(J's LU factors for lu_solve, its reciprocal condition number in the 1-norm, LAPACK's
    estimate: 0 for an exactly singular J); (None, nan) where J cannot be factored or the estimate
    fails."""
    import warnings

    from scipy.linalg import LinAlgWarning, get_lapack_funcs, lu_factor

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LinAlgWarning)  # an exactly singular J: rcond says so
            lu = lu_factor(J, check_finite=False)
    except (ValueError, np.linalg.LinAlgError):
        return None, float("nan")
    (gecon,) = get_lapack_funcs(("gecon",), (lu[0],))
    rcond, info = gecon(lu[0], float(np.linalg.norm(J, 1)), norm="1")
    return (lu, float(rcond)) if info == 0 else (None, float("nan"))


def _scaled(step: np.ndarray, x: np.ndarray, shape) -> float:
    """The largest |step| over the unknowns, each unknown (a row of the node values [K, M]) on its
    own scale max(1, max |x| along its row)."""
    scale = np.maximum(1.0, np.max(np.abs(x.reshape(shape, order="F")), axis=1))[:, None]
    return float(np.max(np.abs(step.reshape(shape, order="F")) / scale))


def _refine(rows: OrbitRows, lu, x: np.ndarray, last: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray] | None:
    """(x_k, d_k): chord steps from x with the check's factored Jacobian ``lu`` (REFINE_STEPS at
    most; ``last`` the step that reached x) until they stop shrinking at round-off (the
    refinement's noise is then the rows' own, alike on neighbouring orbits), d_k the last step
    taken. None where a step above ROUNDOFF is more than REFINE_CONTRACTION of the one before (it
    may be heading for another solution), or none reaches ROUNDOFF."""

    d, now = last, _scaled(last, x, shape)
    for _ in range(REFINE_STEPS):
        if now <= 1e-3 * ROUNDOFF:  # at the last digits already: another step would be round-off
            break
        step = lu_solve(lu, -rows.fun(x), check_finite=False)
        if not np.all(np.isfinite(step)):
            return None
        after = _scaled(step, x, shape)
        if now <= ROUNDOFF and after > 0.1 * now:  # no longer shrinking: round-off reached
            break
        if now > ROUNDOFF and after > REFINE_CONTRACTION * now:  # not contracting: it may be heading elsewhere
            return None
        x, d, now = x + step, step, after
    return (x, d) if now <= ROUNDOFF else None


def _interpolant(X: np.ndarray, theta: np.ndarray, omega: float, discrete: bool):
    """(sigma, d1, d2) [P, K] of the trigonometric interpolant of the node values X [K, M] (M odd) at
    phases theta: d1, d2 its phase derivatives times omega, omega^2 (discrete time: its value one
    step of ``omega`` ahead, and zero)."""
    M = X.shape[1]
    c = np.fft.fft(X, axis=1) / M  # [K, M]
    k = np.fft.fftfreq(M, d=1.0 / M)
    E = np.exp(1j * np.outer(theta, k))  # [P, M]
    return tuple(np.real(E @ (c * f).T) for f in _derivative_factors(k, omega, discrete))


def _fine_interpolant(X: np.ndarray, omega: float, discrete: bool):
    """:func:`_interpolant` at the OVERSAMPLE x M equispaced phases 2 pi j / (OVERSAMPLE M), by a
    zero-padded inverse FFT."""
    K, M = X.shape
    P, h = OVERSAMPLE * M, (M - 1) // 2
    c = np.fft.fft(X, axis=1) / M
    k = np.fft.fftfreq(M, d=1.0 / M)
    out = []
    for f in _derivative_factors(k, omega, discrete):
        padded = np.zeros((K, P), dtype=complex)
        cf = c * f
        padded[:, : h + 1], padded[:, P - h :] = cf[:, : h + 1], cf[:, M - h :]
        out.append(np.real(np.fft.ifft(padded, axis=1) * P).T)
    return tuple(out)


def _derivative_factors(k: np.ndarray, omega: float, discrete: bool) -> tuple:
    """What each harmonic k of sigma is multiplied by for (sigma, d1, d2): continuous time 1,
    i k omega, -(k omega)^2; discrete time 1, e^{i k omega} (one step ahead), 0."""
    if discrete:
        return np.ones_like(k), np.exp(1j * k * omega), np.zeros_like(k)
    return np.ones_like(k), 1j * k * omega, -((k * omega) ** 2)


def _jet(sol: Solution, w: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Solution's (sigma, d1, d2) [M, K] as NumPy arrays (its NumPy path where it has one)."""
    jet = sol.numpy_jet(w, m)
    if jet is None:
        jet = sol.jet(w, m)  # numpy arrays for numpy points
    return tuple(np.asarray(v, dtype=float) for v in jet)  # type: ignore[return-value]


def _states_and_inputs(pi_c) -> np.ndarray:
    """[P, n + m]: the states and inputs of a (pi, c) pair side by side."""
    pi, c = pi_c
    return np.concatenate([np.asarray(pi, dtype=float), np.asarray(c, dtype=float)], axis=1)
