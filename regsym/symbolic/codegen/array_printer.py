"""Print GenFunctions as plain, batched array source: PyTorch (``residuals_torch.py``, differentiable,
what the trainer and the solvers run) and NumPy (``residuals_numpy.py``, what evaluating a trained
network needs without importing torch).

Every argument is an array ``[..., k]``; leading dimensions broadcast. Constants
are Python floats, so one source serves float32 and float64 and, in torch, works with
autograd and ``torch.func``. Both dialects print the same expressions in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .exprs import GenFunction, UnsupportedExpression


@dataclass(frozen=True)
class Dialect:
    """How one array library spells what the printer writes."""

    name: str  # the library, in error messages
    lib: str  # the module prefix: "torch", "np"
    funcs: dict  # sympy function -> the library's function
    rsqrt: str  # 1/sqrt(x), formatted with {x}
    constant: str  # a constant as an array of the reference's dtype, formatted with {value} and {ref}
    stack: str  # the outputs stacked on the last dimension, formatted with {items}
    prelude: str  # the imports and helpers (_atan2, _zeros) the functions call


_TORCH_FUNCS = {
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


_NUMPY_NAMES = {"asin": "arcsin", "acos": "arccos", "atan": "arctan"}
_NUMPY_FUNCS = {fn: "np." + _NUMPY_NAMES.get(name[6:], name[6:]) for fn, name in _TORCH_FUNCS.items()}  # less "torch."


class ArrayExpr:
    """Expression printer in a :class:`Dialect`; ``ref`` names an array used where a bare constant
    must be an array."""

    def __init__(self, dialect: Dialect, ref: str = "_ref"):
        self.dialect = dialect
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
                return f"{self.dialect.lib}.sqrt({self(b)})"
            if x == -sp.Rational(1, 2):
                return self.dialect.rsqrt.format(x=self(b))
            if x == -1:
                return f"(1.0/{self._operand(b)})"
            if x == 2:
                bb = self._operand(b)
                return f"({bb}*{bb})"
            if x.is_Integer:
                return f"({self._operand(b)}**{int(x)})"
            return f"({self._operand(b)}**{self._operand(x)})"
        if isinstance(e, sp.atan2):
            y, x = e.args
            return f"_atan2({self._tensor(y)}, {self._tensor(x)})"
        for fn, name in self.dialect.funcs.items():
            if isinstance(e, fn):
                return f"{name}({self._tensor(e.args[0])})"
        raise UnsupportedExpression(f"no {self.dialect.name} printing rule for {type(e).__name__}: {e}")

    def _operand(self, e) -> str:
        """``e`` printed as an operand of ** or /: parenthesised where its own printing is not one
        whole term (a product printed bare, x*y; a power; a negative number, -2.0): (x*y)**1.5 is
        not x*y**1.5, nor 2**(y*z) 2**y*z."""
        e = sp.sympify(e)
        s = self(e)
        bare = isinstance(e, (sp.Mul, sp.Pow)) or (e.is_number and e.is_negative)
        return f"({s})" if bare and not (s.startswith("(") and s.endswith(")") and _balanced(s[1:-1])) else s

    def _tensor(self, e) -> str:
        s = self(e)
        return self.dialect.constant.format(value=s, ref=self.ref) if sp.sympify(e).is_number else s


def _balanced(s: str) -> bool:
    """Whether every parenthesis of ``s`` closes within it (so that "(" + s + ")" is one group)."""
    depth = 0
    for ch in s:
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth < 0:
            return False
    return depth == 0


def function_source(fn: GenFunction, dialect: Dialect) -> str:
    """The source of ``fn`` in ``dialect``: batched over leading dimensions, its common
    subexpressions once, each output stacked on the last dimension."""
    pr = ArrayExpr(dialect)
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
        lines.append(f"    {name} = " + dialect.stack.format(items=items))
        results.append(name)
    lines.append(f"    return {', '.join(results)}")
    return "\n".join(lines) + "\n"


TORCH_PRELUDE = '''import torch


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


NUMPY_PRELUDE = '''import numpy as np


def _atan2(y, x):
    """atan2, continued analytically for complex arguments (as the torch module's)."""
    if np.iscomplexobj(y) or np.iscomplexobj(x):
        z = x + 1j * y
        return -1j * np.log(z / np.sqrt(x * x + y * y))
    return np.arctan2(y, x)


def _zeros(*args):
    """A zero array of the broadcast batch shape and the dtype of the first argument."""
    shape = np.broadcast_shapes(*(np.shape(a)[:-1] for a in args))
    return np.zeros(shape, dtype=np.asarray(args[0]).dtype)
'''

TORCH = Dialect(
    name="torch",
    lib="torch",
    funcs=_TORCH_FUNCS,
    rsqrt="torch.rsqrt({x})",
    constant="torch.as_tensor({value}, dtype={ref}.dtype)",
    stack="torch.stack([{items}], dim=-1)",
    prelude=TORCH_PRELUDE,
)
NUMPY = Dialect(
    name="numpy",
    lib="np",
    funcs=_NUMPY_FUNCS,
    rsqrt="(1.0/np.sqrt({x}))",
    constant="np.asarray({value}, dtype={ref}.dtype)",
    stack="np.stack([{items}], axis=-1)",
    prelude=NUMPY_PRELUDE,
)


def module_source(header: str, fns: list[GenFunction], meta: dict, dialect: Dialect) -> str:
    """residuals_torch.py or residuals_numpy.py: the header, the dialect's prelude, META and every
    function."""
    parts = [header, dialect.prelude, f"META = {meta!r}\n"]
    parts += [function_source(fn, dialect) for fn in fns]
    return "\n\n".join(parts)
