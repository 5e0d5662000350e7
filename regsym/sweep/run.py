"""``regsym sweep``: independent train/baseline/grid jobs on Dask, one table of their figures, resumed.

No numerics here: the sweep file is read and checked (:func:`load_sweep`), the jobs not finished
yet are submitted to a Dask cluster (a LocalCluster, or ``scheduler``'s), each worker runs
:func:`regsym.sweep.jobs.run_job` and records its job in ``DIR/records/NAME.json``, and the table
``DIR/table.csv`` / ``DIR/table.json`` is rewritten (atomically) as jobs end.

Layout of ``DIR`` (:mod:`regsym.sweep.folder`): ``sweep.json`` (what made the folder a sweep's),
``jobs/NAME/`` (each job's own output: a Solution folder or a grid folder), ``records/NAME.json``
(each job's status, error and figures), ``table.csv`` and ``table.json``; the lock ``.DIR.lock``
beside it while a sweep runs (regsym.locks: one sweep per folder at a time). A job is finished when
its record says ``ok``, was made from the same job description (its keys and the digests of the
files it names) and its output folder still holds the file the record names with the same sha256;
a grid job also needs its Solution unchanged (and its upstream job finished). Anything else (no
record: interrupted; failed; changed) is run again. docs/sweep.md describes the file format.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import sys
import time
import tomllib
from pathlib import Path

from ..errors import InputError, NumericalError, OptionError
from ..infile import regular_file
from .folder import SIGNATURE, clean, file_sha256, job_folder, read_record, solution_folder, write_record

COMMANDS = ("baseline", "train", "grid")
# the keys of each command: name -> (type check, what it must be)
_STR, _NUM, _INT, _BOOL = "a string", "a finite number", "an integer", "true or false"
COMMON = {"name": _STR, "command": _STR}
KEYS = {
    "baseline": {
        "model": _STR,
        "method": _STR,
        "set": "a table of NAME = number",
        "radius": _NUM,
        "order": _INT,
        "formulation": _STR,
        "anchor": _STR,
        "solver": _STR,
    },
    "train": {
        "model": _STR,
        "config": _STR,
        "epochs": _INT,
        "seed": _INT,
        "tol": _NUM,
        "anchor": _STR,
        "device": _STR,
    },
    "grid": {
        "solution": _STR,
        "from_job": _STR,
        "config": _STR,
        "reference": _STR,
        "output": _STR,
        "allow_invalid": _BOOL,
        "device": _STR,
    },
}
REQUIRED = {"baseline": ("model", "method"), "train": ("model",), "grid": ()}
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
FIXED_COLUMNS = ["job", "command", "model", "status", "this_run", "runs", "seconds", "error", "warnings", "output"]
SWEEP_JSON = "sweep.json"


def _ordinal(i: int) -> str:
    return f"job {i + 1}"


def _check_type(value, kind: str) -> bool:
    if kind == _STR:
        return isinstance(value, str) and value != ""
    if kind == _BOOL:
        return isinstance(value, bool)
    if kind == _INT:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == _NUM:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return isinstance(value, dict)  # set: checked item by item below


def load_sweep(path: str | Path) -> list[dict]:
    """The jobs of a sweep file, each checked: a list of dicts with the job's keys, ``name``,
    ``command``, paths made absolute (relative ones are relative to the sweep file's folder), and
    ``digest`` (of its description and the files it names). InputError naming the file, the job and
    the item for a file that is not TOML, an unknown top-level key or command, a missing or unknown
    key, a value of the wrong type, a repeated name, a model that is not derived, an exosystem
    parameter a baseline lacks, a config file that is missing or refused, or a ``from_job`` that
    names no earlier job."""
    path = regular_file(path, "sweep")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, "toml", str(exc)) from None
    extra = sorted(set(raw) - {"job"})
    if extra:
        raise InputError(path, ", ".join(extra), "unknown top-level key (a sweep file holds [[job]] tables only)")
    jobs_raw = raw.get("job")
    if not isinstance(jobs_raw, list) or not jobs_raw or not all(isinstance(j, dict) for j in jobs_raw):
        raise InputError(path, "job", "no jobs: write one [[job]] table per job (docs/sweep.md)")
    base = path.resolve().parent
    jobs: list[dict] = []
    names: dict[str, int] = {}
    for i, j in enumerate(jobs_raw):
        where = _ordinal(i)
        name = j.get("name")
        if not isinstance(name, str) or not NAME_RE.match(name):
            problem = (
                "required (it names the job's folder)"
                if name is None
                else f"letters, digits, '_', '.' or '-' (it names the job's folder), got {name!r}"
            )
            raise InputError(path, f"{where}: name", problem)
        where = f"job {name!r}"
        if name in names:
            raise InputError(path, f"{where}: name", f"given to {_ordinal(names[name])} already")
        names[name] = i
        command = j.get("command")
        if command not in COMMANDS:
            raise InputError(
                path, f"{where}: command", f"unknown command {command!r} (choose from {', '.join(COMMANDS)})"
            )
        allowed = {**COMMON, **KEYS[command]}
        for key, value in j.items():
            if key not in allowed:
                raise InputError(
                    path, f"{where}: {key}", f"unknown key for a {command} job (have {', '.join(allowed)})"
                )
            if not _check_type(value, allowed[key]):
                raise InputError(path, f"{where}: {key}", f"must be {allowed[key]}, got {value!r}")
        for key in REQUIRED[command]:
            if key not in j:
                raise InputError(path, f"{where}: {key}", f"required for a {command} job")
        job = dict(j)
        _check_job(path, where, job, base, names)
        jobs.append(job)
    for job in jobs:
        job["digest"] = _digest(job, {j["name"]: j for j in jobs})
    return jobs


def _abs(base: Path, p: str) -> str:
    return str((base / p).resolve()) if not os.path.isabs(p) else str(Path(p).resolve())


def _check_device(path: Path, where: str, job: dict) -> None:
    """A job's ``device`` (train and grid jobs: the worker's, as their --device) is one regsym knows."""
    from ..device import DEVICES

    if job.get("device", "cpu") not in DEVICES:
        raise InputError(
            path, f"{where}: device", f"unknown device {job['device']!r} (choose from {', '.join(DEVICES)})"
        )


def _check_job(path: Path, where: str, job: dict, base: Path, names: dict) -> None:
    from ..paths import resolve_model_path
    from ..symbolic.generated import load_generated

    command = job["command"]
    if "model" in job:
        m = job["model"]
        if "/" in m or m.endswith(".py"):
            job["model"] = m = _abs(base, m)
        if not resolve_model_path(m).is_file():
            raise InputError(path, f"{where}: model", f"no such model {m!r} (models/{m}.py or a path to a model file)")
        try:
            gen = load_generated(m)
        except InputError as exc:
            raise InputError(path, f"{where}: model", str(exc)) from None
    if "config" in job:
        job["config"] = _abs(base, job["config"])
    if command == "baseline":
        from ..solution.baseline.methods import method

        try:  # the method and its options (an order for Taylor only, a solver for the collocations)
            m = method(job["method"], order=job.get("order"), solver=job.get("solver", "newton"))
        except OptionError as exc:
            problem = exc.problem if exc.item == exc.option else f"{exc.item}: {exc.problem}"
            raise InputError(path, f"{where}: {exc.option}", problem) from None
        sets = job.get("set", {})
        for k, v in sets.items():
            if not _check_type(v, _NUM):
                raise InputError(path, f"{where}: set.{k}", f"must be {_NUM}, got {v!r}")
        exo = gen.meta["exo_params"]
        unknown = [k for k in sets if k not in exo]
        if unknown:
            raise InputError(
                path, f"{where}: set.{unknown[0]}", f"not an exosystem parameter of {gen.name} (have {', '.join(exo)})"
            )
        missing = [k for k in exo if k not in sets and k not in gen.family]  # a family's: its nominal
        if missing:
            raise InputError(
                path, f"{where}: set", f"lacks {', '.join(missing)} (e.g. set = {{ {missing[0]} = 0.75 }})"
            )
        if m.needs_radius and "radius" not in job:
            raise InputError(path, f"{where}: radius", f"required for method {job['method']}")
        if "radius" in job and not job["radius"] > 0:
            raise InputError(path, f"{where}: radius", f"must be positive, got {job['radius']}")
    elif command == "train":
        from ..solution.pinn.config import check_against_model
        from .jobs import train_config

        try:
            cfg = train_config(job)
            check_against_model(cfg.sampling, gen, job.get("config") or "defaults")
        except InputError as exc:
            raise InputError(path, f"{where}: config", str(exc)) from None
        _check_device(path, where, job)
    else:
        if ("solution" in job) == ("from_job" in job):
            raise InputError(
                path,
                f"{where}: solution",
                "give exactly one of solution (a Solution folder) and from_job (a job of this sweep)",
            )
        if "from_job" in job:
            up = job["from_job"]
            if up not in names or up == job["name"]:
                raise InputError(path, f"{where}: from_job", f"{up!r} names no job before this one")
        else:
            job["solution"] = _abs(base, job["solution"])
            if not (Path(job["solution"]) / "solution.json").is_file():
                raise InputError(path, f"{where}: solution", f"{job['solution']} is not a Solution folder")
        _check_device(path, where, job)
        if job.get("reference", "orbit") != "orbit":
            raise InputError(path, f"{where}: reference", f"only 'orbit' is supported, got {job['reference']!r}")
        from ..solution.pinn.solution import OUTPUTS

        if job.get("output", OUTPUTS[0]) not in OUTPUTS:
            raise InputError(path, f"{where}: output", f"choose {' or '.join(OUTPUTS)}, got {job['output']!r}")
        if "config" in job:
            from ..closed_loop.grid.config import load_grid_config

            try:
                load_grid_config(job["config"])
            except InputError as exc:
                raise InputError(path, f"{where}: config", str(exc)) from None


def _digest(job: dict, by_name: dict) -> str:
    """What a job's result depends on: its keys, the content of the files it names, and its
    upstream job's description (a grid's Solution's content is checked apart, at resume)."""
    desc = {k: v for k, v in job.items() if k != "digest"}
    if job.get("command") == "grid":  # a PINN's refined values by default (since 2026-12-25): results before differ
        desc.setdefault("output", "refined")  # (choose_output's default where the check can refine)
    if "config" in job:
        desc["config_sha256"] = file_sha256(Path(job["config"]))
    if "model" in job:
        from ..paths import resolve_model_path

        desc["model_sha256"] = file_sha256(resolve_model_path(job["model"]))
    if "from_job" in job:
        desc["upstream"] = _digest(by_name[job["from_job"]], by_name)
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


