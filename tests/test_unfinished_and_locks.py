"""A checkpoint is not a result, and one folder has one writer (issue 23, items 3 and 4).

Item 3: the folder a training keeps its checkpoint in while it runs (killed by SIGKILL, or
interrupted) says so in its solution.json: eval, simulate, export, compare and a sweep's grid
refuse it (exit 2, naming the folder and --resume), ``train --resume`` reads it, and the finished
training saved over it is read by all. A checkpoint written before checkpoints said so is known by
its metrics and refused too.

Item 4: a writer holds the lock of its output folder for the whole run (regsym.locks): a second
train, baseline or sweep on the same folder is refused at once, naming the first one's pid; a lock
whose process was killed does not block.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import regsym.cli.main as cli
from regsym.errors import InputError

REPO = Path(__file__).resolve().parent.parent
TINY = (
    '[network]\nhidden = [4]\n[sampling]\nkind = "polar"\nn_samples = 60\n'
    "[optim]\nepochs = {epochs}\nlm_iterations = 0\n[validation]\nenabled = false\n"
)
PTS = "w1,w2,Omega\n1,0,0.75\n0,1,0.75\n"
# a process that holds a folder's lock until it is killed
HOLDER = (
    "import sys, time\nfrom regsym.locks import output_lock\n"
    "with output_lock(sys.argv[1], command='the test holder'):\n"
    "    print('locked', flush=True)\n    time.sleep(600)\n"
)


def run(args, capsys):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _config(folder: Path, epochs: int) -> Path:
    p = folder / f"tiny{epochs}.toml"
    p.write_text(TINY.format(epochs=epochs))
    return p


def _interrupted_training(folder: Path, config: Path, after: int = 1) -> None:
    """Train in this process and interrupt it (KeyboardInterrupt) after ``after`` Adam epochs:
    ``folder`` holds the checkpoint of that epoch."""
    from seeded import seeded_train

    from regsym.solution.pinn.config import load_config
    from regsym.symbolic.generated import load_generated

    seen = []

    def stop(h):
        seen.append(h)
        if len(seen) == after:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        seeded_train(load_generated("pendulum"), load_config(config), out=folder, progress=stop)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """The checkpoint a training of 50 epochs leaves after its first (about a second)."""
    root = tmp_path_factory.mktemp("ck")
    folder = root / "run"
    _interrupted_training(folder, _config(root, 50))
    return folder


def _tree(root: Path) -> dict:
    return {
        p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else "dir")
        for p in sorted(Path(root).rglob("*"))
    }


def _assert_refused_as_checkpoint(rc, err, folder):
    assert rc == 2 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("regsym: error: ") and str(folder) in last, err
    assert "unfinished" in last and "--resume" in last and "not validated" in last, err


# --- item 3: a checkpoint is not a finished Solution --------------------------------------------------


def test_a_checkpoint_says_so_and_load_solution_refuses_it_but_to_resume(checkpoint):
    from regsym.solution.loader import load_solution

    meta = json.loads((checkpoint / "solution.json").read_text())
    assert "Adam epoch 1 of 50" in meta["unfinished"] and "no error map" in meta["unfinished"]
    with pytest.raises(InputError, match="unfinished") as exc:
        load_solution(checkpoint)
    assert exc.value.remedy == {"resume": str(checkpoint)}
    assert len(load_solution(checkpoint, allow_unfinished=True).stats["history"]) == 1


@pytest.mark.parametrize(
    "command",
    [
        ["eval", "{ck}", "--points", "{tmp}/pts.csv"],
        ["simulate", "{ck}", "--set", "w1=1", "--set", "Omega=0.75", "--T", "1", "--out", "{tmp}/sim"],
        ["export", "{ck}", "--format", "c", "--out", "{tmp}/exp"],
        ["compare", "{ck}"],
    ],
    ids=["eval", "simulate", "export", "compare"],
)
def test_every_reader_refuses_a_checkpoint_naming_the_folder_and_resume(command, checkpoint, tmp_path, capsys):
    (tmp_path / "pts.csv").write_text(PTS)
    before = _tree(checkpoint)
    args = [a.format(ck=checkpoint, tmp=tmp_path) for a in command]
    rc, out, err = run(args, capsys)
    _assert_refused_as_checkpoint(rc, err, checkpoint)
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == ["pts.csv"]  # nothing written
    assert _tree(checkpoint) == before


def test_a_checkpoint_from_before_the_mark_is_refused_too(checkpoint, tmp_path, capsys):
    """A checkpoint written by a regsym that did not mark them (no 'unfinished', digests that
    agree): its metrics hold the loss and epochs only, which no finished training has."""
    from regsym.solution.protocol import _meta_digest

    old = tmp_path / "old"
    shutil.copytree(checkpoint, old)
    meta = json.loads((old / "solution.json").read_text())
    del meta["unfinished"]
    meta["integrity"]["metadata"] = _meta_digest(meta)
    (old / "solution.json").write_text(json.dumps(meta))
    (tmp_path / "pts.csv").write_text(PTS)
    rc, _, err = run(["eval", old, "--points", tmp_path / "pts.csv"], capsys)
    _assert_refused_as_checkpoint(rc, err, old)


def test_a_killed_training_leaves_a_checkpoint_that_only_resume_reads(tmp_path, capsys):
    """SIGKILL while `regsym train` runs: the folder is refused by eval naming --resume, `train
    --resume` finishes it, and the finished folder is read (and says nothing of a checkpoint)."""
    out = tmp_path / "run"
    cfg = _config(tmp_path, 100000)
    p = subprocess.Popen(
        [sys.executable, "-m", "regsym", "train", "pendulum", "--config", str(cfg), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    try:
        _wait_for(out / "solution.json", p)
        time.sleep(0.5)  # a few more epochs
    finally:
        p.kill()
        p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL
    (tmp_path / "pts.csv").write_text(PTS)
    rc, _, err = run(["eval", out, "--points", tmp_path / "pts.csv"], capsys)
    _assert_refused_as_checkpoint(rc, err, out)
    done = len(json.loads((out / "solution.json").read_text())["stats"]["history"])
    rc, _, err = run(
        ["train", "pendulum", "--config", cfg, "--epochs", done + 1, "--resume", out, "--out", out], capsys
    )
    assert rc == 0, err  # the killed run's lock (beside the folder) did not block it
    meta = json.loads((out / "solution.json").read_text())
    assert "unfinished" not in meta and len(meta["stats"]["history"]) == done + 1
    rc, _, err = run(["eval", out, "--points", tmp_path / "pts.csv", "--json"], capsys)
    assert rc == 0, err


def test_a_sweep_job_interrupted_mid_training_leaves_a_folder_readers_refuse(tmp_path, monkeypatch, capsys):
    import regsym.solution.pinn.train as tr
    from regsym.solution.loader import load_solution
    from regsym.sweep.folder import job_folder
    from regsym.sweep.jobs import run_job

    cfg = tmp_path / "job.toml"
    cfg.write_text(TINY.format(epochs=2).replace("lm_iterations = 0", "lm_iterations = 3\nlm_polish_iterations = 0"))

    def killed(*a, **k):  # the job ends here, after its Adam epochs, as a killed worker's does
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "levenberg_marquardt", killed)
    job = {"name": "t", "command": "train", "model": "pendulum", "config": str(cfg), "digest": "d"}
    with pytest.raises(KeyboardInterrupt):
        run_job(job, tmp_path / "sweep")
    folder = job_folder(tmp_path / "sweep", "t")
    with pytest.raises(InputError, match="Adam epoch 2 of 2 \\(LM to follow\\)"):
        load_solution(folder)
    (tmp_path / "pts.csv").write_text(PTS)
    rc, _, err = run(["eval", folder, "--points", tmp_path / "pts.csv"], capsys)
    _assert_refused_as_checkpoint(rc, err, folder)


# --- item 4: one writer per folder ------------------------------------------------------------------


def _wait_for(path: Path, proc, timeout: float = 120.0) -> None:
    t = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, "the process ended before writing"
        assert time.monotonic() - t < timeout, f"{path} never appeared"
        time.sleep(0.05)


def _hold(target: Path):
    """A process holding ``target``'s lock (until killed)."""
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(target)], stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert p.stdout is not None and p.stdout.readline().strip() == "locked"
    return p


