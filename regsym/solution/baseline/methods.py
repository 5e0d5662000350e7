"""The classical methods behind one interface: a class per method, ``solve(gen, mu, ...) -> Solution``.

Each method is a small frozen object holding its own options (a Taylor series' order, the
collocation's Newton or Ipopt solver) and one :meth:`Method.solve` with the same signature for
all: the model, the exosystem parameters, and the radius, formulation and anchor every method
takes. :meth:`Method.summary` gives the figures a user reads first, :meth:`Method.failure` why a
solved Solution is not usable (an orbit whose steady state breaks an input bound, a disc that
did not converge radially): ``regsym baseline`` exits 3 with it, a sweep records it. The table
:data:`METHODS` (name -> class) and :func:`method` (a method from its options, checked) are what
the command line, the sweep and the benchmarks use, so that each treats every method the same.
The solvers themselves are the ``solve_*`` functions of the method's module.

A PINN is not among them: it is trained over a range of mu by :func:`regsym.solution.pinn.train.train`
from a config, not solved at one mu.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

from ...errors import OptionError
from ...symbolic.generated import Generated
from ..protocol import Solution
from .orbit import SOLVERS

DEFAULT_ORDER = 7  # a Taylor series' order where none is given


class Method(abc.ABC):
    """A classical solver of the regulator equations at one exosystem parameter vector mu."""

    name: ClassVar[str]
    needs_radius: ClassVar[bool] = True  # False: the radius is optional (Taylor: the model's exo_radius)

    @abc.abstractmethod
    def solve(
        self,
        gen: Generated,
        mu: dict,
        *,
        radius: float | list[float] | None = None,
        formulation: str | None = None,
        anchor: str = "refuse",
    ) -> Solution:
        """The Solution of ``gen`` at ``mu`` ({parameter: value}); ``radius`` the orbit's or the
        disc's (OptionError where the method needs one and it is None), ``formulation`` the
        model's (None: its default), ``anchor`` what a steady state that is not unique does
        (:mod:`regsym.solution.solvability`)."""

    @abc.abstractmethod
    def summary(self, sol: Solution) -> dict:
        """The figures of a solved Solution a user reads first (JSON-ready)."""

    def failure(self, sol: Solution) -> str | None:
        """Why the solved Solution is not usable, or None where it is."""
        return None

    def _radius(self, radius: float | list[float] | None) -> float | None:
        """One radius (OptionError for none where the method needs one, and for several)."""
        if isinstance(radius, (list, tuple)):
            why = f"the {self.name} method takes one radius (one per tone: the torus method)"
            raise OptionError("radius", str(list(radius)), why)
        if radius is None and self.needs_radius:
            raise OptionError("radius", "radius", f"required for the {self.name} method")
        return radius


def _with_ipopt(sol: Solution, out: dict) -> dict:
    """``out`` with Ipopt's statistics where Ipopt solved it."""
    return {**out, "ipopt": sol.metrics["ipopt"]} if "ipopt" in sol.metrics else out


@dataclass(frozen=True)
class Taylor(Method):
    """Power series about the trim up to ``order`` (:func:`regsym.solution.baseline.taylor.solve_taylor`)."""

    order: int = DEFAULT_ORDER
    name: ClassVar[str] = "taylor"
    needs_radius: ClassVar[bool] = False

    def __post_init__(self):
        from .taylor import check_order

        check_order(self.order)

    def solve(self, gen, mu, *, radius=None, formulation=None, anchor="refuse"):
        """The series at ``mu``, valid on the disc ``radius`` (several tones: one radius per tone, the
        product of their discs and the biases' ranges; default: the model's exo_radius)."""
        from .taylor import solve_taylor

        return solve_taylor(gen, order=self.order, mu=mu, radius=radius, formulation=formulation, anchor=anchor)

    def summary(self, sol):
        """The order, the residual on the check circles, the plant's regime and the resonance
        screen's nearest pair over the degrees (the full screen per degree is in the metrics)."""
        order = sol.config["order"]
        out = {"order": order, "residual_on_circles": sol.metrics["residual_on_circles"][str(order)]}
        out["regime"] = sol.metrics.get("regime")
        near = [ln for ln in sol.metrics.get("degrees", []) if ln["nearest_resonance"] is not None]
        if near:
            ln = min(near, key=lambda ln: ln["nearest_resonance"]["distance"])
            out["nearest_resonance"] = {"degree": ln["degree"], **ln["nearest_resonance"]}
        return out


@dataclass(frozen=True)
class Orbit(Method):
    """Periodic collocation on the orbit |w| = radius (:func:`regsym.solution.baseline.orbit.solve_orbit`)."""

    solver: str = "newton"
    name: ClassVar[str] = "orbit"

    def solve(self, gen, mu, *, radius=None, formulation=None, anchor="refuse"):
        """The orbit's steady state at ``mu``."""
        from .orbit import solve_orbit

        r = self._radius(radius)
        assert r is not None  # _radius refuses None for a method that needs one
        return solve_orbit(gen, radius=r, mu=mu, formulation=formulation, anchor=anchor, solver=self.solver)

    def summary(self, sol):
        """Harmonics, residuals at and between the nodes, feasibility (and Ipopt's statistics)."""
        m = sol.metrics
        return _with_ipopt(sol, {k: m[k] for k in ("harmonics", "residual_nodes", "residual_offgrid", "feasible")})

    def failure(self, sol):
        """A steady state that breaks an input bound somewhere on the orbit."""
        if sol.metrics["feasible"]:
            return None
        r = float(sol.arrays["radius"])
        return f"no feasible steady state on the orbit r = {r:g}: {sol.metrics['infeasible_reason']}"


