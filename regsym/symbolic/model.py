"""The Model: a plant, its exosystem and its parameters, read from a sympy file.

A model file under ``models/`` defines module-level names::

    states      = [x1, x2, ...]              # plant state symbols (n)
    inputs      = [u1, ...]                  # input symbols (m)
    exo_states  = [w1, w2]                   # exosystem state symbols: tones (pairs) and biases
    exo_params  = {Omega: (0.25, 1.5)}       # exosystem parameters and their ranges
    params      = {m: 4.9, g: 9.81}          # plant parameters and their values
    f = [...]                                # dx/dt = f(x, u, w), one entry per state
    h = [...]                                # regulation error e = h(x, w)
    s = [...]                                # dw/dt = s(w, mu), one entry per exo state
    input_bounds = {u1: (lo, hi)}            # optional; None for an open side
    exo_radius  = 6.0                        # optional: the radius of the w-domain (a list: one per tone)
    exo_bias    = {b: (lo, hi)}              # the range of each constant bias state (s = 0), if any
    family      = {m: (4.0, 6.0)}            # optional: plant parameters the regulator must serve over a range
    input_weights = {u1: 1.0, u2: 4.0}       # optional, more inputs than outputs: the least-norm member's weights
    time        = "discrete"                 # optional: f gives x+ = f(x, u, w) and s gives w+ = s(w, mu)
    reduction   = Reduction(...)             # optional: elimination steps (see regsym.symbolic.derive)

:func:`load_model` imports the file and validates it, raising :class:`ModelError`
naming the file, the item and the problem.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import sympy as sp

from ..errors import InputError, ModelError
from ..infile import regular_file
from ..paths import resolve_model_path
from .model_import import import_file, run_in_child

# names the generated code uses for its arguments, outputs and modules
RESERVED = frozenset(
    {"sig", "d1", "d2", "w", "mu", "x", "u", "r", "s", "f", "e", "pi", "c", "torch", "np", "math", "ca"}
)


@dataclass(frozen=True)
class Pin:
    """Fix a state or input of the steady state to an expression of ``w`` (e.g. psi = 0)."""

    var: sp.Symbol
    value: sp.Expr | float = sp.Integer(0)  # sympified


@dataclass(frozen=True)
class Solve:
    """Solve the named rows of the full regulator equations for the named unknowns.

    ``rows`` are row names (``dot_<state>`` for a dynamics row, ``h<k>`` for an
    error row, 1-based). ``unknowns`` are states or inputs (then eliminated), or
    jet names ``Ls2_<sigma>`` of the reduced unknowns (then the rows become the
    normal-form residuals ``Ls2_<sigma> - F``). Where sympy finds several
    solutions, ``near`` (unknown -> value) picks the one closest to it at the
    reference point (w = 0, jets = 0, exosystem parameters at mid-range).
    """

    rows: Sequence[str]
    unknowns: Sequence[sp.Symbol | str]
    near: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Reduction:
    """A reduced formulation: the unknown functions ``sigma`` and elimination steps."""

    unknowns: Sequence[sp.Symbol]
    steps: Sequence[Pin | Solve]


@dataclass(frozen=True)
class Model:
    name: str
    path: Path
    description: str
    states: tuple
    inputs: tuple
    exo_states: tuple
    exo_params: dict  # symbol -> (lo, hi)
    params: dict  # symbol -> float
    f: tuple
    h: tuple
    s: tuple
    input_bounds: dict  # symbol -> (lo | None, hi | None)
    exo_radius: float | tuple | None  # one tone: a number; several: one per tone
    reduction: Reduction | None
    error_names: tuple | None = None  # optional names of the rows of h (default e1..ep)
    reference_figures: dict | None = None  # optional published figures the report compares with
    exo_tones: tuple = ((0, 1),)  # the index pairs of each tone's states in exo_states
    exo_biases: tuple = ()  # the indices of the constant biases (s = 0)
    exo_bias: dict = field(default_factory=dict)  # bias symbol -> (lo, hi)
    # family parameter symbol -> its nominal value (params' value); each is also an entry of
    # exo_params (its range), after the exosystem's own: a column of mu in the generated code
    family: dict = field(default_factory=dict)
    # input symbol -> its weight in the least-norm member's norm (inputs not named weigh 1; only a
    # plant with more inputs than outputs, whose steady state is a family, declares it)
    input_weights: dict = field(default_factory=dict)
    # "continuous" (x' = f, w' = s) or "discrete" (x+ = f(x, u, w), w+ = s(w, mu): one step per sample)
    time: str = "continuous"

    @property
    def n(self) -> int:
        """The number of states."""
        return len(self.states)

    @property
    def m(self) -> int:
        """The number of inputs."""
        return len(self.inputs)

    @property
    def p(self) -> int:
        """The number of regulation errors (outputs h)."""
        return len(self.h)

    def file_hash(self) -> str:
        """sha256 of the model file's bytes (what generated code records it was derived from)."""
        return hashlib.sha256(self.path.read_bytes()).hexdigest()

    def mu_mid(self) -> dict:
        """Exosystem parameters at the middle of their ranges."""
        return {k: (lo + hi) / 2 for k, (lo, hi) in self.exo_params.items()}