def _kill(p) -> None:
    p.kill()
    p.wait(timeout=30)


def test_a_second_training_or_baseline_into_a_running_trainings_out_is_refused(tmp_path, capsys):
    """Two writers of one --out: the second exits 2 at once naming the first's pid, the first's
    folder untouched; once the first is killed its lock does not block."""
    out = tmp_path / "run"
    cfg = _config(tmp_path, 100000)
    p = subprocess.Popen(
        [sys.executable, "-m", "regsym", "train", "pendulum", "--config", str(cfg), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    try:
        _wait_for(out / "solution.json", p)
        for args in (
            ["train", "pendulum", "--config", _config(tmp_path, 1), "--out", out],
            ["baseline", "pendulum", "--method", "orbit", "--radius", "1", "--set", "Omega=0.5", "--out", out],
        ):
            t = time.monotonic()
            rc, stdout, err = run(args, capsys)
            assert rc == 2 and stdout == "" and "Traceback" not in err, err
            assert f"is being written by another regsym process (pid {p.pid}," in err, err
            assert "regsym train pendulum" in err and str(out) in err
            assert time.monotonic() - t < 5  # at once, not after computing
        assert p.poll() is None  # the first goes on
    finally:
        _kill(p)
    rc, _, err = run(["train", "pendulum", "--config", _config(tmp_path, 1), "--out", out], capsys)
    assert rc == 0, err
    assert json.loads((out / "solution.json").read_text())["stats"]["history"][-1]["epoch"] == 1
    assert not (tmp_path / ".run.lock").exists()  # released and removed


def test_a_second_sweep_of_one_folder_is_refused_at_once(tmp_path, capsys):
    (tmp_path / "sweep.toml").write_text(
        '[[job]]\nname = "o"\ncommand = "baseline"\nmodel = "pendulum"\nmethod = "orbit"\n'
        "radius = 1.0\nset = { Omega = 0.75 }\n"
    )
    out = tmp_path / "sw"
    holder = _hold(out)
    try:
        rc, stdout, err = run(["sweep", tmp_path / "sweep.toml", "--out", out], capsys)
        assert rc == 2 and "Traceback" not in err, err
        assert f"{out}: --out: is being written by another regsym process (pid {holder.pid}," in err, err
        assert not out.exists()  # no job was run, no record written
    finally:
        _kill(holder)


def test_a_sweep_job_whose_folder_has_another_writer_fails_naming_it(tmp_path):
    from regsym.sweep.folder import job_folder, read_record
    from regsym.sweep.jobs import run_job

    out = tmp_path / "sweep"
    job = {"name": "o", "command": "baseline", "model": "pendulum", "method": "orbit", "radius": 1.0}
    job.update({"set": {"Omega": 0.75}, "digest": "d"})
    holder = _hold(job_folder(out, "o"))
    try:
        rec = run_job(job, out)
    finally:
        _kill(holder)
    assert rec["status"] == "failed" and f"pid {holder.pid}" in rec["error"], rec
    assert read_record(out, "o") == rec and not job_folder(out, "o").exists()


def test_a_killed_holders_lock_does_not_block_and_a_lock_leaves_nothing_behind(tmp_path):
    from regsym.locks import lock_path, output_lock

    target = tmp_path / "a" / "b" / "out"
    holder = _hold(target)
    with pytest.raises(InputError, match=f"pid {holder.pid}, `the test holder`"):
        with output_lock(target):
            pass
    _kill(holder)  # SIGKILL: its lock file stays, the kernel released the lock
    assert lock_path(target).exists()
    with output_lock(target) as path:
        with output_lock(target):  # the same process again: no deadlock, no refusal
            assert json.loads(path.read_text())["pid"] == os.getpid()
    assert not lock_path(target).exists()
    fresh = tmp_path / "new" / "deep" / "out"
    with output_lock(fresh):
        assert lock_path(fresh).exists()
    assert not (tmp_path / "new").exists()  # the folders made for the lock file, removed again


def test_resume_refuses_another_models_checkpoint(checkpoint, tmp_path, capsys):
    """A pendulum checkpoint resumed as a training of linear_mimo: refused before its weights are
    read, naming both models (it started from the pendulum's weights and history)."""
    cfg = _config(tmp_path, 50)
    before = _tree(checkpoint)
    rc, out, err = run(
        ["train", "linear_mimo", "--config", cfg, "--resume", checkpoint, "--out", tmp_path / "r"], capsys
    )
    assert rc == 2 and "Traceback" not in err, err
    assert "a training of pendulum" in err and "not of linear_mimo" in err, err
    assert not (tmp_path / "r").exists() and _tree(checkpoint) == before
