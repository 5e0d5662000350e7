"""Regulator (Francis-Byrnes-Isidori) equations, derived from a Model by sympy.

The unknowns are functions ``sigma(w, mu)``; the equations are residual rows in
the *jet* of sigma -- sigma, ``L_s sigma`` and ``L_s^2 sigma``, written as the
symbols ``x``, ``Ls_x`` and ``Ls2_x`` for the state or input ``x`` that sigma
stands for -- and in ``w``, ``mu`` and the plant parameters.

* The **general** formulation has every state and input as an unknown: rows
  ``dot_x: Ls_x - f_x(pi, c, w)`` and ``h_k: h_k(pi, w)``.
* The **reduced** formulation follows the model's declared elimination steps
  (:class:`regsym.symbolic.model.Pin`, :class:`regsym.symbolic.model.Solve`). Each step solves
  rows of the full equations, with everything found so far substituted in and
  Lie derivatives of eliminated quantities computed by the chain rule along
  ``s``; what remains are the residual rows, and the eliminated quantities give
  the reconstruction of the full steady state from the jet of sigma.
* The **min_norm** formulation, for a plant with more inputs than outputs whose steady state is
  a family (n + p rows for n + m unknowns, and no reduction that pins the free part): the
  member of least weighted mean square of every
  state and input on each orbit of the exosystem, min (1/2) mean(sum_z W_z z^2) subject to the
  general rows F = 0 (W_z the model's ``input_weights``, 1 for every state and unnamed input).
  Its first-order conditions are local in w: with one multiplier function nu_k per row, and
  since L_s is skew on an orbit (mean(a L_s b) = -mean(b L_s a): the flow of tones preserves the
  orbit's measure), the stationarity rows ``opt_z: W_z z - sum_k nu_k dF_k/dz + L_s nu_{dot_z}``
  (the last term for states only). Rows F and opt together are square (2n + m + p unknowns:
  the states, the inputs and the multipliers), so every solver of square equations solves them
  as it solves the general rows.

In **discrete time** (a model's ``time = "discrete"``: x+ = f(x, u, w), w+ = s(w, mu)) the
regulator equations are pi(s(w)) = f(pi(w), c(w), w), 0 = h(pi(w), w): the general rows
``next_x: Nx_x - f_x(pi, c, w)`` and ``h_k``, where ``Nx_x`` stands for sigma_x(s(w)), the
unknown one step ahead. It takes the place of ``Ls_x`` in the generated code's arguments (d1),
so every solver hands its own "one step ahead" where a continuous-time one hands L_s.
"""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass

import sympy as sp

from ..errors import ModelError
from .model import Model, Pin, row_names, sigma_name


@dataclass(frozen=True)
class Formulation:
    """One set of regulator equations in the jet of its unknowns."""

    name: str
    sigma: tuple  # the state/input symbols the unknown functions stand for
    sigma_names: tuple  # pi_<x> / c_<u>
    d1: tuple  # Ls_<x> symbols
    d2: tuple  # Ls2_<x> symbols
    rows: tuple  # residual expressions (plant parameters symbolic)
    row_names: tuple
    pi: tuple  # reconstruction of every state
    c: tuple  # reconstruction of every input
    jet_order: int  # highest Lie derivative of sigma the rows use

    @property
    def jet_symbols(self):
        """The unknowns, then their first and second Lie derivatives: the jet's symbols in order."""
        return list(self.sigma) + list(self.d1) + list(self.d2)


@dataclass(frozen=True)
class RegulatorEquations:
    model: Model
    full_rows: tuple  # the general rows, kept for cross-checks
    full_row_names: tuple
    general: Formulation
    reduced: Formulation | None
    steps_log: tuple  # per elimination step: (description, {var: expr})
    min_norm: Formulation | None = None  # more inputs than outputs: the least-norm member's equations
    min_norm_base: Formulation | None = None  # the formulation they are built on (general or reduced)

    @property
    def default(self) -> Formulation:
        """The reduced formulation where there is one, else the general one."""
        return self.reduced if self.reduced is not None else self.general

    def formulations(self):
        """The formulations derived: general, then reduced and min_norm where there are."""
        return [f for f in (self.general, self.reduced, self.min_norm) if f is not None]


