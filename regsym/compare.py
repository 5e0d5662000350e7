"""Errors of one Solution against another where both are valid, and residuals of each."""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .solution import Solution, residual


def reference_points(sol: Solution, n_phase: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Points (w, mu) covering the region a Solution is valid for."""
    th = np.linspace(0, 2 * np.pi, n_phase, endpoint=False) + 0.01
    a = sol.arrays
    if sol.kind == "orbit":
        radii, mus = [float(a["radius"])], [a["mu"]]
    elif sol.kind in ("disc", "taylor"):
        radii, mus = list(np.linspace(0, float(a["radius"]), 13)), [a["mu"]]
    else:
        radii = list(np.linspace(0, float(a["radius"]), 13))
        mus = [np.array(m) for m in np.linspace(a["mu_lo"], a["mu_hi"], 6)]
    w, mu = [], []
    for m in mus:
        for r in radii:
            w.append(np.column_stack([r * np.cos(th), -r * np.sin(th)]))
            mu.append(np.repeat(np.atleast_1d(m)[None], n_phase, 0))
    return np.vstack(w), np.vstack(mu)


def compare(sol: Solution, ref: Solution) -> dict:
    if sol.gen.name != ref.gen.name:
        raise InputError("--reference", ref.gen.name, f"is a Solution of another model than {sol.gen.name}")
    if sol.formulation != ref.formulation:
        raise InputError("--reference", ref.formulation, f"formulation differs from {sol.formulation}")
    w, mu = reference_points(ref)
    ok = sol.valid(w, mu) & ref.valid(w, mu)
    if not ok.any():
        raise InputError("--reference", ref.kind, "no points where both Solutions are valid")
    w, mu = w[ok], mu[ok]
    a, b = sol.jet(w, mu)[0], ref.jet(w, mu)[0]
    err = np.abs(a - b)
    names = sol.gen.formulation(sol.formulation)["sigma"]
    out = {"model": sol.gen.name, "solution": sol.kind, "reference": ref.kind, "points": int(len(w)),
           "error": {n: {"max": float(err[:, k].max()), "median": float(np.median(err[:, k]))}
                     for k, n in enumerate(names)}}
    r = np.round(np.hypot(w[:, 0], w[:, 1]), 9)
    groups = []
    for key in sorted({(float(ri), tuple(np.round(mi, 12))) for ri, mi in zip(r, mu)}):
        sel = (r == key[0]) & np.all(np.round(mu, 12) == np.array(key[1]), axis=1)
        groups.append({"radius": key[0], "mu": [float(v) for v in key[1]],
                       "max_error": {n: float(err[sel, k].max()) for k, n in enumerate(names)}})
    out["by_orbit"] = groups
    for label, s in (("solution", sol), ("reference", ref)):
        rr = np.abs(residual(s, w, mu))
        out[f"residual_{label}"] = {"max": float(np.nanmax(rr)), "median": float(np.nanmedian(rr))}
    return out


def markdown(result: dict) -> str:
    lines = [f"# {result['solution']} vs {result['reference']} ({result['model']}, {result['points']} points)", "",
             "| output | max abs error | median abs error |", "|---|---|---|"]
    for n, e in result["error"].items():
        lines.append(f"| {n} | {e['max']:.3e} | {e['median']:.3e} |")
    lines += ["", "| residual | max | median |", "|---|---|---|"]
    for label in ("solution", "reference"):
        rr = result[f"residual_{label}"]
        lines.append(f"| {label} ({result[label]}) | {rr['max']:.3e} | {rr['median']:.3e} |")
    lines += ["", "| radius | mu | " + " | ".join(f"max err {n}" for n in result["error"]) + " |",
              "|---|---|" + "---|" * len(result["error"])]
    for g in result["by_orbit"]:
        lines.append(f"| {g['radius']:g} | {g['mu']} | " + " | ".join(f"{v:.2e}" for v in g["max_error"].values()) + " |")
    return "\n".join(lines) + "\n"
