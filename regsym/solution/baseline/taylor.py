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

import time
import warnings

import numpy as np
import torch

from ...errors import InputError, NumericalError, OptionError, SeriesWarning
from ...symbolic.generated import Generated
from ..protocol import ARRAYS, Solution, array_error, check_shape, layout_dims, register, residual
from ..solvability import check_anchor, involved, not_unique
from ..steady import mu_vector, orbit_w, trim
from .common import DiscValidity, check_baseline_arrays, check_mu_arrays, check_radius, check_square, harmonic_frequency

MAX_ORDER = 40  # the highest order accepted
DEFAULT_TOL = 1e-4  # estimated truncation error (relative to max(1, |value|)) above which points are invalid
SINGULAR_RTOL = 1e-11  # a degree's operator with s_min <= this * s_max is singular: refused
RESIDUAL_SAFETY = 10.0  # an error implied by the residual above this times the truncation estimate: contradicted
RESIDUAL_FLOOR = 1e-9  # ... and above this (relative): below it the residual is round-off


def lie_matrix(d: int, omega: float) -> np.ndarray:
    """L_s on homogeneous degree-d polynomials in the basis w1^(d-j) w2^j, j = 0..d."""
    L = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        a, b = d - j, j
        if a > 0:
            L[j + 1, j] += omega * a  # a w1^(a-1) w2^b * (omega w2)
        if b > 0:
            L[j - 1, j] -= omega * b  # b w1^a w2^(b-1) * (-omega w1)
    return L


def monomials(w: torch.Tensor, d: int) -> torch.Tensor:
    """[..., d+1]: w1^(d-j) w2^j."""
    w1, w2 = w[..., 0], w[..., 1]
    return torch.stack([w1 ** (d - j) * w2**j for j in range(d + 1)], dim=-1)


def evaluate(coefs: list, w: torch.Tensor) -> torch.Tensor:
    """sum over degrees of coefs[d] [K, d+1] applied to the monomials of w: [..., K]."""
    out = monomials(w, 0) @ torch.as_tensor(coefs[0], dtype=w.dtype).T
    for d in range(1, len(coefs)):
        out = out + monomials(w, d) @ torch.as_tensor(coefs[d], dtype=w.dtype).T
    return out


