"""Taylor series of the steady state about w = 0, order by order (Huang, Krener).

sigma(w) = sum_d sigma_d(w) with sigma_d homogeneous of degree d in w. For a
linear exosystem L_s maps degree-d polynomials to degree-d polynomials (matrix
``lie_matrix``), so the degree-d part of the residual is

    A0 sigma_d + A1 L sigma_d + A2 L^2 sigma_d + q_d = 0,

with A_i the residual's Jacobian in the i-th jet at the trim and q_d the
degree-d part of the residual of the lower-order truncation. Degree 1 is the
Francis/Sylvester equation; every degree is a linear solve with the same
structure. q_d is the d-th Taylor coefficient along rays w = t u, computed by
the Cauchy integral over a circle of complex t (the generated residual is
analytic and runs in complex arithmetic): exact for the polynomial part, with
round-off ~1e-16 / rho^d, where nested forward-mode AD would cost 2^d passes. The
circle must hold no singularity of the residual (a plant's denominator vanishing at a
complex w): it starts at min(1, radius) and is halved until two circles agree. The smallest singular value of each
degree's operator is reported: it vanishes at a resonance k omega = an
eigenfrequency of the zero dynamics.
"""

from __future__ import annotations

import itertools
import time
import warnings

import numpy as np
import torch

from ...errors import InputError, NumericalError, OptionError, SeriesWarning
from ...symbolic.generated import Generated
from ..protocol import ARRAYS, Region, Solution, array_error, check_shape, layout_dims, register, residual
from ..solvability import check_anchor, involved, not_unique
from ..steady import mu_vector, trim
from .common import (
    at_mu,
    check_baseline_arrays,
    check_config_mu,
    check_mu_arrays,
    check_square,
    check_tone_frequencies,
    step_matrix,
    tone_frequencies,
)
from .monomials import composition_matrix, count, evaluate, evaluate_on_rays, exo_matrix, lie_matrix, monomials
from .resonance import degree_screen, pencil_zeros, plant_regime, show_complex
from .series_domain import SeriesDomain, model_domain

MAX_ORDER = 40  # the highest order accepted
MAX_DEGREE_UNKNOWNS = 5000  # a degree's unknowns (K x monomials; its operator is dense and SVD'd) refused above
DEFAULT_TOL = 1e-4  # estimated truncation error (relative to max(1, |value|)) above which points are invalid
SINGULAR_RTOL = 1e-11  # a degree's operator with s_min <= this * s_max is singular: refused
RESIDUAL_SAFETY = 10.0  # an error implied by the residual above this times the truncation estimate: contradicted
RESIDUAL_FLOOR = 1e-9  # ... and above this (relative): below it the residual is round-off


