"""The Solution protocol: (w, mu) -> full steady state, whichever solver made it.

A Solution supplies the jet of its unknowns (sigma, L_s sigma, L_s^2 sigma) at
points (w, mu) and says where it is valid; :func:`steady_state` turns that into
every state and input by name through the model's generated reconstruction,
plus feasibility against the input bounds. On disk a Solution is a folder:

* ``solution.json`` -- kind, model, formulation, hash of the generated code,
  config, versions, metrics, solve statistics;
* ``arrays.npz`` -- its coefficients or weights.

``solution.json`` records the sha256 of every file regsym wrote into the folder and a digest
of its own content (``integrity``). A folder saved before its computation ended (a training's
checkpoint) records why it is not finished (``unfinished``): every reader refuses it
(:func:`refuse_unfinished`) but the training that resumes it.

Loading a folder is :func:`regsym.solution.loader.load_solution`'s
(which imports every kind); this module imports no solver: each kind's class registers itself
(:func:`register`) and checks its own arrays (:meth:`Solution.check_layout`).
"""

from __future__ import annotations

import abc
import hashlib
import io
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .. import __version__
from ..errors import InputError, NumericalError, OptionError
from ..fsutil import write_tree_atomically
from ..symbolic.generated import Generated
from .steady import feasible_inputs, is_tensor, orbit_w

if TYPE_CHECKING:  # torch is imported where a computation needs it: evaluating a PINN does not
    import torch

SOLUTION_JSON = "solution.json"
ARRAYS = "arrays.npz"
UNFINISHED = "unfinished"  # solution.json's record of a folder saved before its computation ended
_KINDS: dict = {}


def register(kind: str):
    """Class decorator: make a Solution class loadable by its kind."""

    def deco(cls):
        cls.kind = kind
        _KINDS[kind] = cls
        return cls

    return deco


def solution_class(kind: str) -> type[Solution] | None:
    """The Solution class registered for ``kind``, or None (its module not imported, or no such kind)."""
    return _KINDS.get(kind)


@dataclass(frozen=True)
class Region:
    """Where a Solution was computed: ``|w| <= radius`` (on the circle ``|w| = radius`` only where
    ``on_orbit``; no bound where radius is None) and mu in the box [mu_lo, mu_hi] ([p] each; equal
    for a Solution at one mu)."""

    radius: float | None
    on_orbit: bool
    mu_lo: np.ndarray
    mu_hi: np.ndarray

    @property
    def single_mu(self) -> bool:
        """Whether the Solution is for one exosystem parameter vector (a baseline), not a range."""
        return bool(np.array_equal(self.mu_lo, self.mu_hi))


