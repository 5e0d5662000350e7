"""Steady-state helpers shared by every solver: the exosystem's orbits, trim, feasibility of inputs."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from ..errors import NumericalError, OptionError, RangeWarning
from ..symbolic.generated import Generated

if TYPE_CHECKING:  # imported where a computation needs it (evaluating a PINN needs none of torch)
    import torch


def is_tensor(*values) -> bool:
    """Whether any of ``values`` is a torch tensor (never, without importing torch, where torch has
    not been imported: nothing can then be a tensor)."""
    torch = sys.modules.get("torch")
    return torch is not None and any(isinstance(v, torch.Tensor) for v in values)


def mu_vector(gen: Generated, values=None) -> np.ndarray:
    """Exosystem parameters in declared order, from {name: value} (defaults at mid-range, a family
    parameter's at its nominal value; unknown names refused) or from a vector already in that order
    (returned as it is)."""
    meta = gen.meta
    if values is not None and not isinstance(values, dict):
        vec = np.asarray(values, dtype=float).ravel()
        if len(vec) != len(meta["exo_params"]):
            raise OptionError("mu", str(vec.tolist()), f"needs {len(meta['exo_params'])} exosystem parameter(s)")
        if not np.all(np.isfinite(vec)):
            raise OptionError("mu", str(vec.tolist()), "exosystem parameters must be finite")
        return vec
    values = dict(values or {})
    out = []
    for name in meta["exo_params"]:
        lo, hi = meta["exo_param_ranges"][name]
        if name in values:
            v = float(values.pop(name))
            if not np.isfinite(v):
                raise OptionError("mu", f"{name}={v}", "must be a finite number")
            if not lo <= v <= hi:
                warn_out_of_range(gen, name, v)
        else:
            v = gen.family.get(name, (lo + hi) / 2)
        out.append(v)
    if values:
        raise OptionError(
            "mu",
            ", ".join(values),
            f"not an exosystem parameter of {gen.name} (have {', '.join(meta['exo_params']) or 'none'})",
        )
    return np.array(out)


def warn_out_of_range(gen: Generated, name: str, value: float) -> None:
    """A RangeWarning: computed, but outside the range the model file declares for ``name``."""
    lo, hi = gen.meta["exo_param_ranges"][name]
    warnings.warn(
        f"{name} = {value:g} is outside the range [{lo:g}, {hi:g}] that {gen.name} declares "
        "for it: computed anyway, but the model is not meant for it there",
        RangeWarning,
        stacklevel=3,
    )


@overload
def orbit_w(radius: torch.Tensor, phase: Any) -> torch.Tensor: ...
@overload
def orbit_w(radius: Any, phase: torch.Tensor) -> torch.Tensor: ...
@overload
def orbit_w(radius: Any, phase: Any) -> np.ndarray: ...
def orbit_w(radius, phase):
    """w [..., 2] on the harmonic exosystem's orbit of radius r at phase t: r (cos t, -sin t).

    The orbit of ``w1' = Omega w2, w2' = -Omega w1`` through (r, 0) at t = Omega * time, the one
    every solver, check and experiment of regsym samples (its phase is ``atan2(-w2, w1)``).
    ``radius`` and ``phase`` broadcast against each other (scalars or arrays; a torch tensor
    among them gives a float64 tensor)."""
    if is_tensor(radius, phase):
        import torch

        radius, phase = (torch.as_tensor(a, dtype=torch.float64) for a in (radius, phase))
        return torch.stack([radius * torch.cos(phase), -radius * torch.sin(phase)], dim=-1)
    radius = np.asarray(radius, dtype=float)
    phase = np.asarray(phase, dtype=float)
    return np.stack([radius * np.cos(phase), -radius * np.sin(phase)], axis=-1)


def torus_w(tones, biases, nw: int, radii, bias_values, phases: np.ndarray) -> np.ndarray:
    """w [N, nw] at phases [N, T] on an exosystem of tones and biases: tone k at
    R_k (cos theta_k, -sin theta_k), each bias at its value (a radius or a bias value may be one
    number per tone or bias, or one per point: [N] arrays broadcast)."""
    phases = np.atleast_2d(phases)
    w = np.zeros((len(phases), nw))
    for k, (i, j) in enumerate(tones):
        w[:, i] = radii[k] * np.cos(phases[:, k])
        w[:, j] = -radii[k] * np.sin(phases[:, k])
    for b, v in zip(biases, bias_values):
        w[:, b] = v
    return w


@overload
def orbit_phase(w: torch.Tensor) -> torch.Tensor: ...
@overload
def orbit_phase(w: Any) -> np.ndarray: ...
def orbit_phase(w):
    """The phase t of points w [..., 2] on the harmonic exosystem's orbits (:func:`orbit_w`'s inverse
    in t): atan2(-w2, w1), in (-pi, pi]; a torch tensor for a torch ``w``, else numpy."""
    if is_tensor(w):
        import torch

        return torch.atan2(-w[..., 1], w[..., 0])
    w = np.asarray(w, dtype=float)
    return np.arctan2(-w[..., 1], w[..., 0])


def feasible_inputs(gen: Generated, c: np.ndarray) -> np.ndarray:
    """Per row of ``c`` [..., m]: every input inside its declared bounds (open sides allowed)."""
    c = np.asarray(c)
    ok = np.all(np.isfinite(c), axis=-1)
    for name, (lo, hi) in gen.meta["input_bounds"].items():
        k = gen.meta["inputs"].index(name)
        if lo is not None:
            ok &= c[..., k] > lo if lo == 0.0 else c[..., k] >= lo
        if hi is not None:
            ok &= c[..., k] <= hi
    return ok


ROUNDOFF = 32 * np.finfo(float).eps  # a row's round-off level, relative to the size of its terms


def row_scale(J: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Size of each residual row's terms near x: 1 + sum_j |J_ij| max(1, |x_j|) (what round-off is
    relative to: a row is converged at ``|r_i| <= ROUNDOFF * row_scale(J, x)_i``, the componentwise
    backward error that the trim's and the collocation's Newton iterations stop at)."""
    return 1.0 + np.abs(J) @ np.maximum(1.0, np.abs(x))