def load_model(name_or_path: str | Path) -> Model:
    """Import and validate a model file (a name under ``models/`` or a path). The file runs in a
    child process (regsym.symbolic.model_import): a file that ends the process is a ModelError too."""
    path = resolve_model_path(name_or_path)
    try:
        path = regular_file(path, "model")
    except InputError as exc:
        raise ModelError(exc.where, exc.item, exc.problem) from None
    return run_in_child(path, _load)


def _load(path: Path) -> Model:
    return build_model(import_file(path), path)


def _mapping(mod, path, item, value, example) -> Mapping:
    if not isinstance(value, Mapping):
        raise ModelError(path, item, f"must be a dict such as {example}, not a {type(value).__name__}")
    return value


def _required(mod, path, item):
    if not hasattr(mod, item):
        raise ModelError(path, item, "is missing (required)")
    return getattr(mod, item)


def _symbol_list(mod, path, item, required=True) -> tuple:
    value = _required(mod, path, item) if required else getattr(mod, item, [])
    try:
        seq = tuple(value)
    except TypeError:
        raise ModelError(path, item, "must be a list of sympy symbols") from None
    for x in seq:
        if not isinstance(x, sp.Symbol):
            raise ModelError(path, item, f"{x!r} is not a sympy Symbol")
    if len(set(seq)) != len(seq):
        raise ModelError(path, item, "lists a symbol twice")
    return seq


def _expr_list(mod, path, item) -> tuple:
    value = _required(mod, path, item)
    if isinstance(value, sp.MatrixBase):
        value = value.flat()  # its entries row by row
    try:
        seq = tuple(sp.sympify(e) for e in value)
    except (TypeError, sp.SympifyError) as exc:
        raise ModelError(path, item, f"must be a list of sympy expressions ({exc})") from None
    return seq


# the names regsym reads from a model file (the module docstring; docs/new-model.md)
MODEL_NAMES = (
    "states",
    "inputs",
    "exo_states",
    "exo_params",
    "params",
    "f",
    "h",
    "s",
    "input_bounds",
    "exo_radius",
    "exo_bias",
    "family",
    "input_weights",
    "time",
    "reduction",
    "error_names",
    "reference_figures",
)


def _is_helper(value) -> bool:
    """Whether a module-level value is a helper a model file may define under any name: a sympy
    object (a symbol, an expression, a matrix), a non-empty list or tuple of them, a module, a
    function or a class (e.g. Pin, Reduction, Solve, or sp.Function("g"))."""
    if isinstance(value, (sp.Basic, sp.MatrixBase)) or inspect.ismodule(value) or inspect.isclass(value):
        return True
    if inspect.isroutine(value):
        return True
    if isinstance(value, (list, tuple)) and value:
        return all(isinstance(v, (sp.Basic, sp.MatrixBase)) for v in value)
    return False