@register("taylor")
class TaylorSolution(Solution):
    """Valid on its domain (:class:`.series_domain.SeriesDomain`: one tone, the disc |w| <= radius;
    several tones and biases, the product of each tone's disc and each bias's range) at its mu where
    the series converges: inside ``decay_radius`` (the scale up to which its neglected terms are
    smaller than its last kept ones) and where the estimated truncation error (the first two
    neglected terms, each unknown relative to max(1, |value|)) is within ``tol``. A Solution saved
    before these checks (no ``term_sizes``) is valid on the disc.

    Arrays: one tone, ``omega`` and ``radius`` numbers; several, ``omega`` and ``radius`` one per tone
    and ``bias_lo``, ``bias_hi`` one per bias (the ranges the series is valid on)."""

    required_arrays = ("order", "omega", "mu", "radius")
    _tol: float | None = None

    @property
    def domain(self) -> SeriesDomain:
        """Where the series was computed."""
        return SeriesDomain.of_arrays(self.gen, self.arrays)

    def _coefs(self, which: str):
        n = int(self.arrays["order"])
        return [self.arrays[f"{which}_{d}"] for d in range(n + 1)]

    def tensor_jet(self, w, mu):
        """(sigma, d1, d2) [N, K]: the series' polynomials up to its order evaluated at w."""
        return tuple(evaluate(*(self._coefs(k) for k in ("sig", "d1", "d2")), w=w))

    @property
    def tol(self) -> float:
        """The tolerance on the estimated truncation error (eval's tol; default the solve's, 1e-4)."""
        if self._tol is not None:
            return self._tol
        return float(self.config.get("tol", DEFAULT_TOL))

    @tol.setter
    def tol(self, value: float) -> None:
        self._tol = float(value)

    def in_domain(self, w, mu):
        """[N] bool: inside the domain the series was computed for, at its mu."""
        return self.domain.inside(w) & at_mu(self.arrays, np.atleast_2d(mu))

    def reference_points(self, n_phase: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """One tone: the protocol's circles over the disc; several: tori spread over the product
        (:meth:`.SeriesDomain.reference_points`, n_phase / 2 phases each), at the Solution's mu."""
        dom = self.domain
        if dom.one_tone:
            return super().reference_points(n_phase)
        w = dom.reference_points(max(1, n_phase // 2))
        return w, np.repeat(np.atleast_1d(self.arrays["mu"])[None].astype(float), len(w), 0)

    def region(self) -> Region:
        """One tone: the disc |w| <= radius at the Solution's mu; several: no single radius."""
        mu = np.asarray(self.arrays["mu"], dtype=float)
        dom = self.domain
        return Region(dom.full if dom.one_tone else None, False, mu, mu)

    def describe_validity(self):
        """The domain and mu, and (with an error estimate) where the terms decay and the estimate is
        within tol."""
        dom = self.domain
        out = f"{dom.describe(self.gen.meta['exo_states'])} at mu = {self.arrays['mu'].tolist()}"
        if "est_order" in self.arrays:
            rho = min(float(self.arrays["decay_radius"]), dom.full)
            out += (
                f", where the series' terms decay ({_scale_words(dom, rho)}) and its estimated truncation "
                f"error is within {self.tol:g}"
            )
        return out

    def error_estimate(self, w, mu) -> np.ndarray | None:
        """[N] estimated error of every state and input, relative to max(1, |value|): the larger of the
        truncation estimate (the series to two further degrees minus this one) and the error the
        residual implies (:meth:`_estimates`); None for a Solution without further degrees."""
        if "est_order" not in self.arrays:
            return None
        return np.max(self._estimates(w, mu), axis=0)

    def _estimates(self, w, mu) -> tuple[np.ndarray, np.ndarray]:
        """([N] truncation estimate, [N] the error its residual implies), both relative to
        max(1, |value|); inf where not finite.

        The truncation estimate is the series to two further degrees minus this one. The implied
        error is the Solution's own residual of the regulator equations over a bound C on how much
        an error moves the residual (:meth:`_residual_gain`): an error delta gives |r| <= C |delta|, so
        |delta| >= |r| / C. A series can be wrong in every degree alike (its further degrees as
        wrong as the kept ones, so their difference is small); its residual cannot hide that."""
        w, mu = np.atleast_2d(np.asarray(w, dtype=float)), np.atleast_2d(np.asarray(mu, dtype=float))
        n, hi = int(self.arrays["order"]), int(self.arrays["est_order"])
        lo = n if hi > n else max(0, n - 2)  # without further degrees: the last two kept ones
        rec = self.gen.reconstruct_fn(self.formulation)
        res = self.gen.residual_fn(self.formulation)
        W, MU = torch.as_tensor(w), torch.as_tensor(mu)

        def jets(top):
            return evaluate(*([self.arrays[f"{k}_{d}"] for d in range(top + 1)] for k in ("sig", "d1", "d2")), w=W)

        def outputs(jet):
            with torch.no_grad():
                pi, c = rec(*jet, W, MU)
            return torch.cat([pi, c], dim=-1).numpy()

        kept = jets(n)  # the Solution's own series: its residual, and the lower end of the estimate
        with np.errstate(all="ignore"):
            a, b = outputs(jets(hi)), outputs(kept if lo == n else jets(lo))
            scale = np.maximum(1.0, np.abs(a))
            est = np.max(np.abs(a - b) / scale, axis=1)
            with torch.no_grad():
                r = res(*kept, W, MU).numpy()
            implied = np.max(np.abs(r), axis=1) / self._residual_gain() / np.max(scale, axis=1)
        return np.where(np.isfinite(est), est, np.inf), np.where(np.isfinite(implied), implied, np.inf)

    def _residual_gain(self) -> float:
        """C with |residual| <= C |error| (max norms) to first order: |A0| + |A1| k Omega + |A2| (k Omega)^2,
        A_i the residual's Jacobian in the i-th jet at the trim and k the highest degree the
        Solution holds (by Bernstein's inequality, L_s = Omega d/dtheta multiplies a degree-k
        polynomial's largest value on a circle by at most k Omega; several tones, Omega the largest
        of theirs: the degrees in each tone's phase add up to at most k)."""
        if getattr(self, "_gain", None) is None:
            A = trim_jacobians(
                self.gen.residual_fn(self.formulation),
                torch.as_tensor(self.arrays["sig_0"][:, 0], dtype=torch.float64),
                torch.as_tensor(np.atleast_1d(self.arrays["mu"]), dtype=torch.float64),
                len(self.gen.meta["exo_states"]),
                self.gen.discrete,
            )
            norms = [float(np.max(np.abs(a).sum(axis=1), initial=0)) for a in A]
            if self.gen.discrete:  # q(R w) has q's largest value on a circle: the step adds no factor
                self._gain = max(norms[0] + norms[1] + norms[2], 1e-300)
                return self._gain
            top = np.max(np.abs(np.atleast_1d(self.arrays["omega"])))
            k = int(self.arrays.get("est_order", self.arrays["order"])) * float(top)
            self._gain = max(norms[0] + norms[1] * k + norms[2] * k * k, 1e-300)
        return self._gain

    def check_layout(self, where) -> None:
        """Refuse an order outside 1..MAX_ORDER or unlike the config's, a missing coefficient array
        up to the order, a coefficient array of the wrong shape, a negative decay radius."""
        K, _, _ = layout_dims(self)
        check_shape(self, where, "order", (), "i")
        n = int(self.arrays["order"])
        if not 1 <= n <= MAX_ORDER:
            raise array_error(where, "order", f"{n} is not between 1 and {MAX_ORDER}")
        cfg_order = self.config.get("order")
        if cfg_order is not None and cfg_order != n:
            raise array_error(where, "order", f"{n} does not match the Solution's config order {cfg_order!r}")
        for d in range(n + 1):
            for which in ("sig", "d1", "d2"):
                name = f"{which}_{d}"
                if name not in self.arrays:
                    raise InputError(
                        where, ARRAYS, f"lacks array {name!r} (order {n}): truncated or not a taylor Solution"
                    )
        nw = len(self.gen.meta["exo_states"])
        for name in self.arrays:  # every coefficient array, also those beyond the order (an error estimate's)
            which, _, deg = name.partition("_")
            if which in ("sig", "d1", "d2") and deg.isdigit():
                check_shape(self, where, name, (K, count(nw, int(deg))))
        if "valid_radius" in self.arrays:
            check_shape(self, where, "valid_radius", ())
            if not float(self.arrays["valid_radius"]) >= 0:
                raise array_error(where, "valid_radius", f"must be >= 0, got {float(self.arrays['valid_radius'])}")
        if "decay_radius" in self.arrays:
            check_shape(self, where, "decay_radius", ())
            if not float(self.arrays["decay_radius"]) >= 0:
                raise array_error(where, "decay_radius", f"must be >= 0, got {float(self.arrays['decay_radius'])}")
        if self.gen.one_tone:
            check_baseline_arrays(self, where)
            check_mu_arrays(self, where)
        else:
            self._check_tones_layout(where)

    def _check_tones_layout(self, where) -> None:
        """Several tones: omega and radius one per tone (radius as the config's, omega the model's
        frequencies at mu), bias_lo and bias_hi one per bias with lo < hi."""
        T, B = len(self.gen.tones), len(self.gen.biases)
        _, p, _ = layout_dims(self)
        for name in ("bias_lo", "bias_hi"):
            if name not in self.arrays:
                raise InputError(where, ARRAYS, f"lacks array {name!r} (a series of several tones): truncated")
        for name, shape in (("omega", (T,)), ("radius", (T,)), ("mu", (p,)), ("bias_lo", (B,)), ("bias_hi", (B,))):
            check_shape(self, where, name, shape)
        radii = self.arrays["radius"]
        if not np.all(radii > 0):
            raise array_error(where, "radius", f"must be positive, got {radii.tolist()}")
        cfg = self.config.get("radius")
        fits = (
            isinstance(cfg, list)
            and len(cfg) == T
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in cfg)
            and np.allclose(cfg, radii, rtol=1e-12, atol=0)
        )
        if cfg is not None and not fits:
            raise array_error(where, "radius", f"{radii.tolist()} does not match the Solution's config radius {cfg}")
        if not np.all(self.arrays["bias_lo"] <= self.arrays["bias_hi"]):
            raise array_error(where, "bias_lo", "each bias's range must have lo <= hi")
        check_tone_frequencies(self, where, "omega", check_config_mu(self, where))

    def _orbit_estimates(self, w, mu, n_phase: int = 24) -> tuple[np.ndarray, np.ndarray]:
        """([N] the largest :meth:`error_estimate` on the exosystem's orbit through each point (the
        circle |w| = const, or the torus of several tones, at ``n_phase`` of its points (several
        tones: twice as many): a steady state is a whole orbit's, so the series reaches it at a
        point only if it does on all of its orbit; inf where unknown), [N] bool: somewhere on the
        orbit the Solution contradicts itself (:func:`_contradicted`))."""
        w, mu = np.atleast_2d(np.asarray(w, dtype=float)), np.atleast_2d(np.asarray(mu, dtype=float))
        dom = self.domain
        n_phase = n_phase if dom.one_tone else 2 * n_phase
        W = dom.orbits(w, n_phase).reshape(-1, w.shape[1])
        trunc, implied = self._estimates(np.vstack([w, W]), np.vstack([mu, np.repeat(mu, n_phase, 0)]))
        est = np.maximum(trunc, implied)
        bad = _contradicted(trunc, implied)

        def on_orbit(x, fold):
            return fold(x[: len(w)], fold.reduce(x[len(w) :].reshape(len(w), n_phase), axis=1))

        est = on_orbit(est, np.maximum)
        return np.where(np.isfinite(est), est, np.inf), on_orbit(bad, np.logical_or)

    def valid(self, w, mu):
        """[N] bool: in the domain and, with an error estimate, inside the decay radius and the valid
        radius (every circle inside it valid), with the largest estimate on the point's orbit within
        tol and a residual there consistent with it."""
        ok = self.in_domain(w, mu)
        if "est_order" in self.arrays:
            w = np.atleast_2d(np.asarray(w, dtype=float))
            r = self.domain.scale(w)
            est, contradicted = self._orbit_estimates(w, mu)
            ok &= (r <= self._radius_limit() * (1 + 1e-12)) & (est <= self.tol) & ~contradicted
        return ok

    def _radius_limit(self) -> float:
        """The decay radius, and the valid radius where the Solution records one at its own tol."""
        lim = float(self.arrays["decay_radius"])
        if "valid_radius" in self.arrays and self.tol == float(self.config.get("tol", DEFAULT_TOL)):
            lim = min(lim, float(self.arrays["valid_radius"]))
        return lim

    def invalid_reason(self, w, mu) -> list[str]:
        """Per point, why it is not valid: outside the disc, beyond the decay or valid radius, a
        residual that contradicts the error estimate, or the estimated error on its orbit above tol
        ('' where valid)."""
        w, mu = np.atleast_2d(w), np.atleast_2d(mu)
        inside = self.in_domain(w, mu)
        est, bad = self._orbit_estimates(w, mu) if "est_order" in self.arrays else (None, None)
        dom = self.domain
        r = dom.scale(w)
        out = []
        for i in range(len(w)):
            if not inside[i]:
                out.append(f"outside the region this taylor Solution is valid for ({self.describe_validity()})")
            elif est is None or bad is None:
                out.append("")
            elif r[i] > float(self.arrays["decay_radius"]) * (1 + 1e-12):
                out.append(
                    f"no steady state reached: the series' terms stop decaying "
                    f"{_beyond(dom, float(self.arrays['decay_radius']))}, outside its radius of convergence (the "
                    "steady state may not exist there)"
                )
            elif bad[i]:
                out.append(
                    f"no steady state reached {_on_orbit(dom, r[i])}: the series' residual of the "
                    "regulator equations there implies a larger error than its truncation estimate (the "
                    "series contradicts itself: not trusted)"
                )
            elif not (np.isfinite(est[i]) and est[i] <= self.tol):
                out.append(
                    f"no steady state reached {_on_orbit(dom, r[i])}: the series' estimated "
                    f"error there, {est[i]:.2e}, is above the tolerance {self.tol:g} (the steady state may "
                    "not exist there, or a higher order is needed)"
                )
            elif r[i] > self._radius_limit() * (1 + 1e-12):
                inside = "every orbit is valid" if dom.one_tone else "the points sampled at every scale are valid"
                out.append(
                    f"no steady state reached: {_beyond(dom, self._radius_limit())}, inside which {inside}, "
                    "a smaller one is not (the series is not trusted further out)"
                )
            else:
                out.append("")
        return out


def _scale_words(dom: SeriesDomain, r: float) -> str:
    """'|w| <= r' (one tone), or the scale r of several tones' domain, in words."""
    if dom.one_tone:
        return f"|w| <= {r:.4g}"
    return f"every tone within {r:.4g} of its radius and every bias within {r:.4g} of its range's end"


def _beyond(dom: SeriesDomain, r: float) -> str:
    """'beyond |w| = r' (one tone), or beyond the scale r of several tones' domain."""
    if dom.one_tone:
        return f"beyond |w| = {r:.4g}"
    return f"beyond scale {r:.4g} (a tone beyond {r:.4g} of its radius, or a bias beyond {r:.4g} of its range's end)"


def _on_orbit(dom: SeriesDomain, r: float) -> str:
    """'on the orbit |w| = r' (one tone), or on the torus through the point."""
    return f"on the orbit |w| = {r:.4g}" if dom.one_tone else f"on the torus through this point (scale {r:.4g})"


def _contradicted(trunc: np.ndarray, implied: np.ndarray) -> np.ndarray:
    """[N] bool: the residual implies an error above RESIDUAL_SAFETY times the truncation estimate
    (and above the round-off floor RESIDUAL_FLOOR), or either is unknown."""
    return ~(implied <= RESIDUAL_SAFETY * trunc + RESIDUAL_FLOOR)


def trim_jacobians(res_fn, sig0: torch.Tensor, mu: torch.Tensor, nw: int, discrete: bool = False) -> list[np.ndarray]:
    """[A0, A1, A2]: the residual's Jacobian in sigma, L_s sigma and L_s^2 sigma at the trim
    (sigma = sig0, its Lie derivatives 0, w = 0 of nw states): the operators of every degree's equations.
    ``discrete``: d1 is sigma one step ahead, sig0 too at the trim (w = 0 is fixed)."""
    z = torch.zeros_like(sig0)
    w0 = torch.zeros(nw, dtype=torch.float64)

    def at_trim(i, v):
        jet = [sig0, sig0 if discrete else z, z]
        jet[i] = jet[i] + v
        return res_fn(*jet, w0, mu)

    return [torch.func.jacrev(lambda v, i=i: at_trim(i, v))(z).numpy() for i in range(3)]


def term_sizes(coefs: list, domain: SeriesDomain, n_points: int = 96) -> np.ndarray:
    """[K, len(coefs)]: max over the domain's points of scale 1 (:meth:`.SeriesDomain.edge`) of
    |sigma_d| for each degree d."""
    U = torch.tensor(domain.edge(n_points))
    return np.stack(
        [np.max(np.abs(monomials(U, d).numpy() @ np.asarray(c).T), axis=0) for d, c in enumerate(coefs)], axis=1
    )


def decay_radius(sizes: np.ndarray, order: int, radius: float, n_r: int = 400) -> float:
    """The largest r <= radius up to which, for every unknown (``sizes`` [K, D]), the first two neglected terms
    are no larger than the last two kept ones (both at round-off level counts as decaying; where the
    last two kept are both at round-off, the last two kept above it: a series whose degrees come
    sparse, as sin(w1 w3)'s 2, 6, 10, is judged on those it has): beyond it
    the terms stop decaying, the series diverges or is useless there. ``radius`` if they decay on
    the whole disc; inf if the neglected terms are unknown."""
    if sizes.shape[1] < order + 3:
        return float("inf")
    rs = np.linspace(0, radius, n_r + 1)[1:]
    ok = np.ones(len(rs), dtype=bool)
    for a in sizes:
        floor = 1e-13 * max(1.0, float(np.max(a[: order + 1])))
        last = list(range(max(1, order - 1), order + 1))
        if all(a[d] <= floor for d in last):  # a series of sparse degrees (x = w1 w3: 2, 6, 10): its last live ones
            last = [d for d in range(1, order + 1) if a[d] > floor][-2:]
        kept = sum((a[d] * rs**d for d in last), np.zeros_like(rs))
        nxt = sum(a[d] * rs**d for d in range(order + 1, order + 3))
        noise = floor * np.maximum(1.0, rs) ** (order + 2)
        ok &= (nxt <= kept) | (nxt <= noise)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(radius)
    return float(rs[bad[0] - 1]) if bad[0] > 0 else 0.0


def _singular(
    d: int,
    s: np.ndarray,
    Vt: np.ndarray,
    names: list,
    A: list,
    omegas,
    biases: bool,
    consistent: bool = False,
    discrete: bool = False,
    screen: dict | None = None,
) -> NumericalError:
    """A NumericalError naming the degree, the null space's dimension and the unknowns it involves:
    NotUnique where the degree's equations are consistent (a family: the anchor "min-norm" picks a
    member), a plain NumericalError where they are not (no steady state: a resonance, and for
    several tones the combination of their frequencies that meets it, :func:`resonant_combination`)."""
    null = s <= SINGULAR_RTOL * s[0]
    V = Vt[null].T  # [K (d+1), dim], unknown-major
    what = "the trim's Jacobian (degree 0)" if d == 0 else f"the degree-{d} operator"
    where = f"Taylor series: {what} is singular, smallest singular value {s[-1]:.2e}, {s[-1] / s[0]:.1e} of the largest"
    if consistent:
        return not_unique(where, V, names)
    if discrete:  # one tone, its angle per step Om: L's eigenvalues on degree d are exp(i k Om)
        why = f"a pole of the zero dynamics at exp(i k Om), k <= {d}, Om = {float(omegas[0]):.6g} rad per step"
    elif len(omegas) == 1:
        why = f"a frequency of the zero dynamics equal to k Omega, k <= {d}"
    else:
        n, lam = resonant_combination(A, omegas, d, biases)
        why = (
            f"a frequency of the zero dynamics equal to the harmonic {list(n)} of the tones' frequencies "
            f"{np.round(omegas, 12).tolist()}: n.Om = {abs(lam):.6g} rad/s"
        )
    near = (screen or {}).get("nearest_resonance")
    if near is not None:
        lam, z = show_complex(near["eigenvalue"]), show_complex(near["zero"])
        why += f"; the nearest pair: the operator's eigenvalue {lam} and the linearised rows' zero {z}"
    return NumericalError(
        f"{where}: null space of dimension {int(null.sum())} involving {', '.join(involved(V, names))}, and "
        f"the degree-{d} equations have no solution: no steady state (a resonance: {why})"
    )


def resonant_combination(A: list, omegas, d: int, biases: bool) -> tuple[tuple[int, ...], float]:
    """The integer combination n of the tones' frequencies whose lam = n.Om makes
    A0 + i lam A1 - lam^2 A2 nearest singular (smallest s_min / s_max), and lam: on degree d the Lie
    derivative's eigenvalues are i n.Om with sum |n_t| <= d (and = d mod 2 without ``biases``), so
    the degree's operator is singular exactly where one of these is."""
    T = len(omegas)
    best, best_ratio = (0,) * T, np.inf
    for n in itertools.product(range(-d, d + 1), repeat=T):
        size = sum(map(abs, n))
        if size > d or (not biases and (d - size) % 2) or (size and next(k for k in n if k) < 0):
            continue  # not an eigenvalue of degree d's L_s (without biases |n| = d mod 2), or -n (the same)
        lam = float(np.dot(n, omegas))
        s = np.linalg.svd(A[0] + 1j * lam * A[1] - lam**2 * A[2], compute_uv=False)
        ratio = s[-1] / s[0] if s[0] > 0 else 0.0
        if ratio < best_ratio:
            best, best_ratio = n, ratio
    return best, float(np.dot(best, omegas))


CAUCHY_NFFT = 64  # points on each Cauchy circle: exact for the polynomial part up to degree 63
CAUCHY_AGREE = 1e-10  # two circles' coefficients agreeing to this (relative) mean g is analytic inside
CAUCHY_HALVINGS = 12  # the circle shrinks at most this often (to 1/4096 of its start) before refusing


def _cauchy_coefficient(g, d: int, n_dirs: int, rho: float) -> tuple[np.ndarray, float]:
    """d-th Taylor coefficient in t of g(t) [n_dirs, rows] at t = 0 by the trapezoidal rule on |t| = rho
    (exact for the polynomial part of degree < CAUCHY_NFFT if g is analytic on the closed disc),
    and its round-off floor (1e-13 max(1, max |g|) / rho^d; inf where g is not finite on the circle)."""
    phase = np.exp(2j * np.pi * np.arange(CAUCHY_NFFT) / CAUCHY_NFFT)
    t = torch.as_tensor(np.repeat(rho * phase[:, None], n_dirs, axis=1).ravel(), dtype=torch.complex128)
    with np.errstate(all="ignore"):
        vals = g(t).reshape(CAUCHY_NFFT, n_dirs, -1).numpy()
        coef = np.tensordot(phase ** (-d), vals, axes=(0, 0)) / CAUCHY_NFFT / rho**d
    if not np.all(np.isfinite(vals)):
        return coef.real, float("inf")
    return coef.real, 1e-13 * max(1.0, float(np.max(np.abs(vals)))) / rho**d


def _homogeneous_part(g, d: int, n_dirs: int, rho: float) -> tuple[np.ndarray, float]:
    """(coefficient, rho used): the d-th Taylor coefficient in t of g(t) at t = 0 by the Cauchy
    integral on the largest circle |t| = rho / 2^k (k = 0, 1, ...) inside which g is analytic.

    The trapezoidal rule on |t| = rho gives the Taylor coefficient only if g has no singularity on
    or inside the circle: a pole inside adds its residue, one on the circle makes the sum blow up,
    one just outside aliases. g is a plant's residual, whose singularities (a denominator such as
    x^2 or M r^2 + J vanishing at complex w) can lie at any distance from w = 0, so the circle is
    checked: the coefficient on |t| = rho is accepted when the one on |t| = rho / 2 agrees with it
    to CAUCHY_AGREE (or within both round-off floors); otherwise the circle is halved. NumericalError
    if no circle down to rho / 2^CAUCHY_HALVINGS is clear of singularities."""
    a, noise_a = _cauchy_coefficient(g, d, n_dirs, rho)
    for _ in range(CAUCHY_HALVINGS):
        b, noise_b = _cauchy_coefficient(g, d, n_dirs, rho / 2)
        gap = float(np.max(np.abs(a - b), initial=0.0)) if np.isfinite(noise_a) else float("inf")
        scale = float(np.max(np.abs(b), initial=0.0))
        if gap <= CAUCHY_AGREE * scale + 10 * (noise_a + noise_b):
            return a, rho
        a, noise_a, rho = b, noise_b, rho / 2
    raise NumericalError(
        f"Taylor series: the degree-{d} part of the regulator equations' residual is not analytic on any "
        f"circle |w| >= {rho:.3g} about w = 0 (a singularity of the plant's equations at the trim?)"
    )


def check_order(order) -> None:
    """OptionError (the option "order") unless ``order`` is an integer from 1 to MAX_ORDER."""
    if not isinstance(order, int) or isinstance(order, bool) or order < 1:
        raise OptionError("order", "order", f"must be a positive integer, got {order!r}")
    if order > MAX_ORDER:
        raise OptionError(
            "order",
            "order",
            f"{order} is above the limit {MAX_ORDER} (the cost grows steeply "
            "with the order: 30 takes about 20 s for the pendulum)",
        )


def check_degree_size(K: int, nw: int, d: int) -> None:
    """OptionError (the option "order") where degree d's operator, K unknowns times the degree-d
    monomials in nw exosystem states, is above MAX_DEGREE_UNKNOWNS (its SVD takes minutes)."""
    n = K * count(nw, d)
    if n > MAX_DEGREE_UNKNOWNS:
        top = max((o for o in range(1, d) if K * count(nw, o + 2) <= MAX_DEGREE_UNKNOWNS), default=0)
        raise OptionError(
            "order",
            "order",
            f"too high for {nw} exosystem states: degree {d} (the order plus the two degrees of the error "
            f"estimate) has {n} unknowns ({K} x {count(nw, d)} monomials), above the limit {MAX_DEGREE_UNKNOWNS}; "
            + (f"order {top} is the highest that fits" if top else "no order fits"),
        )


def solve_taylor(
    gen: Generated,
    *,
    order: int,
    mu: dict | None = None,
    formulation: str | None = None,
    radius: float | list[float] | None = None,
    report_radii=None,
    tol: float | None = None,
    warn: bool = True,
    anchor: str = "refuse",
) -> TaylorSolution:
    """Power series of sigma about w = 0 up to ``order`` at the given exosystem parameters.

    ``radius``: one tone, the disc's (default the model's exo_radius, else 1); several tones, one per
    tone (default the model's), the biases' ranges the model's: the series is valid on that product
    (:class:`.series_domain.SeriesDomain`), ``report_radii`` and the metrics' radii are then scales
    of it (1: its edge).

    NumericalError if a degree's operator is singular (naming the degree, the null space's
    dimension and the unknowns involved). Two further degrees estimate the truncation error; where
    the series' terms stop decaying or that estimate exceeds ``tol`` inside ``radius``, points are
    marked invalid (metrics ``decay_radius``, ``valid_radius``) and, with ``warn``, a
    :class:`SeriesWarning` says so. ``residual_on_circles`` is measured at 1/4, 1/2, 3/4 and 1 of
    ``radius`` unless ``report_radii`` is given.

    Where a degree's operator is singular but its equations are consistent (the steady state is a
    family), ``anchor`` "refuse" raises NotUnique and "min-norm" takes the least-squares solution
    of least norm at every degree (and the trim of least norm): the member whose series has no
    component along any degree's null space (metrics ``null_dims``)."""
    t0 = time.perf_counter()
    check_order(order)
    form = check_square(gen, formulation, anchor)
    name = form["name"]
    K = len(form["sigma"])
    mu_v = mu_vector(gen, mu)
    omegas = tone_frequencies(gen, mu_v)
    domain = model_domain(gen, radius)
    nw, full = domain.nw, domain.full
    S = exo_matrix(nw, gen.tones, omegas)
    check_degree_size(K, nw, order + 2)
    res_fn = gen.residual_fn(name)
    mu_t = torch.as_tensor(mu_v, dtype=torch.float64)
    check_anchor(anchor)
    t = trim(gen, mu_v, name, anchor=anchor)
    sig0 = torch.tensor([t[n] for n in form["sigma"]], dtype=torch.float64)
    A = trim_jacobians(res_fn, sig0, mu_t, nw, gen.discrete)
    s0 = np.linalg.svd(A[0], compute_uv=False) if K else np.zeros(0)
    if K and s0[-1] <= SINGULAR_RTOL * s0[0] and anchor != "min-norm":
        _, s0, Vt0 = np.linalg.svd(A[0])
        raise _singular(0, s0, Vt0, form["sigma"], A, omegas, bool(gen.biases), consistent=True)
    zeros = pencil_zeros(A) if K else np.zeros(0, dtype=complex)  # the resonance screen's zeros
    screen = []  # per degree: regime, smallest singular value, nearest (eigenvalue of L, zero)
    sig = [sig0.numpy()[:, None]]
    d1 = [sig0.numpy()[:, None].copy() if gen.discrete else np.zeros((K, 1))]  # discrete: one step ahead
    d2 = [np.zeros((K, 1))]
    smin = []
    null_dims = {}
    cauchy_rho = domain.cauchy_start()  # the Cauchy circle in t (w = t u): shrunk where needed
    extra = 2  # two degrees beyond the order: the truncation error estimate, never evaluated
    for d in range(1, order + extra + 1):
        n_mon = count(nw, d)
        ndir = 2 * n_mon
        U = torch.tensor(domain.directions(ndir, seed=d))
        Uc = U.to(torch.complex128)

        def g(tt, Uc=Uc):
            w = tt[:, None] * Uc.repeat(len(tt) // len(Uc), 1)
            mus = mu_t.to(torch.complex128).expand(len(tt), -1)
            return res_fn(*evaluate_on_rays(sig, d1, d2, directions=Uc, t=tt), w, mus)

        q_dir, cauchy_rho = _homogeneous_part(g, d, ndir, cauchy_rho)
        V = monomials(U, d).numpy()  # [ndir, n_mon]
        q = np.linalg.lstsq(V, q_dir, rcond=None)[0].T  # [rows, n_mon]
        # L_s on degree d, or in discrete time q -> q(S w) (S the step's rotation, its "frequency" the angle)
        L = composition_matrix(d, step_matrix(omegas[0])) if gen.discrete else lie_matrix(d, S)
        I = np.eye(n_mon)
        op = np.kron(A[0], I) + np.kron(A[1], L) + np.kron(A[2], L @ L)
        Uo, so, Vto = np.linalg.svd(op)
        keep = so > SINGULAR_RTOL * so[0]
        c = (-(Vto[keep].T / so[keep]) @ (Uo[:, keep].T @ q.ravel())).reshape(K, n_mon)  # least norm
        if not keep.all():
            gap = float(np.max(np.abs(op @ c.ravel() + q.ravel())))
            consistent = gap <= 1e-9 * max(1.0, float(np.max(np.abs(q))))
            if not consistent and d > order:  # only the estimate needs this degree: it stays unknown
                break
            if not consistent or anchor != "min-norm":
                line = degree_screen(d, so, zeros, L, int((~keep).sum()), consistent)
                raise _singular(d, so, Vto, form["sigma"], A, omegas, bool(gen.biases), consistent, gen.discrete, line)
            null_dims[d] = int((~keep).sum())
        if d <= order:
            smin.append(float(so[-1]))
            screen.append(degree_screen(d, so, zeros, L, int((~keep).sum()), True))
        sig.append(c)
        d1.append(c @ L.T)
        d2.append(c @ (L @ L).T)
    sizes = term_sizes(sig, domain)  # [K, up to order + 3]
    rho = decay_radius(sizes, order, full)
    arrays = {
        "order": np.array(order),
        "omega": np.array(omegas[0]) if domain.one_tone else omegas,
        "mu": mu_v,
        "radius": np.array(full) if domain.one_tone else domain.radii,
        "term_sizes": sizes,
        "decay_radius": np.array(rho),
        "est_order": np.array(len(sig) - 1),
    }
    if not domain.one_tone:
        arrays["bias_lo"], arrays["bias_hi"] = domain.bias_lo, domain.bias_hi
    for d in range(len(sig)):  # degrees beyond the order only feed the error estimate
        arrays[f"sig_{d}"], arrays[f"d1_{d}"], arrays[f"d2_{d}"] = sig[d], d1[d], d2[d]
    tol = DEFAULT_TOL if tol is None else float(tol)
    sol = TaylorSolution(
        gen=gen,
        formulation=name,
        arrays=arrays,
        config={
            "method": "taylor",
            "order": order,
            "radius": full if domain.one_tone else domain.radii.tolist(),
            "tol": tol,
            "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist())),
            "anchor": anchor,
        },
    )
    if report_radii is None:
        report_radii = [full * f for f in (0.25, 0.5, 0.75, 1.0)]
    valid_radius = _valid_radius(sol, full, mu_v)
    sol.arrays["valid_radius"] = np.array(valid_radius)  # valid() holds every point to it (at this tol)
    sol.metrics = {
        "smallest_singular_value_by_degree": smin,
        "regime": plant_regime(gen.meta),
        "degrees": screen,
        "cauchy_radius": cauchy_rho,
        **({"null_dims": null_dims, "anchor": anchor} if null_dims else {}),
        "residual_on_circles": _truncation_table(sol, order, report_radii, mu_v),
        "decay_radius": min(rho, full),
        "valid_radius": valid_radius,
        "truncation_estimate_at_radius": _estimate_on_circle(sol, full, mu_v),
        "converges_on_disc": bool(rho >= full),
        "valid_on_disc": bool(valid_radius >= full),
    }
    if warn and valid_radius < full:
        why = (
            f"its terms stop decaying {_beyond(domain, float(f'{rho:.3g}'))}"
            if rho < full
            else f"its estimated error exceeds {tol:g}, or its residual contradicts its truncation estimate, "
            f"{_beyond(domain, float(f'{valid_radius:.3g}'))}"
        )
        edge = f"|w| = {full:g}" if domain.one_tone else "its edge"
        asked = f"radius {full:g}" if domain.one_tone else f"domain ({domain.describe(gen.meta['exo_states'])})"
        warnings.warn(
            f"Taylor series of order {order} at mu = {mu_v.tolist()}: {why}, inside the requested "
            f"{asked} (estimated error {sol.metrics['truncation_estimate_at_radius']:.2g} "
            f"at {edge}); points {_beyond(domain, float(f'{valid_radius:.3g}'))} are marked invalid",
            SeriesWarning,
            stacklevel=2,
        )
    sol.stats = {"seconds": time.perf_counter() - t0}
    return sol


def _estimate_on_circle(sol: TaylorSolution, r: float, mu_v) -> float:
    """The largest error estimate on the points of scale r (the circle |w| = r for one tone)."""
    w = sol.domain.shell(r, 72)
    with np.errstate(all="ignore"):
        est = sol.error_estimate(w, np.repeat(mu_v[None], len(w), 0))
    return float(np.max(est)) if est is not None and np.all(np.isfinite(est)) else float("inf")


def _valid_radius(sol: TaylorSolution, radius: float, mu_v, n_r: int = 200) -> float:
    """The largest scale r <= radius such that every circle |w| <= r (several tones: the points of
    every scale up to r) is valid (0 if only w = 0): each circle's points judged as
    :meth:`TaylorSolution.valid` judges an orbit."""
    last = 0.0
    for r in np.linspace(0, radius, n_r + 1)[1:]:
        w = sol.domain.shell(r, 36)
        with np.errstate(all="ignore"):  # the whole circle at once: what valid() checks at each of its points
            trunc, implied = sol._estimates(w, np.repeat(mu_v[None], len(w), 0))
            est = np.maximum(trunc, implied)
            contradicted = bool(_contradicted(trunc, implied).any())
            if r > float(sol.arrays["decay_radius"]) * (1 + 1e-12) or not np.all(est <= sol.tol) or contradicted:
                break
        last = float(r)
    return last


def _truncation_table(sol: TaylorSolution, order: int, radii, mu_v) -> dict:
    """max |residual| on circles of radius r (several tones: the points of scale r) for every
    truncation order n <= order."""
    table = {}
    for n in range(1, order + 1):
        part = TaylorSolution(gen=sol.gen, formulation=sol.formulation, arrays=dict(sol.arrays, order=np.array(n)))
        row = {}
        for r in radii:
            w = sol.domain.shell(r, 72)
            with np.errstate(all="ignore"):
                val = np.max(np.abs(residual(part, w, np.repeat(mu_v[None], len(w), 0))))
            row[str(r)] = float(val) if np.isfinite(val) else None
        table[str(n)] = row
    return table
