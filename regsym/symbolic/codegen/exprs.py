"""What every printer needs: the numbered functions to generate, with CSE applied once.

A :class:`GenFunction` is a named map from named vector arguments to named
vector outputs, as sympy expressions with the plant parameters substituted by
their values. :func:`functions_for` lists the model's functions in a fixed
order; every printer (torch, CasADi, Markdown) walks the same list, so the
generated artefacts agree by construction of their input.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..derive import RegulatorEquations


class UnsupportedExpression(ValueError):
    """A sympy construct that a printer has no rule for (e.g. Piecewise)."""


@dataclass(frozen=True)
class GenFunction:
    name: str
    doc: str
    args: tuple  # ((arg_name, (symbols...)), ...)
    outputs: tuple  # ((out_name, (exprs...)), ...)

    def cse(self):
        """(replacements, outputs-as-lists) from one canonical sympy CSE over all outputs."""
        flat = [e for _, exprs in self.outputs for e in exprs]
        symbols = sp.numbered_symbols("_t")
        reps, reduced = sp.cse(flat, symbols=symbols, order="canonical")
        reduced = list(reduced)  # a list already (sympy's stubs also allow a set)
        out, k = [], 0
        for name, exprs in self.outputs:
            out.append((name, reduced[k : k + len(exprs)]))
            k += len(exprs)
        return reps, out


def _numeric(model, exprs):
    values = {p: sp.Float(v, 17) for p, v in model.params.items()}
    return tuple(sp.sympify(e).xreplace(values) for e in exprs)


def _field_derivative(model):
    """(D_w s) s: the exosystem's acceleration w'' = ds/dt along its own flow."""
    s = sp.Matrix(model.s)
    return tuple(s.jacobian(sp.Matrix(model.exo_states)) * s)


def functions_for(eqs: RegulatorEquations) -> list[GenFunction]:
    """Every generated function of the equations: the exosystem field and jet, the plant's
    dynamics and output, and per formulation its residual and reconstruction."""
    m = eqs.model
    w, mu = ("w", tuple(m.exo_states)), ("mu", tuple(m.exo_params))
    x, u = ("x", tuple(m.states)), ("u", tuple(m.inputs))
    fns = [
        GenFunction("exo_field", "Exosystem field s(w, mu).", (w, mu), (("s", _numeric(m, m.s)),)),
        GenFunction(
            "exo_jet",
            "Exosystem field s(w, mu) and its derivative along the flow, (D s) s.",
            (w, mu),
            (("s", _numeric(m, m.s)), ("ds", _numeric(m, _field_derivative(m)))),
        ),
        GenFunction("dynamics", "Plant field f(x, u, w, mu).", (x, u, w, mu), (("f", _numeric(m, m.f)),)),
        GenFunction("output", "Regulation error h(x, w, mu).", (x, w, mu), (("e", _numeric(m, m.h)),)),
    ]
    for form in eqs.formulations():
        jet = (("sig", form.sigma), ("d1", form.d1), ("d2", form.d2), w, mu)
        fns.append(
            GenFunction(
                f"{form.name}_residual",
                f"Residual rows {', '.join(form.row_names)} of the {form.name} regulator equations.",
                jet,
                (("r", _numeric(m, form.rows)),),
            )
        )
        fns.append(
            GenFunction(
                f"{form.name}_reconstruct",
                f"Full steady state (pi, c) from the jet of the {form.name} unknowns.",
                jet,
                (("pi", _numeric(m, form.pi)), ("c", _numeric(m, form.c))),
            )
        )
    return fns
