"""Closed loop on the full plant: batched RK4, LQR stabilizer, divergence detection.

The plant is the model's own field ``f(x, u, w)`` from the generated code, the
exosystem its field ``s(w, mu)``; both are integrated together by classical RK4.
The controller is the paper's eq. (u): ``u = c(w) + K (x - pi(w))`` with (pi, c)
from any Solution. A trajectory that goes non-finite, leaves the state bound or
needs an input outside its bounds is frozen and marked diverged with the time
and reason; the others go on unaffected.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.linalg import solve_continuous_are, solve_discrete_are

from ..errors import NumericalError, OptionError
from ..solution.feedforward import FunctionFeedforward, as_feedforward
from ..solution.protocol import Solution, apply_to_jet
from ..solution.steady import trim
from ..symbolic.generated import Generated


def solution_feedforward(sol: Solution) -> FunctionFeedforward:
    """(w, mu) -> (pi, c) as torch float64 tensors, from a Solution's jet and the generated reconstruction."""
    rec = sol.gen.reconstruct_fn(sol.formulation)
    return FunctionFeedforward(lambda w, mu: apply_to_jet(sol, rec, w, mu))


@dataclass
class LQR:
    K: np.ndarray  # [m, n]: u = c + K (x - pi)
    A: np.ndarray
    B: np.ndarray
    closed_loop_eigenvalues: np.ndarray


LQR_Q, LQR_R = 1.0, 10.0  # defaults; for the helicopter they keep |lambda| dt ~ 0.9, well inside RK4's
#                             stability region at dt = 0.01 (r = 1 puts it at the edge: slow numerical blow-up)


def lqr_gain(
    gen: Generated, mu: dict | None = None, *, q: float | Sequence[float] = LQR_Q, r: float | Sequence[float] = LQR_R
) -> LQR:
    """LQR on the linearisation of the plant at the trim (w = 0), from the generated dynamics; in
    discrete time (x+ = f) the discrete-time LQR (closed-loop eigenvalues inside the unit circle)."""
    for name, v in (("q", q), ("r", r)):
        arr = np.asarray(v, dtype=float)
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise OptionError(name, f"lqr_{name}", f"LQR weights must be finite and positive, got {v}")
    t = trim(gen, mu, anchor="min-norm")  # the linearisation point: any member of a family serves
    meta = gen.meta
    cpu = torch.device("cpu")  # once, with numpy in and out: the CPU's on any --device
    x0 = torch.tensor([t[n] for n in meta["states"]], dtype=torch.float64, device=cpu)
    u0 = torch.tensor([t[n] for n in meta["inputs"]], dtype=torch.float64, device=cpu)
    w0 = torch.zeros(len(meta["exo_states"]), dtype=torch.float64, device=cpu)
    mu0 = torch.tensor([t[n] for n in meta["exo_params"]], dtype=torch.float64, device=cpu)
    A = torch.func.jacrev(lambda x: gen.torch.dynamics(x, u0, w0, mu0))(x0).numpy()
    B = torch.func.jacrev(lambda u: gen.torch.dynamics(x0, u, w0, mu0))(u0).numpy()
    n, m = B.shape
    Q = np.diag(np.broadcast_to(np.asarray(q, dtype=float), (n,)))
    R = np.diag(np.broadcast_to(np.asarray(r, dtype=float), (m,)))
    try:
        P = solve_discrete_are(A, B, Q, R) if gen.discrete else solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NumericalError(
            f"LQR: no stabilizing gain for {gen.name}'s linearisation at the trim ({exc}): a mode "
            "that the inputs cannot move (e.g. a state that acts on nothing) is not stabilizable; "
            "leave it out of the model or pin it"
        ) from None
    # u = c + K (x - pi): continuous -R^-1 B^T P; discrete (x+ = A x + B u) -(R + B^T P B)^-1 B^T P A
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) if gen.discrete else -np.linalg.solve(R, B.T @ P)
    return LQR(K=K, A=A, B=B, closed_loop_eigenvalues=np.linalg.eigvals(A + B @ K))


MAX_STEPS = 1_000_000  # the most RK4 steps T / dt (the default T = 30 s, dt = 0.01 s takes 3000)