# --- the sweep folder --------------------------------------------------------------------------


def is_finished(out: Path, job: dict, finished: set[str]) -> bool:
    """True when the job's output folder holds the complete result of this very job (see the module
    docstring); ``finished`` names the jobs before it found finished."""
    rec = read_record(out, job["name"])
    if rec is None or rec.get("status") != "ok" or rec.get("digest") != job["digest"]:
        return False
    sig = job_folder(out, job["name"]) / SIGNATURE[job["command"]]
    if rec.get("output_sha256") is None or file_sha256(sig) != rec["output_sha256"]:
        return False
    if job["command"] == "grid":
        if "from_job" in job and job["from_job"] not in finished:
            return False
        if file_sha256(solution_folder(out, job) / "solution.json") != rec.get("solution_sha256"):
            return False
    return True


def check_sweep_folder(out: Path) -> None:
    """DIR must be new, empty or a sweep's folder (holding sweep.json)."""
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise InputError(out, "output folder", "is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / SWEEP_JSON).is_file():
        raise InputError(
            out, "output folder", f"is not empty and not a sweep's folder (no {SWEEP_JSON}); name another folder"
        )


# --- the table ---------------------------------------------------------------------------------


def row(job: dict, rec: dict | None, this_run: str, out: Path) -> dict:
    """A job's row of the sweep table: its name, command, model, status, runs, seconds, error,
    warnings, output folder and figures (a figure named like a fixed column as figure.NAME)."""
    rec = rec or {}
    r = {
        "job": job["name"],
        "command": job["command"],
        "model": rec.get("model", job.get("model")),
        "status": rec.get("status", "not run"),
        "this_run": this_run,
        "runs": rec.get("runs", 0),
        "seconds": rec.get("seconds"),
        "error": rec.get("error"),
        "warnings": " | ".join(rec.get("warnings", [])) or None,
        "output": os.path.relpath(job_folder(out, job["name"]), out),
    }
    for k, v in (rec.get("figures") or {}).items():
        r[k if k not in FIXED_COLUMNS else f"figure.{k}"] = v
    return r


def write_table(out: Path, rows: list[dict]) -> None:
    """table.csv and table.json (the same rows and columns), each written atomically."""
    import csv
    import io

    from ..fsutil import write_bytes_atomically

    cols = list(FIXED_COLUMNS)
    for r in rows:
        cols += [k for k in r if k not in cols]
    full = [{c: clean(r.get(c)) for c in cols} for r in rows]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in full:
        w.writerow(["" if r[c] is None else r[c] for c in cols])
    write_bytes_atomically(Path(out) / "table.csv", buf.getvalue().encode())
    write_bytes_atomically(Path(out) / "table.json", (json.dumps(full, indent=1, allow_nan=False) + "\n").encode())


# --- running ------------------------------------------------------------------------------------


SCHEDULER_TIMEOUT = 30.0  # seconds: --scheduler's connection and handshake, then its first worker


def _client(scheduler: str | None, n_workers: int):
    """A Dask client: of ``scheduler`` (an address: :func:`_connect`), or of a new LocalCluster
    of processes."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError(
            "regsym sweep",
            "dask",
            "dask.distributed is not installed: pip install 'regsym[sweep]' (or 'dask[distributed]')",
        ) from None
    import logging

    if scheduler is not None:
        return _connect(scheduler, SCHEDULER_TIMEOUT), None
    cluster = LocalCluster(  # dashboard_address=None: no dashboard (dask's annotation says str only)
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,  # pyright: ignore[reportArgumentType]
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def _connect(scheduler: str, timeout: float):
    """A Client of the Dask scheduler at ``scheduler`` with at least one worker; OptionError
    naming the address and the reason within about 2 ``timeout`` + 5 seconds otherwise: refused, not
    answering (distributed waits for a handshake without a limit, so the client is made in a
    thread that is given up after ``timeout``), answering with bytes that are not Dask's (its
    reader may then try to allocate exbibytes), or no worker joining it in ``timeout``."""
    import threading

    from dask.distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:  # the address itself, before anything waits on it
        scheme, location = parse_address(scheduler)
        get_backend(scheme)
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise OptionError("scheduler", scheduler, f"not a scheduler address such as tcp://HOST:PORT ({exc})") from None
    made: dict = {}

    def connect():
        try:
            made["client"] = Client(scheduler, timeout=timeout)
        except BaseException as exc:  # noqa: BLE001 - every failure is the scheduler's, reported below
            made["error"] = exc

    thread = threading.Thread(target=connect, name="regsym-scheduler-connect", daemon=True)
    thread.start()
    thread.join(timeout + 5)  # distributed's own timeout first: it names a refused connection
    if thread.is_alive():
        raise OptionError(
            "scheduler", scheduler, f"no Dask handshake within {timeout:g} s (is a Dask scheduler listening there?)"
        )
    if "error" in made:
        raise OptionError("scheduler", scheduler, _connect_failure(made["error"]))
    client = made["client"]
    try:
        client.wait_for_workers(1, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - a timeout, or the scheduler gone meanwhile
        client.close()
        why = f"no worker joined it within {timeout:g} s" if isinstance(exc, TimeoutError) else _reason(exc)
        raise OptionError("scheduler", scheduler, f"cannot run jobs: {why}") from None
    return client


def _reason(exc: BaseException) -> str:
    """An exception as one short line: its type and message."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}" if text else type(exc).__name__


