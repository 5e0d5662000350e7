"""regsym sweep (issue 14, item 5): jobs on a Dask cluster, one table, resumed.

Four small pendulum jobs (an orbit and a Taylor baseline, a tiny PINN, a grid of the orbit
baseline) and one that fails (an orbit at Omega = 20, where the input bound is exceeded), first on
a LocalCluster given by --scheduler, then rerun on the sweep's own LocalCluster: the table is
checked against each job's own output files, the rerun recomputes only the failed job (the files
of the others keep their mtimes and their run counters stay 1), and a bad sweep file is refused
with exit 2 naming the file, the job and the item, before any cluster starts.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

import regsym.cli.main as cli

TINY = (
    '[network]\nhidden = [8]\n[sampling]\nn_samples = 200\n[optim]\nmethod = "mlp"\nepochs = 2\n'
    "lm_iterations = 3\nlm_polish_iterations = 0\n[validation]\nn_radius = 2\nn_mu = 2\ntol = 10.0\n"
)
JOBS = """
[[job]]
name = "orbit"
command = "baseline"
model = "pendulum"
method = "orbit"
radius = 1.0
set = { Omega = 0.75 }

[[job]]
name = "taylor"
command = "baseline"
model = "pendulum"
method = "taylor"
order = 3
set = { Omega = 0.75 }

[[job]]
name = "pinn"
command = "train"
model = "pendulum"
config = "tiny.toml"

[[job]]
name = "grid"
command = "grid"
from_job = "orbit"
config = "short.toml"
device = "auto"

[[job]]
name = "infeasible"
command = "baseline"
model = "pendulum"
method = "orbit"
radius = 1.0
set = { Omega = 20.0 }
"""
FIXED = {"job", "command", "model", "status", "this_run", "runs", "seconds", "error", "warnings", "output"}
GOOD = ("orbit", "taylor", "pinn", "grid")


def leaves(d, prefix=""):
    """Scalar leaves of nested dicts, as the table's columns name them."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(leaves(v, f"{prefix}{k}."))
        elif not isinstance(v, list):
            key = f"{prefix}{k}"
            out[f"figure.{key}" if key in FIXED else key] = v
    return out


def own_figures(folder: Path, command: str) -> dict:
    """What each job's own output files say, read independently of the sweep's records."""
    if command == "grid":
        return leaves(json.loads((folder / "summary.json").read_text()))
    meta = json.loads((folder / "solution.json").read_text())
    metrics = {k: v for k, v in meta["metrics"].items() if k != "error_map"}
    return {**leaves(metrics), **({"kind": meta["kind"]} if command == "baseline" else {})}


def mtimes(out: Path) -> dict:
    return {
        str(p.relative_to(out)): p.stat().st_mtime_ns
        for name in GOOD
        for p in [*(out / "jobs" / name).rglob("*"), out / "records" / f"{name}.json"]
        if p.is_file()
    }


def sweep(args, capsys):
    code = cli.main([str(a) for a in args])
    _, err = capsys.readouterr()
    return code, err


@pytest.fixture()
def files(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "short.toml").write_text("[sim]\nT = 0.5\n")
    (tmp_path / "sweep.toml").write_text(JOBS)
    return tmp_path


