"""The solvability screen every solver runs: is the linearisation of its equations singular?

A steady state that is not isolated (a family: e.g. a cyclic state to which any function
constant on the exosystem's orbits can be added) makes the Jacobian of the solver's equations
singular at the solution. Every solver (trim, the Taylor series' degree operators, orbit and
disc collocation, the PINN's validation through them) checks it with :func:`screen` and then,
by ``anchor``:

* ``"refuse"`` (the default): :class:`NotUnique`, a NumericalError (exit 3) naming where, the
  null space's dimension and the unknowns it involves, and the ``anchor`` option;
* ``"min-norm"``: the minimum-norm member, the solution of least sum of squares of the solver's
  unknowns (node values on an orbit, series coefficients, the trim's unknowns). Its first-order
  condition is that the solution be orthogonal to the null space of the Jacobian there, which
  :func:`project_out` imposes (with Newton's minimum-norm steps, which never move along it).

A plant with more inputs than outputs has fewer general rows than unknowns: its steady state is
a family whatever the point. There "min-norm" is posed as what it is, least weighted mean square
subject to the rows, whose first-order conditions are the square ``min_norm`` formulation
(:mod:`regsym.symbolic.derive`): :func:`square_formulation` hands every solver that one.
"""

from __future__ import annotations

import numpy as np

from ..errors import NumericalError

ANCHORS = ("refuse", "min-norm")
SINGULAR_RTOL = 1e-10  # s_min <= this * s_max: the linearisation is singular (its null space is reported)


class NotUnique(NumericalError):
    """The steady state is not isolated: the solver's linearisation has a null space."""


def check_anchor(anchor: str) -> str:
    """``anchor`` itself if it is one of ANCHORS, else OptionError."""
    from ..errors import OptionError

    if anchor not in ANCHORS:
        raise OptionError("anchor", anchor, f"unknown anchor (choose from {', '.join(ANCHORS)})")
    return anchor


def square_formulation(gen, formulation: str | None, anchor: str = "refuse") -> dict:
    """The formulation (None: the model's default) a solver of square equations solves, as
    :meth:`regsym.symbolic.generated.Generated.formulation` gives it: the requested one where it has
    as many rows as unknowns; for a plant with more inputs than outputs (fewer rows), with ``anchor``
    "min-norm", its ``min_norm`` formulation (the least-norm member's equations); otherwise
    InputError naming the formulation and what is wrong, with the remedy anchor "min-norm" where it
    applies."""
    from ..errors import InputError

    form = gen.formulation(formulation)
    rows, unknowns = len(form["rows"]), len(form["sigma"])
    if rows == unknowns:
        return form
    where, item = gen.folder, f"formulation {form['name']}"
    if rows > unknowns:
        raise InputError(where, item, f"{rows} rows for {unknowns} unknowns: not square")
    if "min_norm" not in gen.meta["formulations"]:
        default = gen.formulation(None)
        if len(default["rows"]) == len(default["sigma"]):  # a reduction pins the free part (the helicopter's yaw)
            raise InputError(
                where,
                item,
                f"{rows} rows for {unknowns} unknowns: not square; {gen.name}'s {default['name']} formulation "
                "(the default) pins the free part and is square: solve that one",
            )
        raise InputError(
            where,
            item,
            f"{rows} rows for {unknowns} unknowns: not square, and the code has no least-norm (min_norm) "
            f"formulation: derive {gen.name} again",
        )
    if check_anchor(anchor) == "min-norm":
        return gen.formulation("min_norm")
    n_in, n_out = len(gen.meta["inputs"]), int(gen.meta["errors"])
    raise InputError(
        where,
        item,
        f"{rows} rows for {unknowns} unknowns: {gen.name} has {n_in} inputs for {n_out} output(s), so its steady "
        f'state is a family ({n_in - n_out} free input direction(s) at every point); the anchor "min-norm" takes '
        "the member of least mean square of every state and input on each orbit, weighted by the model's "
        "input_weights (docs/new-model.md)",
        remedy={"anchor": "min-norm"},
    )


def reference_anchor(gen) -> str:
    """The anchor of an exact reference for the model: "min-norm" for a plant with more inputs
    than outputs (whose only reference is its least-norm member, the one every Solution of it
    takes), "refuse" otherwise."""
    form = gen.formulation(None)
    return "min-norm" if len(form["rows"]) < len(form["sigma"]) and "min_norm" in gen.meta["formulations"] else "refuse"


def norm_weights(gen, form: dict) -> np.ndarray:
    """[K] the weight of each unknown of ``form`` in the least-norm member's norm: the model's
    input_weights for its inputs, 1 for every other state and input, 0 for a multiplier of the
    min_norm formulation (not a part of the steady state)."""
    weights = gen.meta.get("input_weights", {})
    plant = set(gen.meta["states"]) | set(gen.meta["inputs"])
    return np.array(
        [float(weights.get(v, 1.0)) if v in plant else 0.0 for v in form["sigma_vars"]],
        dtype=float,
    )