def jet_symbol(x: sp.Symbol, order: int) -> sp.Symbol:
    """The symbol of the ``order``-th Lie derivative of ``x`` along the exosystem (Ls_x, Ls2_x);
    ``x`` itself for order 0."""
    if order == 0:
        return x
    prefix = "Ls" if order == 1 else f"Ls{order}"
    return sp.Symbol(f"{prefix}_{x}", real=True)


def next_symbol(x: sp.Symbol) -> sp.Symbol:
    """The symbol of the unknown ``x`` one step ahead, sigma_x(s(w)), in discrete time: Nx_x."""
    return sp.Symbol(f"Nx_{x}", real=True)


def lie(expr, sigma, s_map: dict, max_order: int = 2):
    """L_s of an expression in the jet of ``sigma`` and in w (chain rule along s)."""
    expr = sp.sympify(expr)
    out = sp.Integer(0)
    for x in sigma:
        for k in range(max_order + 1):
            zk = jet_symbol(x, k)
            if zk not in expr.free_symbols:
                continue
            if k == max_order:
                raise ValueError(f"L_s of an expression containing {zk} needs a jet beyond order {max_order}")
            out += sp.diff(expr, zk) * jet_symbol(x, k + 1)
    for wi, si in s_map.items():
        if wi in expr.free_symbols:
            out += sp.diff(expr, wi) * si
    return out


def derive(model: Model) -> RegulatorEquations:
    """The general formulation and, where the model declares one, the reduced one."""
    discrete = model.time == "discrete"
    names = row_names(model.states, model.h)
    if discrete:
        names = [f"next_{x}" for x in model.states] + names[model.n :]
    ahead = next_symbol if discrete else (lambda x: jet_symbol(x, 1))
    full = tuple([ahead(x) - fx for x, fx in zip(model.states, model.f)] + list(model.h))
    sigma = tuple(model.states) + tuple(model.inputs)
    general = Formulation(
        name="general",
        sigma=sigma,
        sigma_names=tuple(sigma_name(x, model) for x in sigma),
        d1=tuple(ahead(x) for x in sigma),
        d2=tuple(jet_symbol(x, 2) for x in sigma),
        rows=full,
        row_names=tuple(names),
        pi=tuple(model.states),
        c=tuple(model.inputs),
        jet_order=1,
    )
    reduced, log = (None, ())
    if model.reduction is not None:
        reduced, log = _reduce(model, full, names)
    base = _min_norm_base(model, general, reduced) if _free_inputs(model, reduced) else None
    return RegulatorEquations(
        model=model,
        full_rows=full,
        full_row_names=tuple(names),
        general=general,
        reduced=reduced,
        steps_log=log,
        min_norm=_min_norm(model, base) if base is not None else None,
        min_norm_base=base,
    )


def _min_norm_base(model: Model, general: Formulation, reduced: Formulation | None) -> Formulation:
    """The formulation the least-norm equations are built on: the reduced one where it leaves the
    free inputs and every state and input it eliminates is a function of w and mu alone (those add
    a constant to the norm, so the least-norm member is the same, and its equations are fewer: no
    multiplier for an eliminated row), and its rows hold at most L_s of the unknowns (the
    stationarity rows take L_s of the rows' derivatives); the general one otherwise."""
    if reduced is None or len(reduced.rows) >= len(reduced.sigma):
        return general
    jets = {jet_symbol(x, k) for x in reduced.sigma for k in range(3)}
    pinned = [e for x, e in zip((*model.states, *model.inputs), (*reduced.pi, *reduced.c)) if x not in reduced.sigma]
    if any(sp.sympify(e).free_symbols & jets for e in pinned):
        return general
    if any(jet_symbol(x, 2) in sp.sympify(r).free_symbols for r in reduced.rows for x in reduced.sigma):
        return general
    return reduced


