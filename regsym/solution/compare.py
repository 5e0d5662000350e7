"""Errors of one Solution against another where both are defined, and residuals of each.

Errors are on every state and input by name (what a controller applies), scaled as in
:mod:`regsym.solution.accuracy`: absolute, relative where the reference's magnitude exceeds 1.
Without a reference Solution, :func:`compare_held_out` measures against orbit collocation on
orbits spread over the Solution's domain, between the training circles and mu values."""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .accuracy import held_out_orbits, orbit_error, scaled_errors, steady_state_names, summarize
from .protocol import Solution, residual, steady_state


def _unique_points(w: np.ndarray, mu: np.ndarray):
    """The distinct points (w, mu), in their first order."""
    _, first = np.unique(np.round(np.column_stack([w, mu]), 12), axis=0, return_index=True)
    keep = np.sort(first)
    return w[keep], mu[keep]


def _orbit_invariants(sol: Solution, w: np.ndarray) -> np.ndarray:
    """[N, T + B] what the exosystem's flow keeps constant at each point, rounded to 1e-9: each
    tone's radius, then each bias's value (one tone: the orbit's radius)."""
    cols = [np.hypot(w[:, i], w[:, j]) for i, j in sol.gen.tones] + [w[:, b] for b in sol.gen.biases]
    return np.round(np.column_stack(cols), 9)


def compare(sol: Solution, ref: Solution) -> dict:
    """Every state and input of ``sol`` against ``ref`` at points of both Solutions' regions where
    both are defined: max and median error by name, by orbit, and both Solutions' residuals."""
    if sol.gen.name != ref.gen.name:
        raise OptionError("reference", ref.gen.name, f"is a Solution of another model than {sol.gen.name}")
    if sol.formulation != ref.formulation:
        raise OptionError("reference", ref.formulation, f"formulation differs from {sol.formulation}")
    # points over both Solutions' regions (a baseline at one mu and radius, a PINN over its
    # range), kept where both are defined: a baseline's own orbit or mu lies within the PINN's
    # range whichever of the two is the reference
    w, mu = (np.vstack(p) for p in zip(ref.reference_points(), sol.reference_points()))
    w, mu = _unique_points(w, mu)
    ok = sol.in_domain(w, mu) & ref.in_domain(w, mu)
    if not ok.any():
        raise OptionError("reference", ref.kind, "no points where both Solutions are valid")
    w, mu = w[ok], mu[ok]
    names = steady_state_names(sol)
    errs = scaled_errors(steady_state(sol, w, mu), steady_state(ref, w, mu), names)
    err = np.column_stack([errs[n] for n in names])
    out = {
        "model": sol.gen.name,
        "solution": sol.kind,
        "reference": ref.kind,
        "points": int(len(w)),
        "metric": "|v - ref| / max(1, |ref|)",
        "error": {
            n: {"max": float(err[:, k].max()), "median": float(np.median(err[:, k]))} for k, n in enumerate(names)
        },
    }
    inv = _orbit_invariants(sol, w)
    groups = []
    for key in sorted({(tuple(ri), tuple(np.round(mi, 12))) for ri, mi in zip(inv, mu)}):
        sel = np.all(inv == np.array(key[0]), axis=1) & np.all(np.round(mu, 12) == np.array(key[1]), axis=1)
        T = len(sol.gen.tones)
        where = {"radius": key[0][0]} if sol.gen.one_tone else {"radii": list(key[0][:T]), "bias": list(key[0][T:])}
        groups.append(
            {
                **where,
                "mu": [float(v) for v in key[1]],
                "max_error": {n: float(err[sel, k].max()) for k, n in enumerate(names)},
            }
        )
    out["by_orbit"] = groups
    for label, s in (("solution", sol), ("reference", ref)):
        rr = np.abs(residual(s, w, mu))
        out[f"residual_{label}"] = {"max": float(np.nanmax(rr)), "median": float(np.nanmedian(rr))}
    return out