def _connect_failure(exc: BaseException) -> str:
    """Why connecting to a scheduler failed, in words: a connection that failed or closed, or an
    answer that is not Dask's protocol."""
    if isinstance(exc, (OSError, TimeoutError)):
        return f"cannot connect ({_reason(exc)})"
    return f"what answers there does not speak Dask's protocol ({_reason(exc)})"


def default_workers(n_jobs: int, threads: int) -> int:
    """LocalCluster workers: the cores divided by the threads per job, at least 1, at most n_jobs."""
    return max(1, min(n_jobs, (os.cpu_count() or 1) // max(threads, 1)))


def run_sweep(
    sweep_path: str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    threads: int = 1,
    log=None,
) -> list[dict]:
    """Run the jobs of a sweep file not finished in ``out``; the table's rows (also written to
    ``out``). ``log(line)`` is told of each job as it is skipped or ends. Failed jobs are rows with
    status "failed" and their error; the others run to their end regardless. The sweep holds the
    lock of ``out`` throughout (regsym.locks): a second sweep of the same folder is refused at
    once (InputError naming the process running the first), not run beside it."""
    from ..locks import output_lock

    with output_lock(out, command=f"regsym sweep {sweep_path} --out {out}"):
        return _run_sweep(sweep_path, out, scheduler=scheduler, workers=workers, threads=threads, log=log)


def _run_sweep(sweep_path, out, *, scheduler, workers, threads, log) -> list[dict]:
    """:func:`run_sweep`'s work, under the folder's lock."""
    from ..fsutil import write_bytes_atomically
    from .jobs import run_job

    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    jobs = load_sweep(sweep_path)
    out = Path(os.path.abspath(out))
    check_sweep_folder(out)
    (out / "records").mkdir(parents=True, exist_ok=True)
    write_bytes_atomically(
        out / SWEEP_JSON,
        (
            json.dumps({"sweep": str(Path(sweep_path).resolve()), "jobs": [j["name"] for j in jobs]}, indent=1) + "\n"
        ).encode(),
    )
    finished: set[str] = set()
    for job in jobs:
        if is_finished(out, job, finished):
            finished.add(job["name"])
    rows = {
        j["name"]: row(j, read_record(out, j["name"]), "skipped" if j["name"] in finished else "pending", out)
        for j in jobs
    }
    for job in jobs:
        if job["name"] in finished:
            log(f"{job['name']}: finished before, skipped")
    todo = [j for j in jobs if j["name"] not in finished]
    write_table(out, list(rows.values()))
    if todo:
        t0 = time.perf_counter()
        client, cluster = _client(scheduler, workers or default_workers(len(todo), threads))
        try:
            futures = {}
            for job in todo:
                up = futures.get(job.get("from_job"))  # an upstream job run in this sweep: wait for it
                futures[job["name"]] = client.submit(
                    run_job,
                    job,
                    str(out),
                    threads,
                    up,
                    pure=False,
                    key=f"regsym-{job['name']}-{os.getpid()}-{time.time_ns()}",
                )
            by_key = {f.key: name for name, f in futures.items()}
            from dask.distributed import as_completed

            for fut in as_completed(list(futures.values())):
                name = by_key[fut.key]
                job = next(j for j in jobs if j["name"] == name)
                if fut.status == "cancelled":  # the scheduler went away (or cancelled it)
                    raise _lost_scheduler(scheduler, f"job {name!r} was cancelled")
                if fut.status == "error":  # the worker died or the task could not run: recorded here
                    rec = _lost_record(out, job, fut)
                else:
                    rec = fut.result()
                rows[name] = row(job, rec, "computed", out)
                write_table(out, list(rows.values()))
                log(
                    f"{name}: {rec['status']}"
                    + (f" ({rec['error']})" if rec.get("error") else "")
                    + f", {rec.get('seconds') or 0:.1f} s"
                )
        except (OSError, TimeoutError) as exc:  # the connection to the scheduler failed mid-run
            raise _lost_scheduler(scheduler, _reason(exc)) from None
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        log(f"sweep: {len(todo)} job(s) run in {time.perf_counter() - t0:.1f} s, {len(finished)} skipped")
    return list(rows.values())


def _lost_scheduler(scheduler: str | None, why: str) -> InputError:
    """The error for a scheduler lost during the sweep (OptionError naming ``scheduler``, or the
    local cluster): the jobs recorded so far stay, and a rerun skips them."""
    problem = f"lost during the sweep ({why}); the jobs finished so far are recorded, a rerun skips them"
    if scheduler is None:
        return InputError("regsym sweep", "the local Dask cluster", problem)
    return OptionError("scheduler", scheduler, problem)


def _lost_record(out: Path, job: dict, fut) -> dict:
    try:
        exc = fut.exception()
        why = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - the reason itself could not be fetched
        why = f"{type(exc).__name__}: {exc}"
    prev = read_record(out, job["name"]) or {}
    rec = {
        "job": job["name"],
        "command": job["command"],
        "model": job.get("model"),
        "digest": job["digest"],
        "status": "failed",
        "error": f"the job did not run to its end: {why}",
        "runs": prev.get("runs", 0) + 1,
        "seconds": None,
        "warnings": [],
        "figures": {},
    }
    write_record(out, rec)
    return rec


def failure(rows: list[dict], out: Path) -> NumericalError | None:
    """A NumericalError naming the jobs whose status is not ok, or None if all are."""
    bad = [r["job"] for r in rows if r["status"] != "ok"]
    if not bad:
        return None
    return NumericalError(
        f"{len(bad)} of {len(rows)} job(s) failed: {', '.join(bad)} (errors in {Path(out) / 'table.csv'})"
    )