def _free_inputs(model: Model, reduced: Formulation | None) -> bool:
    """Whether the default formulation leaves a family of free inputs (more inputs than outputs, not
    pinned by a reduction: the helicopter's reduction pins its yaw, so its square reduced rows are
    what every solver solves and no min_norm formulation is derived)."""
    if model.m <= model.p:
        return False
    return reduced is None or len(reduced.rows) < len(reduced.sigma)


def multiplier_symbol(row: str) -> sp.Symbol:
    """The multiplier function of a general row in the min_norm formulation: nu_<row>."""
    return sp.Symbol(f"nu_{row}", real=True)


def _min_norm(model: Model, base: Formulation) -> Formulation:
    """The least-norm member's equations (the module docstring) on ``base`` (the general
    formulation, or a reduced one whose eliminated states and inputs are functions of w alone,
    :func:`_min_norm_base`): its rows and one stationarity row per unknown z, with a multiplier
    nu_k per row: W_z z - sum_k nu_k dF_k/dz + L_s(sum_k nu_k dF_k/dLs_z) (mean(a L_s b) =
    -mean(b L_s a) on an orbit; on the general rows the last term is L_s nu_{dot_z})."""
    nus = tuple(multiplier_symbol(r) for r in base.row_names)
    taken = {str(z) for z in (*model.states, *model.inputs, *model.exo_states, *model.exo_params, *model.params)}
    clash = sorted(taken & {str(n) for n in nus})
    if clash:
        raise ModelError(
            model.path, ", ".join(clash), "is the name of a multiplier of the least-norm equations: rename it"
        )
    weights = {z: model.input_weights.get(z, 1.0) for z in base.sigma}
    weights = {z: sp.Integer(1) if v == 1.0 else sp.Float(v, 17) for z, v in weights.items()}
    sigma = base.sigma + nus
    s_map = dict(zip(model.exo_states, model.s))
    stationarity = []
    for z in base.sigma:
        row = weights[z] * z - sum((nu * sp.diff(F, z) for nu, F in zip(nus, base.rows)), sp.Integer(0))
        along = sum((nu * sp.diff(F, jet_symbol(z, 1)) for nu, F in zip(nus, base.rows)), sp.Integer(0))
        row += lie(along, sigma, s_map)  # on the general rows: L_s nu_{dot_z} for a state z
        stationarity.append(row)
    rows = base.rows + tuple(stationarity)
    free = set().union(*(sp.sympify(r).free_symbols for r in rows))
    return Formulation(
        name="min_norm",
        sigma=sigma,
        sigma_names=base.sigma_names + tuple(str(n) for n in nus),
        d1=tuple(jet_symbol(x, 1) for x in sigma),
        d2=tuple(jet_symbol(x, 2) for x in sigma),
        rows=rows,
        row_names=base.row_names + tuple(f"opt_{z}" for z in base.sigma),
        pi=base.pi,
        c=base.c,
        jet_order=max((k for x in sigma for k in range(3) if jet_symbol(x, k) in free), default=0),
    )


def _reference_point(model: Model, sigma) -> dict:
    point = {p: v for p, v in model.params.items()}
    point.update(model.mu_mid())
    for x in sigma:
        for k in range(3):
            point[jet_symbol(x, k)] = 0.0
    for wi in model.exo_states:
        point[wi] = 0.0
    return point


def _random_point(model: Model, sigma, rng: random.Random) -> dict:
    point = {p: v for p, v in model.params.items()}
    for k, (lo, hi) in model.exo_params.items():
        point[k] = rng.uniform(lo, hi)
    for x in sigma:
        for k in range(3):
            point[jet_symbol(x, k)] = rng.uniform(-0.2, 0.2)
    for wi in model.exo_states:
        point[wi] = rng.uniform(-1, 1)
    return point


def _numeric(expr, point) -> complex:
    return complex(sp.sympify(expr).xreplace({k: sp.Float(v, 30) for k, v in point.items()}).evalf(30))