@dataclass
class Solution(abc.ABC):
    """Base class. Subclasses implement :meth:`tensor_jet`, :meth:`valid` and :meth:`region`."""

    gen: Generated
    formulation: str
    arrays: dict
    config: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    kind = "abstract"
    required_arrays: ClassVar[tuple] = ()  # a class constant, not a field (else every instance gets ())
    # the tolerance on the estimated error of a kind that estimates it (a PINN, a Taylor series; eval
    # sets it), and a PINN's measured error map: none by default (class attributes, not fields)
    # (a type comment: an annotation would make them dataclass fields)
    tol = None  # type: float | None
    error_map = None  # type: dict | None

    @property
    def anchor(self) -> str:
        """How a steady state that is not unique was pinned (regsym.solution.solvability): "refuse" (the
        default: it was unique, or would have been refused) or "min-norm"; config.anchor."""
        return self.config.get("anchor", "refuse")

    def check_arrays(self, where) -> None:
        """Refuse arrays that do not belong to this Solution: a missing or unexpected name, a
        shape or dtype that does not fit the model's manifest or the Solution's metadata, a
        non-finite number (InputError naming ``where``, the array and what is wrong)."""
        for k in self.required_arrays:
            if k not in self.arrays:
                raise InputError(where, ARRAYS, f"lacks array {k!r}: truncated or not a {self.kind} Solution")
        for k, a in self.arrays.items():
            if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
                dt = a.dtype if isinstance(a, np.ndarray) else type(a).__name__
                raise InputError(where, f"{ARRAYS}: {k}", f"dtype {dt} is not a real number type")
            bad = _non_finite(self.kind, k, a)
            if bad:
                raise InputError(
                    where,
                    f"{ARRAYS}: {k}",
                    f"holds {bad} non-finite value(s) of {a.size} "
                    "(NaN or inf): corrupt, or saved from a failed computation",
                )
        self.check_layout(where)

    def check_layout(self, where) -> None:  # noqa: B027 (a hook: the base class has no layout to check)
        """Refuse arrays whose names, shapes or dtypes do not fit this kind's layout for the model
        and the Solution's metadata (InputError naming ``where`` and the array); each kind its own."""

    # whether `regsym export` can write this kind as a controller (a PINN: valid over a whole range)
    exportable: ClassVar[bool] = False

    def jet(self, w, mu):
        """(sigma, d1, d2), each [N, K] float64, at points w [N, nw], mu [N, nmu]: torch tensors
        (on the CPU) for torch tensors, numpy arrays for anything else. Each kind computes it in
        torch (:meth:`tensor_jet`), as the network and the generated code do, so a caller in torch
        (:func:`apply_to_jet`) converts nothing."""
        import torch

        with torch.no_grad():
            out = self.tensor_jet(_points(w), _points(mu))
        return out if is_tensor(w) else tuple(o.numpy() for o in out)

    def numpy_jet(self, w: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(sigma, d1, d2) as :meth:`jet` gives them, computed in NumPy without importing torch, at
        float64 arrays w [N, nw], mu [N, nmu]; None for a kind that has no such path (its callers
        then take :meth:`jet`'s). A PINN has one: :func:`steady_state` of a network (``regsym
        eval``) then starts without torch's import."""
        return None

    @abc.abstractmethod
    def tensor_jet(self, w: torch.Tensor, mu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(sigma, d1, d2), each [N, K] float64 tensors, at w [N, nw], mu [N, nmu] (float64 tensors)."""

    @abc.abstractmethod
    def region(self) -> Region:
        """The (w, mu) region the Solution was computed for (:meth:`in_domain` is membership)."""

    def reference_points(self, n_phase: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """Points (w, mu) [N, 2], [N, p] covering the Solution's region: ``n_phase`` phases on its
        orbit, or on 13 circles from 0 to its radius, at its mu or at 6 values across its mu range."""
        reg = self.region()
        if reg.radius is None:
            raise OptionError("reference", self.kind, "the Solution declares no radius to place points on")
        th = np.linspace(0, 2 * np.pi, n_phase, endpoint=False) + 0.01
        radii = [reg.radius] if reg.on_orbit else list(np.linspace(0, reg.radius, 13))
        mus = [reg.mu_lo] if reg.single_mu else [np.array(m) for m in np.linspace(reg.mu_lo, reg.mu_hi, 6)]
        w = [orbit_w(r, th) for m in mus for r in radii]
        mu = [np.repeat(np.atleast_1d(m)[None], n_phase, 0) for m in mus for r in radii]
        return np.vstack(w), np.vstack(mu)

    def training_points(self) -> list | None:
        """The (radius, mu) pairs the Solution was fitted at, where it was trained on circles (a
        grid marks them), or None (a baseline solves its equations, it is not trained)."""
        return None

    @abc.abstractmethod
    def valid(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """[N] bool: inside the region this Solution is valid for."""

    def in_domain(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """[N] bool: inside the region the Solution was computed for (comparisons use this; ``valid``
        may be stricter, e.g. a PINN's measured error above its tolerance)."""
        return self.valid(w, mu)

    def error_estimate(self, w: np.ndarray, mu: np.ndarray) -> np.ndarray | None:
        """[N] estimated max error over states and inputs (nan: unknown), or None where the
        Solution carries no measured error (a baseline's accuracy is its solver tolerance)."""
        return None

    def invalid_reason(self, w: np.ndarray, mu: np.ndarray) -> list[str]:
        """Per point, why it is not valid ('' where it is)."""
        ok = self.valid(np.atleast_2d(w), np.atleast_2d(mu))
        return [
            "" if v else f"outside the region this {self.kind} Solution is valid for ({self.describe_validity()})"
            for v in ok
        ]

    def describe_validity(self) -> str:
        """Where the Solution is valid, in words (the base class: nothing to say)."""
        return ""

    def extra_files(self) -> dict:
        """Further files of the folder ({name: bytes}), e.g. a training history."""
        return {}

    @classmethod
    def unfinished_reason(cls, meta: dict) -> str | None:
        """Why the folder whose solution.json is ``meta`` holds no finished Solution (its
        ``unfinished`` record: a checkpoint saved while the computation ran), or None."""
        why = meta.get(UNFINISHED)
        return None if why is None else str(why)

    # --- on disk -------------------------------------------------------------------
    def save(self, folder: Path, *, unfinished: str | None = None) -> Path:
        """Write the folder atomically; NumericalError (nothing written, the folder keeps what it
        held) if an array holds a non-finite number: a failed state is never saved as a Solution.
        ``unfinished``: why this is not a finished Solution (a training's checkpoint, saved while
        it runs), recorded in solution.json: loading the folder is then refused but to resume it."""
        folder = Path(folder)
        for k, a in self.arrays.items():
            bad = _non_finite(self.kind, k, np.asarray(a))
            if bad:
                raise NumericalError(
                    f"{folder}: not saved: the {self.kind} Solution's array {k!r} holds "
                    f"{bad} non-finite value(s) of {np.size(a)}; the folder keeps what it held"
                )
        buf = io.BytesIO()
        np.savez(buf, **self.arrays)
        meta = {
            "kind": self.kind,
            "model": self.gen.name,
            "formulation": self.formulation,
            "code_hash": self.gen.code_hash,
            "config": self.config,
            "metrics": self.metrics,
            "stats": self.stats,
            "validity": self.describe_validity(),
            "versions": {
                "regsym": __version__,
                "torch": _torch_version(),
                "numpy": np.__version__,
                "python": platform.python_version(),
            },
        }
        files = {ARRAYS: buf.getvalue(), **self.extra_files()}
        if unfinished is not None:
            meta[UNFINISHED] = unfinished
        meta = _jsonable(meta)
        meta["integrity"] = {"files": {n: _sha256(b) for n, b in sorted(files.items())}, "metadata": _meta_digest(meta)}
        files[SOLUTION_JSON] = (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()
        write_tree_atomically(folder, files)
        return folder


def refuse_unfinished(folder: Path, meta: dict, cls: type[Solution]) -> None:
    """InputError naming ``folder`` where its solution.json ``meta`` (of kind ``cls``) is not a
    finished Solution (:meth:`Solution.unfinished_reason`): a checkpoint has no validation and no
    error map, so nothing may take it for a result; its remedy is resuming it (``resume``)."""
    why = cls.unfinished_reason(meta)
    if why is not None:
        raise InputError(
            folder,
            UNFINISHED,
            f"not a finished Solution: {why}; only resuming that training reads it (or train again)",
            remedy={"resume": str(folder)},
        )


# arrays where +inf is a value, not a failure: a Taylor series whose decay radius is unknown
_INFINITE_OK = {("taylor", "decay_radius")}


def _non_finite(kind: str, name: str, a: np.ndarray) -> int:
    """How many values of a float array are NaN or inf (+inf not counted where it is a value)."""
    if a.dtype.kind not in "fc":
        return 0
    ok = np.isfinite(a)
    if (kind, name) in _INFINITE_OK and a.dtype.kind == "f":
        ok |= np.isposinf(a)
    return int(a.size - ok.sum())


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _meta_digest(meta: dict) -> str:
    """sha256 of solution.json's content (without its integrity record), key order and layout aside."""
    body = {k: v for k, v in meta.items() if k != "integrity"}
    return _sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())


def _torch_version() -> str:
    import torch

    return torch.__version__


def _points(a) -> torch.Tensor:
    """Points [N, n] as a float64 tensor (a tensor kept as it is where it is one already)."""
    import torch

    t = a if isinstance(a, torch.Tensor) else torch.as_tensor(np.asarray(a, dtype=float))
    return torch.atleast_2d(t.to(torch.float64))


def apply_to_jet(sol: Solution, fn, w, mu):
    """A generated function of (sigma, d1, d2, w, mu) applied to the Solution's jet at (w, mu)
    [N, nw], [N, nmu] (numpy or torch); returns torch float64 tensors, no autograd. The points
    become tensors once; the jet and ``fn`` are torch."""
    import torch

    w, mu = _points(w), _points(mu)
    sig, d1, d2 = sol.jet(w, mu)
    with torch.no_grad():
        return fn(sig, d1, d2, w, mu)


def steady_state(sol: Solution, w, mu, validity: bool = True) -> dict:
    """Every state and input by name at points (w, mu), with 'valid' and 'feasible' [N] ('valid'
    left out with ``validity`` False: for callers that compare or simulate values, which need not
    pay for a Solution's validity, e.g. a PINN's orbit checks)."""
    w = np.atleast_2d(np.asarray(w, dtype=float))
    mu = np.atleast_2d(np.asarray(mu, dtype=float))
    pi, c = reconstructed(sol, w, mu)
    meta = sol.gen.meta
    out = {n: w[:, k] for k, n in enumerate(meta["exo_states"])}
    out.update({n: mu[:, k] for k, n in enumerate(meta["exo_params"])})
    out.update({n: pi[:, k] for k, n in enumerate(meta["states"])})
    out.update({n: c[:, k] for k, n in enumerate(meta["inputs"])})
    if validity:
        out["valid"] = sol.valid(w, mu)
    out["feasible"] = feasible_inputs(sol.gen, c) & np.all(np.isfinite(pi), axis=-1)
    return out


def reconstructed(sol: Solution, w: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pi, c) [N, n], [N, m] at float64 points: in NumPy where the Solution and the generated
    code both have a NumPy path (a PINN's: no torch imported), otherwise through torch. Both
    compute the same expressions in float64; they agree to round-off (tests/test_numpy_path.py).
    Non-finite values come out as they are (the callers mark them infeasible), without warnings."""
    fn = sol.gen.numpy_reconstruct_fn(sol.formulation)
    jet = sol.numpy_jet(w, mu) if fn is not None else None
    if fn is None or jet is None:
        pi, c = apply_to_jet(sol, sol.gen.reconstruct_fn(sol.formulation), w, mu)
        return pi.numpy(), c.numpy()
    return reconstructed_from_jet(sol, jet, w, mu)


def reconstructed_from_jet(sol: Solution, jet, w: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pi, c) [N, n], [N, m] of a given jet (sigma, d1, d2), NumPy arrays [N, K], at float64 points:
    the generated NumPy reconstruction where the code has one, else torch's (a jet that is not the
    Solution's own, e.g. the orbit check's corrected one). Non-finite values come out as they are."""
    fn = sol.gen.numpy_reconstruct_fn(sol.formulation)
    if fn is None:
        import torch

        with torch.no_grad():
            pi, c = sol.gen.reconstruct_fn(sol.formulation)(*(torch.as_tensor(v) for v in (*jet, w, mu)))
        return pi.numpy(), c.numpy()
    with np.errstate(all="ignore"):
        return fn(*jet, w, mu)


def residual(sol: Solution, w, mu) -> np.ndarray:
    """Residual rows [N, r] of the Solution's own formulation at (w, mu)."""
    return apply_to_jet(sol, sol.gen.residual_fn(sol.formulation), w, mu).numpy()


# --- what a kind's arrays must look like: the helpers of each kind's check_layout ----------------------
# Each kind checks its own layout (its check_layout) against the model's generated manifest (K
# unknowns, p exosystem parameters, nw exosystem states) and its own metadata (its config: mu,
# radius, order; a PINN's dtype and parameter ranges). Arrays a kind does not know are allowed for
# the baselines (a newer solver may store more), not for a PINN, whose every weight must fit the network.


def array_error(where, name, problem) -> InputError:
    """The InputError for array ``name`` of the folder's arrays.npz."""
    return InputError(where, f"{ARRAYS}: {name}", problem)


def check_shape(sol: Solution, where, name: str, shape, kind: str = "f") -> None:
    """Array ``name`` is of a float (``kind`` "f") or an integer ("i") type and of ``shape``."""
    a = sol.arrays[name]
    if a.dtype.kind not in ("iu" if kind == "i" else "f"):
        raise array_error(where, name, f"dtype {a.dtype} is not {'an integer' if kind == 'i' else 'a float'} type")
    if tuple(a.shape) != tuple(shape):
        raise array_error(
            where,
            name,
            f"shape {tuple(a.shape)} does not fit {sol.gen.name} ({sol.formulation}): "
            f"expected {tuple(shape)}; not this model's {sol.kind} Solution",
        )


def close(a, b, rel: float = 1e-9) -> bool:
    """Whether a and b agree to ``rel`` relative to the larger of 1, |a| and |b|."""
    return abs(float(a) - float(b)) <= rel * max(1.0, abs(float(a)), abs(float(b)))


def layout_dims(sol: Solution) -> tuple[int, int, int]:
    """(K unknowns of the Solution's formulation, p exosystem parameters, nw exosystem states)."""
    meta = sol.gen.meta
    return len(sol.gen.formulation(sol.formulation)["sigma"]), len(meta["exo_params"]), len(meta["exo_states"])


def refuse_unexpected(sol: Solution, where, expected) -> None:
    """InputError for an array outside ``expected``."""
    extra = sorted(set(sol.arrays) - set(expected))
    if extra:
        raise array_error(
            where,
            extra[0],
            f"unexpected array in a {sol.kind} Solution (has {', '.join(extra)}): not this kind's arrays",
        )


def check_radius_array(sol: Solution, where, cfg_radius) -> None:
    """The array ``radius`` is positive and matches the config's radius (where it records one)."""
    r = float(sol.arrays["radius"])
    if not r > 0:
        raise array_error(where, "radius", f"must be positive, got {r:g}")
    if isinstance(cfg_radius, (int, float)) and not isinstance(cfg_radius, bool) and not close(r, cfg_radius):
        raise array_error(where, "radius", f"{r:g} does not match the Solution's config radius {cfg_radius:g}")
