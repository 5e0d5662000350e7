"""Errors of one Solution against another where both are defined, and residuals of each.

Errors are on every state and input by name (what a controller applies), scaled as in
:mod:`regsym.solution.accuracy`: absolute, relative where the reference's magnitude exceeds 1.
Without a reference Solution, :func:`compare_held_out` measures against orbit collocation on
orbits spread over the Solution's domain, between the training circles and mu values."""

from __future__ import annotations

import itertools

import numpy as np

from ..errors import OptionError
from .accuracy import held_out_orbits, orbit_error, scaled_errors, steady_state_names, summarize
from .protocol import Solution, residual, steady_state
from .torus_map import invariants


def _unique_points(w: np.ndarray, mu: np.ndarray):
    """The distinct points (w, mu), in their first order."""
    _, first = np.unique(np.round(np.column_stack([w, mu]), 12), axis=0, return_index=True)
    keep = np.sort(first)
    return w[keep], mu[keep]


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
    errs = scaled_errors(steady_state(sol, w, mu, False), steady_state(ref, w, mu, False), names)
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
    inv = np.round(np.column_stack(invariants(sol.gen, w)), 9)  # each tone's radius, each bias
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
    if not sol.gen.one_tone and not reg.single_mu and hasattr(sol, "domain"):
        return _held_out_tori(sol, progress=progress)
    if reg.single_mu or reg.on_orbit or reg.radius is None:
        raise OptionError(
            "reference",
            sol.kind,
            "a Solution valid at one orbit or mu is compared with a reference "
            "Solution (compare), not on held-out orbits",
        )
    names = steady_state_names(sol)
    orbits = held_out_orbits(reg.radius, reg.mu_lo, reg.mu_hi, n_radius, n_mu)
    entries = [(lambda r=r, m=m: orbit_error(sol, r, m), m) for r, m in orbits]
    return _held_out(sol, entries, "orbit collocation (held-out orbits)", names, progress)


def _held_out(sol: Solution, entries, reference: str, names: list[str], progress) -> dict:
    """The held-out comparison: each entry (a thunk giving an orbit's or a torus' error entry, its
    mu) computed, with the Solution's own estimate at its worst point; the summary."""
    out = []
    for compute, m in entries:
        e = compute()
        if e["error"] is not None:
            est = sol.error_estimate(np.array([e["where"]["w"]]), np.atleast_2d(m))
            e["estimate"] = None if est is None or not np.isfinite(est[0]) else float(est[0])
        out.append(e)
        if progress is not None:
            progress(e)
    return {
        "model": sol.gen.name,
        "solution": sol.kind,
        "reference": reference,
        "metric": "|v - ref| / max(1, |ref|)",
        "orbits": out,
        "summary": summarize(out, names),
    }


def _held_out_tori(sol: Solution, progress=None) -> dict:
    """:func:`compare_held_out` for several tones: torus collocation on tori spread over the domain,
    each tone at 3/4 and 0.95 of its radius (between the default map's nodes 0, R/2, R), the biases
    and the parameters at 1/4 and 3/4 of their ranges (off those nodes too)."""
    from .torus_map import torus_error

    dom = getattr(sol, "domain")  # noqa: B009 (the several-tone Solutions' domain; not on the protocol)
    reg = sol.region()
    names = steady_state_names(sol)
    fracs = list(itertools.product((0.75, 0.95), repeat=len(dom.radii)))
    biases = list(
        itertools.product(*[(lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)) for lo, hi in zip(dom.bias_lo, dom.bias_hi)])
    )
    mus = [
        np.array(m)
        for m in itertools.product(*[(a + 0.25 * (b - a), a + 0.75 * (b - a)) for a, b in zip(reg.mu_lo, reg.mu_hi)])
    ]
    entries = [
        (lambda f=f, b=b, m=m: torus_error(sol, np.asarray(f) * dom.radii, b, m), m)
        for m in mus
        for f in fracs
        for b in biases
    ]
    return _held_out(sol, entries, "torus collocation (held-out tori)", names, progress)


def markdown_held_out(result: dict) -> str:
    """The result of :func:`compare_held_out` as a markdown table, one row per orbit."""
    names = [n for n, v in result["summary"]["worst"].items()]
    lines = [
        f"# {_label(result)} vs {result['reference']} ({result['model']})",
        "",
        f"Error: {result['metric']}, max over 96 phases of each orbit.",
        "",
        f"| {'r' if all('radius' in e for e in result['orbits']) else 'radii, biases'} | mu | worst | where | "
        + " | ".join(names)
        + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    for e in result["orbits"]:
        where = f"{e['radius']:g}" if "radius" in e else ", ".join(f"{v:g}" for v in e["radii"] + e["bias"])
        if e["error"] is None:
            lines.append(f"| {where} | {e['mu']} | - | {e['reason'][:60]} |" + " |" * len(names))
            continue
        lines.append(
            f"| {where} | {e['mu']} | {e['worst']:.1e} | {e['where']['name']} | "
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
        f"# {_label(result)} vs {result['reference']} ({result['model']}, {result['points']} points)",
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


def _label(result: dict) -> str:
    """The compared Solution's kind, and which of a PINN's values were compared (``solution_output``)."""
    output = result.get("solution_output")
    return result["solution"] + (f" ({output} values)" if output else "")
