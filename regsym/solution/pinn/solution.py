"""The PINN Solution: a trained network, the region it was trained for, and its measured error.

Loading a trained PINN (eval, compare, export, grid) needs this module only, not the trainer.
``solution.json`` carries, besides the training config, an *error map* (``metrics.error_map``,
see :mod:`regsym.solution.accuracy`): the worst error of every state and input measured against orbit
collocation on a grid of (r, mu) at the end of training. :meth:`PINNSolution.error_estimate`
measures the error on each point's own orbit (:mod:`regsym.solution.orbit_check`) and reads the
map where that check does not apply; :meth:`PINNSolution.valid` is true only where the estimate is
within the tolerance asked for (``tol``), never where the error is known to be large or is
unknown, and nowhere without a map. ``output`` says which values the jets give: the network's
("network", the class default: training, validation and export) or, on each orbit the check
refines, the orbit's collocation solution reached from them ("refined", what the command line
gives); the estimate is then the refined values'.
"""

from __future__ import annotations

import io
import itertools
import json
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from .. import torus_map
from ..accuracy import check_error_map, estimate
from ..protocol import (
    ARRAYS,
    Region,
    Solution,
    array_error,
    check_radius_array,
    check_shape,
    layout_dims,
    refuse_unexpected,
    register,
)
from ..steady import orbit_w
from .arrays import PREFIX, NetworkArrays, layer_count, layer_keys
from .config import to_toml

if TYPE_CHECKING:  # torch and the network are imported where they are used: eval needs neither
    import torch

    from ..orbit_check import OrbitCheck  # and the orbit check (CasADi) only where it runs
    from .network import RegulatorNet
DEFAULT_TOL = 1e-4
ORBIT_SAFETY = 1.25  # the orbit check's error times this is the estimate: above 1 / (1 - CONTRACTION), docs/pinn.md
ORBIT_CACHE = 4096  # orbits whose checks a Solution keeps
# refined values are given this fraction of the radius beyond the trained disc too (valid there they
# are not): a closed loop's RK4 stages on the disc's edge step that far out
REFINE_BEYOND = 1e-3
ORBIT_PHASES = 64  # the orbit mean of the minimum-norm projection (trapezoidal: spectrally accurate)
ORBIT_BLOCK = 128  # orbits whose means are taken at once (ORBIT_PHASES points each)


