"""One job of a sweep, run on a Dask worker: the library functions the CLI's baseline, train and
grid commands call, the job's output in ``DIR/jobs/NAME``, and its record (status, error,
figures) in ``DIR/records/NAME.json``, written atomically last (regsym.sweep.run reads it to resume).

:func:`run_job` never raises for a job that fails: the failure is its record's status and error,
so one job's failure does not stop the others.
"""

from __future__ import annotations

import contextlib
import json
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError, NumericalError
from ..locks import output_lock
from .folder import SIGNATURE, file_sha256, job_folder, read_record, solution_folder, write_record

if TYPE_CHECKING:
    from ..solution.pinn.config import TrainConfig


def flatten(d: dict, prefix: str = "") -> dict:
    """The scalar leaves of nested dicts as {'a.b': value}; lists (histories, maps) left out."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[key] = v
    return out


def _baseline(job: dict, folder: Path) -> tuple[dict, str]:
    """Solve the job's method, save it in ``folder``; (figures, the failure `regsym baseline` exits 3
    for, or ""). The Solution is kept in the job's folder either way."""
    from ..solution.baseline.methods import method
    from ..symbolic.generated import load_generated

    gen = load_generated(job["model"])
    m = method(job["method"], order=job.get("order"), solver=job.get("solver", "newton"))
    sets = {k: float(v) for k, v in job.get("set", {}).items()}
    sol = m.solve(
        gen, sets, radius=job.get("radius"), formulation=job.get("formulation"), anchor=job.get("anchor", "refuse")
    )
    sol.save(folder)
    return {"kind": sol.kind, **flatten(sol.metrics)}, m.failure(sol) or ""


def train_config(job: dict) -> TrainConfig:
    """A train job's configuration: its config file (or the defaults) with the job's overrides."""
    from ..solution.pinn.config import load_config

    return load_config(
        job.get("config"),
        **{
            "optim.epochs": job.get("epochs"),
            "optim.seed": job.get("seed"),
            "validation.tol": job.get("tol"),
            "validation.anchor": job.get("anchor"),
        },
    )


def _train(job: dict, folder: Path, threads: int) -> tuple[dict, str]:
    from ..solution.pinn.config import check_against_model, torch_settings
    from ..solution.pinn.health import mark_diverged
    from ..solution.pinn.train import train
    from ..symbolic.generated import load_generated

    cfg = train_config(job)
    # one worker, this many threads (the sweep's, not the config's; saved so)
    cfg = replace(cfg, optim=replace(cfg.optim, threads=threads))
    gen = load_generated(job["model"])
    check_against_model(cfg.sampling, gen, job.get("config") or "defaults")
    from ..device import resolve_device

    device = resolve_device(job.get("device", "cpu"))  # the worker's own GPU, if any (as train --device)
    with torch_settings(cfg.optim):
        sol = train(gen, cfg, out=folder, device=device)
    why = mark_diverged(sol, folder)  # marked in the folder, as `regsym train` does: loading it is refused
    if why is not None:
        return flatten({k: v for k, v in sol.metrics.items() if k != "error_map"}), f"the training diverged: {why}"
    figures = flatten({k: v for k, v in sol.metrics.items() if k != "error_map"})
    v = sol.metrics.get("validation", {})
    if v.get("status") == "above tolerance":
        return figures, (
            f"the trained network is above the tolerance {v['tol']:g} at "
            f"{v['nodes_with_reference'] - v['nodes_within_tol']} of {v['nodes_with_reference']} "
            "error-map nodes"
        )
    return figures, ""


def _grid(job: dict, folder: Path, solution: Path) -> tuple[dict, str]:
    from ..closed_loop.grid.config import load_grid_config, resolve_time
    from ..closed_loop.grid.output import grid_axes, grid_files
    from ..closed_loop.grid.run import run_grid
    from ..device import resolve_device
    from ..fsutil import write_tree_atomically
    from ..solution.loader import load_solution
    from ..solution.pinn.solution import choose_output

    sol = load_solution(solution)
    choose_output(sol, job.get("output"), job["name"])  # a PINN's refined values, as grid gives them
    reference = job.get("reference")
    device = resolve_device(job.get("device", "cpu"))  # the worker's own GPU, if any
    where = job.get("config") or "defaults"
    cfg = load_grid_config(job.get("config"), axes=grid_axes(sol, reference), family=list(sol.gen.family))
    cfg = resolve_time(cfg, sol.gen, where)  # discrete time: its samples, saved as run
    result = run_grid(
        sol.gen,
        sol,
        cfg,
        reference=reference,
        training_points=sol.training_points(),
        invalid="warn" if job.get("allow_invalid") else "skip",
        where=str(solution),
        device=device,
    )
    files = grid_files(result, cfg, str(solution), reference, False)
    write_tree_atomically(folder, {k: v.encode() for k, v in files.items()}, kind="grid", item="job folder")
    return flatten(result["summary"]), ""


def run_job(job: dict, out: str | Path, threads: int = 1, upstream: dict | None = None) -> dict:
    """Run one job and record it; the record (also written to ``DIR/records/NAME.json``)."""
    import torch

    torch.set_num_threads(threads)
    out = Path(out)
    folder = job_folder(out, job["name"])
    prev = read_record(out, job["name"]) or {}
    rec = {
        "job": job["name"],
        "command": job["command"],
        "model": job.get("model"),
        "digest": job["digest"],
        "runs": prev.get("runs", 0) + 1,
        "figures": {},
        "warnings": [],
        "error": None,
    }
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, contextlib.ExitStack() as held:
        warnings.simplefilter("always")
        try:  # the job folder's lock (regsym.locks): no other writer of it while the job runs
            held.enter_context(output_lock(folder, "job folder", command=f"regsym sweep job {job['name']} of {out}"))
            if upstream is not None and upstream.get("status") != "ok":
                raise InputError("from_job", job["from_job"], "the upstream job failed; this grid was not run")
            if job["command"] == "baseline":
                figures, problem = _baseline(job, folder)
            elif job["command"] == "train":
                figures, problem = _train(job, folder, threads)
            else:
                sol_dir = solution_folder(out, job)
                rec["solution_sha256"] = file_sha256(sol_dir / "solution.json")
                figures, problem = _grid(job, folder, sol_dir)
                if rec["model"] is None:
                    rec["model"] = json.loads((sol_dir / "solution.json").read_text()).get("model")
            rec["figures"] = figures
            rec["status"], rec["error"] = ("failed", problem) if problem else ("ok", None)
        except (InputError, NumericalError, OSError) as exc:
            rec["status"], rec["error"] = "failed", f"{type(exc).__name__}: {_one_line(exc)}"
        except Exception as exc:  # noqa: BLE001 - any other failure is this job's, not the sweep's
            rec["status"] = "failed"
            rec["error"] = f"{type(exc).__name__}: {_one_line(exc)}"
            rec["traceback"] = traceback.format_exc()
    rec["warnings"] = sorted({_one_line(w.message) for w in caught if issubclass(w.category, UserWarning)})
    rec["seconds"] = time.perf_counter() - t0
    rec["output_sha256"] = file_sha256(folder / SIGNATURE[job["command"]]) if rec["status"] == "ok" else None
    write_record(out, rec)
    return rec


def _one_line(exc) -> str:
    return " ".join(part.strip() for part in str(exc).splitlines() if part.strip())
