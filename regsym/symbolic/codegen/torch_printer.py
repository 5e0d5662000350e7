"""Print GenFunctions as plain, batched, differentiable PyTorch source.

Every argument is a tensor ``[..., k]``; leading dimensions broadcast. Constants
are Python floats, so one source serves float32 and float64 and works with
autograd and ``torch.func``.
"""

from __future__ import annotations

import sympy as sp

from .exprs import GenFunction, UnsupportedExpression

_FUNCS = {
    sp.sin: "torch.sin",
    sp.cos: "torch.cos",
    sp.tan: "torch.tan",
    sp.exp: "torch.exp",
    sp.log: "torch.log",
    sp.tanh: "torch.tanh",
    sp.sinh: "torch.sinh",
    sp.cosh: "torch.cosh",
    sp.asin: "torch.asin",
    sp.acos: "torch.acos",
    sp.atan: "torch.atan",
    sp.Abs: "torch.abs",
    sp.sign: "torch.sign",
}


def _num(e) -> str:
    return repr(float(e))


class TorchExpr:
    """Expression printer; ``ref`` names a tensor used where a bare constant must be a tensor."""

    def __init__(self, ref: str = "_ref"):
        self.ref = ref

    def __call__(self, e) -> str:
        e = sp.sympify(e)
        if e.is_number:
            return _num(e)
        if isinstance(e, sp.Symbol):
            return str(e)
        if isinstance(e, sp.Add):
            return "(" + " + ".join(self(a) for a in e.as_ordered_terms()) + ")"
        if isinstance(e, sp.Mul):
            coeff, rest = e.as_coeff_Mul()
            factors = [self(a) for a in sp.Mul.make_args(rest)]
            body = "*".join(factors)
            if coeff == 1:
                return body
            if coeff == -1:
                return f"(-{body})"
            return f"({_num(coeff)}*{body})"
        if isinstance(e, sp.Pow):
            b, x = e.as_base_exp()
            if x == sp.Rational(1, 2):
                return f"torch.sqrt({self(b)})"
            if x == -sp.Rational(1, 2):
                return f"torch.rsqrt({self(b)})"
            if x == -1:
                return f"(1.0/{self(b)})"
            if x == 2:
                bb = self(b)
                return f"({bb}*{bb})"
            if x.is_Integer:
                return f"({self(b)}**{int(x)})"
            return f"({self(b)}**{self(x)})"
        if isinstance(e, sp.atan2):
            y, x = e.args
            return f"_atan2({self._tensor(y)}, {self._tensor(x)})"
        for fn, name in _FUNCS.items():
            if isinstance(e, fn):
                return f"{name}({self._tensor(e.args[0])})"
        raise UnsupportedExpression(f"no torch printing rule for {type(e).__name__}: {e}")

    def _tensor(self, e) -> str:
        s = self(e)
        return f"torch.as_tensor({s}, dtype={self.ref}.dtype)" if sp.sympify(e).is_number else s


def function_source(fn: GenFunction) -> str:
    """The torch source of ``fn``: batched over leading dimensions, its common subexpressions once,
    each output stacked on the last dimension."""
    pr = TorchExpr()
    argnames = [a for a, _ in fn.args]
    lines = [f"def {fn.name}({', '.join(argnames)}):", f'    """{fn.doc}"""']
    for a, syms in fn.args:
        for k, sym in enumerate(syms):
            lines.append(f"    {sym} = {a}[..., {k}]")
    lines.append(f"    _ref = _zeros({', '.join(argnames)})")
    reps, outs = fn.cse()
    for sym, e in reps:
        lines.append(f"    {sym} = {pr(e)}")
    results = []
    for name, exprs in outs:
        items = ", ".join(f"_ref + {pr(e)}" for e in exprs)
        lines.append(f"    {name} = torch.stack([{items}], dim=-1)")
        results.append(name)
    lines.append(f"    return {', '.join(results)}")
    return "\n".join(lines) + "\n"


PRELUDE = '''import torch


def _atan2(y, x):
    """atan2, continued analytically for complex arguments (used by complex-step Taylor series)."""
    if torch.is_complex(y) or torch.is_complex(x):
        z = x + 1j * y
        return -1j * torch.log(z / torch.sqrt(x * x + y * y))
    return torch.atan2(y, x)


def _zeros(*args):
    """A zero tensor of the broadcast batch shape, dtype and device of the arguments (broadcast
    here: torch.broadcast_shapes imports torch's symbolic-shape machinery, seconds, on first use)."""
    shapes = [tuple(a.shape[:-1]) for a in args]
    n = max(len(s) for s in shapes)
    shape = []
    for i in range(n):
        sizes = [s[i - n + len(s)] for s in shapes if i - n + len(s) >= 0]
        shape.append(next((d for d in sizes if d != 1), 1))
    return torch.zeros(shape, dtype=args[0].dtype, device=args[0].device)
'''


def module_source(header: str, fns: list[GenFunction], meta: dict) -> str:
    """residuals_torch.py: the header, the prelude, META and every function."""
    parts = [header, PRELUDE, f"META = {meta!r}\n"]
    parts += [function_source(fn) for fn in fns]
    return "\n\n".join(parts)
