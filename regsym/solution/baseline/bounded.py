"""The best bounded periodic trajectory on one orbit where exact regulation is infeasible.

Where the steady state on an orbit |w| = R breaks an input bound (the helicopter's main-rotor
thrust would have to be negative, or |u_b| > 0.3491, somewhere on it), no regulator makes the
error vanish. This poses the optimal periodic control problem on the orbit instead, by the
same spectral collocation as :mod:`.orbit`, in the model's general formulation (unknowns:
every state and input at M = 2N + 1 phases):

* constraints: the plant's own dynamics ``omega d/dtheta x = f(x, u, w)`` at every node (the
  ``dot_*`` rows of the general residual; periodic in the phase by construction);
* bounds: every input bound of the model, moved inward by ``margin`` (1 % of the interval's
  half-width, or of the trim value for a one-sided bound such as a positive thrust) so that the
  stabiliser's correction ``K (x - pi)`` has room in the closed loop, which refuses an input
  outside its bounds; and the model's domain bounds (states or inputs outside which the
  model is not meant to be used, ``configs/domain/<model>.toml``: without them the optimum
  exploits the model where it no longer describes the plant, e.g. a helicopter rolled beyond
  90 degrees thrusting down with its tail rotor);
* objective: the mean square of the output error over the period, (1/M) sum_j |h(x_j, w_j)|^2,
  plus ``weight`` (1e-5) times the mean square of every unknown's distance to the trim,
  relative to its size (max(1, |trim|)). The regulariser picks one member where the error is
  flat in some direction (the helicopter's yaw and attitude while the thrust is at its bound
  leave the error nearly unchanged; Ipopt wanders there otherwise); it moves a well-determined
  unknown by about ``weight`` times its distance to the trim.

The result is a :class:`BoundedOrbitSolution`: its pi and c along the orbit are a periodic
trajectory of the plant within the bounds, **not** a solution of the regulator equations (the
error is not zero). ``eval``, ``simulate`` and ``grid`` use it like any orbit Solution; its
metrics give the achievable error (mean square, rms and mean |e| of each output over the
period) and Ipopt's status.
"""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np
import torch

from ...errors import InputError
from ...paths import REPO_ROOT
from ...symbolic.generated import Generated, error_names
from ..protocol import register, steady_state
from ..steady import mu_vector, orbit_w, trim
from .common import check_radius, harmonic_frequency
from .nlp import ipopt
from .orbit import OrbitSolution, _Collocation, _resample, interpolate
from .orbit_rows import diff_matrix

MARGIN = 0.01  # input bounds moved inward by this share (see the module docstring)
WEIGHT = 1e-5  # the regulariser's weight
SMOOTH = 1e-4  # the weight of the inputs' curvature (mean square of d^2 u / dt^2, relative to size)
N_HARMONICS = 16  # the collocation's degree; doubled once (to 32) to measure the resolution


@register("bounded")
class BoundedOrbitSolution(OrbitSolution):
    """A periodic trajectory of the plant on one orbit, within the input bounds (general formulation).

    Its inputs between the nodes are the interpolant clipped to the bounds the optimisation
    used (``config.bounds``), so every point it gives is within them."""

    def tensor_jet(self, w, mu):
        """The orbit's jet with each bounded unknown clipped to its bounds (config.bounds); where
        clipped, its derivatives are 0."""
        s, d1, d2 = super().tensor_jet(w, mu)
        names = self.gen.formulation(self.formulation)["sigma_vars"]
        for name, (lo, hi) in self.config.get("bounds", {}).items():
            if lo is None and hi is None:
                continue
            k = names.index(name)
            clipped = torch.clamp(s[:, k], min=lo, max=hi)  # None: that side open
            hit = clipped != s[:, k]
            s[:, k], d1[hit, k], d2[hit, k] = clipped, 0.0, 0.0
        return s, d1, d2

    def describe_validity(self):
        """The orbit's validity, marked as a bounded periodic trajectory rather than a steady state."""
        return super().describe_validity() + " (a bounded periodic trajectory, not a steady state)"

    def check_arrays(self, where) -> None:
        """An orbit's checks, then config.bounds: a dict of unknowns of this model's general formulation."""
        super().check_arrays(where)  # an orbit's arrays (OrbitSolution.check_layout), then the bounds
        names = self.gen.formulation(self.formulation)["sigma_vars"]
        bounds = self.config.get("bounds", {})
        if self.formulation != "general" or not isinstance(bounds, dict) or any(n not in names for n in bounds):
            raise InputError(where, "config.bounds", "not a bounded trajectory of this model's general formulation")


DOMAIN_DIR = REPO_ROOT / "configs" / "domain"