def _reduce(model: Model, full, names):
    red = model.reduction
    assert red is not None  # called for a model with a reduction
    path = model.path
    sigma = tuple(red.unknowns)
    s_map = dict(zip(model.exo_states, model.s))
    allowed = set(model.exo_states) | set(model.exo_params) | set(model.params)
    allowed |= {jet_symbol(x, k) for x in sigma for k in range(3)}
    unknown_vars = (set(model.states) | set(model.inputs)) - set(sigma)
    known: dict = {}  # eliminated state/input -> expression in the jet of sigma
    jet_solutions: dict = {}  # Ls2_x -> F
    normal_rows: list = []
    used: set = set()
    log = []
    rng = random.Random(0)

    def substitute(expr):
        rep = {}
        for x, e in known.items():
            rep[x] = e
            if x in model.states:
                rep[jet_symbol(x, 1)] = lie(e, sigma, s_map)
        return sp.sympify(expr).xreplace(rep).xreplace(jet_solutions)

    def undetermined(expr):
        out = []
        for z in sorted(expr.free_symbols - allowed, key=str):
            out.append(str(z))
        return out

    for i, step in enumerate(red.steps):
        where = f"reduction.steps[{i}]"
        if isinstance(step, Pin):
            if step.var in known or step.var in sigma:
                raise ModelError(path, where, f"{step.var} is already determined")
            value = sp.sympify(step.value)
            if value.free_symbols - allowed:
                raise ModelError(path, where, f"Pin value of {step.var} uses {undetermined(value)}")
            known[step.var] = value
            log.append((f"pin {step.var} = {value}", {step.var: value}))
            continue

        targets = []
        for u in step.unknowns:
            t = sp.Symbol(u, real=True) if isinstance(u, str) else u
            if isinstance(u, str) and t not in allowed:
                t = next((x for x in unknown_vars if str(x) == u), t)
            if t in known or t in jet_solutions:
                raise ModelError(path, where, f"{t} is already determined by an earlier step")
            if t not in unknown_vars and not (t in allowed and str(t).startswith("Ls2_")):
                raise ModelError(path, where, f"{t} is neither an eliminable state/input nor a jet Ls2_<unknown>")
            targets.append(t)
        for r in step.rows:
            if r in used:
                raise ModelError(path, where, f"row {r} is already used by an earlier step")
        exprs = [substitute(full[names.index(r)]) for r in step.rows]
        tset = set(targets)
        for r, e in zip(step.rows, exprs):
            bad = [z for z in undetermined(e) if z not in {str(t) for t in tset}]
            if bad:
                raise ModelError(
                    path, where, f"row {r} still depends on {', '.join(bad)}, which no earlier step determines"
                )
        present = set().union(*(e.free_symbols for e in exprs))
        for t in targets:
            if t not in present:
                raise ModelError(path, where, f"does not solve for {t}: rows {', '.join(step.rows)} do not contain it")
        sols = _solve(exprs, targets, path, where)
        sol = _pick(sols, targets, step.near, model, sigma, path, where)
        sol = {t: _tidy(e) for t, e in sol.items()}
        _verify(step.rows, exprs, targets, sol, model, sigma, rng, path, where)
        used.update(step.rows)
        if all(t in unknown_vars for t in targets):
            known.update(sol)
        elif all(t not in unknown_vars for t in targets):
            for t in targets:
                normal_rows.append(t - sol[t])
            jet_solutions.update(sol)
        else:
            raise ModelError(path, where, "cannot mix states/inputs and jets in one step")
        log.append((f"solve {', '.join(step.rows)} for {', '.join(map(str, targets))}", sol))

    leftover = [(r, substitute(full[names.index(r)])) for r in names if r not in used]
    for r, e in leftover:
        bad = undetermined(e)
        if bad:
            raise ModelError(path, "reduction", f"row {r} still depends on {', '.join(bad)}, which no step determines")
    for x in sorted(unknown_vars, key=str):
        if x not in known:
            raise ModelError(path, "reduction", f"{x} is neither an unknown nor determined by a step")
    rows = tuple(normal_rows + [e for _, e in leftover])
    free = set().union(*(e.free_symbols for e in rows))
    order = max((k for x in sigma for k in range(3) if jet_symbol(x, k) in free), default=0)
    pi = tuple(x if x in sigma else known[x] for x in model.states)
    c = tuple(u if u in sigma else known[u] for u in model.inputs)
    formulation = Formulation(
        name="reduced",
        sigma=sigma,
        sigma_names=tuple(sigma_name(x, model) for x in sigma),
        d1=tuple(jet_symbol(x, 1) for x in sigma),
        d2=tuple(jet_symbol(x, 2) for x in sigma),
        rows=rows,
        row_names=tuple(f"F{k + 1}" for k in range(len(rows))),
        pi=pi,
        c=c,
        jet_order=order,
    )
    return formulation, tuple(log)


