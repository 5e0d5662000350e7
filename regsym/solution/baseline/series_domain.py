"""The domain of a series about w = 0, measured by one scale.

One tone: the disc ``|w| <= R``, its scale ``|w|`` (full scale R), its orbits the circles. Several
tones and biases: the product of each tone's disc ``|(w_i, w_j)| <= R_k`` and each bias's range
``[lo, hi]``, its scale the largest of ``|(w_i, w_j)| / R_k`` and ``b / hi`` (b > 0) or ``b / lo``
(b < 0) (full scale 1: the domain lies inside scale 1), its orbits the tori (every tone's radius and
every bias fixed, the phases free). The series' homogeneous degree d grows as scale^d along a ray,
which is what its decay test and its valid radius are stated in.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ...errors import OptionError
from ..steady import orbit_w, torus_w
from .common import check_radius


@dataclass(frozen=True)
class SeriesDomain:
    tones: tuple[tuple[int, int], ...]
    biases: tuple[int, ...]
    nw: int
    radii: np.ndarray  # [T] each tone's radius
    bias_lo: np.ndarray  # [B] each bias's range
    bias_hi: np.ndarray

    @classmethod
    def of(cls, gen, radii, bias_lo=(), bias_hi=()) -> SeriesDomain:
        """The domain of the model ``gen``'s exosystem with these radii (one per tone) and bias ranges."""
        return cls(
            tuple((int(i), int(j)) for i, j in gen.tones),
            tuple(int(b) for b in gen.biases),
            len(gen.meta["exo_states"]),
            np.atleast_1d(np.asarray(radii, dtype=float)),
            np.atleast_1d(np.asarray(bias_lo, dtype=float)),
            np.atleast_1d(np.asarray(bias_hi, dtype=float)),
        )

    @classmethod
    def of_arrays(cls, gen, arrays: dict) -> SeriesDomain:
        """The domain a Solution's arrays record: ``radius`` (one per tone) and ``bias_lo``,
        ``bias_hi`` (one per bias; absent for one tone)."""
        return cls.of(gen, arrays["radius"], arrays.get("bias_lo", ()), arrays.get("bias_hi", ()))

    @property
    def one_tone(self) -> bool:
        """The paper's exosystem: one tone of two states, the disc."""
        return len(self.tones) == 1 and not self.biases and self.nw == 2

    @property
    def full(self) -> float:
        """The scale of the domain's edge: the radius for one tone, 1 for several."""
        return float(self.radii[0]) if self.one_tone else 1.0

    def _bias_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """[B] each bias's extent above 0 and below (its range's end on that side, or the range's
        largest magnitude where the range does not reach that side; 0 for a bias fixed at 0)."""
        big = np.maximum(np.abs(self.bias_lo), np.abs(self.bias_hi))
        return np.where(self.bias_hi > 0, self.bias_hi, big), np.where(self.bias_lo < 0, -self.bias_lo, big)

    def extents(self) -> np.ndarray:
        """[nw] each state's largest size on the domain: a tone's radius, a bias's largest |value|
        (1 for a bias fixed at 0: a unit of its own, where it is never anything but 0)."""
        out = np.ones(self.nw)
        for (i, j), R in zip(self.tones, self.radii):
            out[i] = out[j] = R
        big = np.maximum(np.abs(self.bias_lo), np.abs(self.bias_hi))
        for b, e in zip(self.biases, big):
            out[b] = e if e > 0 else 1.0
        return out

    def scale(self, w) -> np.ndarray:
        """[N] each point's scale."""
        w = np.atleast_2d(np.asarray(w, dtype=float))
        if self.one_tone:
            return np.hypot(w[:, 0], w[:, 1])
        parts = [np.hypot(w[:, i], w[:, j]) / R for (i, j), R in zip(self.tones, self.radii)]
        up, down = self._bias_bounds()
        with np.errstate(divide="ignore", invalid="ignore"):  # a bias fixed at 0: scale 0 there, inf off it
            for k, b in enumerate(self.biases):
                part = np.where(w[:, b] >= 0, w[:, b] / up[k], -w[:, b] / down[k])
                parts.append(np.where(w[:, b] == 0, 0.0, part))
        return np.max(np.column_stack(parts), axis=1)

    def inside(self, w) -> np.ndarray:
        """[N] bool: in the domain (relative slack 1e-12)."""
        w = np.atleast_2d(np.asarray(w, dtype=float))
        if self.one_tone:
            return self.scale(w) <= self.full * (1 + 1e-12)
        ok = np.ones(len(w), dtype=bool)
        for (i, j), R in zip(self.tones, self.radii):
            ok &= np.hypot(w[:, i], w[:, j]) <= R * (1 + 1e-12)
        for b, lo, hi in zip(self.biases, self.bias_lo, self.bias_hi):
            ok &= (w[:, b] >= lo - 1e-12 * max(1.0, abs(lo))) & (w[:, b] <= hi + 1e-12 * max(1.0, abs(hi)))
        return ok

    def edge(self, n: int) -> np.ndarray:
        """Points of scale 1, where a homogeneous polynomial's size on the domain is measured: one
        tone, n equispaced on the unit circle; several, 4 n of them, the first with every tone at its
        radius, the others with each tone's radius, phase and bias drawn at random (seed 0) and
        scaled to scale 1."""
        if self.one_tone:
            return orbit_w(1.0, np.linspace(0, 2 * np.pi, n, endpoint=False))
        n *= 4
        rng = np.random.default_rng(0)
        T = len(self.tones)
        frac = rng.uniform(size=(n, T))
        frac[0] = 1.0
        phase = rng.uniform(0, 2 * np.pi, size=(n, T))
        bias = [rng.uniform(lo, hi, size=n) for lo, hi in zip(self.bias_lo, self.bias_hi)]
        w = torus_w(self.tones, self.biases, self.nw, [f * R for f, R in zip(frac.T, self.radii)], bias, phase)
        return w / self.scale(w)[:, None]

    def shell(self, t: float, n: int) -> np.ndarray:
        """Points of scale t: :meth:`edge` times t (one tone: the circle |w| = t at n equispaced phases)."""
        if self.one_tone:
            return orbit_w(t, np.linspace(0, 2 * np.pi, n, endpoint=False))
        return t * self.edge(n)

    def orbits(self, w, n_phase: int) -> np.ndarray:
        """[N, n_phase, nw]: points on the exosystem's orbit through each point (one tone: the circle at
        n_phase equispaced phases, offset by a quarter step; several: the torus at n_phase phase
        vectors drawn at random, seed 1)."""
        w = np.atleast_2d(np.asarray(w, dtype=float))
        if self.one_tone:
            th = 2 * np.pi * (np.arange(n_phase) + 0.25) / n_phase
            return orbit_w(np.hypot(w[:, 0], w[:, 1])[:, None], th)
        phase = np.random.default_rng(1).uniform(0, 2 * np.pi, size=(n_phase, len(self.tones)))
        radii = [np.repeat(np.hypot(w[:, i], w[:, j]), n_phase) for i, j in self.tones]
        bias = [np.repeat(w[:, b], n_phase) for b in self.biases]
        out = torus_w(self.tones, self.biases, self.nw, radii, bias, np.tile(phase, (len(w), 1)))
        return out.reshape(len(w), n_phase, self.nw)

    def reference_points(self, n_phase: int) -> np.ndarray:
        """[M n_phase, nw] points spread over several tones' domain: the tori with each tone's radius
        at 1/4, 1/2, 3/4 and 1 of its own and each bias at its range's ends and middle, n_phase
        phase vectors drawn at random (seed 2) on each."""
        T = len(self.tones)
        phase = np.random.default_rng(2).uniform(0, 2 * np.pi, size=(n_phase, T))
        fracs = itertools.product((0.25, 0.5, 0.75, 1.0), repeat=T)
        biases = list(itertools.product(*[(lo, (lo + hi) / 2, hi) for lo, hi in zip(self.bias_lo, self.bias_hi)]))
        out = [
            torus_w(self.tones, self.biases, self.nw, np.asarray(f) * self.radii, b, phase)
            for f in fracs
            for b in biases
        ]
        return np.vstack(out)

    def directions(self, n_dir: int, seed: int) -> np.ndarray:
        """[n_dir, nw] directions to fit a homogeneous polynomial on: one tone, n_dir unit vectors
        equispaced on the half circle; several, drawn at random on the sphere with ``seed`` and
        stretched by :meth:`extents` (so that t = 1 along them reaches the domain's size in every
        state: the Cauchy integral's round-off, ~1e-16 / rho^d, is then that of the domain's own
        scale)."""
        if self.one_tone:
            ang = np.pi * np.arange(n_dir) / n_dir
            return np.column_stack([np.cos(ang), np.sin(ang)])
        U = np.random.default_rng(seed).normal(size=(n_dir, self.nw))
        return U / np.linalg.norm(U, axis=1, keepdims=True) * self.extents()[None, :]

    def cauchy_start(self) -> float:
        """The Cauchy circle's first radius in t along :meth:`directions`: min(1, R) for one tone
        (|w| <= 1), 1 for several (the domain's size)."""
        return min(1.0, self.full) if self.one_tone else 1.0

    def describe(self, names) -> str:
        """The domain in words."""
        if self.one_tone:
            return f"the disc |w| <= {self.full:g}"
        parts = [f"|({names[i]}, {names[j]})| <= {R:g}" for (i, j), R in zip(self.tones, self.radii)]
        parts += [f"{names[b]} in [{lo:g}, {hi:g}]" for b, lo, hi in zip(self.biases, self.bias_lo, self.bias_hi)]
        return "the product " + ", ".join(parts)


def model_domain(gen, radius=None) -> SeriesDomain:
    """The domain of ``gen``'s exosystem for ``radius``: one tone, a number (or a list of one; None:
    the model's exo_radius, else 1); several tones, one radius per tone (None: the model's, else 1
    each); the biases' ranges the model's. OptionError (the option "radius") for a radius that is
    not finite and positive, or not one per tone."""
    T = len(gen.tones)
    names = gen.meta["exo_states"]
    if radius is None:
        radius = gen.meta.get("exo_radius") or [1.0] * T
    if isinstance(radius, np.ndarray):
        values = radius.ravel().tolist()
    else:
        values = list(radius) if isinstance(radius, (list, tuple)) else [radius]
    if len(values) != T:
        pairs = ", ".join(f"({names[i]}, {names[j]})" for i, j in gen.tones)
        raise OptionError("radius", str(radius), f"needs one radius per tone: {T} ({pairs})")
    radii = [check_radius(v) for v in values]
    return SeriesDomain.of(gen, radii, *zip(*gen.bias_ranges)) if gen.biases else SeriesDomain.of(gen, radii)
