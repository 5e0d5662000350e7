"""Training samples: the paper's polar grid over (w, mu), screened for feasibility."""

from __future__ import annotations

import warnings

import numpy as np
import torch

from ...errors import NumericalError
from ...symbolic.generated import Generated
from ..steady import feasible_inputs, trim
from .config import Sampling

# fractions of each exosystem parameter's range used for training by default; 0.4 is held out
# (for the helicopter, Omega in {0.25, 0.5, 1.0, 1.25, 1.5}; 0.75 is never seen)
DEFAULT_MU_FRACTIONS = (0.0, 0.2, 0.6, 0.8, 1.0)


def default_mu_values(gen: Generated) -> list[list[float]]:
    """The default parameter values: each range at the fractions DEFAULT_MU_FRACTIONS ([[]] for a
    model without parameters)."""
    ranges = [gen.meta["exo_param_ranges"][n] for n in gen.meta["exo_params"]]
    if not ranges:
        return [[]]
    return [[lo + f * (hi - lo) for lo, hi in ranges] for f in DEFAULT_MU_FRACTIONS]


def polar_grid(radius: float, step: float, n_total: int) -> np.ndarray:
    """Points on circles r = 0, step, ..., radius; angular count proportional to r, about n_total in all."""
    radii = np.arange(0.0, radius + 1e-9, step)
    c = (n_total - 1) / max(radii[1:].sum(), 1e-12)
    pts = [np.zeros((1, 2))]
    for k, r in enumerate(radii[1:], start=1):
        n = max(1, int(round(c * r)))
        a = 2 * np.pi * (np.arange(n) + 0.5 * (k % 2)) / n
        pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    return np.vstack(pts)


def screen(
    gen: Generated, formulation: str, w: np.ndarray, mu: np.ndarray, trim_at: np.ndarray | None = None
) -> np.ndarray:
    """Keep points whose steady state is feasible with sigma at the trim (jets zero): a cheap,
    model-independent test that removes e.g. orbits needing negative thrust. ``trim_at`` [N, p]:
    the mu at which each point's trim is taken (default: its own mu)."""
    keep = np.ones(len(w), dtype=bool)
    form = gen.formulation(formulation)
    rec = gen.reconstruct_fn(formulation)
    trim_at = mu if trim_at is None else trim_at
    ranges = np.array([gen.meta["exo_param_ranges"][p] for p in gen.meta["exo_params"]], dtype=float).reshape(-1, 2)
    for m in np.unique(trim_at, axis=0):
        rows = np.all(trim_at == m, axis=1)
        try:
            t = trim(gen, m, formulation, anchor="min-norm")  # a feasibility screen: any member of a family serves
        except NumericalError:
            if np.all((m >= ranges[:, 0]) & (m <= ranges[:, 1])):
                raise
            keep[rows] = False  # past the model's ranges (sampling.extend) without a trim: not sampled
            continue
        sig = torch.tensor([t[n] for n in form["sigma"]], dtype=torch.float64).expand(int(rows.sum()), -1)
        z = torch.zeros_like(sig)
        with torch.no_grad():
            pi, c = rec(sig, z, z, torch.as_tensor(w[rows]), torch.as_tensor(mu[rows]))
        keep[rows] = feasible_inputs(gen, c.numpy()) & np.all(np.isfinite(pi.numpy()), axis=1)
    return keep


