"""What the baselines share: the harmonic exosystem, the formulation's residual, Newton."""

from __future__ import annotations

import numpy as np

from ...errors import InputError, NumericalError, OptionError
from ...symbolic.generated import Generated
from ..protocol import Region, array_error, check_radius_array, check_shape, close, layout_dims
from ..solvability import SINGULAR_RTOL
from ..steady import ROUNDOFF, row_scale


def harmonic_frequency(gen: Generated, mu: np.ndarray, what: str = "this solver") -> float:
    """omega such that s(w) = [[0, omega], [-omega, 0]] w at these parameters, else InputError
    (naming ``what``, the solver that needs one tone, for an exosystem of several):
    :func:`tone_frequencies` of the one tone."""
    gen.require_one_tone(what)
    return float(tone_frequencies(gen, mu)[0])


def tone_frequencies(gen: Generated, mu: np.ndarray) -> np.ndarray:
    """[T] the frequency Om_k of each tone at the parameters ``mu``, read off the generated
    exosystem field (s at the unit vectors; in discrete time the angle the tone turns by per step);
    InputError where the field there is not that of the
    declared tones and biases (a frequency of zero, or a field that is not block-diagonal)."""
    tones, biases = gen.tones, gen.biases
    nw = len(gen.meta["exo_states"])
    eye = np.eye(nw)
    probe = np.vstack([eye, np.random.default_rng(0).normal(size=(1, nw))])
    s = _field(gen, probe, mu)
    S = s[:nw].T  # S[:, j] = s(e_j): the field's matrix, if it is linear
    if not np.allclose(S @ probe[-1], s[-1], atol=1e-12 * max(1.0, float(np.abs(S).max()))):
        raise InputError(
            gen.folder, "exosystem", f"at mu = {np.asarray(mu).tolist()} the exosystem field is not linear"
        )
    if gen.discrete:  # w+ = S w, one tone rotated by an angle per step: that angle
        angle = float(np.arctan2(S[0, 1], S[0, 0]))
        if S.shape != (2, 2) or not np.allclose(S, step_matrix(angle), atol=1e-12) or np.sin(angle) == 0:
            raise InputError(
                gen.folder,
                "exosystem",
                f"{gen.name}'s sampled exosystem at mu = {np.asarray(mu).tolist()} is not a rotation by an angle "
                f"that is not a multiple of pi: its matrix is {S.tolist()}",
            )
        return np.array([angle])
    expected = np.zeros_like(S)
    om = []
    for i, j in tones:
        om.append(float(S[i, j]))
        expected[i, j], expected[j, i] = S[i, j], -S[i, j]
    if not np.allclose(S, expected, atol=1e-12) or any(o == 0 or not np.isfinite(o) for o in om):
        raise InputError(
            gen.folder,
            "exosystem",
            f"{gen.name}'s exosystem is not harmonic at mu = {np.asarray(mu).tolist()}: its field's matrix "
            f"{S.tolist()} is not the declared tones {tones} (each [[0, Om], [-Om, 0]], Om not zero) and "
            f"biases {biases} (zero): no circular orbits",
        )
    return np.array(om)


def step_matrix(angle: float) -> np.ndarray:
    """R [2, 2] of one tone sampled at ``angle`` per step, w+ = R w (the orbit's phase advances by it)."""
    c, s_ = np.cos(angle), np.sin(angle)
    return np.array([[c, s_], [-s_, c]])


def exo_flow(gen: Generated, w0, mu, t) -> np.ndarray:
    """w(t) [len(t), nw] of the exosystem from w0 at mu: each tone turning at its frequency
    (:func:`tone_frequencies`; w = R (cos theta, -sin theta), theta = theta0 + Om t), each bias
    constant; exact, the flow of s(w) = S(mu) w. In discrete time t counts steps (Om is the angle
    per step): w at step k of w+ = s(w)."""
    from ..steady import torus_w

    w0 = np.asarray(w0, dtype=float)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    om = tone_frequencies(gen, np.asarray(mu, dtype=float))
    radii = [float(np.hypot(w0[i], w0[j])) for i, j in gen.tones]
    theta0 = np.array([np.arctan2(-w0[j], w0[i]) for i, j in gen.tones])
    phases = theta0[None] + t[:, None] * om[None]
    return torus_w(gen.tones, gen.biases, len(w0), radii, [w0[b] for b in gen.biases], phases)