def domain_bounds(gen: Generated, path: str | Path | None = None) -> dict:
    """{state or input: (lo, hi)} from a domain file (``[bounds]``, NAME = [lo, hi], +-inf for an
    open side): ``path``, else ``configs/domain/<model>.toml`` where it exists, else none."""
    from ...tomlconfig import read_toml

    if path is None:
        path = DOMAIN_DIR / f"{gen.name}.toml"
        if not path.is_file():
            return {}
    raw = read_toml(path, "domain")
    if set(raw) - {"bounds"}:
        raise InputError(path, ", ".join(sorted(set(raw) - {"bounds"})), "unknown section (have bounds)")
    names = gen.meta["states"] + gen.meta["inputs"]
    out = {}
    for name, pair in raw.get("bounds", {}).items():
        if name not in names:
            raise InputError(path, f"bounds.{name}", f"is not a state or an input of {gen.name}")
        if not (
            isinstance(pair, list)
            and len(pair) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair)
        ):
            raise InputError(path, f"bounds.{name}", f"must be [lo, hi] (numbers; inf for an open side), got {pair!r}")
        lo, hi = (float(v) for v in pair)
        if not lo < hi or np.isnan(lo) or np.isnan(hi):
            raise InputError(path, f"bounds.{name}", f"empty interval [{lo}, {hi}]")
        out[name] = (None if lo == -np.inf else lo, None if hi == np.inf else hi)
    return out


def nlp_bounds(gen: Generated, trim_values: dict, margin: float = MARGIN, domain: dict | None = None) -> dict:
    """{name: (lo, hi)} the optimisation keeps to: the input bounds moved inward by ``margin``
    (a lower bound 0 means strictly positive: it becomes margin x |trim|), then the domain's."""
    out = {}
    for name, (lo, hi) in [
        *gen.meta["input_bounds"].items(),
        *(domain_bounds(gen) if domain is None else domain).items(),
    ]:
        lo0, hi0 = out.get(name, (None, None))
        if lo is not None and hi is not None:
            d = margin * (hi - lo) / 2
            lo, hi = lo + d, hi - d
        elif lo is not None:
            lo = lo + margin * max(abs(trim_values[name]), abs(lo), 1e-3 if lo == 0 else 0.0)
        elif hi is not None:
            hi = hi - margin * max(abs(trim_values[name]), abs(hi))
        out[name] = (
            lo if lo0 is None else max(lo, lo0) if lo is not None else lo0,
            hi if hi0 is None else min(hi, hi0) if hi is not None else hi0,
        )
    return out


class _BoundedNLP:
    """The optimal periodic control problem on M nodes of one orbit (general formulation)."""

    def __init__(self, gen, M, R, omega, mu_v, x_trim, bounds, weight, smooth):
        form = gen.formulation("general")
        self.coll = _Collocation(gen, "general", M, R, omega, mu_v)
        K, rows = self.coll.K, form["rows"]
        dyn = [i for i, r in enumerate(rows) if r.startswith("dot_")]
        out = [i for i, r in enumerate(rows) if not r.startswith("dot_")]
        X = ca.MX.sym("X", K * M)
        res = ca.reshape(self.coll.f(X), len(rows), M)
        self.error = ca.Function("e", [X], [res[out, :]])
        ref = np.repeat(x_trim[:, None], M, axis=1)
        scale = np.repeat(np.maximum(1.0, np.abs(x_trim))[:, None], M, axis=1)
        dev = (ca.reshape(X, K, M) - ca.DM(ref)) / ca.DM(scale)
        self.x, self.g = X, ca.vec(res[dyn, :])
        nx = len(gen.meta["states"])
        D2 = diff_matrix(M) @ diff_matrix(M) * omega**2
        curv = ca.mtimes(ca.reshape(X, K, M)[nx:, :], ca.DM(D2.T)) / ca.DM(scale[nx:])
        self.f = ca.sumsqr(res[out, :]) / M + weight * ca.sumsqr(dev) / M + smooth * ca.sumsqr(curv) / M
        lbx, ubx = np.full((K, M), -np.inf), np.full((K, M), np.inf)
        for name, (lo, hi) in bounds.items():
            k = form["sigma_vars"].index(name)
            lbx[k] = -np.inf if lo is None else lo
            ubx[k] = np.inf if hi is None else hi
        self.lbx, self.ubx = lbx.ravel(order="F"), ubx.ravel(order="F")
        self.K, self.M = K, M

    def solve(self, X0: np.ndarray, tol: float, what: str):
        x0 = np.clip(X0.ravel(order="F"), self.lbx, self.ubx)
        x, info = ipopt(
            self.x,
            self.f,
            self.g,
            x0,
            lbx=self.lbx,
            ubx=self.ubx,
            options={"ipopt.tol": tol, "ipopt.constr_viol_tol": 1e-10},
            what=what,
        )
        info["dynamics_residual"] = float(np.max(np.abs(np.array(ca.Function("g", [self.x], [self.g])(x)))))
        return x.reshape((self.K, self.M), order="F"), info