@register("pinn")
class PINNSolution(Solution):
    required_arrays = ("radius", "mu_lo", "mu_hi")
    exportable = True
    net: RegulatorNet | None = None
    _arrays_net: NetworkArrays | None = None  # the weights as NumPy arrays in its dtype, for numpy_jet
    _tol: float | None = None
    checkpoint_state: dict | None = None  # the optimizer's state a training leaves (checkpoint.pt), if any
    _orbit_cache = None  # type: dict | None  # (radius, mu) -> OrbitCheck: orbit_checks
    estimator = "orbit"  # what error_estimate uses: "orbit" (the orbit check, the map where it cannot apply) or "map"
    # what the jets give: "network" (the network's own; training, validation and export use it) or
    # "refined" (on each orbit the check refines, Newton's refinement of it: eval, compare, grid)
    output = "network"

    def network(self) -> RegulatorNet:
        """The RegulatorNet, built from the stored arrays on first use and kept."""
        if self.net is None:
            cfg = self.config
            net = build_network_from_arrays(self, cfg)
            self.net = net
        return self.net

    @property
    def anchor(self) -> str:
        """How a steady state that is not unique was pinned: "refuse" (it was unique) or "min-norm"."""
        return self.config.get("anchor", {}).get("rule", "refuse")

    def _net_jet(self, w: torch.Tensor, mu: torch.Tensor):
        """The network's jet at float64 tensors w, mu, in the network's dtype, returned as float64."""
        import torch

        from .network import lie_jet

        net = self.network()
        dt = next(net.parameters()).dtype
        with torch.no_grad():
            step = self.gen.torch.exo_field if self.gen.discrete else None  # discrete: sigma one step ahead
            out = lie_jet(net, w.to(dt), mu.to(dt), self.gen.torch.exo_jet, step=step)
        return tuple(o.to(torch.float64) for o in out)

    def tensor_jet(self, w, mu):
        """(sigma, d1, d2) at w, mu: the network's (:meth:`network_tensor_jet`), or with ``output``
        "refined" its Newton refinement on each point's orbit where there is one (:meth:`numpy_jet`)."""
        if self.output != "refined":
            return self.network_tensor_jet(w, mu)
        import torch

        jet = self._refined(tuple(v.numpy() for v in self.network_tensor_jet(w, mu)), w.numpy(), mu.numpy())
        return tuple(torch.as_tensor(v) for v in jet)

    def network_tensor_jet(self, w, mu):
        """(sigma, d1, d2) at w, mu from the network; with the min-norm anchor, sigma less its mean along
        the trim's null space over the orbit through each point."""
        s, d1, d2 = self._net_jet(w, mu)
        if self.anchor != "min-norm":
            return s, d1, d2
        import torch

        # the minimum-norm member: no mean along the trim's null space N on the orbit through each
        # point (a function constant on orbits, so the Lie derivatives d1, d2 are unchanged)
        N = torch.as_tensor(np.asarray(self.config["anchor"]["null"], dtype=float))  # [K, dim]
        # each distinct orbit once (a kink check's 8192 phases share one), in blocks of orbits: the
        # network at ORBIT_PHASES points per orbit would otherwise take gigabytes
        orbits, which = torch.unique(
            torch.cat([torch.hypot(w[:, 0], w[:, 1])[:, None], mu], dim=1), dim=0, return_inverse=True
        )
        th = torch.as_tensor(2 * np.pi * np.arange(ORBIT_PHASES) / ORBIT_PHASES)
        means = []
        for block in torch.split(orbits, ORBIT_BLOCK):
            W = orbit_w(block[:, :1], th).reshape(-1, 2)
            s_orbit = self._net_jet(W, block[:, 1:].repeat_interleave(ORBIT_PHASES, 0))[0]
            means.append(s_orbit.reshape(len(block), ORBIT_PHASES, -1).mean(dim=1))
        # discrete time: d1 = sigma(s(w)) lies on the same orbit, shifted alike
        shift = (torch.cat(means)[which] @ N) @ N.T
        return s - shift, (d1 - shift if self.gen.discrete else d1), d2

    def numpy_jet(self, w, mu):
        """:meth:`tensor_jet` in NumPy (no torch imported; None where the generated code has no NumPy
        module): the network's (:meth:`network_numpy_jet`), or with ``output`` "refined", on each
        point's orbit where the orbit check refined it, the refined steady state's
        (:meth:`.orbit_check.OrbitCheck.refined_jet` at the point's phase)."""
        jet = self.network_numpy_jet(w, mu)
        if jet is None or self.output != "refined":
            return jet
        return self._refined(jet, np.atleast_2d(np.asarray(w, dtype=float)), np.atleast_2d(np.asarray(mu, dtype=float)))

    def network_jet(self, w, mu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The network's own (sigma, d1, d2) as float64 NumPy arrays, whatever ``output`` says: its
        NumPy path where there is one, else torch's."""
        jet = self.network_numpy_jet(w, mu)
        if jet is not None:
            return jet
        import torch

        with torch.no_grad():
            out = self.network_tensor_jet(
                *(torch.atleast_2d(torch.as_tensor(np.asarray(a, dtype=float))) for a in (w, mu))
            )
        return tuple(o.numpy() for o in out)  # type: ignore[return-value]

    def _refined(self, jet, w: np.ndarray, mu: np.ndarray):
        """``jet`` (the network's at w, mu) with the rows on orbits the check refined replaced by the
        refined steady state at their phases (also up to REFINE_BEYOND past the trained radius)."""
        if not self.checks_orbits:
            return jet
        from ..steady import orbit_phase

        sig, d1, d2 = (np.array(v, dtype=float) for v in jet)
        by_orbit: dict[int, list[int]] = {}
        checks = self.orbit_checks(w, mu, beyond=REFINE_BEYOND)
        for i, c in enumerate(checks):
            if c is not None and c.refined is not None:
                by_orbit.setdefault(id(c), []).append(i)
        for rows in by_orbit.values():
            c = checks[rows[0]]
            assert c is not None
            s_r, d1_r, d2_r = c.refined_jet(orbit_phase(w[rows]))
            sig[rows], d1[rows], d2[rows] = s_r, d1_r, d2_r
        return sig, d1, d2

    def network_numpy_jet(self, w, mu):
        """:meth:`network_tensor_jet` in NumPy (no torch imported): the network's jet
        (:meth:`NetworkArrays.forward_jet`) in the network's dtype, returned as float64, with the
        min-norm anchor's orbit mean removed alike. None where the generated code has no NumPy
        module (derived before it had one)."""
        module = self.gen.numpy
        if module is None:
            return None
        dtype = np.dtype(self.config["train"]["optim"]["dtype"])
        if self._arrays_net is None:  # the weights in the network's dtype, cast once
            self._arrays_net = NetworkArrays.from_arrays(self.arrays).astype(dtype)
        data = self._arrays_net

        def net_jet(w, mu):  # the exosystem's jet in the network's dtype too, as lie_jet has it
            if self.gen.discrete:  # (sigma(w), sigma(s(w)), 0): one step ahead
                z = np.zeros_like(w, dtype=dtype)
                ahead = np.asarray(module.exo_field(w.astype(dtype), mu.astype(dtype)))
                with np.errstate(all="ignore"):
                    now, nxt = (data.forward_jet(p, mu, z, z, dtype=dtype)[0] for p in (w, ahead))
                return now.astype(float), nxt.astype(float), np.zeros_like(now, dtype=float)
            s, ds = module.exo_jet(w.astype(dtype), mu.astype(dtype))
            with np.errstate(all="ignore"):
                out = data.forward_jet(w, mu, s, ds, dtype=dtype)
            return tuple(o.astype(float) for o in out)

        w, mu = np.atleast_2d(np.asarray(w, dtype=float)), np.atleast_2d(np.asarray(mu, dtype=float))
        sig, d1, d2 = net_jet(w, mu)
        if self.anchor != "min-norm":
            return sig, d1, d2
        N = np.asarray(self.config["anchor"]["null"], dtype=float)  # [K, dim]
        th = 2 * np.pi * np.arange(ORBIT_PHASES) / ORBIT_PHASES
        orbits, which = np.unique(np.column_stack([np.hypot(w[:, 0], w[:, 1]), mu]), axis=0, return_inverse=True)
        means = []
        for start in range(0, len(orbits), ORBIT_BLOCK):  # each distinct orbit once, in blocks (tensor_jet)
            block = orbits[start : start + ORBIT_BLOCK]
            s_orbit = net_jet(orbit_w(block[:, :1], th).reshape(-1, 2), np.repeat(block[:, 1:], ORBIT_PHASES, 0))[0]
            means.append(s_orbit.reshape(len(block), ORBIT_PHASES, -1).mean(axis=1))
        shift = (np.concatenate(means)[which.reshape(-1)] @ N) @ N.T
        return sig - shift, (d1 - shift if self.gen.discrete else d1), d2

    @property
    def domain(self):
        """Several tones: the product of the tones' discs and the biases' ranges it was trained on
        (:class:`regsym.solution.baseline.series_domain.SeriesDomain`)."""
        from ..baseline.series_domain import SeriesDomain

        return SeriesDomain.of_arrays(self.gen, self.arrays)

    def region(self) -> Region:
        """The disc |w| <= radius over the trained mu range (several tones: no single radius)."""
        return Region(
            float(self.arrays["radius"]) if self.gen.one_tone else None,
            False,
            np.ravel(np.asarray(self.arrays["mu_lo"], dtype=float)),
            np.ravel(np.asarray(self.arrays["mu_hi"], dtype=float)),
        )

    def reference_points(self, n_phase: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """One tone: the protocol's circles; several: tori spread over the product
        (:meth:`.SeriesDomain.reference_points`, n_phase / 4 phases each) at 3 values of each
        parameter (or its one value)."""
        if self.gen.one_tone:
            return super().reference_points(n_phase)
        w = self.domain.reference_points(max(1, n_phase // 4))
        lo, hi = self.arrays["mu_lo"], self.arrays["mu_hi"]
        mus = np.array(list(itertools.product(*[np.linspace(a, b, 3) if b > a else [a] for a, b in zip(lo, hi)])))
        return np.tile(w, (len(mus), 1)), np.repeat(mus, len(w), 0)

    def training_points(self) -> list | None:
        """The (radius, mu) pairs on the training circles (sampling.radius_step apart, at the
        sampling's mu values), which a grid marks."""
        samp = self.config.get("sampling", {})
        if not self.gen.one_tone:
            return None  # drawn over the product of discs, not on circles
        step = float(self.config["train"]["sampling"]["radius_step"])
        radii = [round(step * k, 6) for k in range(int(round(samp.get("radius", 0) / step)) + 1)]
        return [(r, m[0]) for r in radii for m in samp.get("mu_values", []) if m]

    def in_domain(self, w, mu):
        """[N] bool: inside the (w, mu) region the network was trained for."""
        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        lo, hi = self.arrays["mu_lo"], self.arrays["mu_hi"]
        in_box = np.all((mu >= lo - 1e-12) & (mu <= hi + 1e-12), axis=1)
        if not self.gen.one_tone:
            return self.domain.inside(w) & in_box
        r = np.hypot(w[:, 0], w[:, 1])
        return (r <= float(self.arrays["radius"]) * (1 + 1e-12)) & in_box

    @property
    def tol(self) -> float:
        """The tolerance on the estimated error (eval sets it; default: the validation's)."""
        if self._tol is not None:
            return self._tol
        return float(self.metrics.get("validation", {}).get("tol", DEFAULT_TOL))

    @tol.setter
    def tol(self, value: float) -> None:
        self._tol = float(value)

    @property
    def error_map(self) -> dict | None:
        """The error map measured by the validation (metrics.error_map), or None."""
        return self.metrics.get("error_map")

    def error_estimate(self, w, mu):
        """[N] estimated max error over states and inputs (nan: unknown), or None without an error
        map (a network is certified only once its training's validation measured it: the map's kink
        check sees features narrower than any orbit check's phases). ``estimator`` "orbit" (the
        default): at each point in the trained region, ORBIT_SAFETY times the orbit check's error on
        the orbit through it (:mod:`..orbit_check`) where the check applies (with ``output``
        "refined", of the refined values where there are some), the map's estimate elsewhere and
        wherever the map found a kink (+inf); "map": the map's alone."""
        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        by_map = self._map_estimate(w, mu)
        if by_map is None or not self.checks_orbits:
            return by_map
        from threadpoolctl import threadpool_limits

        checks = self.orbit_checks(w, mu)
        est = np.array(by_map, dtype=float)
        refined = self.output == "refined"
        with threadpool_limits(limits=1, user_api="blas"):  # the checks' errors are measured here, when first asked
            for i, c in enumerate(checks):
                if c is not None and c.applies:
                    est[i] = ORBIT_SAFETY * (c.refined_worst if refined and c.refined is not None else c.worst)
        est[np.isposinf(by_map)] = np.inf  # a kink narrower than any check's phases: never trusted
        return est

    @property
    def checks_orbits(self) -> bool:
        """Whether :meth:`error_estimate` is the orbit check's (at points in the trained region):
        ``estimator`` "orbit", an error map, and a model and anchor the check applies to."""
        if self.estimator != "orbit" or self.error_map is None:
            return False
        from .. import orbit_check  # CasADi: only where the check may run

        return orbit_check.not_applicable(self) is None

    def no_check_reason(self) -> str:
        """Why :attr:`checks_orbits` is false, in words ('' where it is true)."""
        from .. import orbit_check

        if self.estimator != "orbit":
            return f"its estimator is {self.estimator!r}"
        if self.error_map is None:
            return "it has no error map (trained with validation.enabled = false)"
        return orbit_check.not_applicable(self) or ""

    def _map_estimate(self, w, mu):
        """[N] the error map's estimate (nan: unknown), or None without a map."""
        emap = self.error_map
        if emap is None:
            return None
        if emap.get("kind") == "torus":
            return torus_map.estimate(emap, self.gen, w, mu)
        return estimate(emap, w, mu)

    def orbit_checks(self, w, mu, beyond: float = 0.0) -> list[OrbitCheck | None]:
        """[N] the orbit check of the orbit through each point in the trained region, its radius
        widened by the fraction ``beyond`` (None elsewhere, or where the check cannot apply to the
        model), each distinct orbit checked once per call and kept for later calls (ORBIT_CACHE
        orbits at most)."""
        from .. import orbit_check

        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        if orbit_check.not_applicable(self) is not None:
            return [None] * len(w)
        inside = self.in_domain(w / (1.0 + beyond), mu)
        keys = [orbit_key(w[i], mu[i]) if inside[i] else None for i in range(len(w))]
        if self._orbit_cache is None:  # per instance (its arrays do not change)
            self._orbit_cache = {}
        cache = self._orbit_cache
        batch = {k: cache[k] for k in keys if k is not None and k in cache}
        missing = [k for k in dict.fromkeys(keys) if k is not None and k not in batch]
        if missing:
            from threadpoolctl import threadpool_limits

            # many small LAPACK calls: a second BLAS thread beside busy processes only waits for a core
            with threadpool_limits(limits=1, user_api="blas"):
                for key in missing:
                    batch[key] = orbit_check.check_orbit(self, key[0], np.array(key[1:]), jet=self.network_jet)
        for key in missing:  # kept for later calls, the oldest dropped past ORBIT_CACHE
            if len(cache) >= ORBIT_CACHE:
                cache.pop(next(iter(cache)))
            cache[key] = batch[key]
        return [None if key is None else batch[key] for key in keys]

    def valid(self, w, mu):
        """[N] bool: in the trained domain with a finite estimate within tol; nowhere without an
        error map (a network's error is unknown until it is measured)."""
        ok = self.in_domain(w, mu)
        est = self.error_estimate(w, mu)
        if est is None:
            return np.zeros_like(ok)
        return ok & np.isfinite(est) & (est <= self.tol)

    def invalid_reason(self, w, mu) -> list[str]:
        """Why each point is not valid ('' where it is)."""
        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        dom = self.in_domain(w, mu)
        est = self.error_estimate(w, mu)
        by_map = self._map_estimate(w, mu)
        checks = self.orbit_checks(w, mu) if self.checks_orbits else [None] * len(w)
        out = []
        for i in range(len(w)):
            c = checks[i]
            check = c if c is not None and c.applies else None
            if not dom[i]:
                out.append(f"outside the trained region ({self.describe_validity()})")
            elif est is None:
                out.append(
                    "its error is unknown: the Solution has no error map (trained with validation.enabled "
                    "= false, or the map was removed); train with validation to use it"
                )
            elif by_map is not None and np.isposinf(by_map[i]):
                out.append(
                    "not trusted: the network's L_s sigma has a kink (a near-step, narrower than the error "
                    "map's phases) on the orbit of a neighbouring node of its error map"
                )
            elif check is not None and check.reason:
                out.append(f"not trusted: the orbit check on the orbit through it: {check.reason}")
            elif check is not None and np.isposinf(est[i]):
                out.append("not trusted: the orbit check found values that are not finite on the orbit through it")
            elif not np.isfinite(est[i]):
                out.append(
                    f"no steady state reached: {'orbit' if self.gen.one_tone else 'torus'} collocation found no "
                    "reference at a neighbouring node of the error map (no steady state there, one that is not "
                    "unique, or no convergence), so the error is unknown"
                )
            elif est[i] > self.tol:
                by = "the orbit check" if check is not None else "the error map"
                out.append(f"estimated error {est[i]:.2e} ({by}) above the tolerance {self.tol:g}")
            else:
                out.append("")
        return out

    def check_layout(self, where) -> None:
        """Refuse a config dtype other than float32 or float64, missing or misshapen network arrays,
        arrays not of the configured dtype, and a radius that does not fit the config."""
        K, p, nw = layout_dims(self)
        n_in = nw + p
        train = self.config.get("train")
        optim = train.get("optim") if isinstance(train, dict) else None
        dtype = optim.get("dtype") if isinstance(optim, dict) else None
        if dtype not in ("float32", "float64"):
            raise InputError(
                where,
                "config.train.optim.dtype",
                f"{dtype!r} is not float32 or float64: corrupt or not a PINN Solution",
            )
        n_layers = layer_count(self.arrays)
        if n_layers == 0:
            raise InputError(
                where, ARRAYS, f"lacks the network's weights ({layer_keys(0)[0]}): truncated or not a PINN Solution"
            )
        expected = (
            {"radius", "mu_lo", "mu_hi"}
            | ({"bias_lo", "bias_hi"} if not self.gen.one_tone else set())
            | {f"net.{k}" for k in ("in_shift", "in_scale", "out_offset", "out_scale")}
        )
        fan_in = n_in
        for k in range(n_layers):
            wname, bname = layer_keys(k)
            W = self.arrays[wname]
            out = K if k == n_layers - 1 else (W.shape[0] if W.ndim == 2 else 0)
            check_shape(self, where, wname, (out, fan_in))
            if bname not in self.arrays:
                raise InputError(where, ARRAYS, f"lacks array '{bname}': truncated or not a PINN Solution")
            check_shape(self, where, bname, (out,))
            expected |= {wname, bname}
            fan_in = out
        if "net.skip.weight" in self.arrays:
            check_shape(self, where, "net.skip.weight", (K, n_in))
            expected.add("net.skip.weight")
        if "net.in_log" in self.arrays:  # which inputs enter as their logarithm: 0/1, mu columns only
            check_shape(self, where, "net.in_log", (n_in,))
            flags = self.arrays["net.in_log"]
            if not (np.all((flags == 0) | (flags == 1)) and not np.any(flags[: n_in - p])):
                raise array_error(
                    where, "net.in_log", f"{flags.tolist()} is not 0/1 on the exosystem parameters only: corrupt"
                )
            if np.any(flags[n_in - p :] * (self.arrays["mu_lo"] <= 0)):
                raise array_error(
                    where, "net.in_log", "takes the logarithm of a parameter whose range is not positive: corrupt"
                )
            expected.add("net.in_log")
        for name, n in (("in_shift", n_in), ("in_scale", n_in), ("out_offset", K), ("out_scale", K)):
            if f"net.{name}" not in self.arrays:
                raise InputError(where, ARRAYS, f"lacks array 'net.{name}': truncated or not a PINN Solution")
            check_shape(self, where, f"net.{name}", (n,))
        refuse_unexpected(self, where, expected)
        want = np.dtype(dtype)
        for k in expected:
            if k.startswith("net.") and self.arrays[k].dtype != want:
                raise array_error(where, k, f"dtype {self.arrays[k].dtype} does not match the configured {dtype}")
        T, B = len(self.gen.tones), len(self.gen.biases)
        if self.gen.one_tone:
            for name, shape in (("radius", ()), ("mu_lo", (p,)), ("mu_hi", (p,))):
                check_shape(self, where, name, shape)
            samp = self.config.get("sampling")
            check_radius_array(self, where, samp.get("radius") if isinstance(samp, dict) else None)
        else:
            for name, shape in (
                ("radius", (T,)),
                ("bias_lo", (B,)),
                ("bias_hi", (B,)),
                ("mu_lo", (p,)),
                ("mu_hi", (p,)),
            ):
                check_shape(self, where, name, shape)
            if not np.all(self.arrays["radius"] > 0) or not np.all(self.arrays["bias_lo"] <= self.arrays["bias_hi"]):
                raise array_error(where, "radius", "radii must be positive and each bias range lo <= hi: corrupt")
            if self.anchor != "refuse":
                raise InputError(where, "config.anchor", "a PINN of several tones solves unique steady states only")
        ranges = [self.gen.meta["exo_param_ranges"][n] for n in self.gen.meta["exo_params"]]
        lo, hi = self.arrays["mu_lo"], self.arrays["mu_hi"]
        for k, (a, b) in enumerate(ranges):  # the trained box lies in the model's declared range
            tol = 1e-9 * max(1.0, abs(a), abs(b))
            if not (a - tol <= lo[k] <= hi[k] <= b + tol):
                raise array_error(
                    where,
                    "mu_lo/mu_hi",
                    f"[{lo.tolist()}, {hi.tolist()}] is not within "
                    f"{self.gen.name}'s range of {self.gen.meta['exo_params'][k]} "
                    f"[{a:g}, {b:g}]: not this model's Solution",
                )
        if np.any(self.arrays["net.in_scale"] == 0):
            raise array_error(where, "net.in_scale", "holds a zero: corrupt")

    def check_arrays(self, where) -> None:
        """The arrays' checks, then the error map's (check_error_map)."""
        super().check_arrays(where)
        emap = self.error_map
        if emap is not None:
            if self.gen.one_tone != (emap.get("kind") != "torus"):
                raise InputError(
                    where, "error_map", "is not of this model's exosystem (orbits for one tone, tori for several)"
                )
            if emap.get("kind") == "torus":
                a = self.arrays
                torus_map.check_error_map(
                    emap, where, self.gen, a["radius"], a["bias_lo"], a["bias_hi"], a["mu_lo"], a["mu_hi"]
                )
            else:
                check_error_map(emap, where)

    def describe_validity(self):
        """The disc and mu box the network was trained on, in words."""
        if not self.gen.one_tone:
            names = self.gen.meta["exo_states"]
            return (
                f"{self.domain.describe(names)}, mu in [{self.arrays['mu_lo'].tolist()}, "
                f"{self.arrays['mu_hi'].tolist()}]"
            )
        return (
            f"|w| <= {float(self.arrays['radius']):g}, mu in [{self.arrays['mu_lo'].tolist()}, "
            f"{self.arrays['mu_hi'].tolist()}]"
        )

    @classmethod
    def unfinished_reason(cls, meta: dict) -> str | None:
        """The checkpoint's record (Solution.unfinished_reason); a folder from before checkpoints
        recorded it is one too where its metrics lack the figures every finished training has
        recorded since the first (train_residual_max: its checkpoints held the loss and epochs only)."""
        why = super().unfinished_reason(meta)
        metrics = meta.get("metrics")
        if why is None and isinstance(metrics, dict) and "train_residual_max" not in metrics:
            why = "the checkpoint of a training that did not finish (no training figures: not validated, no error map)"
        return why

    def extra_files(self) -> dict:
        """config.toml (the training config), history.jsonl and, when there is one, checkpoint.pt."""
        files = {"config.toml": to_toml(self.config["train"]).encode()}
        hist = self.stats.get("history", [])
        files["history.jsonl"] = "".join(json.dumps(h) + "\n" for h in hist).encode()
        if self.checkpoint_state is not None:
            import torch

            buf = io.BytesIO()
            torch.save(self.checkpoint_state, buf)
            files["checkpoint.pt"] = buf.getvalue()
        return files


OUTPUTS = ("refined", "network")


def choose_output(sol: Solution, output: str | None, where, item: str = "output") -> None:
    """Set a PINN Solution's ``output`` (None: "refined", what a user is given by default, where its
    estimator is the orbit check, else "network"); refuse one not in OUTPUTS, "refined" where the
    check cannot refine, and one given for another kind (InputError naming ``where`` and ``item``)."""
    if output is not None and output not in OUTPUTS:
        raise InputError(where, item, f"{output!r}: choose {' or '.join(OUTPUTS)}")
    if isinstance(sol, PINNSolution):
        if output == "refined" and not sol.checks_orbits:
            raise InputError(
                where, item, f"'refined' needs the orbit check, which this PINN has not: {sol.no_check_reason()}"
            )
        sol.output = output or ("refined" if sol.checks_orbits else "network")
    elif output is not None:
        raise InputError(where, item, f"a PINN's choice; this Solution is of kind {sol.kind!r}")


def orbit_key(w, mu) -> tuple[float, ...]:
    """The orbit through a point (w [2], mu [p]) of a one-tone exosystem, as a key: its radius to 12
    significant digits and mu to 15 (the points of one orbit, radii equal to round-off, share it)."""
    return (float(f"{float(np.hypot(w[0], w[1])):.12g}"), *(float(f"{float(v):.15g}") for v in mu))


def build_network_from_arrays(sol: PINNSolution, cfg: dict) -> RegulatorNet:
    """The RegulatorNet of the Solution's arrays (:class:`NetworkArrays`), in the configured dtype."""
    import torch

    from .network import RegulatorNet

    try:
        data = NetworkArrays.from_arrays(sol.arrays)
    except KeyError as exc:
        raise InputError(sol.gen.folder, "weights", f"lack {exc}") from None
    n_in = len(sol.gen.meta["exo_states"]) + len(sol.gen.meta["exo_params"])
    n_out = len(sol.gen.formulation(sol.formulation)["sigma"])
    dt = getattr(torch, cfg["train"]["optim"]["dtype"])  # float32 or float64 (check_layout)
    # widths from the stored weights (a random-feature network's are not network.hidden)
    net = RegulatorNet(
        n_in,
        n_out,
        data.hidden,
        in_shift=data.in_shift,
        in_scale=data.in_scale,
        out_offset=data.out_offset,
        out_scale=data.out_scale,
        skip_init=data.skip,
        in_log=data.in_log,
        dtype=dt,
    )
    state = {k[len(PREFIX) :]: torch.as_tensor(v).to(dt) for k, v in sol.arrays.items() if k.startswith(PREFIX)}
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(sol.gen.folder, "weights", f"do not fit the configured network ({exc})") from None
    return net