def random_set(
    gen: Generated,
    formulation: str,
    radius: float,
    n: int,
    seed: int,
    margin: float = 0.0,
    boundary: float = 0.0,
    extend: float = 0.0,
):
    """n points uniform in the disc |w| <= radius (by area) and in the box of mu, from a scrambled
    Sobol sequence (even coverage, seeded), screened like the polar grid; the centre w = 0 is added.
    A share ``boundary`` of the n points lies on the domain's boundary instead: half on the circle
    |w| = radius, half on the faces of the mu box (where an interior sample is thinnest). With
    ``extend`` > 0 the disc and the box are that share of their size larger (:func:`extended`): the
    domain's edges lie inside the sample, where a network fits better than at the sample's edge
    (the default helicopter network off the singular band, four seeds: worst 1.1e-4 to 1.8e-4 ->
    5.0e-5 to 9.4e-5 with 0.05; docs/pinn.md)."""
    from scipy.stats import qmc

    ranges = [extended(gen.meta["exo_param_ranges"][p], extend) for p in gen.meta["exo_params"]]
    radius = radius * (1 + extend)
    n_b = int(round(boundary * n)) if ranges else 0
    with warnings.catch_warnings():  # n need not be a power of 2 here
        warnings.simplefilter("ignore", UserWarning)
        # seed=, not rng=, which scipy's stubs name alone: rng= draws other points from the same int
        u = qmc.Sobol(2 + len(ranges), scramble=True, seed=seed).random(n - n_b)  # pyright: ignore[reportCallIssue]
        ub = qmc.Sobol(3 + len(ranges), scramble=True, seed=seed + 1).random(n_b)  # pyright: ignore[reportCallIssue]
    r, a = radius * np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
    lo = np.array([lo for lo, _ in ranges]).reshape(1, -1)
    hi = np.array([hi for _, hi in ranges]).reshape(1, -1)
    mu = lo + u[:, 2:] * (hi - lo)
    if n_b:
        on_circle = np.arange(n_b) < n_b // 2
        rb = np.where(on_circle, radius, radius * np.sqrt(ub[:, 0]))
        mub = lo + ub[:, 2 : 2 + len(ranges)] * (hi - lo)
        face = np.arange(n_b) % len(ranges)  # which parameter sits on a face
        side = np.where(ub[:, -1] < 0.5, lo[0, face], hi[0, face])
        rows = np.flatnonzero(~on_circle)
        mub[rows, face[rows]] = side[rows]
        r, a = np.concatenate([r, rb]), np.concatenate([a, 2 * np.pi * ub[:, 1]])
        mu = np.vstack([mu, mub])
    w = np.vstack([np.zeros((1, 2)), np.column_stack([r * np.cos(a), r * np.sin(a)])])
    mu = np.vstack([(lo + hi) / 2, mu])
    # the screen's trim per distinct mu: on a 9-value grid per parameter (a cheap test, not a solve)
    grid = lo + np.round((mu - lo) / np.where(hi > lo, hi - lo, 1) * 8) / 8 * (hi - lo)
    keep = screen(gen, formulation, w, mu, trim_at=grid)
    if margin > 0:  # also feasible a margin further out: keeps away from where the steady state is singular
        keep &= screen(gen, formulation, w * (1 + margin), mu, trim_at=grid)
    return w[keep], mu[keep], int(len(w)), int((~keep).sum())


def extended(bounds, extend: float) -> tuple[float, float]:
    """A range (lo, hi) widened by ``extend`` of its span at each end; a positive lower end is kept
    positive (at most halved): a frequency or a mass stays one."""
    lo, hi = (float(v) for v in bounds)
    d = extend * (hi - lo)
    return (max(lo - d, lo / 2) if lo > 0 else lo - d), hi + d