def _not_declarations(path: Path, mod) -> set[str]:
    """Names the file binds by an import (all the names of a ``from M import *``), a ``for`` or
    ``with`` target: never declarations, whatever their value."""
    try:
        tree = ast.parse(path.read_bytes(), filename=str(path))
    except (SyntaxError, ValueError, OSError):
        return set()
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                if a.name == "*" and isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    src = sys.modules.get(node.module)
                    out.update(getattr(src, "__all__", None) or (dir(src) if src is not None else ()))
                else:
                    out.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, (ast.For, ast.AsyncFor)):
            out.update(n.id for n in ast.walk(node.target) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.With, ast.AsyncWith)):
            for item in node.items:
                if item.optional_vars is not None:
                    out.update(n.id for n in ast.walk(item.optional_vars) if isinstance(n, ast.Name))
    return out


def _check_names(mod, path: Path) -> None:
    """ModelError naming every public module-level name that regsym does not read and that is not
    a helper (:func:`_is_helper`): a declaration regsym would silently ignore, such as a misspelt
    ``tme = "discrete"`` or ``familly = {...}``. A leading underscore marks a helper of any kind."""
    skip = _not_declarations(path, mod)
    unknown = sorted(
        name
        for name, value in vars(mod).items()
        if not name.startswith("_") and name not in MODEL_NAMES and name not in skip and not _is_helper(value)
    )
    if unknown:
        raise ModelError(
            path,
            ", ".join(unknown),
            f"{'is not a name' if len(unknown) == 1 else 'are not names'} regsym reads from a model file "
            f"({', '.join(MODEL_NAMES)}), and would be ignored; a helper that is not a sympy object, a module, "
            f"a function or a class takes a leading underscore, e.g. _{unknown[0]} (docs/new-model.md)",
        )


EXOSYSTEM_FORM = (
    "s must be tones and constant biases: each tone two adjacent states with s = [k*w_b, -k*w_a] "
    "(k free of w and not zero, e.g. k = Omega), each bias one state with s = 0, at least one tone"
)


def _check_exosystem(path: Path, exo_states: tuple, s: tuple) -> tuple[tuple, tuple]:
    """(tones, biases): the index pairs of the tones' states and the indices of the biases, in the
    order of ``exo_states``; ModelError unless the exosystem is of that form (every solver's and
    the closed loop's): s(w) = S w with S block-diagonal, a 2 x 2 block [[0, k], [-k, 0]] per tone
    (k free of w, not zero) and a zero per constant bias."""

    def zero(e) -> bool:
        return sp.expand(e) == 0 or sp.simplify(e) == 0

    tones, biases = [], []
    i, n = 0, len(exo_states)
    while i < n:
        if zero(s[i]):
            biases.append(i)
            i += 1
            continue
        if i + 1 >= n:
            raise ModelError(
                path, f"s[{i}]", f"{s[i]} is neither a bias (0) nor the first state of a tone: {EXOSYSTEM_FORM}"
            )
        a, b = exo_states[i], exo_states[i + 1]
        k = sp.diff(s[i], b)
        if k.free_symbols & set(exo_states) or zero(k) or not zero(s[i] - k * b) or not zero(s[i + 1] + k * a):
            raise ModelError(path, "s", f"[{s[i]}, {s[i + 1]}] (for {a}, {b}) is not a tone: {EXOSYSTEM_FORM}")
        tones.append((i, i + 1))
        i += 2
    if not tones:
        raise ModelError(path, "s", f"has no tone: {EXOSYSTEM_FORM}")
    return tuple(tones), tuple(biases)