def check_tone_frequencies(sol, where, name: str, mu: np.ndarray) -> None:
    """The array ``name`` (a Solution's tones' frequencies) against the model's at ``mu``
    (:func:`tone_frequencies`, to 1e-9 relative): an InputError naming it otherwise."""
    omegas = tone_frequencies(sol.gen, mu)
    if not np.allclose(sol.arrays[name], omegas, rtol=1e-9, atol=0):
        raise array_error(
            where,
            name,
            f"{np.atleast_1d(sol.arrays[name]).tolist()} are not {sol.gen.name}'s tones' frequencies "
            f"{omegas.tolist()} at mu = {np.asarray(mu).tolist()}: not this model's Solution",
        )


def _field(gen: Generated, w: np.ndarray, mu) -> np.ndarray:
    """s(w) [N, nw] at points w [N, nw] and one parameter vector mu (NumPy where the code has it)."""
    m = np.repeat(np.asarray(mu, float)[None], len(w), 0)
    if gen.numpy is not None:
        return np.asarray(gen.numpy.exo_field(w, m))
    import torch  # code generated before the NumPy module: through torch

    with torch.no_grad():
        return gen.torch.exo_field(torch.as_tensor(w), torch.as_tensor(m)).numpy()


def check_radius(radius) -> float:
    """A finite positive radius of the w-domain (OptionError naming the option "radius" otherwise)."""
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise OptionError("radius", "radius", f"must be a number, got {radius!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise OptionError("radius", "radius", f"must be a finite positive number, got {radius}")
    return r


def check_square(gen: Generated, formulation: str | None, anchor: str = "refuse") -> dict:
    """The formulation (None: the model's default) as a dict, square: for a plant with more
    inputs than outputs and ``anchor`` "min-norm", its min_norm formulation; InputError otherwise
    (:func:`regsym.solution.solvability.square_formulation`)."""
    from ..solvability import square_formulation

    return square_formulation(gen, formulation, anchor)


def newton_solve(
    fun, jac, x0: np.ndarray, *, tol: float = 1e-13, max_iter: int = 60, min_norm: bool = False, null_dim: int = 0
):
    """Damped Newton for a square system; returns (x, iterations, residual max-norm).

    ``min_norm``: minimum-norm least-squares steps (SVD, singular values below
    ``solvability.SINGULAR_RTOL`` dropped), which never move along the Jacobian's null space: the
    steps of the anchor "min-norm" rule (:mod:`regsym.solution.solvability`) where the system is singular.
    With ``null_dim`` > 0 (the family's dimension, known from a solve before) the steps are those of
    :func:`newton_on_family` instead, which follow a null space that turns with the solution.

    Converged when max |r| < ``tol``, or when every row is at its round-off level relative to the
    size of its terms (``ROUNDOFF *`` :func:`regsym.solution.steady.row_scale`, a componentwise backward
    error): rows whose terms are large (an input of size 10^4) cannot reach an absolute 1e-13, and
    a Newton step from round-off only adds noise amplified by the Jacobian's conditioning.

    Not :func:`regsym.solution.steady.newton` (Levenberg-Marquardt by SVD, with restarts), on purpose: this
    one solves the orbit collocation, square systems of up to thousands of unknowns (K x M) started
    by continuation close to the root, where one LU solve per step is what it costs and an SVD per
    step (only ``min_norm`` takes one) would be several times more; the backtracking line search on
    max |r| keeps it from diverging where continuation's start is less close. ``steady.newton``
    solves the trim (a few unknowns, from zero)."""
    if min_norm and null_dim > 0:
        return newton_on_family(fun, jac, x0, null_dim, tol=tol, max_iter=max_iter)
    x = np.array(x0, dtype=float)
    r = fun(x)
    norm = np.max(np.abs(r)) if r.size else 0.0
    scale = None
    for it in range(1, max_iter + 1):
        if not np.all(np.isfinite(r)):
            raise NumericalError("Newton reached a point where the residual is not finite")
        if norm < tol:
            return x, it - 1, norm
        J = jac(x)
        scale = row_scale(J, x)
        if np.all(np.abs(r) <= ROUNDOFF * scale):  # at round-off: a further step would only add noise
            return x, it - 1, norm
        try:
            dx = np.linalg.lstsq(J, -r, rcond=SINGULAR_RTOL)[0] if min_norm else np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            raise NumericalError("singular Jacobian in Newton iteration (resonance?)") from None
        step = 1.0
        while step > 1e-4:
            xn = x + step * dx
            rn = fun(xn)
            nn = np.max(np.abs(rn))
            if np.isfinite(nn) and nn < (1 - 1e-4 * step) * norm or nn < tol:
                break
            step /= 2
        else:
            if norm < 1e3 * tol or np.all(np.abs(r) <= 1e3 * ROUNDOFF * scale):  # stagnation at round-off
                return x, it - 1, norm
            raise NumericalError(f"Newton line search failed (residual {norm:.3g})")
        x, r, norm = xn, rn, nn
    if norm < tol * 100 or (scale is not None and np.all(np.abs(r) <= 100 * ROUNDOFF * scale)):
        return x, max_iter, norm
    raise NumericalError(f"Newton did not converge in {max_iter} iterations (residual {norm:.3g})")


def newton_on_family(fun, jac, x0: np.ndarray, null_dim: int, *, tol: float = 1e-13, max_iter: int = 60):
    """The least-norm member of a family of solutions of dimension ``null_dim``: Gauss-Newton on
    F(x) = 0 together with N(x)^T x = 0, N(x) the Jacobian's null space at the iterate (the
    first-order condition of least |x| on the family, the family's tangent being N). Each step is
    the least-squares solution of [J; N^T] dx = -[F; N^T x]: since J N = 0 it splits into the
    truncated-SVD step on the rows (the ``null_dim`` smallest singular values dropped, whatever
    their size off the family) plus the move -N N^T x along the family. N is taken afresh at
    every iterate, so the steps follow a null space that turns with the solution (a free constant
    that enters nonlinearly), where projecting and re-solving (:func:`..solvability.anchored`)
    would not settle. Returns (x, iterations, residual max-norm); NumericalError where the line
    search on max(|F|, |N^T x|) fails."""
    x = np.array(x0, dtype=float)

    def split(x):
        J = jac(x)
        U, s, Vt = np.linalg.svd(J)
        k = len(s) - null_dim
        keep = np.arange(len(s)) < k
        keep &= s > SINGULAR_RTOL * max(float(s[0]), np.finfo(float).tiny)
        return J, U[:, keep], s[keep], Vt[keep], Vt[len(s) - null_dim :].T

    r = fun(x)
    for it in range(1, max_iter + 1):
        if not np.all(np.isfinite(r)):
            raise NumericalError("Newton reached a point where the residual is not finite")
        J, Uk, sk, Vk, N = split(x)
        comp = N.T @ x
        norm = float(np.max(np.abs(r), initial=0.0))
        settled = np.max(np.abs(comp), initial=0.0) <= 1e-12 * max(1.0, float(np.max(np.abs(x))))
        if settled and (norm < tol or np.all(np.abs(r) <= ROUNDOFF * row_scale(J, x))):
            return x, it - 1, norm
        dx = -(Vk.T / sk) @ (Uk.T @ r) - N @ comp
        merit = max(norm, float(np.max(np.abs(comp), initial=0.0)))
        step = 1.0
        while step > 1e-4:
            xn = x + step * dx
            rn = fun(xn)
            mn = max(float(np.max(np.abs(rn), initial=0.0)), float(np.max(np.abs(N.T @ xn), initial=0.0)))
            if np.isfinite(mn) and (mn < (1 - 1e-4 * step) * merit or mn < tol):
                break
            step /= 2
        else:
            if merit < 1e3 * tol or np.all(np.abs(r) <= 1e3 * ROUNDOFF * row_scale(J, x)):  # round-off
                return x, it - 1, norm
            raise NumericalError(f"Newton on the family's least-norm member: line search failed (residual {merit:.3g})")
        x, r = xn, rn
    norm = float(np.max(np.abs(r), initial=0.0))
    if norm < 100 * tol:
        return x, max_iter, norm
    raise NumericalError(f"Newton on the family's least-norm member did not converge (residual {norm:.3g})")


def at_mu(arrays: dict, mu: np.ndarray) -> np.ndarray:
    """[N] bool: the points' exosystem parameters equal the Solution's single mu."""
    ref = arrays["mu"]
    return np.all(np.abs(mu - ref[None, :]) <= 1e-12 * (1 + np.abs(ref)), axis=1)


class DiscValidity:
    """Mixin for Solutions valid on the disc |w| <= radius at one mu (Taylor, disc collocation)."""

    arrays: dict  # the Solution's

    def valid(self, w, mu):
        """[N] bool: inside the disc |w| <= radius (relative slack 1e-12) at the Solution's mu."""
        r = np.hypot(w[:, 0], w[:, 1])
        return (r <= float(self.arrays["radius"]) * (1 + 1e-12)) & at_mu(self.arrays, mu)

    def describe_validity(self):
        """The disc and mu the Solution is valid on, in words."""
        return f"the disc |w| <= {float(self.arrays['radius']):g} at mu = {self.arrays['mu'].tolist()}"

    def region(self) -> Region:
        """The disc |w| <= radius at the Solution's mu."""
        mu = np.asarray(self.arrays["mu"], dtype=float)
        return Region(float(self.arrays["radius"]), False, mu, mu)


# --- the arrays every baseline stores (its check_layout's part) ------------------------------------


def check_baseline_arrays(sol, where) -> None:
    """omega, mu and radius by shape, and radius against the Solution's config radius."""
    _, p, _ = layout_dims(sol)
    for name, shape in (("omega", ()), ("mu", (p,)), ("radius", ())):
        check_shape(sol, where, name, shape)
    check_radius_array(sol, where, sol.config.get("radius"))


def check_mu_arrays(sol, where) -> None:
    """mu (the one exosystem parameter vector of a baseline) against config.mu and the model's exosystem."""
    mu = check_config_mu(sol, where)
    omega = harmonic_frequency(sol.gen, mu)
    if not close(sol.arrays["omega"], omega):
        raise array_error(
            where,
            "omega",
            f"{float(sol.arrays['omega']):g} is not {sol.gen.name}'s exosystem "
            f"frequency {omega:g} at mu = {mu.tolist()}: not this model's Solution",
        )


def check_config_mu(sol, where) -> np.ndarray:
    """The arrays' mu, checked against config.mu (names and values) where the config records it."""
    names = sol.gen.meta["exo_params"]
    mu = sol.arrays["mu"]
    cfg_mu = sol.config.get("mu")
    if isinstance(cfg_mu, dict):
        if sorted(cfg_mu) != sorted(names):
            raise InputError(
                where, "config.mu", f"names {sorted(cfg_mu)} are not {sol.gen.name}'s exosystem parameters {names}"
            )
        for k, n in enumerate(names):
            v = cfg_mu[n]
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not close(v, mu[k]):
                raise array_error(where, "mu", f"{mu.tolist()} does not match the Solution's config mu {cfg_mu}")
    return mu