@pytest.mark.slow
def test_sweep_collects_each_jobs_figures_and_a_rerun_skips_the_finished(files, capsys):
    from dask.distributed import LocalCluster

    out = files / "out"
    # dashboard_address=None turns the dashboard off (dask's annotation says str only)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)  # pyright: ignore[reportArgumentType]
    with cluster:
        code, err = sweep(
            ["sweep", files / "sweep.toml", "--out", out, "--scheduler", cluster.scheduler_address], capsys
        )
    assert code == 3, err  # one job failed, and the sweep says so
    assert "1 of 5 job(s) failed: infeasible" in err.splitlines()[-1], err
    rows = {r["job"]: r for r in csv.DictReader((out / "table.csv").read_text().splitlines())}
    rows_json = {r["job"]: r for r in json.loads((out / "table.json").read_text())}
    assert list(rows) == ["orbit", "taylor", "pinn", "grid", "infeasible"] and rows.keys() == rows_json.keys()
    for name in GOOD:
        r, rj = rows[name], rows_json[name]
        assert r["status"] == "ok" and r["this_run"] == "computed" and r["runs"] == "1", r
        own = own_figures(out / "jobs" / name, r["command"])
        assert own, name
        for k, v in own.items():  # every figure of the job's own files, in both tables
            assert rj[k] == (None if isinstance(v, float) and not math.isfinite(v) else v), (name, k)
            assert r[k] == ("" if v is None else str(v)), (name, k, r[k], v)
    # what the figures are, independently: the pendulum's orbit collocation is exact, so is its grid
    assert float(rows["orbit"]["residual_nodes"]) < 1e-10 and rows["orbit"]["feasible"] == "True"
    cells = json.loads((out / "jobs" / "grid" / "cells.json").read_text())
    assert rows_json["grid"]["cells"] == len(cells) == 1 and rows_json["grid"]["median"] < 1e-8
    assert json.loads((out / "jobs" / "grid" / "config.json").read_text())["solution"] == str(out / "jobs" / "orbit")
    assert rows_json["pinn"]["validation.status"] == "ok" and rows_json["pinn"]["epochs"] == 2
    assert "Taylor series of order 3" in rows["taylor"]["warnings"]  # its warning is kept
    bad = rows_json["infeasible"]
    assert (
        bad["status"] == "failed"
        and "no feasible steady state" in bad["error"]
        and "above its bound 60" in bad["error"]
    )

    before = mtimes(out)
    code, err = sweep(["sweep", files / "sweep.toml", "--out", out, "--workers", "1"], capsys)  # its own LocalCluster
    assert code == 3, err
    again = {r["job"]: r for r in json.loads((out / "table.json").read_text())}
    for name in GOOD:  # not recomputed: same files, same figures, run once
        assert again[name]["this_run"] == "skipped" and again[name]["runs"] == 1, again[name]
        assert {k: v for k, v in again[name].items() if k != "this_run"} == {
            k: v for k, v in rows_json[name].items() if k != "this_run"
        }
    assert mtimes(out) == before
    assert again["infeasible"]["this_run"] == "computed" and again["infeasible"]["runs"] == 2
    for name in GOOD:
        assert f"{name}: finished before, skipped" in err


def test_what_counts_as_finished(files):
    """An interrupted job (no record), a changed job, a changed config file and an upstream job
    that is not finished are run again; is_finished reads only the folder."""
    from regsym.sweep.folder import SIGNATURE, job_folder, record_path, write_record
    from regsym.sweep.run import is_finished, load_sweep

    out = files / "out"
    jobs = {j["name"]: j for j in load_sweep(files / "sweep.toml")}
    for name in ("orbit", "grid"):  # a finished-looking pair, made by hand
        f = job_folder(out, name)
        f.mkdir(parents=True)
        (f / SIGNATURE[jobs[name]["command"]]).write_text("{}")
    import hashlib

    sha = hashlib.sha256(b"{}").hexdigest()
    write_record(out, {"job": "orbit", "status": "ok", "digest": jobs["orbit"]["digest"], "output_sha256": sha})
    write_record(
        out,
        {
            "job": "grid",
            "status": "ok",
            "digest": jobs["grid"]["digest"],
            "output_sha256": sha,
            "solution_sha256": hashlib.sha256(b"{}").hexdigest(),
        },
    )
    (job_folder(out, "orbit") / "solution.json").write_text("{}")
    assert is_finished(out, jobs["orbit"], set())
    assert is_finished(out, jobs["grid"], {"orbit"})
    assert not is_finished(out, jobs["grid"], set())  # its upstream is to be rerun
    (job_folder(out, "orbit") / "solution.json").write_text('{"x": 1}')  # the output changed
    assert not is_finished(out, jobs["orbit"], set()) and not is_finished(out, jobs["grid"], {"orbit"})
    record_path(out, "orbit").unlink()  # interrupted before its record
    assert not is_finished(out, jobs["orbit"], set())
    (files / "short.toml").write_text("[sim]\nT = 0.25\n")  # the grid's config changed
    assert load_sweep(files / "sweep.toml")[3]["digest"] != jobs["grid"]["digest"]
    (files / "sweep.toml").write_text(JOBS.replace("order = 3", "order = 4"))
    assert load_sweep(files / "sweep.toml")[1]["digest"] != jobs["taylor"]["digest"]