TIMES = ("continuous", "discrete")
SAMPLED_FORM = (
    "in discrete time s gives w+ = s(w, mu), one tone of two states rotated by an angle Om per step: "
    "s = [cos(Om)*w1 + sin(Om)*w2, -sin(Om)*w1 + cos(Om)*w2] (Om free of w, sin(Om) not zero)"
)


def _time(mod, path: Path) -> str:
    """The model's optional ``time``: "continuous" (the default) or "discrete"; a module bound to the
    name (``import time``) is no declaration."""
    value = getattr(mod, "time", "continuous")
    if inspect.ismodule(value):
        return "continuous"
    if value not in TIMES:
        raise ModelError(path, "time", f"{value!r} is not one of {', '.join(map(repr, TIMES))}")
    return value


def _check_sampled(path: Path, exo_states: tuple, s: tuple) -> tuple[tuple, tuple]:
    """(tones, biases) = (((0, 1),), ()) for a discrete-time exosystem that is one tone rotated by
    a fixed angle per step (SAMPLED_FORM); ModelError naming ``s`` otherwise."""
    if len(exo_states) != 2:
        raise ModelError(path, "exo_states", f"has {len(exo_states)} states: {SAMPLED_FORM} (one tone so far)")
    a, b = exo_states
    cos_, sin_ = sp.diff(s[0], a), sp.diff(s[0], b)

    def zero(e) -> bool:
        return sp.expand(e) == 0 or sp.simplify(e) == 0

    rotation = (
        not ((cos_.free_symbols | sin_.free_symbols) & set(exo_states))
        and zero(s[0] - cos_ * a - sin_ * b)
        and zero(s[1] + sin_ * a - cos_ * b)
        and zero(cos_**2 + sin_**2 - 1)
        and not zero(sin_)
    )
    if not rotation:
        raise ModelError(path, "s", f"[{s[0]}, {s[1]}] is not a rotation of ({a}, {b}): {SAMPLED_FORM}")
    return ((0, 1),), ()


def _input_weights(mod, path: Path, inputs: tuple, p: int) -> dict:
    """{input: weight} of the model's optional ``input_weights`` (the least-norm member's norm
    weighs each input's square by it; every state and unnamed input weighs 1); ModelError naming
    ``input_weights[name]`` for a name that is not an input or a weight that is not a finite positive
    number, and naming ``input_weights`` on a plant whose steady state is no family of free inputs
    (as many inputs as outputs)."""
    raw = _mapping(mod, path, "input_weights", getattr(mod, "input_weights", {}), "{u1: 1.0, u2: 4.0}")
    if raw and len(inputs) <= p:
        raise ModelError(
            path,
            "input_weights",
            f"weigh the least-norm member of a plant with more inputs than outputs; this one has {len(inputs)} "
            f"input(s) for {p} output(s), so its inputs are not free",
        )
    out = {}
    for k, v in raw.items():
        item = f"input_weights[{k}]"
        if k not in inputs:
            raise ModelError(path, item, f"{k} is not an input ({', '.join(map(str, inputs))})")
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        if not ok:
            raise ModelError(path, item, f"{v!r} is not a finite positive number")
        out[k] = float(v)
    return out


def _family(mod, path: Path, params: dict) -> dict:
    """{symbol: (lo, hi)} of the model's optional ``family``: plant parameters (declared in params,
    whose value is the nominal member) with the range the regulator must serve; ModelError naming
    ``family[name]`` for a symbol that is not a parameter, a bad range, or a nominal outside it."""
    out = {}
    for k, rng in _mapping(mod, path, "family", getattr(mod, "family", {}), "{m: (4.0, 6.0)}").items():
        item = f"family[{k}]"
        if k not in params:
            raise ModelError(path, item, f"{k} is not a plant parameter: declare it in params with its nominal value")
        lo, hi = _range(path, item, rng)
        if not lo < hi:
            raise ModelError(path, item, f"range ({lo}, {hi}) is one value: a fixed parameter belongs in params only")
        if not lo <= params[k] <= hi:
            raise ModelError(path, item, f"the nominal value {params[k]:g} (params) is outside the range ({lo}, {hi})")
        out[k] = (lo, hi)
    return out


