"""Steady-state helpers shared by every solver: trim, feasibility of inputs."""
from __future__ import annotations

import warnings

import numpy as np
import torch

from .errors import InputError, NumericalError, RangeWarning
from .generated import Generated


def mu_vector(gen: Generated, values=None) -> np.ndarray:
    """Exosystem parameters in declared order, from {name: value} (defaults at mid-range, unknown
    names refused) or from a vector already in that order (returned as it is)."""
    meta = gen.meta
    if values is not None and not isinstance(values, dict):
        vec = np.asarray(values, dtype=float).ravel()
        if len(vec) != len(meta["exo_params"]):
            raise InputError("mu", str(vec.tolist()), f"needs {len(meta['exo_params'])} exosystem parameter(s)")
        if not np.all(np.isfinite(vec)):
            raise InputError("mu", str(vec.tolist()), "exosystem parameters must be finite")
        return vec
    values = dict(values or {})
    out = []
    for name in meta["exo_params"]:
        lo, hi = meta["exo_param_ranges"][name]
        if name in values:
            v = float(values.pop(name))
            if not np.isfinite(v):
                raise InputError("--set", f"{name}={v}", "must be a finite number")
            if not lo <= v <= hi:
                warn_out_of_range(gen, name, v)
        else:
            v = (lo + hi) / 2
        out.append(v)
    if values:
        raise InputError("--set", ", ".join(values), f"not an exosystem parameter of {gen.name} "
                                                     f"(have {', '.join(meta['exo_params']) or 'none'})")
    return np.array(out)


def warn_out_of_range(gen: Generated, name: str, value: float) -> None:
    """A RangeWarning: computed, but outside the range the model file declares for ``name``."""
    lo, hi = gen.meta["exo_param_ranges"][name]
    warnings.warn(f"--set {name}={value:g} is outside the range [{lo:g}, {hi:g}] that {gen.name} declares "
                  "for it: computed anyway, but the model is not meant for it there", RangeWarning, stacklevel=3)


def feasible_inputs(gen: Generated, c: np.ndarray) -> np.ndarray:
    """Per row of ``c`` [..., m]: every input inside its declared bounds (open sides allowed)."""
    c = np.asarray(c)
    ok = np.all(np.isfinite(c), axis=-1)
    for name, (lo, hi) in gen.meta["input_bounds"].items():
        k = gen.meta["inputs"].index(name)
        if lo is not None:
            ok &= c[..., k] > lo if lo == 0.0 else c[..., k] >= lo
        if hi is not None:
            ok &= c[..., k] <= hi
    return ok


def newton(fun, x0: np.ndarray, *, tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """Gauss-Newton on a torch function R^k -> R^r in float64 (r >= k); NumericalError if not converged."""
    x = torch.tensor(x0, dtype=torch.float64)
    for _ in range(max_iter):
        r = fun(x)
        if not torch.all(torch.isfinite(r)):
            raise NumericalError("Newton iteration reached a point where the equations are not finite")
        if float(r.abs().max()) < tol:
            return x.numpy()
        J = torch.func.jacrev(fun)(x)
        dx = torch.linalg.lstsq(J, -r.unsqueeze(-1)).solution.squeeze(-1)
        x = x + dx
    r = fun(x)
    if float(r.abs().max()) < tol * 100:
        return x.numpy()
    raise NumericalError(f"Newton iteration did not converge (residual {float(r.abs().max()):.3g})")


def trim(gen: Generated, mu=None, formulation: str | None = None) -> dict:
    """The steady state at w = 0 (jets vanish there since s(0) = 0), by name, with feasibility."""
    form = gen.formulation(formulation)
    k = len(form["sigma"])
    mu_v = torch.tensor(mu_vector(gen, mu), dtype=torch.float64)
    w0 = torch.zeros(len(gen.meta["exo_states"]), dtype=torch.float64)
    if float(gen.torch.exo_field(w0, mu_v).abs().max()) != 0.0:
        raise NumericalError("w = 0 is not an equilibrium of the exosystem: no trim")
    zeros = torch.zeros(k, dtype=torch.float64)
    res = gen.residual_fn(form["name"])
    sig = newton(lambda z: res(z, zeros, zeros, w0, mu_v), np.zeros(k))
    pi, c = gen.reconstruct_fn(form["name"])(torch.tensor(sig), zeros, zeros, w0, mu_v)
    out = {n: float(v) for n, v in zip(gen.meta["exo_states"], w0)}
    out.update({n: float(v) for n, v in zip(gen.meta["exo_params"], mu_v)})
    out.update({n: float(v) for n, v in zip(gen.meta["states"], pi)})
    out.update({n: float(v) for n, v in zip(gen.meta["inputs"], c)})
    out.update({n: float(v) for n, v in zip(form["sigma"], sig)})
    out["feasible"] = bool(feasible_inputs(gen, c.numpy()))
    return out