def _verify(rows, exprs, targets, sol, model, sigma, rng, path, where, needed=3):
    """The chosen solution zeroes its rows at random real points (guards against lost branches)."""
    checked = 0
    for _ in range(40):
        pt = _random_point(model, sigma, rng)
        vals = {t: _numeric(sol[t], pt) for t in targets}
        if any(not math.isfinite(abs(v)) or abs(v.imag) > 1e-12 * (1 + abs(v)) for v in vals.values()):
            continue  # outside the model's real domain (e.g. a negative thrust under a 3/2 power)
        pt.update({t: v.real for t, v in vals.items()})
        errs = [_numeric(e, pt) for e in exprs]
        if any(abs(e.imag) > 1e-9 for e in errs):
            continue
        scale = 1 + max(abs(v) for v in vals.values())
        for r, e in zip(rows, errs):
            if abs(e) > 1e-12 * scale:
                raise ModelError(
                    path,
                    where,
                    f"the solution for {targets} does not satisfy row {r} (residual {abs(e):.3g} at a random point)",
                )
        checked += 1
        if checked == needed:
            return
    raise ModelError(path, where, f"could not verify the solution for {targets}: no real test point found")


def _solve(exprs, targets, path, where):
    """All solutions of ``exprs = 0`` for ``targets``, as dicts.

    Targets that occur only as sin(t) and cos(t) are replaced by unknowns S_t, C_t
    on the unit circle; where the rows are then linear in a set of monomials of
    the unknowns (as the force rows of a rigid body are: T sin a, T cos a, ...),
    those are solved for linearly first and the small monomial system after that.
    This is much faster than handing sympy the trigonometric system, and gives
    t = atan2(S_t, C_t) on the branch the unknowns select.
    """
    try:
        sols = _solve_linear(exprs, targets)
        if sols is None:
            sols = _solve_by_monomials(exprs, targets)
        if sols is None:
            sols = sp.solve(exprs, targets, dict=True, simplify=False, check=False)
    except NotImplementedError as exc:
        raise ModelError(path, where, f"sympy cannot solve for {targets}: {exc}") from None
    sols = [s for s in sols if all(t in s for t in targets)]
    if not sols:
        raise ModelError(path, where, f"does not solve for {', '.join(map(str, targets))}: sympy finds no solution")
    return sols


def _solve_linear(exprs, targets):
    """Rows affine in the targets: one LU solve, no simplification (None if not affine)."""
    A = sp.Matrix(exprs).jacobian(targets)
    if A.free_symbols & set(targets):
        return None
    b = sp.Matrix(exprs).xreplace({t: 0 for t in targets})
    probe = {z: 0.3 + 0.1 * k for k, z in enumerate(sorted(A.free_symbols, key=str))}
    if abs(complex(A.xreplace(probe).evalf().det())) < 1e-12:
        return None
    x = A.LUsolve(-b)
    return [dict(zip(targets, x))]