def solve_bounded(
    gen: Generated,
    *,
    radius: float,
    mu: dict | None = None,
    n_harmonics: int = N_HARMONICS,
    margin: float = MARGIN,
    weight: float = WEIGHT,
    smooth: float = SMOOTH,
    tol: float = 1e-8,
    domain: dict | None = None,
) -> BoundedOrbitSolution:
    """The bounded optimal periodic trajectory on the orbit |w| = radius (module docstring).

    Solved on 2 n_harmonics + 1 nodes from the trim, then on twice as many from that result
    (kept); the change of the achievable error between the two is ``resolution_change``.
    NumericalError where Ipopt does not succeed (its status named)."""
    t0 = time.perf_counter()
    gen.require_continuous("the bounded orbit collocation")
    radius = check_radius(radius)
    if "general" not in gen.meta["formulations"]:
        raise InputError(gen.folder, "formulation", "the bounded problem needs the general formulation")
    mu_v = mu_vector(gen, mu)
    omega = harmonic_frequency(gen, mu_v, "the bounded orbit collocation")
    form = gen.formulation("general")
    t = trim(gen, mu_v)
    x_trim = np.array([t[n] for n in form["sigma_vars"]])
    bounds = nlp_bounds(gen, t, margin, domain)
    runs, achieved = [], []
    X = None
    for N in (n_harmonics, 2 * n_harmonics):
        M = 2 * N + 1
        nlp = _BoundedNLP(gen, M, radius, omega, mu_v, x_trim, bounds, weight, smooth)
        X0 = np.repeat(x_trim[:, None], M, axis=1) if X is None else _resample(X, M)
        X, info = nlp.solve(X0, tol, f"the bounded periodic problem on r = {radius:g}, mu = {mu_v.tolist()}, {M} nodes")
        runs.append(info)
        achieved.append(_achieved(gen, X, radius, omega, mu_v))
    sol = BoundedOrbitSolution(
        gen=gen,
        formulation="general",
        arrays={"nodes": X, "radius": np.array(radius), "omega": np.array(omega), "mu": mu_v},
        config={
            "method": "bounded",
            "radius": radius,
            "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist())),
            "bounds": {k: list(v) for k, v in bounds.items()},
            "margin": margin,
            "weight": weight,
            "smooth": smooth,
            "tol": tol,
            "n_harmonics": n_harmonics,
            "solver": "ipopt",
        },
    )
    th = np.linspace(0, 2 * np.pi, 1024, endpoint=False)
    w = orbit_w(radius, th)
    ss = steady_state(sol, w, np.repeat(mu_v[None], len(th), 0))
    names = error_names(gen.meta)
    best = achieved[-1]
    sol.metrics = {
        "note": "pi and c are a periodic trajectory of the plant within the input bounds on this orbit, not a "
        "solution of the regulator equations: the output error is not zero (achievable_error)",
        "achievable_error": {
            "mean_square": best["mean_square"],
            "rms": best["rms"],
            "mean_abs": dict(zip(names, best["mean_abs"])),
            "max_abs": dict(zip(names, best["max_abs"])),
        },
        "resolution_change": abs(achieved[-1]["rms"] - achieved[0]["rms"]),
        "harmonics": (X.shape[1] - 1) // 2,
        "nodes": X.shape[1],
        "dynamics_residual": runs[-1]["dynamics_residual"],
        "feasible": bool(np.all(ss["feasible"])),
        "input_ranges": {u: [float(np.min(ss[u])), float(np.max(ss[u]))] for u in gen.meta["inputs"]},
        "ipopt": {
            "return_status": sorted({r["return_status"] for r in runs}),
            "iterations": [r["iterations"] for r in runs],
            "objective": runs[-1]["objective"],
        },
    }
    sol.stats = {"seconds": time.perf_counter() - t0, "ipopt_iterations": sum(r["iterations"] for r in runs)}
    return sol


def _achieved(gen, X, radius, omega, mu_v) -> dict:
    """The output error of the trajectory X over the period: on a fine grid of the interpolant."""
    import torch

    th = np.linspace(0, 2 * np.pi, 1024, endpoint=False)
    s = interpolate(X, th, order=0)[0]
    nx = len(gen.meta["states"])
    w = orbit_w(radius, th)
    T = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    with torch.no_grad():
        e = gen.torch.output(T(s[:, :nx]), T(w), T(np.repeat(mu_v[None], len(th), 0))).numpy()
    ms = float(np.mean(np.sum(e**2, axis=1)))
    return {
        "mean_square": ms,
        "rms": float(np.sqrt(ms)),
        "mean_abs": np.mean(np.abs(e), axis=0).tolist(),
        "max_abs": np.max(np.abs(e), axis=0).tolist(),
    }