def compare_held_out(sol: Solution, n_radius: int = 6, n_mu: int = 5, progress=None) -> dict:
    """Every state and input of a Solution valid over a range of mu against orbit collocation on
    held-out orbits (:func:`regsym.solution.accuracy.held_out_orbits`)."""
    reg = sol.region()
    if reg.single_mu or reg.on_orbit or reg.radius is None:
        raise OptionError(
            "reference",
            sol.kind,
            "a Solution valid at one orbit or mu is compared with a reference "
            "Solution (compare), not on held-out orbits",
        )
    names = steady_state_names(sol)
    entries = []
    for r, m in held_out_orbits(reg.radius, reg.mu_lo, reg.mu_hi, n_radius, n_mu):
        e = orbit_error(sol, r, m)
        if e["error"] is not None:
            w = np.array([e["where"]["w"]])
            est = sol.error_estimate(w, np.atleast_2d(m))
            e["estimate"] = None if est is None or not np.isfinite(est[0]) else float(est[0])
        entries.append(e)
        if progress is not None:
            progress(e)
    return {
        "model": sol.gen.name,
        "solution": sol.kind,
        "reference": "orbit collocation (held-out orbits)",
        "metric": "|v - ref| / max(1, |ref|)",
        "orbits": entries,
        "summary": summarize(entries, names),
    }


def markdown_held_out(result: dict) -> str:
    """The result of :func:`compare_held_out` as a markdown table, one row per orbit."""
    names = [n for n, v in result["summary"]["worst"].items()]
    lines = [
        f"# {result['solution']} vs {result['reference']} ({result['model']})",
        "",
        f"Error: {result['metric']}, max over 96 phases of each orbit.",
        "",
        "| r | mu | worst | where | " + " | ".join(names) + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    for e in result["orbits"]:
        if e["error"] is None:
            lines.append(f"| {e['radius']:g} | {e['mu']} | - | {e['reason'][:60]} |" + " |" * len(names))
            continue
        lines.append(
            f"| {e['radius']:g} | {e['mu']} | {e['worst']:.1e} | {e['where']['name']} | "
            + " | ".join(f"{e['error'][n]:.1e}" for n in names)
            + " |"
        )
    s = result["summary"]
    lines += [
        "",
        f"Worst by name over {s['with_reference']} of {s['orbits']} orbits with a reference: "
        + ", ".join(f"{n} {v:.1e}" for n, v in s["worst"].items() if v is not None),
    ]
    return "\n".join(lines) + "\n"


def markdown(result: dict) -> str:
    """The result of :func:`compare` as markdown tables: errors by name, residuals, errors by orbit."""
    lines = [
        f"# {result['solution']} vs {result['reference']} ({result['model']}, {result['points']} points)",
        "",
        "| output | max abs error | median abs error |",
        "|---|---|---|",
    ]
    for n, e in result["error"].items():
        lines.append(f"| {n} | {e['max']:.3e} | {e['median']:.3e} |")
    lines += ["", "| residual | max | median |", "|---|---|---|"]
    for label in ("solution", "reference"):
        rr = result[f"residual_{label}"]
        lines.append(f"| {label} ({result[label]}) | {rr['max']:.3e} | {rr['median']:.3e} |")
    lines += [
        "",
        f"| {'radius' if all('radius' in g for g in result['by_orbit']) else 'radii, biases'} | mu | "
        + " | ".join(f"max err {n}" for n in result["error"])
        + " |",
        "|---|---|" + "---|" * len(result["error"]),
    ]
    for g in result["by_orbit"]:
        where = f"{g['radius']:g}" if "radius" in g else ", ".join(f"{v:g}" for v in g["radii"] + g["bias"])
        lines.append(f"| {where} | {g['mu']} | " + " | ".join(f"{v:.2e}" for v in g["max_error"].values()) + " |")
    return "\n".join(lines) + "\n"