def check_horizon(T, dt) -> int:
    """The number of RK4 steps for horizon T and step dt; InputError unless both are finite and
    positive and the steps are between 1 and MAX_STEPS."""
    try:
        T, dt = float(T), float(dt)
    except (TypeError, ValueError):
        raise OptionError("T/dt", f"{T}/{dt}", "must be numbers") from None
    if not (math.isfinite(T) and math.isfinite(dt) and T > 0 and dt > 0):
        raise OptionError("T/dt", f"T = {T}, dt = {dt}", "must be finite and positive")
    steps = int(round(T / dt))
    if not 1 <= steps <= MAX_STEPS:
        raise OptionError(
            "T/dt", f"T = {T}, dt = {dt}", f"give {T / dt:.3g} steps; between 1 and {MAX_STEPS:.0e} are allowed"
        )
    return steps


@dataclass
class SimResult:
    t_end: np.ndarray  # [B] time reached (T unless diverged)
    diverged: np.ndarray  # [B] bool
    reason: list  # [B] '' or why
    mean_abs_error: np.ndarray  # [B, p] mean over time of |e_k|
    max_abs_error: np.ndarray  # [B, p]
    times: np.ndarray | None = None  # recorded samples (simulate)
    traces: dict = field(default_factory=dict)  # name -> [B, samples]


def exo_stages(gen: Generated, w, mu, dt: float, n: int):
    """The exosystem's RK4 for n steps from w [B, nw] with simulate's arithmetic: (the stage points
    [B, 4n, nw], the field at each [B, 4n, nw], the end point [B, nw])."""
    s = gen.torch.exo_field
    pts, ks = [], []
    for _ in range(n):
        k1 = s(w, mu)
        w2 = w + 0.5 * dt * k1
        k2 = s(w2, mu)
        w3 = w + 0.5 * dt * k2
        k3 = s(w3, mu)
        w4 = w + dt * k3
        k4 = s(w4, mu)
        pts += [w, w2, w3, w4]
        ks += [k1, k2, k3, k4]
        w = w + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return torch.stack(pts, 1), torch.stack(ks, 1), w


PROGRESS_STEPS = 100  # simulate's progress callback, every so many steps
CHUNK = 250  # RK4 steps whose feedforward a row-aligned feedforward with along() gives in one call

_PLANT_WRAPPER = r"""
#include "%(source)s"
/* f(x, u, w, mu) for n rows, row-major: one call of the generated dynamics per row. */
long regsym_dynamics_batch(long n, const double *x, const double *u, const double *w, const double *mu,
                           double *f) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  dynamics_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const casadi_real *arg[sz_arg > 4 ? sz_arg : 4];
  casadi_real *res[sz_res > 1 ? sz_res : 1];
  casadi_int iw[sz_iw + 1];
  casadi_real work[sz_w + 1];
  for (long i = 0; i < n; ++i) {
    arg[0] = x + i * %(nx)d; arg[1] = u + i * %(nu)d; arg[2] = w + i * %(nw)d; arg[3] = mu + i * %(nmu)d;
    res[0] = f + i * %(nx)d;
    if (dynamics(arg, res, iw, work, 0)) return -1;
  }
  return 0;
}
"""


def c_plant(gen: Generated):
    """The plant field f(x, u, w, mu) on a batch of float64 rows through the model's generated C
    (CasADi's code generator, the same expressions as the torch code): one C call instead of about
    a hundred small torch operations. Compiled once per generated source and cached in this
    user's folder of the temporary folder; None where there is no C compiler or the compile fails
    (the torch code is then used)."""
    import ctypes
    import hashlib
    import os
    import shutil
    import subprocess
    import tempfile
    from pathlib import Path

    meta = gen.meta
    dims = {
        "nx": len(meta["states"]),
        "nu": len(meta["inputs"]),
        "nw": len(meta["exo_states"]),
        "nmu": len(meta["exo_params"]),
    }
    src = gen.c_source()
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or not src.is_file():
        return None
    code = _PLANT_WRAPPER % {"source": str(src.resolve()), **dims}
    key = hashlib.sha256(src.read_bytes() + code.encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / f"regsym-plant-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    if folder.stat().st_uid != os.getuid() or folder.stat().st_mode & 0o022:
        folder = Path(tempfile.mkdtemp(prefix="regsym-plant-"))  # not ours alone: no cache
    lib = folder / f"{gen.name}-{key}.so"
    if not lib.is_file():
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".c")
        with os.fdopen(fd, "w") as fh:
            fh.write(code)
        so = tmp[:-2] + ".so"
        proc = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", so, tmp, "-lm"], capture_output=True)
        os.unlink(tmp)
        if proc.returncode != 0:
            return None
        os.replace(so, lib)
    fn = ctypes.CDLL(str(lib)).regsym_dynamics_batch
    vp = ctypes.c_void_p
    fn.argtypes, fn.restype = [ctypes.c_long, vp, vp, vp, vp, vp], ctypes.c_long
    nx = dims["nx"]

    def f(x, u, w, mu):
        x, u, w, mu = (a.to(torch.float64).contiguous() for a in (x, u, w, mu))
        out = torch.empty(len(x), nx, dtype=torch.float64, device="cpu")  # C: the CPU's only (simulate)
        fn(len(x), x.data_ptr(), u.data_ptr(), w.data_ptr(), mu.data_ptr(), out.data_ptr())
        return out

    return f


