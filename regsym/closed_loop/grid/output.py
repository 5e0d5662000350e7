"""A grid folder's files (cells.csv, cells.json, summary.json, config.json) and a grid's default
axes; used by ``regsym grid`` and by the sweep's grid jobs alike."""

from __future__ import annotations

import io
import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .config import Axis, ExoAxes, GridConfig


def reference_axes(sol) -> dict[str, Axis] | ExoAxes:
    """Default axes of a reference grid (``reference="orbit"``): the model's domain (the Solution's radius where
    the model declares no exo_radius; several tones: the model's, which declares one per tone)."""
    from .run import default_axes, one_tone_axes

    if sol.gen.meta.get("exo_radius") or not sol.gen.one_tone or sol.gen.family:
        return default_axes(sol.gen)
    return {"w1": one_tone_axes(sol.gen, sol)["w1"], "Omega": one_tone_axes(sol.gen, None)["Omega"]}


def grid_axes(sol, reference) -> dict[str, Axis] | ExoAxes:
    """Default axes of a grid of ``sol``: the model's domain, within the Solution's region unless the
    grid is of the exact reference (``reference`` "orbit", which does not use the Solution's steady
    state: :func:`reference_axes`)."""
    from .run import default_axes

    return default_axes(sol.gen, sol) if reference is None else reference_axes(sol)


def grid_files(result: dict, cfg: GridConfig, solution: str, reference, bounded: bool) -> dict[str, str]:
    """{file name: text} of a grid folder for ``run_grid``'s result."""
    buf = io.StringIO()
    keys = list(result["cells"][0])
    buf.write(",".join(keys) + "\n")
    for c in result["cells"]:
        buf.write(",".join("" if c[k] is None else str(c[k]) for k in keys) + "\n")
    return {
        "cells.csv": buf.getvalue(),
        "cells.json": json.dumps(result["cells"]) + "\n",
        "summary.json": json.dumps(result["summary"], indent=2) + "\n",
        "config.json": json.dumps(
            {"grid": cfg.as_dict(), "solution": solution, "reference": reference, "bounded": bool(bounded)}, indent=2
        )
        + "\n",
    }