def _solve_by_monomials(exprs, targets):
    trig = {}
    rep = {}
    for t in targets:
        S, C = sp.Symbol(f"_S_{t}", real=True), sp.Symbol(f"_C_{t}", real=True)
        has = any(e.has(sp.sin(t)) or e.has(sp.cos(t)) for e in exprs)
        if has:
            trig[t] = (S, C)
            rep[sp.sin(t)], rep[sp.cos(t)] = S, C
    gens = [t for t in targets if t not in trig] + [z for sc in trig.values() for z in sc]
    polys = []
    for e in exprs:
        e2 = sp.expand(e.xreplace(rep))
        if any(t in e2.free_symbols for t in trig):
            return None  # a target also occurs outside sin/cos
        try:
            polys.append(sp.Poly(e2, *gens))
        except sp.PolynomialError:
            return None
    monos = sorted({mo for p in polys for mo in p.monoms() if any(mo)}, key=lambda mo: (-sum(mo), mo))
    if not trig or len(monos) < len(exprs):
        return None  # nothing trigonometric (sympy's linear solver does that) or too few monomials
    # Solve linearly for as many monomials as there are rows, products first; the
    # rest (single unknowns) stay as unknowns of the small system.
    A_full = sp.zeros(len(exprs), len(monos))
    b = sp.zeros(len(exprs), 1)
    for i, p in enumerate(polys):
        for mo, coeff in p.terms():
            if any(mo):
                A_full[i, monos.index(mo)] = coeff
            else:
                b[i] = -coeff
    rng = random.Random(1)
    probe = [{z: rng.uniform(0.1, 0.9) for z in A_full.free_symbols | b.free_symbols} for _ in range(3)]
    chosen = None
    for combo in itertools.combinations(range(len(monos)), len(exprs)):
        A = A_full[:, list(combo)]
        if all(abs(complex(A.xreplace(pt).det())) > 1e-9 for pt in probe):
            chosen = combo
            break
    if chosen is None:
        return None
    free = [k for k in range(len(monos)) if k not in chosen]
    mono_expr = [sp.Mul(*[g**k for g, k in zip(gens, mo)]) for mo in monos]
    A = A_full[:, list(chosen)]
    rhs = b - A_full[:, free] * sp.Matrix([mono_expr[k] for k in free]) if free else b
    values = [_drop_numeric_zeros(sp.expand(v), gens, probe) for v in A.LUsolve(rhs)]
    system = [mono_expr[k] - v for k, v in zip(chosen, values)]
    system += [S**2 + C**2 - 1 for S, C in trig.values()]
    small = sp.solve(system, gens, dict=True, simplify=False, check=False)
    out = []
    for sol in small:
        if not all(g in sol for g in gens):
            continue
        res = {}
        for t in targets:
            if t in trig:
                S, C = trig[t]
                res[t] = sp.atan2(sol[S], sol[C])
            else:
                res[t] = sol[t]
        out.append(res)
    return out


def _pick(sols, targets, near, model, sigma, path, where):
    if len(sols) == 1 and not near:
        return sols[0]
    if not near:
        raise ModelError(path, where, f"{len(sols)} solutions for {targets}; say which with near={{...}}")
    near = {(sp.Symbol(k, real=True) if isinstance(k, str) else k): float(v) for k, v in near.items()}
    ref = _reference_point(model, sigma)
    best, best_d = None, math.inf
    for sol in sols:
        d = 0.0
        for t in targets:
            v = _numeric(sol[t], ref)
            if abs(v.imag) > 1e-9 or not math.isfinite(v.real):
                d = math.inf
                break
            if t in near:
                d += (v.real - near[t]) ** 2
        if d < best_d:
            best, best_d = sol, d
    if best is None:
        raise ModelError(path, where, f"no real solution for {targets} at the reference point")
    return best


def _tidy(expr, max_ops: int = 60):
    """sympy.simplify, but only for small expressions, where it is cheap and pays."""
    if sp.count_ops(expr) > max_ops:
        return expr
    simpler = sp.simplify(expr)
    return simpler if sp.count_ops(simpler) < sp.count_ops(expr) else expr


def _drop_numeric_zeros(expr, gens, probe):
    """Collect ``expr`` in ``gens`` and drop coefficients that vanish at every probe
    point (identically zero trigonometric combinations that sympy leaves unsimplified)."""
    poly = sp.Poly(expr, *gens)
    out = sp.Integer(0)
    for mo, coeff in poly.terms():
        coeff = sp.together(coeff)
        if all(abs(complex(sp.N(coeff.xreplace(pt)))) < 1e-12 for pt in probe):
            continue
        out += coeff * sp.Mul(*[g**k for g, k in zip(gens, mo)])
    return out