def feasible_inputs_torch(gen: Generated, u):
    """:func:`regsym.solution.steady.feasible_inputs` on a tensor, where it is: [B] bool."""
    ok = torch.isfinite(u).all(-1)
    for name, (lo, hi) in gen.meta["input_bounds"].items():
        k = gen.meta["inputs"].index(name)
        if lo is not None:
            ok &= u[..., k] > lo if lo == 0.0 else u[..., k] >= lo
        if hi is not None:
            ok &= u[..., k] <= hi
    return ok


def simulate(
    gen: Generated,
    feedforward,
    K: np.ndarray,
    w0,
    mu,
    *,
    T: float = 30.0,
    dt: float = 0.01,
    x_offset=None,
    state_bound: float = 1e3,
    record_every: int = 0,
    controller=None,
    plant: str = "c",
    plant_mu=None,
    device: str | torch.device = "cpu",
    progress=None,
) -> SimResult:
    """Batched RK4 of plant + exosystem under u = c(w) + K (x - pi(w)); x(0) = pi(w(0)) + offset.

    ``controller(x, w, mu) -> u`` (float64 tensors), when given, replaces that law (e.g. an
    exported C controller); ``feedforward`` (a :class:`regsym.solution.feedforward.Feedforward` or a function)
    then gives x(0) only. A row-aligned feedforward (``row_aligned``: one Solution per row) is always
    called on the whole batch, and the frozen rows' outputs are discarded. Such a feedforward with
    ``along(W [B, P, nw], mu) -> (pi [B, P, nx], c [B, P, nu])`` is asked once per CHUNK steps
    for every RK4 stage of them (w(t) does not depend on the state: :func:`exo_stages`), and the
    steps then integrate only the plant. ``plant``: "c" evaluates the plant's field through the
    generated C (:func:`c_plant`; the torch code where it cannot be built), "torch" the torch code.

    ``plant_mu`` [B, nmu], when given, is the parameter vector the plant and its error run at (a
    family's other member than the regulator assumes, which sees ``mu``: a mismatch), default mu.

    ``device``: where every tensor of the loop lives (``feedforward`` and ``controller`` must give
    tensors there: :func:`regsym.solution.feedforward.feedforward_on`); the C plant is the CPU's, so on another
    device the plant is the torch code. The results are numpy arrays either way.

    ``progress``, when given, is called every PROGRESS_STEPS steps and at the last with
    ``{"phase": "simulation", "step": k, "of": steps}``.
    """
    gen.require_continuous("the RK4 closed loop (regsym.closed_loop.discrete steps a discrete-time one)")
    steps = check_horizon(T, dt)
    feedforward = as_feedforward(feedforward)
    row_aligned = feedforward.row_aligned
    meta = gen.meta
    dev = torch.device(device)
    w = torch.tensor(np.array(np.atleast_2d(w0), dtype=float), device=dev)  # a copy: integrated in place
    mu = torch.tensor(np.array(np.atleast_2d(mu), dtype=float), device=dev)
    mp = mu if plant_mu is None else torch.tensor(np.array(np.atleast_2d(plant_mu), dtype=float), device=dev)
    Bn = len(w)
    Kt = torch.as_tensor(K, dtype=torch.float64, device=dev)
    f, s, h = gen.torch.dynamics, gen.torch.exo_field, gen.torch.output
    if plant == "c":
        f = (c_plant(gen) if dev.type == "cpu" else None) or f
    elif plant != "torch":
        raise OptionError("plant", plant, "choose c or torch")
    pi0, _ = feedforward(w, mu)
    x = pi0.clone()
    if x_offset is not None:
        x = x + torch.as_tensor(x_offset, dtype=torch.float64, device=dev)

    ahead = row_aligned and controller is None and feedforward.along is not None
    table = {}  # when ahead: the chunk's stage points' fields and feedforward, [B, 4 CHUNK, .]

    def control(x, w, mu, j=None):
        if controller is not None:
            return controller(x, w, mu)
        pi, c = (table["pi"][:, j], table["c"][:, j]) if j is not None else feedforward(w, mu)
        return c + (x - pi) @ Kt.T

    def rhs(x, w, mu, m_plant, j=None):
        u = control(x, w, mu, j)
        return f(x, u, w, m_plant), s(w, mu) if j is None else table["s"][:, j], u

    alive = torch.ones(Bn, dtype=torch.bool, device=dev)
    t_end = np.full(Bn, T)
    reason = [""] * Bn
    p = int(meta["errors"])
    sum_e = torch.zeros(Bn, p, dtype=torch.float64, device=dev)
    max_e = torch.zeros(Bn, p, dtype=torch.float64, device=dev)
    e = h(x, w, mp).abs()
    sum_e += 0.5 * e
    max_e = torch.maximum(max_e, e)
    rec_t, rec = [], {"e": [], "w1": [], "w": [], "u": []}
    for k in range(1, steps + 1):
        idx = alive.nonzero().squeeze(-1)
        if len(idx) == 0:
            break
        if row_aligned:  # the feedforward knows its rows by position: step them all, keep the live ones
            idx = torch.arange(Bn, device=dev)
        xa, wa, ma, pa = x[idx], w[idx], mu[idx], mp[idx]
        j = None
        if ahead:
            j = 4 * ((k - 1) % CHUNK)
            if j == 0:
                assert feedforward.along is not None  # ahead
                W, table["s"], _ = exo_stages(gen, wa, ma, dt, min(CHUNK, steps - k + 1))
                table["pi"], table["c"] = feedforward.along(W, ma)
        k1x, k1w, u1 = rhs(xa, wa, ma, pa, j)
        k2x, k2w, _ = rhs(xa + 0.5 * dt * k1x, wa + 0.5 * dt * k1w, ma, pa, None if j is None else j + 1)
        k3x, k3w, _ = rhs(xa + 0.5 * dt * k2x, wa + 0.5 * dt * k2w, ma, pa, None if j is None else j + 2)
        k4x, k4w, _ = rhs(xa + dt * k3x, wa + dt * k3w, ma, pa, None if j is None else j + 3)
        xn = xa + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        wn = wa + dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
        # divergence: non-finite, out of bound, or an input outside its bounds
        bad_state = ~torch.isfinite(xn).all(-1) | (xn.abs() > state_bound).any(-1)
        bad_input = ~feasible_inputs_torch(gen, u1)
        live = alive[idx]
        bad = (bad_state | bad_input) & live
        for j, by_state in zip(idx[bad].tolist(), bad_state[bad].tolist()):
            t_end[j] = (k - 1) * dt
            reason[j] = f"state non-finite or beyond {state_bound:g}" if by_state else "input outside its bounds"
        keep = live & ~bad
        good = idx[keep]
        x[good], w[good] = xn[keep], wn[keep]
        alive[idx[bad]] = False
        e = h(x[good], w[good], mp[good]).abs()
        weight = 0.5 if k == steps else 1.0  # trapezoidal mean over [0, T]
        sum_e[good] += weight * e
        max_e[good] = torch.maximum(max_e[good], e)
        if record_every and k % record_every == 0:
            rec_t.append(k * dt)
            ee = h(x, w, mp)
            rec["e"].append(ee.cpu().numpy().copy())
            rec["w1"].append(w[:, 0].cpu().numpy().copy())
            rec["w"].append(w.cpu().numpy().copy())
            rec["u"].append(control(x, w, mu).cpu().numpy().copy())
        if progress is not None and (k % PROGRESS_STEPS == 0 or k == steps):
            progress({"phase": "simulation", "step": k, "of": steps})
    diverged = ~alive.cpu().numpy()
    mean = (sum_e / steps).cpu().numpy()
    mean[diverged] = np.nan
    res = SimResult(
        t_end=t_end, diverged=diverged, reason=reason, mean_abs_error=mean, max_abs_error=max_e.cpu().numpy()
    )
    if record_every:
        res.times = np.array(rec_t)
        # diverged before a sample: empty traces
        empty = {"e": (Bn, 0, p), "w1": (Bn, 0), "w": (Bn, 0, w.shape[1]), "u": (Bn, 0, len(meta["inputs"]))}
        res.traces = {k: np.stack(v, axis=1) if v else np.zeros(empty[k]) for k, v in rec.items()}
    return res