def lm_step(J: np.ndarray, r: np.ndarray, damping: float = 0.0, rcond: float = 1e-13) -> np.ndarray:
    """The (damped) least-squares step dx minimising |J dx + r|^2 + damping^2 |dx|^2, by SVD.

    Rank-revealing: singular values below ``rcond * s_max`` are dropped, so a rank-deficient J
    (a vanishing column, e.g. a thrust-like input at 0) gives the minimum-norm step, never a zero
    or huge one. Deterministic (LAPACK gesdd through numpy), unlike torch's default gelsy driver."""
    if J.size == 0:
        return np.zeros(J.shape[1])
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    keep = s > rcond * s[0] if s.size else s.astype(bool)
    coef = np.zeros_like(s)
    coef[keep] = s[keep] / (s[keep] ** 2 + damping**2)
    return -(Vt.T * coef) @ (U.T @ r)


def newton(fun, x0: np.ndarray, *, tol: float = 1e-13, max_iter: int = 50, starts=None) -> np.ndarray:
    """Least squares on a torch function R^k -> R^r in float64 (r >= k); NumericalError if not converged.

    Levenberg-Marquardt: each step is the rank-revealing (SVD) Gauss-Newton step, damped until the
    residual decreases. Converged when max |r| < ``tol`` or when every row is at its round-off level
    relative to the size of its terms (``ROUNDOFF *`` :func:`row_scale`: rows with large terms, which
    an absolute 1e-13 would fail). If ``x0`` fails, the further ``starts`` (default: deterministic
    perturbations of x0, scaled by each unknown's size) are tried in order.

    Not :func:`regsym.solution.baseline.common.newton_solve`, on purpose: this one solves the trim, a few
    unknowns from a start that knows nothing (zero), where a thrust-like input at 0 makes the
    Jacobian rank-deficient and the full Newton step of a square solve is zero or huge; the SVD of
    a small J costs nothing, the damping and the restarts make it robust, and r > k is allowed.
    ``newton_solve`` solves collocation systems of thousands of unknowns from a continuation's
    close start, where an SVD per step would dominate and the plain step converges."""
    x0 = np.asarray(x0, dtype=float)
    if starts is None:
        rng = np.random.default_rng(0)
        starts = [x0 + a * rng.standard_normal(x0.shape) * np.maximum(1.0, np.abs(x0)) for a in (0.1, 0.5, 1.0)]
    failures = []
    for start in [x0, *starts]:
        try:
            return _lm(fun, np.asarray(start, dtype=float), tol, max_iter)
        except NumericalError as exc:
            failures.append(str(exc))
    raise NumericalError(
        f"Newton iteration did not converge from {len(failures)} start(s) ({'; '.join(dict.fromkeys(failures))})"
    )


