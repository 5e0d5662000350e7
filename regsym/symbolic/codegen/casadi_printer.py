"""Build CasADi Functions from GenFunctions (serialized and as C by CasADi's generator)."""

from __future__ import annotations

import casadi as ca
import sympy as sp

from .exprs import GenFunction, UnsupportedExpression

_FUNCS = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.tanh: ca.tanh,
    sp.sinh: ca.sinh,
    sp.cosh: ca.cosh,
    sp.asin: ca.asin,
    sp.acos: ca.acos,
    sp.atan: ca.atan,
    sp.Abs: ca.fabs,
    sp.sign: ca.sign,
}


class CasadiExpr:
    """sympy -> CasADi SX, memoized on sympy nodes (shared subtrees convert once)."""

    def __init__(self, env: dict):
        self.env = dict(env)
        self.memo: dict = {}

    def __call__(self, e):
        e = sp.sympify(e)
        if e in self.memo:
            return self.memo[e]
        out = self._convert(e)
        self.memo[e] = out
        return out

    def _convert(self, e):
        if e.is_number:
            return ca.SX(float(e))
        if isinstance(e, sp.Symbol):
            return self.env[e]
        if isinstance(e, sp.Add):
            first, *rest = e.as_ordered_terms()  # an Add has two terms or more
            acc = self(first)
            for a in rest:
                acc = acc + self(a)
            return acc
        if isinstance(e, sp.Mul):
            first, *rest = e.as_ordered_factors()  # a Mul has two factors or more
            acc = self(first)
            for a in rest:
                acc = acc * self(a)
            return acc
        if isinstance(e, sp.Pow):
            b, x = e.as_base_exp()
            if x == sp.Rational(1, 2):
                return ca.sqrt(self(b))
            if x == -1:
                return 1.0 / self(b)
            if x.is_Integer and x > 0:
                return ca.constpow(self(b), int(x))
            return ca.power(self(b), self(x))
        if isinstance(e, sp.atan2):
            return ca.atan2(self(e.args[0]), self(e.args[1]))
        for fn, op in _FUNCS.items():
            if isinstance(e, fn):
                return op(self(e.args[0]))
        raise UnsupportedExpression(f"no CasADi rule for {type(e).__name__}: {e}")


def build_function(fn: GenFunction) -> ca.Function:
    """The CasADi SX Function of ``fn``: one vector input per argument, its common subexpressions
    once, one output per output (empty ones 0 x 1)."""
    env, inputs = {}, []
    for name, syms in fn.args:
        v = ca.SX.sym(name, len(syms))
        inputs.append(v)
        for k, sym in enumerate(syms):
            env[sym] = v[k]
    conv = CasadiExpr(env)
    reps, outs = fn.cse()
    for sym, e in reps:
        conv.env[sym] = conv(e)
    outputs = [ca.vertcat(*[conv(e) for e in exprs]) if exprs else ca.SX(0, 1) for _, exprs in outs]
    return ca.Function(fn.name, inputs, outputs, [a for a, _ in fn.args], [o for o, _ in fn.outputs])


def c_source(functions: list[ca.Function], name: str) -> str:
    """C source for all functions, from CasADi's code generator (returned as text)."""
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    return gen.dump()