@dataclass(frozen=True)
class Disc(Method):
    """Collocation on the disc |w| <= radius (:func:`regsym.solution.baseline.disc.solve_disc`)."""

    solver: str = "newton"
    name: ClassVar[str] = "disc"

    def solve(self, gen, mu, *, radius=None, formulation=None, anchor="refuse"):
        """The disc's steady state at ``mu``."""
        from .disc import solve_disc

        r = self._radius(radius)
        assert r is not None
        return solve_disc(gen, radius=r, mu=mu, formulation=formulation, anchor=anchor, solver=self.solver)

    def summary(self, sol):
        """Radial nodes, harmonics, interpolation error, feasible share, worst orbit residual."""
        keys = ("radial_nodes", "harmonics", "interpolation_error", "feasible_fraction", "max_orbit_residual")
        return _with_ipopt(sol, {k: sol.metrics[k] for k in keys})

    def failure(self, sol):
        """A radial interpolation that did not reach its tolerance."""
        if sol.metrics["converged"]:
            return None
        return (
            f"disc collocation did not converge radially (interpolation error {sol.metrics['interpolation_error']:.3g})"
        )


@dataclass(frozen=True)
class BoundedOrbit(Method):
    """The best periodic trajectory within the input bounds on the orbit, by Ipopt
    (:func:`regsym.solution.baseline.bounded.solve_bounded`): a trajectory of the plant, not a solution of
    the regulator equations; the general formulation, nothing to anchor."""

    name: ClassVar[str] = "bounded orbit"

    def solve(self, gen, mu, *, radius=None, formulation=None, anchor="refuse"):
        """The bounded trajectory at ``mu`` (``formulation`` and ``anchor`` must be the defaults)."""
        from .bounded import solve_bounded

        if formulation not in (None, "general"):
            raise OptionError("formulation", formulation, "the bounded problem is posed in the general formulation")
        if anchor != "refuse":
            raise OptionError("anchor", anchor, "a bounded trajectory is an optimum: there is nothing to anchor")
        r = self._radius(radius)
        assert r is not None
        return solve_bounded(gen, radius=r, mu=mu)

    def summary(self, sol):
        """The achievable error, its change with resolution, the trajectory's residual and ranges."""
        keys = (
            "achievable_error",
            "resolution_change",
            "harmonics",
            "dynamics_residual",
            "feasible",
            "input_ranges",
            "ipopt",
        )
        return {k: sol.metrics[k] for k in keys}

    def failure(self, sol):
        """The clipped interpolant outside the bounds (the clip makes that a failure of the solve)."""
        if sol.metrics["feasible"]:
            return None
        return f"the bounded trajectory on r = {float(sol.arrays['radius']):g} breaks an input bound"


@dataclass(frozen=True)
class Torus(Method):
    """Collocation on one invariant torus of an exosystem of several tones and biases
    (:func:`regsym.solution.baseline.torus.solve_torus`): ``radius`` one radius per tone, ``mu``
    the exosystem parameters and the biases' values."""

    solver: str = "newton"
    name: ClassVar[str] = "torus"

    def solve(self, gen, mu, *, radius=None, formulation=None, anchor="refuse"):
        """The torus' steady state at ``mu`` (biases among its names)."""
        from .torus import solve_torus

        if radius is None:
            raise OptionError("radius", "radius", "required for the torus method: one per tone")
        r = list(radius) if isinstance(radius, (list, tuple)) else [radius]
        biases = {gen.meta["exo_states"][b] for b in gen.biases}
        params = {k: v for k, v in mu.items() if k not in biases}
        bias = {k: v for k, v in mu.items() if k in biases}
        return solve_torus(
            gen, radii=r, mu=params, bias=bias, formulation=formulation, anchor=anchor, solver=self.solver
        )

    def summary(self, sol):
        """Harmonics per tone, nodes, residuals at and between the nodes, the smallest divisor, feasibility."""
        m = sol.metrics
        keys = ("harmonics", "nodes", "residual_nodes", "residual_offgrid", "small_divisor", "feasible")
        return _with_ipopt(sol, {k: m[k] for k in keys})

    def failure(self, sol):
        """A steady state that breaks an input bound somewhere on the torus."""
        if sol.metrics["feasible"]:
            return None
        return f"no feasible steady state on the torus ({sol.describe_validity()}): an input leaves its bounds"


METHODS: dict[str, type[Method]] = {"taylor": Taylor, "orbit": Orbit, "disc": Disc, "torus": Torus}


def method(name: str, *, order: int | None = None, solver: str = "newton", bounded: bool = False) -> Method:
    """The method ``name`` (a key of :data:`METHODS`) with its options, each checked against the
    method (OptionError naming the option): ``order`` a Taylor series' only (default 7),
    ``solver`` "newton" or "ipopt" the collocations' only, ``bounded`` the orbit's with Ipopt."""
    if name not in METHODS:
        raise OptionError("method", name, f"unknown method (choose from {', '.join(METHODS)})")
    if solver not in SOLVERS:
        raise OptionError("solver", solver, f"unknown solver (choose from {', '.join(SOLVERS)})")
    if order is not None and name != "taylor":
        raise OptionError("order", str(order), f"a Taylor series' option, not the {name} method's")
    if bounded:
        if name != "orbit":
            raise OptionError("bounded", name, "only with the orbit method")
        if solver != "ipopt":
            raise OptionError("bounded", f"solver {solver}", "needs the ipopt solver (an NLP with bounds)")
        return BoundedOrbit()
    if name == "taylor":
        if solver != "newton":
            raise OptionError(
                "solver", solver, "only for the orbit or disc method (a Taylor series solves linear systems)"
            )
        return Taylor(DEFAULT_ORDER if order is None else order)
    return {"orbit": Orbit, "disc": Disc, "torus": Torus}[name](solver)