ORBIT = (
    '[[job]]\nname = "a"\ncommand = "baseline"\nmodel = "pendulum"\nmethod = "orbit"\nradius = 1.0\n'
    "set = { Omega = 0.75 }\n"
)


@pytest.mark.parametrize(
    "text, needle",
    [
        (ORBIT.replace('"baseline"', '"simulate"'), "job 'a': command: unknown command 'simulate'"),
        (ORBIT.replace('"pendulum"', '"nosuch"'), "job 'a': model: no such model 'nosuch'"),
        (ORBIT + 'colour = "red"\n', "job 'a': colour: unknown key for a baseline job"),
        (ORBIT.replace("radius = 1.0", 'radius = "big"'), "job 'a': radius: must be a finite number"),
        (ORBIT.replace("radius = 1.0\n", ""), "job 'a': radius: required for method orbit"),
        (ORBIT.replace("Omega = 0.75", "omega = 0.75"), "job 'a': set.omega: not an exosystem parameter"),
        (ORBIT.replace('method = "orbit"', 'method = "spline"'), "job 'a': method: spline: unknown method (choose"),
        (ORBIT.replace('model = "pendulum"\n', ""), "job 'a': model: required for a baseline job"),
        (ORBIT + ORBIT, "job 'a': name: given to job 1 already"),
        (ORBIT.replace('name = "a"\n', ""), "job 1: name: required"),
        (
            ORBIT + '[[job]]\nname = "g"\ncommand = "grid"\nfrom_job = "later"\n',
            "job 'g': from_job: 'later' names no job",
        ),
        ('[[job]]\nname = "t"\ncommand = "train"\nmodel = "pendulum"\nconfig = "bad.toml"\n', "job 't': config:"),
        ("jobs = 1\n", "jobs: unknown top-level key"),
        (
            ORBIT + '[[job]]\nname = "g"\ncommand = "grid"\nfrom_job = "a"\ndevice = "tpu"\n',
            "job 'g': device: unknown device 'tpu'",
        ),
        (
            '[[job]]\nname = "t"\ncommand = "train"\nmodel = "pendulum"\ndevice = "tpu"\n',
            "job 't': device: unknown device 'tpu'",
        ),
        (ORBIT + "order = 5\n", "job 'a': order: 5: a Taylor series' option, not the orbit method's"),
        (
            ORBIT + '[[job]]\nname = "g"\ncommand = "grid"\nfrom_job = "a"\noutput = "exact"\n',
            "job 'g': output: choose refined or network, got 'exact'",
        ),
        ("[[job]\n", "toml:"),
    ],
    ids=[
        "command",
        "model",
        "key",
        "type",
        "radius",
        "set",
        "method",
        "no-model",
        "repeated",
        "no-name",
        "from-job",
        "train-config",
        "top-level",
        "grid-device",
        "train-device",
        "orbit-order",
        "grid-output",
        "not-toml",
    ],
)
def test_bad_sweep_file_is_refused_naming_the_item(text, needle, tmp_path, capsys):
    (tmp_path / "bad.toml").write_text('[optim]\nepochs = "many"\n')
    path = tmp_path / "s.toml"
    path.write_text(text)
    code, err = sweep(["sweep", path, "--out", tmp_path / "out"], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"regsym: error: {path}: "), err
    assert needle in err, (needle, err)
    assert not (tmp_path / "out").exists()  # refused before anything is written or started


def test_a_folder_that_is_not_a_sweeps_is_refused(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(ORBIT)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code, err = sweep(["sweep", tmp_path / "s.toml", "--out", tmp_path / "mine"], capsys)
    assert code == 2 and "not a sweep's folder" in err, err
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["notes.txt"]