def _lm(fun, x: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
    import torch

    def evaluate(z):
        with torch.no_grad():
            r = fun(torch.as_tensor(z, dtype=torch.float64)).numpy()
        return r

    jac = torch.func.jacrev(fun)
    r = evaluate(x)
    damping = 0.0
    for _ in range(max_iter):
        if not np.all(np.isfinite(r)):
            raise NumericalError("Newton iteration reached a point where the equations are not finite")
        J = jac(torch.as_tensor(x, dtype=torch.float64)).numpy().reshape(len(r), len(x))
        scale = row_scale(J, x)
        if r.size == 0 or np.max(np.abs(r)) < tol or np.all(np.abs(r) <= ROUNDOFF * scale):
            return x
        norm = float(np.linalg.norm(r))
        s_max = float(np.linalg.norm(J, 2)) if J.size else 0.0
        for _ in range(40):
            dx = lm_step(J, r, damping)
            xn = x + dx
            rn = evaluate(xn)
            nn = float(np.linalg.norm(rn))
            if np.isfinite(nn) and nn < norm:
                damping = damping / 10 if damping > 1e-8 * s_max else 0.0
                break
            if np.all(np.abs(dx) <= 1e-15 * np.maximum(1.0, np.abs(x))):
                break  # no further progress is possible at this precision
            damping = max(10 * damping, 1e-6 * s_max)
        else:
            raise NumericalError(f"Newton iteration stagnated (residual {np.max(np.abs(r)):.3g})")
        if not (np.isfinite(nn) and nn < norm):  # stagnated at round-off: accept if nearly converged
            if np.max(np.abs(r)) < 100 * tol or np.all(np.abs(r) <= 100 * ROUNDOFF * scale):
                return x
            raise NumericalError(f"Newton iteration stagnated (residual {np.max(np.abs(r)):.3g})")
        x, r = xn, rn
    J = jac(torch.as_tensor(x, dtype=torch.float64)).numpy().reshape(len(r), len(x))
    if np.all(np.isfinite(r)) and (
        np.max(np.abs(r)) < 100 * tol or np.all(np.abs(r) <= 100 * ROUNDOFF * row_scale(J, x))
    ):
        return x
    raise NumericalError(f"Newton iteration did not converge (residual {float(np.max(np.abs(r))):.3g})")


def _trim_equations(gen: Generated, mu, formulation):
    """(form, mu tensor, residual at w = 0 with jets zero as a function of sigma, its Jacobian)."""
    import torch

    form = gen.formulation(formulation)
    k = len(form["sigma"])
    mu_v = torch.tensor(mu_vector(gen, mu), dtype=torch.float64)
    w0 = torch.zeros(len(gen.meta["exo_states"]), dtype=torch.float64)
    if float(gen.torch.exo_field(w0, mu_v).abs().max()) != 0.0:
        raise NumericalError("w = 0 is not an equilibrium of the exosystem: no trim")
    zeros = torch.zeros(k, dtype=torch.float64)
    res = gen.residual_fn(form["name"])
    if gen.discrete:  # w = 0 is a fixed point of w+ = s(w): one step ahead the trim is the trim
        fun = lambda z: res(z, z, zeros, w0, mu_v)  # noqa: E731
    else:
        fun = lambda z: res(z, zeros, zeros, w0, mu_v)  # noqa: E731
    jac = lambda z: torch.func.jacrev(fun)(torch.as_tensor(z, dtype=torch.float64)).numpy().reshape(-1, k)  # noqa: E731
    return form, mu_v, fun, jac


_TRIMS: dict | None = None  # within cached_trims(): (code, formulation, mu, anchor) -> the trim


@contextmanager
def cached_trims() -> Iterator[None]:
    """Within the block, :func:`trim` solves each (generated code, formulation, mu, anchor) once and
    returns copies (a validation's orbit collocations start from the trim at their mu, and a map
    has a few mu values for many radii); a failure is not kept. Outside such a block nothing is kept."""
    global _TRIMS
    outer = _TRIMS
    if outer is None:
        _TRIMS = {}
    try:
        yield
    finally:
        _TRIMS = outer


def trim(gen: Generated, mu=None, formulation: str | None = None, anchor: str = "refuse") -> dict:
    """The steady state at w = 0 (jets vanish there since s(0) = 0), by name, with feasibility;
    within :func:`cached_trims` solved once per (model, formulation, mu, anchor)."""
    if _TRIMS is None:
        return _trim(gen, mu, formulation, anchor)
    key = (str(gen.folder), gen.code_hash, formulation, tuple(mu_vector(gen, mu).tolist()), anchor)
    if key not in _TRIMS:
        _TRIMS[key] = _trim(gen, mu, formulation, anchor)
    return dict(_TRIMS[key])


def _trim(gen: Generated, mu=None, formulation: str | None = None, anchor: str = "refuse") -> dict:
    """The steady state at w = 0 (jets vanish there since s(0) = 0), by name, with feasibility.

    Screened (:mod:`regsym.solution.solvability`): where the Jacobian there is singular (a continuum of
    trims), ``anchor`` "refuse" raises NotUnique naming the unknowns of its null space and
    "min-norm" returns the trim of least norm (key ``null_dim`` > 0 then). A plant with more inputs
    than outputs (fewer rows than unknowns) is anchored by its min_norm rows: "min-norm" solves those
    (the result then also holds each multiplier, by name), "refuse" raises NotUnique."""
    import torch

    from .solvability import anchored, check_anchor

    check_anchor(anchor)
    asked = form = gen.formulation(formulation)
    if anchor == "min-norm" and len(form["rows"]) < len(form["sigma"]):  # more inputs than outputs
        from .solvability import square_formulation

        formulation = square_formulation(gen, formulation, anchor)["name"]  # the least-norm member's rows
    form, mu_v, fun, jac = _trim_equations(gen, mu, formulation)
    k = len(form["sigma"])
    sig = newton(fun, np.zeros(k))
    sig, screen = anchored(
        lambda z: newton(fun, z, starts=[]),
        jac,
        sig,
        anchor,
        f"the trim's Jacobian at mu = {mu_v.tolist()}: a continuum of trims",
        form["sigma"],
    )
    zeros = torch.zeros(k, dtype=torch.float64)
    w0 = torch.zeros(len(gen.meta["exo_states"]), dtype=torch.float64)
    pi, c = gen.reconstruct_fn(form["name"])(torch.tensor(sig), zeros, zeros, w0, mu_v)
    out = {n: float(v) for n, v in zip(gen.meta["exo_states"], w0)}
    out.update({n: float(v) for n, v in zip(gen.meta["exo_params"], mu_v)})
    out.update({n: float(v) for n, v in zip(gen.meta["states"], pi)})
    out.update({n: float(v) for n, v in zip(gen.meta["inputs"], c)})
    out.update({n: float(v) for n, v in zip(form["sigma"], sig)})
    if asked["name"] == "general" and form["name"] != "general":  # min_norm on a reduction: the general unknowns too
        out.update({n: float(v) for n, v in zip(asked["sigma"], [*pi, *c])})
    out["feasible"] = bool(feasible_inputs(gen, c.numpy()))
    if screen["null_dim"]:
        out["null_dim"] = screen["null_dim"]
    return out


def trim_null_space(gen: Generated, mu=None, formulation: str | None = None) -> dict:
    """{"null": basis [K][dim] (lists), "unknowns": names} of the Jacobian's null space at the
    minimum-norm trim (dim 0 where the trim is isolated)."""
    from .solvability import involved, null_space

    form, _, _, jac = _trim_equations(gen, mu, formulation)
    t = trim(gen, mu, formulation, anchor="min-norm")
    N = null_space(jac(np.array([t[n] for n in form["sigma"]])))
    return {"null": N.tolist(), "unknowns": involved(N, form["sigma"])}
