"""The collocation systems as nonlinear programmes for CasADi + Ipopt.

Newton (:func:`regsym.solution.baseline.common.newton_solve`) is the default for the square
collocation system of an orbit. Ipopt is for what Newton cannot pose:

* ``solve_collocation`` -- the same collocation rows as equality constraints, with either no
  objective (``objective="none"``: a feasibility problem, the same point as Newton's) or
  ``objective="min-norm"``: the mean square of the unknowns over the orbit, (1/M) sum_j |X_j|^2
  (the M-node trapezoidal rule, exact for the interpolant's square; each input's square weighted
  by the model's ``input_weights`` where it declares them). Where the rows determine
  the unknowns the objective changes nothing; where they leave a family (a steady state that
  is not unique) it picks the family's member of least mean square, whose first-order
  condition is that the solution be orthogonal to the rows' null space (for a constant that
  may be added on each orbit: zero mean). The unknowns themselves, not their distance to a
  trim, are what is measured: the trim of such a plant is a continuum too, so it names no
  branch to measure from.
* ``ipopt`` -- one Ipopt solve with bounds, whose return status is checked: anything but
  ``Solve_Succeeded`` is a NumericalError naming the status (never a silent answer).
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from ...errors import NumericalError
from ..steady import ROUNDOFF, row_scale

# Ipopt quiet (no banner, no iteration log); the problem's own units (no gradient scaling, so
# the constraint tolerance means what Newton's does); no "acceptable" early stop.
BASE_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.nlp_scaling_method": "none",
    "ipopt.acceptable_iter": 0,
    "ipopt.max_iter": 500,
}
OBJECTIVES = ("none", "min-norm")


def ipopt(
    x: ca.MX,
    f: ca.MX,
    g: ca.MX,
    x0: np.ndarray,
    *,
    lbx: float | Sequence[float] | np.ndarray = -np.inf,
    ubx: float | Sequence[float] | np.ndarray = np.inf,
    lbg: float | Sequence[float] | np.ndarray = 0.0,
    ubg: float | Sequence[float] | np.ndarray = 0.0,
    options: dict | None = None,
    what: str = "the NLP",
    at_roundoff=None,
) -> tuple[np.ndarray, dict]:
    """Solve min f(x) s.t. lbg <= g(x) <= ubg, lbx <= x <= ubx by Ipopt from x0.

    Returns (x, {"return_status", "iterations", "objective", "constraint_violation"}); a status
    other than Solve_Succeeded is a NumericalError naming it and ``what``. The one exception:
    Solved_To_Acceptable_Level (Ipopt stopped short of its tolerance, e.g. because round-off
    stops further progress) is kept where ``at_roundoff(x)`` says the point is at the
    round-off level of its rows, Newton's own criterion; the status is reported as it is."""
    opts = {**BASE_OPTIONS, **(options or {})}
    solver = ca.nlpsol("regsym_ipopt", "ipopt", {"x": x, "f": f, "g": g}, opts)
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    xs = np.array(res["x"]).ravel()
    gv = np.array(res["g"]).ravel()
    viol = float(np.max(np.maximum(np.asarray(lbg) - gv, gv - np.asarray(ubg)), initial=0.0))
    info = {
        "return_status": status,
        "iterations": int(st.get("iter_count", -1)),
        "objective": float(res["f"]),
        "constraint_violation": viol,
    }
    ok = status == "Solve_Succeeded" or (
        status == "Solved_To_Acceptable_Level" and at_roundoff is not None and bool(at_roundoff(xs))
    )
    if not ok or not np.all(np.isfinite(xs)):
        raise NumericalError(
            f"Ipopt did not solve {what}: return status {status} after {info['iterations']} "
            f"iterations (constraint violation {viol:.3g})"
        )
    return xs, info


def at_roundoff(r: np.ndarray, J: np.ndarray, x: np.ndarray, factor: float = 100.0) -> bool:
    """Every row within ``factor`` times its round-off level, relative to the size of its terms
    (the componentwise backward error that :func:`.common.newton_solve` stops at)."""
    return bool(np.all(np.abs(r) <= factor * ROUNDOFF * row_scale(J, x)))


def solve_collocation(coll, x0: np.ndarray, tol: float, objective: str = "none") -> tuple[np.ndarray, dict]:
    """The collocation rows ``coll.f(X) = 0`` of an orbit (:class:`..orbit._Collocation`; square, or
    with the min-norm objective fewer than the unknowns: a plant with more inputs than outputs)
    solved by Ipopt from x0 (flat, column-major [K, M]); returns (x, info) with Ipopt's status."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective {objective!r} not in {OBJECTIVES}")
    X = ca.MX.sym("X", coll.K * coll.M)
    g = coll.f(X)
    dropped = redundant_rows(coll.jac(x0)) if objective == "min-norm" else []
    if dropped:  # a family: the rows are dependent (no unique multipliers); keep an independent set
        keep = np.setdiff1d(np.arange(g.shape[0]), dropped)
        g = g[keep.tolist()]
    unit = getattr(coll, "weights", None)  # the least-norm weights of each unknown (orbit collocation's)
    weights = np.tile(np.ones(coll.K) if unit is None else np.asarray(unit, dtype=float), coll.M)  # [K, M] column-major
    if objective != "min-norm":
        f = ca.MX(0)
    elif np.all(weights == 1.0):
        f = ca.sumsqr(X) / coll.M
    else:  # the model's input_weights (a plant with more inputs than outputs)
        f = ca.dot(ca.DM(weights), X * X) / coll.M
    # the constraint tolerance is Newton's; the optimality tolerance a little looser (1e-12; with
    # the min-norm objective 1e-10: its gradient is exact only to the round-off of J^T lambda)
    opts = {
        "ipopt.tol": max(tol, 1e-10 if objective == "min-norm" else 1e-12),
        "ipopt.constr_viol_tol": tol,
        "ipopt.acceptable_tol": 1e-10,
        "ipopt.acceptable_constr_viol_tol": 1e-10,
        # a zero objective: the Lagrangian's Hessian vanishes at the solution (multipliers at
        # round-off) and L-BFGS costs nothing; min-norm: the exact one (L-BFGS stalls on the family)
        "ipopt.hessian_approximation": "exact" if objective == "min-norm" else "limited-memory",
    }
    x, info = ipopt(
        X,
        f,
        g,
        x0,
        options=opts,
        what=f"the collocation system on {coll.M} nodes",
        at_roundoff=lambda x: at_roundoff(coll.fun(x), coll.jac(x), x),
    )
    info["residual"] = float(np.max(np.abs(coll.fun(x)))) if x.size else 0.0  # every row, the dropped too
    info["dropped_rows"] = len(dropped)
    return x, info


def redundant_rows(J: np.ndarray, rtol: float = 1e-9) -> list[int]:
    """Rows of a square Jacobian that depend on the others (one per dimension of its left null
    space, s < rtol s_max): those with the largest weight in the null vectors (pivoted QR), so
    the rows kept are independent and the constraints of the NLP regular."""
    import scipy.linalg

    U, sv, _ = np.linalg.svd(J)
    d = int(np.sum(sv < rtol * sv[0])) if sv.size else 0
    if d == 0:
        return []
    # scipy's stubs do not tie the result's length to pivoting=True
    _, _, piv = scipy.linalg.qr(U[:, -d:].T, pivoting=True)  # pyright: ignore[reportAssignmentType]
    return sorted(int(i) for i in piv[:d])