def _exo_radius(mod, path: Path, n_tones: int):
    """exo_radius: None, a finite positive number, or (several tones) a list of one per tone."""
    radius = getattr(mod, "exo_radius", None)
    if radius is None:
        return None
    several = isinstance(radius, (list, tuple))
    if n_tones > 1 and not several:
        raise ModelError(
            path, "exo_radius", f"must be a list of {n_tones} radii, one per tone in the order of exo_states"
        )
    values = list(radius) if several else [radius]
    if len(values) != n_tones:
        raise ModelError(path, "exo_radius", f"has {len(values)} radii for {n_tones} tone(s): one per tone")
    out = []
    for v in values:
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ModelError(path, "exo_radius", f"{v!r} is not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise ModelError(path, "exo_radius", f"must be a finite positive number, got {v}")
        out.append(v)
    return tuple(out) if n_tones > 1 else out[0]  # one tone: a number, given as one or as [one]


def _bias_ranges(mod, path: Path, exo_states: tuple, biases: tuple) -> dict:
    """exo_bias: {bias state: (lo, hi)}, one range per bias state (none without biases)."""
    raw = _mapping(mod, path, "exo_bias", getattr(mod, "exo_bias", {}), "{b: (lo, hi)}")
    names = [exo_states[b] for b in biases]
    for k in raw:
        if k not in names:
            raise ModelError(
                path, "exo_bias", f"{k} is not a bias state (s = 0) of exo_states: biases are {names or 'none'}"
            )
    out = {}
    for x in names:
        if x not in raw:
            raise ModelError(path, "exo_bias", f"the bias state {x} needs its range, e.g. exo_bias = {{{x}: (lo, hi)}}")
        out[x] = _range(path, f"exo_bias[{x}]", raw[x])
    return out


def _range(path: Path, item: str, rng) -> tuple[float, float]:
    """(lo, hi) of a declared range (an exosystem parameter's, a bias's): a pair of finite numbers,
    lo <= hi; ModelError naming ``item`` otherwise."""
    try:
        lo, hi = (float(r) for r in rng)
    except (TypeError, ValueError):
        raise ModelError(path, item, "range must be a pair (lo, hi) of numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ModelError(path, item, f"range ({lo}, {hi}) is not finite")
    if not lo <= hi:
        raise ModelError(path, item, f"empty range ({lo}, {hi})")
    return lo, hi


def build_model(mod, path: Path) -> Model:
    """The Model that the module ``mod`` (the model file at ``path``) describes; ModelError naming
    the item for anything missing or inconsistent, or any public name regsym does not read."""
    _check_names(mod, path)
    states = _symbol_list(mod, path, "states")
    inputs = _symbol_list(mod, path, "inputs")
    exo_states = _symbol_list(mod, path, "exo_states")
    exo_params = dict(_mapping(mod, path, "exo_params", getattr(mod, "exo_params", {}), "{Omega: (lo, hi)}"))
    raw_params = _mapping(mod, path, "params", _required(mod, path, "params"), "{m: 4.9, g: 9.81}")
    f = _expr_list(mod, path, "f")
    h = _expr_list(mod, path, "h")
    s = _expr_list(mod, path, "s")

    if len(f) != len(states):
        raise ModelError(path, "f", f"has {len(f)} entries but there are {len(states)} states")
    if len(s) != len(exo_states):
        raise ModelError(
            path, "s", f"the exosystem field has {len(s)} entries but there are {len(exo_states)} exosystem states"
        )
    if not h:
        raise ModelError(path, "h", "the regulation error has no entries")

    params = {}
    for k, v in raw_params.items():
        if not isinstance(k, sp.Symbol):
            raise ModelError(path, "params", f"key {k!r} is not a sympy Symbol")
        if v is None:
            raise ModelError(path, f"params[{k}]", "parameter has no value")
        try:
            params[k] = float(v)
        except (TypeError, ValueError):
            raise ModelError(path, f"params[{k}]", f"value {v!r} is not a number") from None
        if not math.isfinite(params[k]):
            raise ModelError(path, f"params[{k}]", f"value {v!r} is not finite")
    for k, rng in exo_params.items():
        if not isinstance(k, sp.Symbol):
            raise ModelError(path, "exo_params", f"key {k!r} is not a sympy Symbol")
        exo_params[k] = _range(path, f"exo_params[{k}]", rng)

    groups = {
        "states": states,
        "inputs": inputs,
        "exo_states": exo_states,
        "exo_params": tuple(exo_params),
        "params": tuple(params),
    }
    seen = {}
    for gname, syms in groups.items():
        for x in syms:
            if x in seen:
                raise ModelError(path, gname, f"symbol {x} is also declared in {seen[x]}")
            seen[x] = gname
    declared = set(seen)
    for x, gname in seen.items():
        name = str(x)
        if not name.isidentifier() or name.startswith(("_", "Ls", "Nx_")) or name in RESERVED:
            raise ModelError(
                path,
                gname,
                f"symbol name {name!r} is reserved or not an identifier "
                f"(reserved: {', '.join(sorted(RESERVED))}, names starting "
                "with '_', 'Ls' or 'Nx_')",
            )

    for item, exprs in (("f", f), ("h", h), ("s", s)):
        for i, e in enumerate(exprs):
            extra = e.free_symbols - declared
            if extra:
                names = ", ".join(sorted(map(str, extra)))
                raise ModelError(path, f"{item}[{i}]", f"uses undeclared symbol(s) {names}")
    allowed_s = set(exo_states) | set(exo_params) | set(params)
    for i, e in enumerate(s):
        bad = e.free_symbols - allowed_s
        if bad:
            raise ModelError(
                path,
                f"s[{i}]",
                "the exosystem field may depend only on exosystem states "
                f"and parameters, not on {', '.join(sorted(map(str, bad)))}",
            )
    time = _time(mod, path)
    tones, biases = (
        _check_exosystem(path, exo_states, s) if time == "continuous" else _check_sampled(path, exo_states, s)
    )

    used_f = set().union(*(e.free_symbols for e in f))
    used_h = set().union(*(e.free_symbols for e in h))
    used_s = set().union(*(e.free_symbols for e in s))
    for i, x in enumerate(states):
        # a cyclic coordinate (acts on nothing, x' = g(others) != 0) is allowed: its steady
        # state is fixed only up to a function constant on the exosystem's orbits, which
        # every solver's solvability screen reports; a state that also never moves is a slip
        others = used_h.union(*(e.free_symbols for j, e in enumerate(f) if j != i))
        still = f[i] if time == "continuous" else f[i] - x  # x' = 0, or x+ = x
        if x not in others | (f[i].free_symbols if time == "continuous" else set()) and sp.simplify(still) == 0:
            raise ModelError(path, "states", f"state {x} appears nowhere in f or h and {x}' = 0")
    for x in inputs:
        if x not in used_f:
            raise ModelError(path, "inputs", f"input {x} appears nowhere in f")
    for gname in ("exo_states", "exo_params", "params"):
        for x in groups[gname]:
            if x not in used_f | used_h | used_s:
                raise ModelError(path, gname, f"{x} is declared but appears nowhere in f, h or s")

    bounds = {}
    for k, b in _mapping(mod, path, "input_bounds", getattr(mod, "input_bounds", {}), "{u1: (lo, hi)}").items():
        if k not in inputs:
            raise ModelError(path, "input_bounds", f"{k} is not an input")
        try:
            lo, hi = b
            lo = None if lo is None else float(lo)
            hi = None if hi is None else float(hi)
        except (TypeError, ValueError):
            raise ModelError(path, f"input_bounds[{k}]", "must be a pair (lo, hi), None for an open side") from None
        if any(v is not None and not math.isfinite(v) for v in (lo, hi)):
            raise ModelError(path, f"input_bounds[{k}]", f"({lo}, {hi}) is not finite: use None for an open side")
        if lo is not None and hi is not None and not lo < hi:
            raise ModelError(path, f"input_bounds[{k}]", f"empty interval ({lo}, {hi})")
        bounds[k] = (lo, hi)

    if time == "discrete" and len(h) != len(inputs):
        raise ModelError(
            path,
            "time",
            f"a discrete-time plant with {len(inputs)} input(s) for {len(h)} output(s): discrete time supports as "
            "many inputs as outputs so far",
        )
    if len(h) > len(inputs):
        raise ModelError(
            path,
            "h",
            f"{len(h)} outputs for {len(inputs)} input(s): more outputs than inputs, so the regulator equations "
            f"have more rows ({len(states) + len(h)}) than unknowns ({len(states) + len(inputs)}) and generically "
            "no steady state exists; regulate at most as many outputs as there are inputs",
        )
    weights = _input_weights(mod, path, inputs, len(h))
    family = _family(mod, path, params)
    for k, rng in family.items():  # a member's parameter: an input of the generated code, a column of mu
        exo_params[k] = rng
    nominal = {k: params.pop(k) for k in family}

    radius = _exo_radius(mod, path, len(tones))
    bias_ranges = _bias_ranges(mod, path, exo_states, biases)

    reduction = getattr(mod, "reduction", None)
    if reduction is not None and time == "discrete":
        raise ModelError(
            path, "reduction", "a reduction's Lie derivatives are those of continuous time: not for time = 'discrete'"
        )
    if reduction is not None:
        _check_reduction(reduction, path, states, inputs, f, h)
    error_names = _error_names(mod, path, len(h))
    figures = _reference_figures(mod, path, error_names or [f"e{k + 1}" for k in range(len(h))])

    return Model(
        name=path.stem,
        path=path,
        description=(mod.__doc__ or "").strip(),
        states=states,
        inputs=inputs,
        exo_states=exo_states,
        exo_params=exo_params,
        params=params,
        f=f,
        h=h,
        s=s,
        input_bounds=bounds,
        exo_radius=radius,
        exo_tones=tones,
        exo_biases=biases,
        exo_bias=bias_ranges,
        reduction=reduction,
        error_names=error_names,
        reference_figures=figures,
        family=nominal,
        input_weights=weights,
        time=time,
    )


# what a model's optional ``reference_figures`` may hold: key -> (required, description)
REFERENCE_FIGURE_KEYS = {
    "error": (True, "the error (a name of error_names, default e1..ep) the figures are about"),
    "median_mean_abs_error": (True, "the reference's median over its grid of each run's mean |error|"),
    "label": (False, "the reference's row in the report's table"),
    "source": (False, "how the report names the reference ('the paper')"),
    "quantity": (False, "what the error is ('vertical error')"),
    "unit": (False, "its unit ('m')"),
    "showcase": (False, "(w1(0), Omega) cells of the report's time-trace figures"),
    "maps_w1": (False, "w1(0) of the orbits in the learned-maps figure"),
    "maps_Omega": (False, "Omega of the learned-maps and residual figures"),
}
RESERVED_ERROR_NAMES = ("worst",)  # the grid's column for the largest of several errors


def _error_names(mod, path, p: int) -> tuple | None:
    names = getattr(mod, "error_names", None)
    if names is None:
        return None
    if not isinstance(names, (list, tuple)) or len(names) != p:
        raise ModelError(path, "error_names", f"must be a list of {p} names, one per row of h")
    for n in names:
        if not (isinstance(n, str) and n.isidentifier()) or n in RESERVED_ERROR_NAMES:
            raise ModelError(
                path, "error_names", f"{n!r} is not a valid name (an identifier, not {', '.join(RESERVED_ERROR_NAMES)})"
            )
    if len(set(names)) != p:
        raise ModelError(path, "error_names", "names must be distinct")
    return tuple(names)


def _reference_figures(mod, path, error_names) -> dict | None:
    fig = getattr(mod, "reference_figures", None)
    if fig is None:
        return None
    if not isinstance(fig, dict):
        raise ModelError(path, "reference_figures", "must be a dict (see docs/new-model.md)")
    for k in fig:
        if k not in REFERENCE_FIGURE_KEYS:
            raise ModelError(
                path, f"reference_figures[{k!r}]", f"unknown key (have {', '.join(REFERENCE_FIGURE_KEYS)})"
            )
    for k, (required, _) in REFERENCE_FIGURE_KEYS.items():
        if required and k not in fig:
            raise ModelError(path, "reference_figures", f"lacks {k!r}")
    if fig["error"] not in error_names:
        raise ModelError(path, "reference_figures['error']", f"{fig['error']!r} is not one of {', '.join(error_names)}")

    def number(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    out = {}
    for k, v in fig.items():
        if k == "median_mean_abs_error" or k == "maps_Omega":
            ok = number(v) and v > 0
            v = float(v) if ok else v
        elif k == "showcase":
            ok = isinstance(v, (list, tuple)) and all(
                isinstance(c, (list, tuple)) and len(c) == 2 and all(number(x) for x in c) for c in v
            )
            v = [[float(a), float(b)] for a, b in v] if ok else v
        elif k == "maps_w1":
            ok = isinstance(v, (list, tuple)) and len(v) > 0 and all(number(x) for x in v)
            v = [float(x) for x in v] if ok else v
        else:
            ok = isinstance(v, str)
        if not ok:
            raise ModelError(path, f"reference_figures[{k!r}]", f"{v!r} is not valid: {REFERENCE_FIGURE_KEYS[k][1]}")
        out[k] = v
    return out


def row_names(states, h) -> list[str]:
    """Names of the full regulator-equation rows: ``dot_<state>`` then ``h1..hp``."""
    return [f"dot_{x}" for x in states] + [f"h{k + 1}" for k in range(len(h))]


def _check_reduction(red, path, states, inputs, f, h):
    """Structural checks; whether each step really solves is checked by the derivation."""
    if not isinstance(red, Reduction):
        raise ModelError(path, "reduction", "must be a regsym.symbolic.model.Reduction")
    vars_ = set(states) | set(inputs)
    for x in red.unknowns:
        if x not in vars_:
            raise ModelError(path, "reduction.unknowns", f"{x} is not a state or an input")
    rows = set(row_names(states, h))
    for i, step in enumerate(red.steps):
        where = f"reduction.steps[{i}]"
        if isinstance(step, Pin):
            if step.var not in vars_:
                raise ModelError(path, where, f"Pin names {step.var}, which is not a state or an input")
        elif isinstance(step, Solve):
            for r in step.rows:
                if r not in rows:
                    raise ModelError(path, where, f"row {r!r} does not exist (rows are {', '.join(sorted(rows))})")
            if len(step.rows) != len(step.unknowns):
                raise ModelError(path, where, f"{len(step.rows)} row(s) for {len(step.unknowns)} unknown(s)")
        else:
            raise ModelError(path, where, f"{step!r} is neither a Pin nor a Solve")


def sigma_name(x: sp.Symbol, model: Model) -> str:
    """Name of the unknown function standing for state or input ``x``: pi_<x> or c_<u>."""
    if x in model.states:
        return f"pi_{x}"
    name = str(x)
    return "c_" + (name[2:] if name.startswith("u_") else name)
