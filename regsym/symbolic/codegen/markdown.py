"""equations.md: the derived equations in readable LaTeX, with a table of every symbol."""

from __future__ import annotations

import re

import sympy as sp

from ..derive import Formulation, RegulatorEquations, jet_symbol, next_symbol
from ..model import sigma_name

_BIG = 400  # expressions above this many operations are shown through common subexpressions


def _latex_names(eqs: RegulatorEquations) -> dict:
    """LaTeX for each symbol: states as pi_x, inputs as c_u, jets as L_s pi_x."""
    m = eqs.model
    names = {}
    greek = set(
        "alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi pi rho sigma "
        "tau upsilon phi chi psi omega Omega".split()
    )

    def tex(name):
        head, _, sub = name.partition("_")
        head = "\\" + head if head in greek else head
        if sub:
            sub = "\\" + sub if sub in greek else sub.replace("_", ",")
            return f"{head}_{{{sub}}}"
        return head

    for x in list(m.states) + list(m.inputs):
        sn = sigma_name(x, m)
        kind, _, base = sn.partition("_")
        core = f"\\pi_{{{tex(base)}}}" if kind == "pi" else f"c_{{{base}}}"
        names[x] = core
        names[jet_symbol(x, 1)] = f"\\mathcal{{L}}_s {core}"
        names[jet_symbol(x, 2)] = f"\\mathcal{{L}}_s^2 {core}"
        names[next_symbol(x)] = f"{core}^{{+}}"
    for x in list(m.exo_states) + list(m.exo_params) + list(m.params):
        names[x] = tex(str(x))
    if eqs.min_norm is not None and eqs.min_norm_base is not None:  # the multipliers nu_<row>
        base = eqs.min_norm_base
        for x, row in zip(eqs.min_norm.sigma[len(base.sigma) :], base.row_names):
            label = row.replace("_", "\\_")
            core = f"\\nu_{{\\mathrm{{{label}}}}}"
            names[x] = core
            names[jet_symbol(x, 1)] = f"\\mathcal{{L}}_s {core}"
    return names


def _tex(e, names) -> str:
    return sp.latex(e, symbol_names=names)


def _equation_block(lhs: str, e, names, sym_prefix: str) -> list[str]:
    if sp.count_ops(e) <= _BIG:
        return [f"$$ {lhs} = {_tex(e, names)} $$", ""]
    reps, (red,) = sp.cse([e], symbols=sp.numbered_symbols(f"{sym_prefix}_"), order="canonical")
    local = dict(names)
    for s, _ in reps:
        idx = str(s).split("_")[-1]
        head, num = sym_prefix[0], sym_prefix[1:]
        local[s] = f"{head}_{{{num},{idx}}}" if num else f"{head}_{{{idx}}}"
    out = [f"With the common subexpressions ${sym_prefix[0]}$ below, $ {lhs} = {_tex(red, local)} $", ""]
    for s, sub in reps:
        out.append(f"- $ {local[s]} = {_tex(sub, local)} $")
    out.append("")
    return out


def _formulation(form: Formulation, names, letter: str) -> list[str]:
    out = [f"## {form.name.capitalize()} formulation", ""]
    out.append(
        "Unknown functions: " + ", ".join(f"${names[x]}$ (`{n}`)" for x, n in zip(form.sigma, form.sigma_names)) + "."
    )
    out.append("")
    out.append("### Residual rows (each must vanish)")
    out.append("")
    for k, (rn, e) in enumerate(zip(form.row_names, form.rows)):
        out.append(f"**{rn}**")
        out.append("")
        out += _equation_block(f"r_{{\\mathrm{{{rn}}}}}", e, names, f"{letter}{k + 1}")
    return out