@register("taylor")
class TaylorSolution(DiscValidity, Solution):
    """Valid on the disc |w| <= radius at its mu where the series converges: inside ``decay_radius``
    (where its neglected terms are smaller than its last kept ones) and where the estimated
    truncation error (the first two neglected terms, each unknown relative to max(1, |value|)) is
    within ``tol``. A Solution saved before these checks (no ``term_sizes``) is valid on the disc."""

    required_arrays = ("order", "omega", "mu", "radius")
    _tol: float | None = None

    def _coefs(self, which: str):
        n = int(self.arrays["order"])
        return [self.arrays[f"{which}_{d}"] for d in range(n + 1)]

    def tensor_jet(self, w, mu):
        """(sigma, d1, d2) [N, K]: the series' polynomials up to its order evaluated at w."""
        return tuple(evaluate(self._coefs(k), w) for k in ("sig", "d1", "d2"))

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
        """[N] bool: inside the disc the series was computed for, at its mu."""
        return DiscValidity.valid(self, w, mu)

    def describe_validity(self):
        """The disc and mu, and (with an error estimate) where the terms decay and the estimate is
        within tol."""
        out = DiscValidity.describe_validity(self)
        if "est_order" in self.arrays:
            rho = min(float(self.arrays["decay_radius"]), float(self.arrays["radius"]))
            out += (
                f", where the series' terms decay (|w| <= {rho:.4g}) and its estimated truncation error "
                f"is within {self.tol:g}"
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
            return [evaluate([self.arrays[f"{k}_{d}"] for d in range(top + 1)], W) for k in ("sig", "d1", "d2")]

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
        polynomial's largest value on a circle by at most k Omega)."""
        if getattr(self, "_gain", None) is None:
            A = trim_jacobians(
                self.gen.residual_fn(self.formulation),
                torch.as_tensor(self.arrays["sig_0"][:, 0], dtype=torch.float64),
                torch.as_tensor(np.atleast_1d(self.arrays["mu"]), dtype=torch.float64),
            )
            norms = [float(np.max(np.abs(a).sum(axis=1), initial=0)) for a in A]
            k = int(self.arrays.get("est_order", self.arrays["order"])) * abs(float(self.arrays["omega"]))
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
        for name in self.arrays:  # every coefficient array, also those beyond the order (an error estimate's)
            which, _, deg = name.partition("_")
            if which in ("sig", "d1", "d2") and deg.isdigit():
                check_shape(self, where, name, (K, int(deg) + 1))
        if "valid_radius" in self.arrays:
            check_shape(self, where, "valid_radius", ())
            if not float(self.arrays["valid_radius"]) >= 0:
                raise array_error(where, "valid_radius", f"must be >= 0, got {float(self.arrays['valid_radius'])}")
        if "decay_radius" in self.arrays:
            check_shape(self, where, "decay_radius", ())
            if not float(self.arrays["decay_radius"]) >= 0:
                raise array_error(where, "decay_radius", f"must be >= 0, got {float(self.arrays['decay_radius'])}")
        check_baseline_arrays(self, where)
        check_mu_arrays(self, where)

    def _orbit_estimates(self, w, mu, n_phase: int = 24) -> tuple[np.ndarray, np.ndarray]:
        """([N] the largest :meth:`error_estimate` on the exosystem's orbit through each point (the
        circle |w| = const: a steady state is a whole orbit's, so the series reaches it at a point
        only if it does on all of its orbit; inf where unknown), [N] bool: somewhere on the orbit the
        Solution contradicts itself (:func:`_contradicted`))."""
        w, mu = np.atleast_2d(np.asarray(w, dtype=float)), np.atleast_2d(np.asarray(mu, dtype=float))
        r = np.hypot(w[:, 0], w[:, 1])
        th = 2 * np.pi * (np.arange(n_phase) + 0.25) / n_phase
        W = orbit_w(r[:, None], th).reshape(-1, 2)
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
            r = np.hypot(w[:, 0], w[:, 1])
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
        dom = self.in_domain(w, mu)
        est, bad = self._orbit_estimates(w, mu) if "est_order" in self.arrays else (None, None)
        r = np.hypot(w[:, 0], w[:, 1])
        out = []
        for i in range(len(w)):
            if not dom[i]:
                out.append(f"outside the region this taylor Solution is valid for ({self.describe_validity()})")
            elif est is None or bad is None:
                out.append("")
            elif r[i] > float(self.arrays["decay_radius"]) * (1 + 1e-12):
                out.append(
                    f"no steady state reached: the series' terms stop decaying beyond |w| = "
                    f"{float(self.arrays['decay_radius']):.4g}, outside its radius of convergence (the steady "
                    "state may not exist there)"
                )
            elif bad[i]:
                out.append(
                    f"no steady state reached on the orbit |w| = {r[i]:.4g}: the series' residual of the "
                    "regulator equations there implies a larger error than its truncation estimate (the "
                    "series contradicts itself: not trusted)"
                )
            elif not (np.isfinite(est[i]) and est[i] <= self.tol):
                out.append(
                    f"no steady state reached on the orbit |w| = {r[i]:.4g}: the series' estimated "
                    f"error there, {est[i]:.2e}, is above the tolerance {self.tol:g} (the steady state may "
                    "not exist there, or a higher order is needed)"
                )
            elif r[i] > self._radius_limit() * (1 + 1e-12):
                out.append(
                    f"no steady state reached: beyond |w| = {self._radius_limit():.4g}, inside which every "
                    "orbit is valid, a smaller orbit is not (the series is not trusted further out)"
                )
            else:
                out.append("")
        return out


def _contradicted(trunc: np.ndarray, implied: np.ndarray) -> np.ndarray:
    """[N] bool: the residual implies an error above RESIDUAL_SAFETY times the truncation estimate
    (and above the round-off floor RESIDUAL_FLOOR), or either is unknown."""
    return ~(implied <= RESIDUAL_SAFETY * trunc + RESIDUAL_FLOOR)


def trim_jacobians(res_fn, sig0: torch.Tensor, mu: torch.Tensor) -> list[np.ndarray]:
    """[A0, A1, A2]: the residual's Jacobian in sigma, L_s sigma and L_s^2 sigma at the trim
    (sigma = sig0, its Lie derivatives 0, w = 0): the operators of every degree's equations."""
    z = torch.zeros_like(sig0)
    w0 = torch.zeros(2, dtype=torch.float64)

    def at_trim(i, v):
        jet = [sig0, z, z]
        jet[i] = jet[i] + v
        return res_fn(*jet, w0, mu)

    return [torch.func.jacrev(lambda v, i=i: at_trim(i, v))(z).numpy() for i in range(3)]


def term_sizes(coefs: list, n_theta: int = 96) -> np.ndarray:
    """[K, len(coefs)]: max over the unit circle of |sigma_d| for each degree d."""
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    U = torch.tensor(np.column_stack([np.cos(th), np.sin(th)]))
    return np.stack(
        [np.max(np.abs(monomials(U, d).numpy() @ np.asarray(c).T), axis=0) for d, c in enumerate(coefs)], axis=1
    )


def decay_radius(sizes: np.ndarray, order: int, radius: float, n_r: int = 400) -> float:
    """The largest r <= radius up to which, for every unknown (``sizes`` [K, D]), the first two neglected terms
    are no larger than the last two kept ones (both at round-off level counts as decaying): beyond it
    the terms stop decaying, the series diverges or is useless there. ``radius`` if they decay on
    the whole disc; inf if the neglected terms are unknown."""
    if sizes.shape[1] < order + 3:
        return float("inf")
    rs = np.linspace(0, radius, n_r + 1)[1:]
    ok = np.ones(len(rs), dtype=bool)
    for a in sizes:
        kept = sum(a[d] * rs**d for d in range(max(1, order - 1), order + 1))
        nxt = sum(a[d] * rs**d for d in range(order + 1, order + 3))
        noise = 1e-13 * max(1.0, float(np.max(a[: order + 1]))) * np.maximum(1.0, rs) ** (order + 2)
        ok &= (nxt <= kept) | (nxt <= noise)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(radius)
    return float(rs[bad[0] - 1]) if bad[0] > 0 else 0.0


def _singular(d: int, s: np.ndarray, Vt: np.ndarray, names: list, consistent: bool = False) -> NumericalError:
    """A NumericalError naming the degree, the null space's dimension and the unknowns it involves:
    NotUnique where the degree's equations are consistent (a family: the anchor "min-norm" picks a
    member), a plain NumericalError where they are not (no steady state: a resonance)."""
    null = s <= SINGULAR_RTOL * s[0]
    V = Vt[null].T  # [K (d+1), dim], unknown-major
    what = "the trim's Jacobian (degree 0)" if d == 0 else f"the degree-{d} operator"
    where = f"Taylor series: {what} is singular, smallest singular value {s[-1]:.2e}, {s[-1] / s[0]:.1e} of the largest"
    if consistent:
        return not_unique(where, V, names)
    return NumericalError(
        f"{where}: null space of dimension {int(null.sum())} involving {', '.join(involved(V, names))}, and "
        f"the degree-{d} equations have no solution: no steady state (a resonance: a frequency of the zero "
        f"dynamics equal to k Omega, k <= {d})"
    )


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


def solve_taylor(
    gen: Generated,
    *,
    order: int,
    mu: dict | None = None,
    formulation: str | None = None,
    radius: float | None = None,
    report_radii=None,
    tol: float | None = None,
    warn: bool = True,
    anchor: str = "refuse",
) -> TaylorSolution:
    """Power series of sigma about w = 0 up to ``order`` at the given exosystem parameters.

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
    form = check_square(gen, formulation)
    name = form["name"]
    K = len(form["sigma"])
    mu_v = mu_vector(gen, mu)
    omega = harmonic_frequency(gen, mu_v, "the Taylor series")
    radius = check_radius(radius if radius is not None else (gen.meta.get("exo_radius") or 1.0))
    res_fn = gen.residual_fn(name)
    mu_t = torch.as_tensor(mu_v, dtype=torch.float64)
    check_anchor(anchor)
    t = trim(gen, mu_v, name, anchor=anchor)
    sig0 = torch.tensor([t[n] for n in form["sigma"]], dtype=torch.float64)
    A = trim_jacobians(res_fn, sig0, mu_t)
    s0 = np.linalg.svd(A[0], compute_uv=False) if K else np.zeros(0)
    if K and s0[-1] <= SINGULAR_RTOL * s0[0] and anchor != "min-norm":
        _, s0, Vt0 = np.linalg.svd(A[0])
        raise _singular(0, s0, Vt0, form["sigma"], consistent=True)
    sig = [sig0.numpy()[:, None]]
    d1 = [np.zeros((K, 1))]
    d2 = [np.zeros((K, 1))]
    smin = []
    null_dims = {}
    cauchy_rho = min(1.0, radius)  # the Cauchy circle in t (|w| = t): shrunk where the residual is singular
    extra = 2  # two degrees beyond the order: the truncation error estimate, never evaluated
    for d in range(1, order + extra + 1):
        ndir = 2 * (d + 1)
        ang = np.pi * np.arange(ndir) / ndir
        U = torch.tensor(np.column_stack([np.cos(ang), np.sin(ang)]))
        Uc = U.to(torch.complex128)

        def g(tt, Uc=Uc):
            w = tt[:, None] * Uc.repeat(len(tt) // len(Uc), 1)
            mus = mu_t.to(torch.complex128).expand(len(tt), -1)
            return res_fn(evaluate(sig, w), evaluate(d1, w), evaluate(d2, w), w, mus)

        q_dir, cauchy_rho = _homogeneous_part(g, d, ndir, cauchy_rho)
        V = monomials(U, d).numpy()  # [ndir, d+1]
        q = np.linalg.lstsq(V, q_dir, rcond=None)[0].T  # [rows, d+1]
        L = lie_matrix(d, omega)
        I = np.eye(d + 1)
        op = np.kron(A[0], I) + np.kron(A[1], L) + np.kron(A[2], L @ L)
        Uo, so, Vto = np.linalg.svd(op)
        keep = so > SINGULAR_RTOL * so[0]
        c = (-(Vto[keep].T / so[keep]) @ (Uo[:, keep].T @ q.ravel())).reshape(K, d + 1)  # least norm
        if not keep.all():
            gap = float(np.max(np.abs(op @ c.ravel() + q.ravel())))
            consistent = gap <= 1e-9 * max(1.0, float(np.max(np.abs(q))))
            if not consistent and d > order:  # only the estimate needs this degree: it stays unknown
                break
            if not consistent or anchor != "min-norm":
                raise _singular(d, so, Vto, form["sigma"], consistent)
            null_dims[d] = int((~keep).sum())
        if d <= order:
            smin.append(float(so[-1]))
        sig.append(c)
        d1.append(c @ L.T)
        d2.append(c @ (L @ L).T)
    sizes = term_sizes(sig)  # [K, up to order + 3]
    rho = decay_radius(sizes, order, radius)
    arrays = {
        "order": np.array(order),
        "omega": np.array(omega),
        "mu": mu_v,
        "radius": np.array(radius),
        "term_sizes": sizes,
        "decay_radius": np.array(rho),
        "est_order": np.array(len(sig) - 1),
    }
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
            "radius": radius,
            "tol": tol,
            "mu": dict(zip(gen.meta["exo_params"], mu_v.tolist())),
            "anchor": anchor,
        },
    )
    if report_radii is None:
        report_radii = [radius * f for f in (0.25, 0.5, 0.75, 1.0)]
    valid_radius = _valid_radius(sol, radius, mu_v)
    sol.arrays["valid_radius"] = np.array(valid_radius)  # valid() holds every point to it (at this tol)
    sol.metrics = {
        "smallest_singular_value_by_degree": smin,
        "cauchy_radius": cauchy_rho,
        **({"null_dims": null_dims, "anchor": anchor} if null_dims else {}),
        "residual_on_circles": _truncation_table(sol, order, report_radii, mu_v),
        "decay_radius": min(rho, radius),
        "valid_radius": valid_radius,
        "truncation_estimate_at_radius": _estimate_on_circle(sol, radius, mu_v),
        "converges_on_disc": bool(rho >= radius),
        "valid_on_disc": bool(valid_radius >= radius),
    }
    if warn and valid_radius < radius:
        why = (
            f"its terms stop decaying beyond |w| = {rho:.3g}"
            if rho < radius
            else f"its estimated error exceeds {tol:g}, or its residual contradicts its truncation estimate, "
            f"beyond |w| = {valid_radius:.3g}"
        )
        warnings.warn(
            f"Taylor series of order {order} at mu = {mu_v.tolist()}: {why}, inside the requested "
            f"radius {radius:g} (estimated error {sol.metrics['truncation_estimate_at_radius']:.2g} "
            f"at |w| = {radius:g}); points beyond |w| = {valid_radius:.3g} are marked invalid",
            SeriesWarning,
            stacklevel=2,
        )
    sol.stats = {"seconds": time.perf_counter() - t0}
    return sol


def _estimate_on_circle(sol: TaylorSolution, r: float, mu_v) -> float:
    theta = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    w = orbit_w(r, theta)
    with np.errstate(all="ignore"):
        est = sol.error_estimate(w, np.repeat(mu_v[None], len(w), 0))
    return float(np.max(est)) if est is not None and np.all(np.isfinite(est)) else float("inf")


def _valid_radius(sol: TaylorSolution, radius: float, mu_v, n_r: int = 200) -> float:
    """The largest r <= radius such that every circle |w| <= r is valid (0 if only w = 0): each
    circle's points judged as :meth:`TaylorSolution.valid` judges an orbit."""
    theta = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    last = 0.0
    for r in np.linspace(0, radius, n_r + 1)[1:]:
        w = orbit_w(r, theta)
        with np.errstate(all="ignore"):  # the whole circle at once: what valid() checks at each of its points
            trunc, implied = sol._estimates(w, np.repeat(mu_v[None], len(w), 0))
            est = np.maximum(trunc, implied)
            contradicted = bool(_contradicted(trunc, implied).any())
            if r > float(sol.arrays["decay_radius"]) * (1 + 1e-12) or not np.all(est <= sol.tol) or contradicted:
                break
        last = float(r)
    return last


def _truncation_table(sol: TaylorSolution, order: int, radii, mu_v) -> dict:
    """max |residual| on circles of radius r for every truncation order n <= order."""
    theta = np.linspace(0, 2 * np.pi, 73)[:-1]
    table = {}
    for n in range(1, order + 1):
        part = TaylorSolution(gen=sol.gen, formulation=sol.formulation, arrays=dict(sol.arrays, order=np.array(n)))
        row = {}
        for r in radii:
            w = orbit_w(r, theta)
            with np.errstate(all="ignore"):
                val = np.max(np.abs(residual(part, w, np.repeat(mu_v[None], len(theta), 0))))
            row[str(r)] = float(val) if np.isfinite(val) else None
        table[str(n)] = row
    return table