def random_set_tones(
    gen: Generated,
    formulation: str,
    radii,
    n: int,
    seed: int,
    margin: float = 0.0,
    boundary: float = 0.0,
    extend: float = 0.0,
):
    """:func:`random_set` for an exosystem of several tones and biases: n points uniform (by area) in
    each tone's disc |(w_i, w_j)| <= R_k, each bias uniform over its range, mu in its box (a
    scrambled Sobol sequence, seeded), screened alike; the centre (w = 0, the biases and mu at
    mid-range) added. A share ``boundary`` of the points has one tone (in turn) on its circle
    |(w_i, w_j)| = R_k, the domain's boundary, where an interior sample is thinnest. With ``extend``
    > 0 every disc, bias range and mu range is that share of its size larger (:func:`extended`)."""
    from scipy.stats import qmc

    tones, biases = gen.tones, gen.biases
    names = gen.meta["exo_states"]
    ranges = [extended(gen.meta["exo_param_ranges"][p], extend) for p in gen.meta["exo_params"]]
    b_ranges = [extended(b, extend) for b in gen.bias_ranges]
    radii = [float(R) * (1 + extend) for R in radii]
    dim = 2 * len(tones) + len(biases) + len(ranges)
    with warnings.catch_warnings():  # n need not be a power of 2 here
        warnings.simplefilter("ignore", UserWarning)
        u = qmc.Sobol(dim, scramble=True, seed=seed).random(n)  # pyright: ignore[reportCallIssue]
    w = np.zeros((n + 1, len(names)))
    edge = np.zeros((n, len(tones)), dtype=bool)  # the boundary share: the last points, a tone in turn
    n_b = int(round(boundary * n))
    edge[np.arange(n - n_b, n), np.arange(n_b) % len(tones)] = True
    for k, ((i, j), R) in enumerate(zip(tones, radii)):
        r, a = float(R) * np.where(edge[:, k], 1.0, np.sqrt(u[:, 2 * k])), 2 * np.pi * u[:, 2 * k + 1]
        w[1:, i], w[1:, j] = r * np.cos(a), r * np.sin(a)
    col = 2 * len(tones)
    for k, (b, (lo, hi)) in enumerate(zip(biases, b_ranges)):
        w[0, b] = (lo + hi) / 2
        w[1:, b] = lo + u[:, col + k] * (hi - lo)
    lo = np.array([lo for lo, _ in ranges]).reshape(1, -1)
    hi = np.array([hi for _, hi in ranges]).reshape(1, -1)
    mu = np.vstack([(lo + hi) / 2, lo + u[:, col + len(biases) :] * (hi - lo)])
    grid = lo + np.round((mu - lo) / np.where(hi > lo, hi - lo, 1) * 8) / 8 * (hi - lo)
    keep = screen(gen, formulation, w, mu, trim_at=grid)
    if margin > 0:
        keep &= screen(gen, formulation, w * (1 + margin), mu, trim_at=grid)
    return w[keep], mu[keep], int(len(w)), int((~keep).sum())


def training_set(
    gen: Generated, formulation: str, sampling: Sampling, seed: int = 0, *, rng: np.random.Generator | None = None
):
    """(w [N,2], mu [N,p], info) for the ``sampling`` section (``seed``: the Sobol sequence's,
    optim.seed); uniform random points when rng is given."""
    sc = sampling
    if not gen.one_tone:  # several tones: the product of the model's discs (checked: sobol, no radius)
        radii = np.atleast_1d(np.asarray(gen.meta.get("exo_radius") or [1.0] * len(gen.tones), dtype=float)).tolist()
        w, mu, n_gen, n_out = random_set_tones(
            gen,
            formulation,
            radii,
            int(sc.n_samples),
            int(seed),
            float(sc.margin),
            float(sc.boundary),
            float(sc.extend),
        )
        return w, mu, {"radius": radii, "kind": "sobol", "n_generated": n_gen, "n_screened_out": n_out}
    radius = float(sc.radius or gen.meta.get("exo_radius") or 1.0)
    if sc.kind == "sobol" and rng is None:
        w, mu, n_gen, n_out = random_set(
            gen,
            formulation,
            radius,
            int(sc.n_samples),
            int(seed),
            float(sc.margin),
            float(sc.boundary),
            float(sc.extend),
        )
        return w, mu, {"radius": radius, "kind": "sobol", "n_generated": n_gen, "n_screened_out": n_out}
    mus = sc.mu_values if sc.mu_values is not None else default_mu_values(gen)
    mus = [list(np.atleast_1d(np.asarray(m, dtype=float))) for m in mus]
    per_mu = max(1, int(round(sc.n_samples / len(mus))))
    ws, ms = [], []
    for m in mus:
        if rng is None:
            w = polar_grid(radius, float(sc.radius_step), per_mu)
            mm = np.repeat(np.array(m)[None], len(w), 0)
        else:
            r = radius * np.sqrt(rng.uniform(size=per_mu))
            a = rng.uniform(0, 2 * np.pi, per_mu)
            w = np.column_stack([r * np.cos(a), r * np.sin(a)])
            ranges = [gen.meta["exo_param_ranges"][n] for n in gen.meta["exo_params"]]
            mm = (
                np.column_stack([rng.uniform(lo, hi, per_mu) for lo, hi in ranges]) if ranges else np.zeros((per_mu, 0))
            )
        ws.append(w)
        ms.append(mm)
    w, mu = np.vstack(ws), np.vstack(ms)
    keep = screen(gen, formulation, w, mu) if rng is None else np.ones(len(w), dtype=bool)
    info = {"radius": radius, "mu_values": mus, "n_generated": int(len(w)), "n_screened_out": int((~keep).sum())}
    return w[keep], mu[keep], info