def equations_markdown(eqs: RegulatorEquations, header: str) -> str:
    """equations.md: the exosystem, for a reduced formulation its elimination steps, reconstruction
    and rows, the general formulation, and a table of the symbols, in LaTeX."""
    m = eqs.model
    names = _latex_names(eqs)
    out = [f"# Regulator equations of `{m.name}`", "", header, ""]
    out.append(
        "Unknowns are functions of the exosystem state $w$ and parameters $\\mu$; "
        "$\\mathcal{L}_s$ is the Lie derivative along the exosystem field $s$. "
        "Every residual below is derived by sympy from the model file."
    )
    if m.time == "discrete":
        out.append("")
        out.append(
            "**Discrete time**: the plant is $x^+ = f(x, u, w)$ and the exosystem $w^+ = s(w, \\mu)$; "
            "$\\pi_x^{+}$ stands for $\\pi_x(s(w))$, the steady state one step ahead (the rows "
            "$\\pi(s(w)) = f(\\pi(w), c(w), w)$, $0 = h(\\pi(w), w)$)."
        )
    out.append("")
    out.append("## Exosystem")
    out.append("")
    for wi, si in zip(m.exo_states, m.s):
        lhs = f"{names[wi]}^+" if m.time == "discrete" else f"\\dot {names[wi]}"
        out.append(f"$$ {lhs} = {_tex(si, names)} $$")
    out.append("")
    red = eqs.reduced
    if red is not None:
        out.append("## Elimination steps")
        out.append("")
        for desc, _ in eqs.steps_log:
            out.append(f"- {desc}")
        out.append("")
        out.append("## Reconstruction of the steady state")
        out.append("")
        for x, e in zip(m.states, red.pi):
            if x not in red.sigma:
                out += _equation_block(names[x], e, names, "p")
        for u, e in zip(m.inputs, red.c):
            if u not in red.sigma:
                out += _equation_block(names[u], e, names, "q")
        out += _formulation(red, names, "a")
    out += (
        _formulation(eqs.general, names, "b")
        if red is None
        else [
            "## General formulation",
            "",
            "Rows $\\mathcal{L}_s \\pi_x - f_x(\\pi, c, w)$ for every state $x$ and $h_k(\\pi, w)$ for "
            "every error component, with every state and input unknown (generated as `general_residual`).",
            "",
        ]
    )
    if eqs.min_norm is not None:
        weights = ", ".join(f"$W_{{{names[u]}}} = {v:g}$" for u, v in m.input_weights.items())
        weights = (
            f"the model's `input_weights` {weights}, every other weight 1" if weights else "every weight $W_z = 1$"
        )
        on_reduced = eqs.min_norm_base is not None and eqs.min_norm_base.name == "reduced"
        out += [
            "## Least-norm member (min_norm formulation)",
            "",
            f"The plant has {m.m} inputs for {m.p} output(s): the general rows leave a family of steady states. "
            "The member of least weighted mean square on each orbit, "
            "$\\min \\tfrac12 \\overline{\\sum_z W_z z^2}$ subject to the general rows, satisfies the general "
            "rows and the stationarity rows $W_z z - \\sum_k \\nu_k \\partial r_k / \\partial z + "
            "\\mathcal{L}_s \\nu_{\\dot z} = 0$ (the last term for states), with a multiplier function $\\nu_k$ per "
            f"general row; {weights}. Generated as `min_norm_residual`.",
            "",
        ]
        if on_reduced:  # the reduction's eliminated states and inputs are functions of w alone
            out[-2] = (
                f"The plant has {m.m} inputs for {m.p} output(s): the reduced rows leave a family of steady states. "
                "The reduction eliminates states and inputs that are functions of $w$ alone, so they add a "
                "constant to the norm: the member of least weighted mean square on each orbit, "
                "$\\min \\tfrac12 \\overline{\\sum_z W_z z^2}$ subject to the reduced rows $F_k$ over their "
                "unknowns $z$, is the general rows' least-norm member. It satisfies the reduced rows and the "
                "stationarity rows $W_z z - \\sum_k \\nu_k \\partial F_k / \\partial z + \\mathcal{L}_s "
                "(\\sum_k \\nu_k \\partial F_k / \\partial \\mathcal{L}_s z) = 0$, with a multiplier function "
                f"$\\nu_k$ per reduced row; {weights}. Generated as `min_norm_residual`."
            )
        out += _formulation(eqs.min_norm, names, "c")
    out.append("## Symbols")
    out.append("")
    out.append("| symbol | name in code | meaning |")
    out.append("|---|---|---|")
    used = set()
    for f in eqs.formulations():
        for e in list(f.rows) + list(f.pi) + list(f.c):
            used |= sp.sympify(e).free_symbols
    used |= set(m.exo_states) | set(m.exo_params)
    for x in sorted(used, key=lambda z: (z not in m.exo_states, str(z))):
        if x not in names:
            continue
        if x in m.params:
            meaning = f"plant parameter = {m.params[x]:g}"
        elif x in m.exo_params:
            lo, hi = m.exo_params[x]
            meaning = f"exosystem parameter in [{lo:g}, {hi:g}]"
        elif x in m.exo_states:
            meaning = "exosystem state"
        elif str(x).startswith("Ls2_"):
            meaning = "second Lie derivative along s of the unknown"
        elif str(x).startswith("Ls_"):
            meaning = "Lie derivative along s of the unknown"
        elif str(x).startswith("Nx_"):
            meaning = "the unknown one step ahead, at s(w)"
        elif str(x).startswith("nu_"):
            meaning = "multiplier of a general row (least-norm member)"
        else:
            meaning = "steady-state value (unknown function of w, mu)"
        out.append(f"| ${names[x]}$ | `{x}` | {meaning} |")
    out.append("| $a_{k,j}$, $b_{k,j}$, $p_j$, $q_j$ | | common subexpressions, defined where used |")
    out.append("")
    text = "\n".join(out)
    return re.sub(r"[ \t]+\n", "\n", text)