def null_space(J: np.ndarray, rtol: float = SINGULAR_RTOL, info: dict | None = None) -> np.ndarray:
    """Orthonormal basis [n, dim] of the numerical null space of J (dim 0 if J is regular); with
    ``info``, its "conditioning" = s_min / s_max (small but above rtol: ill-conditioned, nearly
    not unique)."""
    J = np.atleast_2d(J)
    if J.size == 0:
        return np.zeros((J.shape[1], 0))
    if not np.all(np.isfinite(J)):
        raise NumericalError(
            f"the Jacobian of the equations holds {int(np.sum(~np.isfinite(J)))} non-finite value(s) "
            "(e.g. exp(-1/x^2) or x / x evaluated at x = 0, or a division by zero at the point): no "
            "linearisation there; write the model so that its derivatives are finite at the trim"
        )
    s = np.linalg.svd(J, compute_uv=False)  # the cheap test first: most Jacobians are regular
    if info is not None:
        info["conditioning"] = float(s[-1] / s[0]) if J.shape[0] >= J.shape[1] and s[0] > 0 else 0.0
    if J.shape[0] >= J.shape[1] and s[-1] > rtol * s[0]:
        return np.zeros((J.shape[1], 0))
    _, s, Vt = np.linalg.svd(J)
    s_full = np.zeros(J.shape[1])
    s_full[: len(s)] = s
    return Vt[s_full <= rtol * max(s_full[0], np.finfo(float).tiny)].T


def involved(N: np.ndarray, names: list[str], layout: str = "unknown-major") -> list[str]:
    """The unknowns (by name) a null-space basis N [K * n, dim] involves: those carrying more than
    1e-3 of its weight. ``layout``: "unknown-major" (unknown k's n entries together) or
    "node-major" (the K unknowns of each node together, as orbit collocation stacks them)."""
    K = len(names)
    if N.shape[1] == 0:
        return []
    n = N.shape[0] // K
    V = N.reshape(K, n, -1) if layout == "unknown-major" else N.reshape(n, K, -1).transpose(1, 0, 2)
    weight = np.sqrt(np.sum(V**2, axis=(1, 2)))
    return [nm for nm, wgt in zip(names, weight) if wgt > 1e-3]


def not_unique(
    where: str, N: np.ndarray, names: list[str], layout: str = "unknown-major", extra: str = ""
) -> NotUnique:
    """The NotUnique error for a steady state with null space N: which unknowns it involves and
    the remedy anchor = min-norm."""
    dim = N.shape[1]
    return NotUnique(
        f"steady state not unique: {dim}-dimensional null space in {', '.join(involved(N, names, layout))} "
        f'({where}){extra}; the anchor "min-norm" takes the minimum-norm member, or pin '
        "the free part by an output or a reduction (docs/new-model.md)",
        remedy={"anchor": "min-norm"},
    )


def project_out(x: np.ndarray, N: np.ndarray) -> np.ndarray:
    """x minus its component in span(N) (N orthonormal): the minimum-norm condition N^T x = 0."""
    return x - N @ (N.T @ x) if N.shape[1] else x


def anchored(
    solve,
    jac,
    x: np.ndarray,
    anchor: str,
    where: str,
    names: list[str],
    layout: str = "unknown-major",
    max_rounds: int = 8,
) -> tuple[np.ndarray, dict]:
    """Screen the converged ``x`` of ``solve`` (a function x0 -> x) by the Jacobian ``jac`` there.

    Regular: (x, {"null_dim": 0}). Singular: NotUnique with ``anchor`` "refuse"; with "min-norm",
    alternate projecting out the null space and re-solving (the solver's minimum-norm steps keep
    the projection) until N^T x is at round-off, and return the anchored x with what was found."""
    cond: dict = {}
    N = null_space(jac(x), info=cond)
    if N.shape[1] == 0:
        return x, {"null_dim": 0, **cond}
    if anchor != "min-norm":
        raise not_unique(where, N, names, layout)
    for _ in range(max_rounds):
        comp = float(np.max(np.abs(N.T @ x)))
        if comp <= 1e-12 * max(1.0, float(np.max(np.abs(x)))):
            return x, {
                "null_dim": int(N.shape[1]),
                "null_unknowns": involved(N, names, layout),
                "anchor": "min-norm",
                "null_component": comp,
            }
        x = solve(project_out(x, N))
        N = null_space(jac(x))
        if N.shape[1] == 0:  # the family ended here (the null space was only at the old point)
            return x, {"null_dim": 0}
    raise NumericalError(
        f"minimum-norm anchor did not settle ({where}): the null space turns with the solution "
        f"(last component {comp:.2e})"
    )
