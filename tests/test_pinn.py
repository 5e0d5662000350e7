"""PINN: Lie-derivative implementations, loss, reproducibility, resume, failure handling,
and a short helicopter training against the trim and orbit collocation."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from seeded import seeded_train

from regsym.errors import InputError, NumericalError
from regsym.solution.baseline.orbit import solve_orbit
from regsym.solution.loader import load_solution
from regsym.solution.pinn.config import load_config, torch_settings
from regsym.solution.pinn.network import RegulatorNet, lie_jet
from regsym.solution.pinn.solution import PINNSolution
from regsym.solution.pinn.train import train
from regsym.solution.steady import trim

TINY = {
    "network.hidden": [16, 16],
    "sampling.n_samples": 300,
    "optim.epochs": 3,
    "optim.batch_size": 64,
    "optim.method": "mlp",
}


def test_lie_derivative_methods_agree_with_each_other_and_the_flow(gen):
    g = gen("helicopter")
    torch.manual_seed(0)
    net = RegulatorNet(
        3,
        3,
        [16, 32, 16],
        in_shift=[0, 0, 0.875],
        in_scale=[6, 6, 0.625],
        out_offset=[0.04, 0.02, 0.006],
        out_scale=[1, 1, 1],
    )
    w = torch.randn(20, 2, dtype=torch.float64) * 3
    mu = torch.rand(20, 1, dtype=torch.float64) + 0.25
    a = lie_jet(net, w, mu, g.torch.exo_jet, "jet")
    b = lie_jet(net, w, mu, g.torch.exo_jet, "jvp")
    for x, y in zip(a, b):
        assert (x - y).abs().max() < 1e-12
    # independent: central differences along the exact exosystem flow (rotation by Omega t)
    h = 1e-4

    def at(t):
        c, s = torch.cos(mu[:, 0] * t), torch.sin(mu[:, 0] * t)
        wt = torch.stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1]], -1)
        return net(wt, mu)

    with torch.no_grad():
        d1 = (at(h) - at(-h)) / (2 * h)
        d2 = (at(h) - 2 * at(0.0) + at(-h)) / h**2
    assert (a[1] - d1).abs().max() < 1e-8 and (a[2] - d2).abs().max() < 1e-5


@pytest.mark.slow
def test_short_training_decreases_loss_and_is_bit_reproducible(gen):
    g = gen("pendulum")
    cfg = load_config(None, **TINY)
    with torch_settings(cfg.optim):  # train() seeds nothing itself: the caller does
        s1 = train(g, cfg)
    with torch_settings(cfg.optim):
        s2 = train(g, cfg)
    h1 = [h["loss"] for h in s1.stats["history"]]
    assert h1[-1] < h1[0]
    # metrics count the Adam epochs asked for; the history also holds the LM phases
    assert s1.metrics["epochs"] == 3 and [h["phase"] for h in s1.stats["history"]] == ["adam"] * 3 + ["lm", "lm_polish"]
    assert h1 == [h["loss"] for h in s2.stats["history"]]
    for k, v in s1.arrays.items():
        assert np.array_equal(v, s2.arrays[k])
    other = seeded_train(g, load_config(None, **{**TINY, "optim.seed": 1}))
    assert [h["loss"] for h in other.stats["history"]] != h1


@pytest.mark.slow
def test_train_leaves_the_seed_and_the_threads_to_its_caller(gen):
    """train() neither seeds torch nor sets its thread count: the network starts from the caller's
    generator state; torch_settings sets both and restores the thread count after."""
    g = gen("pendulum")
    cfg = load_config(None, **{**TINY, "optim.epochs": 1, "optim.lm_iterations": 0, "optim.threads": 2})
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        runs = []
        for seed in (5, 5, 6):
            torch.manual_seed(seed)
            runs.append(train(g, cfg).arrays)
            assert torch.get_num_threads() == 1
        with torch_settings(cfg.optim):
            assert torch.get_num_threads() == 2
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    a, b, c = runs
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["net.layers.0.weight"], c["net.layers.0.weight"])


@pytest.mark.slow
def test_auto_trains_after_the_features_the_network_mlp_trains(gen):
    """Method auto, its features above tol: the network it trains next starts from the caller's
    generator state at train()'s start, as method mlp's does (the same final loss, bit for bit)."""
    g = gen("pendulum")
    small = {"network.features": 4, "optim.feature_iterations": 1, "validation.n_radius": 1, "validation.n_mu": 1}
    auto = seeded_train(g, load_config(None, **{**TINY, **small, "optim.method": "auto"}))
    mlp = seeded_train(g, load_config(None, **{**TINY, **small}))
    cands = [auto.metrics] + auto.metrics.get("candidates", [])
    (trained,) = [c for c in cands if c["method"] == "mlp"]
    assert trained["final_loss"] == mlp.metrics["final_loss"]


@pytest.mark.slow
def test_resume_continues_the_same_history(gen, tmp_path):
    g = gen("pendulum")
    straight = seeded_train(g, load_config(None, **{**TINY, "optim.epochs": 4}))
    cfg4 = load_config(None, **{**TINY, "optim.epochs": 4})
    # the learning-rate schedule spans the configured epochs, so the first run must know the total:
    # interrupt it after two epochs instead of configuring two
    calls = {"n": 0}

    def stop_after_two(h):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        seeded_train(g, cfg4, out=tmp_path / "run", progress=stop_after_two)
    assert len(load_solution(tmp_path / "run", allow_unfinished=True).stats["history"]) == 2  # a checkpoint
    resumed = seeded_train(g, cfg4, out=tmp_path / "run", resume=tmp_path / "run")
    assert [h["loss"] for h in resumed.stats["history"]] == [h["loss"] for h in straight.stats["history"]]


@pytest.mark.slow
def test_corrupt_or_mismatched_checkpoint_is_a_clear_error(gen, tmp_path):
    g = gen("pendulum")
    seeded_train(g, load_config(None, **TINY), out=tmp_path / "run")
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"garbage")
    with pytest.raises(InputError, match="checkpoint"):
        seeded_train(g, load_config(None, **TINY), out=tmp_path / "run2", resume=tmp_path / "run")
    seeded_train(g, load_config(None, **TINY), out=tmp_path / "run3")
    with pytest.raises(InputError, match="checkpoint"):
        seeded_train(
            g, load_config(None, **{**TINY, "network.hidden": [8]}), out=tmp_path / "run4", resume=tmp_path / "run3"
        )


class _RunsCode:
    """A pickle payload that would create a file when unpickled (stands for any command)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.slow
def test_crafted_checkpoint_runs_no_code_on_resume(gen, tmp_path):
    g = gen("pendulum")
    seeded_train(g, load_config(None, **TINY), out=tmp_path / "run")
    marker = tmp_path / "code_ran"
    torch.save({"optimizer": _RunsCode(marker)}, tmp_path / "run" / "checkpoint.pt")
    with pytest.raises(InputError, match="checkpoint"):
        seeded_train(g, load_config(None, **TINY), out=tmp_path / "run2", resume=tmp_path / "run")
    assert not marker.exists()
    assert not (tmp_path / "run2").exists()


def test_nan_in_the_data_stops_training_with_a_message(gen, tmp_path, monkeypatch):
    import regsym.solution.pinn.train as tr

    g = gen("pendulum")
    real = tr.training_set

    def poisoned(*a, **k):
        w, mu, info = real(*a, **k)
        w[5, 0] = np.nan
        return w, mu, info

    monkeypatch.setattr(tr, "training_set", poisoned)
    with pytest.raises(NumericalError, match="loss became nan at epoch 1"):
        seeded_train(g, load_config(None, **TINY), out=tmp_path / "run")


def test_bad_config_is_refused(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[optim]\nepochs = 0\n")
    with pytest.raises(InputError, match="optim.epochs"):
        load_config(p)
    p.write_text("[optim]\nlearning_rate = 1\n")
    with pytest.raises(InputError, match="unknown key"):
        load_config(p)
    p.write_text("[loss]\nkind = 'cubic'\n")
    with pytest.raises(InputError, match="loss.kind"):
        load_config(p)


def _random_disc(radius, n, seed):
    rng = np.random.default_rng(seed)
    r, a = radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a)]), rng


def _worst_by_name(sol, model, w, mu):
    """max |v - ref| / max(1, |ref|) of every state and input against tests/references.py."""
    from references import reference

    from regsym.solution.protocol import steady_state

    ss, ref = steady_state(sol, w, mu, validity=False), reference(model, w, mu)
    return {n: float(np.max(np.abs(ss[n] - ref[n]) / np.maximum(1, np.abs(ref[n])))) for n in ref}


@pytest.mark.slow
@pytest.mark.parametrize(
    "model, radius, options",
    [
        # the default with the linear Omega input only (the default also fits the log input and
        # keeps the better: tests/test_pinn_new_plants.py)
        ("pendulum", 1.5, {"network.mu_input": "linear"}),
        ("linear_mimo", 2.0, {"network.features": 1000, "sampling.n_samples": 2000, "network.mu_input": "linear"}),
    ],
)  # default width: 5e-5
def test_short_training_reaches_1e5_on_every_state_and_input_at_held_out_omega(gen, model, radius, options):
    """The default training (random features, kept by its own validation) against the closed form
    (pendulum) and Francis' equations (linear_mimo), at Omega values and points it never saw:
    every state and input within 1e-5."""
    g = gen(model)
    sol = seeded_train(g, load_config(None, **{"validation.n_radius": 3, "validation.n_mu": 3}, **options))
    assert sol.metrics["method"] == "features" and sol.metrics["validation"]["status"] == "ok"
    w, rng = _random_disc(radius, 2000, 5)
    mu = rng.uniform(0.25, 1.5, (len(w), 1))
    err = _worst_by_name(sol, model, w, mu)
    assert set(err) == set(g.meta["states"]) | set(g.meta["inputs"])
    assert max(err.values()) < 1e-5, err


@pytest.fixture(scope="module")
def heli_pinn(gen):
    return seeded_train(gen("helicopter"), load_config("configs/short_lm.toml", **{"validation.enabled": False}))


@pytest.mark.slow
def test_helicopter_short_training_reproduces_trim_and_orbit(gen, heli_pinn):
    g = gen("helicopter")
    t = trim(g, {"Omega": 0.5})
    sig = heli_pinn.jet(np.zeros((1, 2)), np.array([[0.5]]))[0][0]
    for k, n in enumerate(["pi_phi", "pi_theta", "c_b"]):
        # three significant digits: within half a unit of the third (0.0442, 0.0179, 0.00613)
        assert abs(sig[k] - t[n]) < 0.5 * 10 ** (np.floor(np.log10(abs(t[n]))) - 2), (n, sig[k], t[n])
    orb = solve_orbit(g, radius=1.0, mu={"Omega": 0.5})
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    w = np.column_stack([np.cos(th), -np.sin(th)])
    mu = np.full((64, 1), 0.5)
    assert np.abs(heli_pinn.jet(w, mu)[0] - orb.jet(w, mu)[0]).max() < 1e-3


@pytest.mark.slow
def test_train_and_compare_cli(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "[network]\nhidden = [16, 16]\n[sampling]\nn_samples = 400\n"
        '[optim]\nmethod = "mlp"\nepochs = 2\nlm_iterations = 0\n'
        "[validation]\nn_radius = 2\nn_mu = 2\n"
    )
    run = lambda *a: subprocess.run([sys.executable, "-m", "regsym", *a], capture_output=True, text=True)  # noqa: E731
    r = run("train", "helicopter", "--config", str(cfg), "--out", str(tmp_path / "pinn"))
    # two Adam epochs are far from 1e-4: exit 3 with the measured error by name, the Solution kept
    assert r.returncode == 3 and "above the tolerance" in r.stderr and "u_TT" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    for f in ("solution.json", "arrays.npz", "config.toml", "history.jsonl", "checkpoint.pt"):
        assert (tmp_path / "pinn" / f).is_file()
    assert len((tmp_path / "pinn" / "history.jsonl").read_text().splitlines()) == 2
    r = run(
        "baseline",
        "helicopter",
        "--method",
        "orbit",
        "--radius",
        "2",
        "--set",
        "Omega=0.5",
        "--out",
        str(tmp_path / "orb"),
    )
    assert r.returncode == 0, r.stderr
    argv = ("compare", str(tmp_path / "pinn"), "--reference", str(tmp_path / "orb"), "--json")
    r = run(*argv, "--output", "network")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"phi", "theta", "u_TM", "u_TT", "u_a", "u_b", "px", "wx"} <= set(out["error"]) and out["points"] == 128
    assert out["residual_reference"]["max"] < 1e-10 < out["residual_solution"]["max"]
    r = run(*argv)  # the default: the short network refined on the orbit, to the reference's residual
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["solution_output"] == "refined"
    assert out["residual_solution"]["max"] < 1e-10 and max(e["max"] for e in out["error"].values()) < 1e-8
    r = run("export", str(tmp_path / "pinn"), "--format", "torch", "--out", str(tmp_path / "exp"))
    assert r.returncode == 0, r.stderr
    assert {p.name for p in (tmp_path / "exp").iterdir()} == {
        "export.json",
        "regulator.pt2",
        "controller.pt2",
        ".regsym-output",
    }
    r = run("export", str(tmp_path / "orb"), "--format", "c", "--out", str(tmp_path / "exp2"))
    assert r.returncode == 2 and "only PINN" in r.stderr and not (tmp_path / "exp2").exists()


@pytest.mark.parametrize("estimator", ["map", "orbit"])
def test_eval_marks_points_invalid_where_the_estimate_exceeds_tol(gen, tmp_path, estimator):
    """The stored error map and the orbit check are both measured against orbit collocation's
    system; each estimate is checked here against the pendulum's closed form (independent of
    both): it bounds the true error, and eval (``--estimator``) marks exactly the points above
    --tol invalid, with the reason."""
    from references import reference

    g = gen("pendulum")
    cfg = load_config(
        None,
        **{
            "network.hidden": [16, 16],
            "sampling.n_samples": 600,
            "optim.lbfgs_batch": 600,
            "optim.epochs": 3,
            "optim.lm_iterations": 60,
            "optim.lm_polish_iterations": 0,
            "validation.n_radius": 4,
            "validation.n_mu": 4,
            "optim.method": "mlp",
        },
    )
    sol = seeded_train(g, cfg, out=tmp_path / "run")
    emap = sol.metrics["error_map"]
    assert len(emap["radii"]) == 5 and len(emap["mu_axes"][0]) == 4
    w, rng = _random_disc(1.5, 400, 11)
    mu = rng.uniform(0.25, 1.5, (len(w), 1))
    sol.estimator = estimator
    est = sol.error_estimate(w, mu)
    assert est is not None  # a PINN carries its error map
    ref = reference("pendulum", w, mu)
    from regsym.solution.protocol import steady_state

    ss = steady_state(sol, w, mu, validity=False)
    true = np.max([np.abs(ss[n] - ref[n]) / np.maximum(1, np.abs(ref[n])) for n in ("theta", "omega", "u_tau")], axis=0)
    assert np.all(np.isfinite(est)) and np.all(true <= est), float(np.max(true / est))
    tol = float(np.median(est))  # about half the points above it
    pts = tmp_path / "p.csv"
    pts.write_text("w1,w2,Omega\n" + "".join(f"{a},{b},{c}\n" for (a, b), (c,) in zip(w, mu)))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "regsym",
            "eval",
            str(tmp_path / "run"),
            "--points",
            str(pts),
            "--tol",
            repr(tol),
            "--json",
            "--estimator",
            estimator,
            "--output",
            "network",  # the network's values and their estimate (the refined ones: tests/test_refined.py)
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)["points"]
    valid = np.array([p["valid"] for p in out])
    assert np.array_equal(valid, est <= tol) and 0 < valid.sum() < len(valid)
    bad = [p for p in out if not p["valid"]]
    assert all("above the tolerance" in p["reason"] and p["u_tau"] is None for p in bad)
    assert all(p["error_estimate"] > tol for p in bad)


def test_log_parameter_input_is_the_linear_network_of_log_omega():
    """A network whose Omega enters as log(Omega) equals the same weights given log(Omega) as a
    plain input, jet included (Omega is constant along the flow); log(lo) and log(hi) map to -1, 1."""
    import math

    torch.manual_seed(3)
    lo, hi = math.log(0.25), math.log(1.5)
    kw: dict = dict(
        in_shift=[0, 0, (lo + hi) / 2], in_scale=[6, 6, (hi - lo) / 2], out_offset=[0.1, 0.2], out_scale=[1, 2]
    )
    a = RegulatorNet(3, 2, [8, 8], in_log=[0, 0, 1], **kw)
    b = RegulatorNet(3, 2, [8, 8], **kw)
    b.load_state_dict({k: v for k, v in a.state_dict().items() if k != "in_log"})
    w, dw, ddw = (torch.randn(10, 2, dtype=torch.float64) for _ in range(3))
    mu = 0.25 + 1.25 * torch.rand(10, 1, dtype=torch.float64)
    with torch.no_grad():
        for x, y in zip(a.forward_jet(w, mu, dw, ddw), b.forward_jet(w, torch.log(mu), dw, ddw)):
            assert (x - y).abs().max() < 1e-14
        ends = a.scale_inputs(
            torch.zeros(2, 2, dtype=torch.float64), torch.tensor([[0.25], [1.5]], dtype=torch.float64)
        )
    assert torch.allclose(ends[:, 2], torch.tensor([-1.0, 1.0], dtype=torch.float64), atol=1e-15)


def test_random_features_solution_loads_and_cannot_be_resumed(gen, tmp_path):
    """A random-feature Solution (one hidden layer, wider than network.hidden) saves and loads as
    the same network; --resume of it is a clear error, since it has no epochs."""
    from regsym.errors import InputError

    g = gen("pendulum")
    cfg = load_config(
        None,
        **{
            "optim.method": "features",
            "network.features": 60,
            "sampling.n_samples": 300,
            "validation.n_radius": 1,
            "validation.n_mu": 1,
        },
    )
    sol = seeded_train(g, cfg, out=tmp_path / "f")
    back = load_solution(tmp_path / "f")
    assert isinstance(back, PINNSolution)
    w, rng = _random_disc(1.5, 50, 2)
    mu = rng.uniform(0.25, 1.5, (len(w), 1))
    assert back.metrics["method"] == "features" and back.network().layers[0].out_features == 60
    assert np.array_equal(back.jet(w, mu)[0], sol.jet(w, mu)[0])
    with pytest.raises(InputError, match="nothing to resume"):
        seeded_train(g, load_config(None, **TINY), out=tmp_path / "g", resume=tmp_path / "f")


def _features_fit(gen, model, width, n_samples):
    """A random-feature network of ``width`` on ``model`` and its output layer's fit (history entry),
    then a second fit from the result (its entry), on the same points."""
    import time
    from dataclasses import replace

    from regsym.solution.baseline.common import check_square
    from regsym.solution.pinn.features import fit_output_layer, randomize_hidden_layer
    from regsym.solution.pinn.loss import Loss
    from regsym.solution.pinn.sampling import training_set
    from regsym.solution.pinn.train import build_network

    g = gen(model)
    cfg = load_config(None, **{"network.features": width, "sampling.n_samples": n_samples})
    form = check_square(g, None)["name"]
    w, mu, info = training_set(g, form, cfg.sampling, cfg.optim.seed)
    W, MU = torch.as_tensor(w), torch.as_tensor(mu)
    one_layer = replace(cfg.network, hidden=(width,), linear_skip=False)
    net = build_network(g, form, one_layer, torch.float64, info["radius"])
    randomize_hidden_layer(net, cfg.network.feature_scale, 0)
    loss_fn = Loss(g, form, cfg.loss)
    first = fit_output_layer(net, loss_fn, W, MU, cfg.optim, time.perf_counter())
    again = fit_output_layer(net, loss_fn, W, MU, cfg.optim, time.perf_counter())
    return first, again


def test_a_linear_plants_features_fit_stops_after_one_solve_with_nothing_left_to_gain(gen):
    """linear_mimo's rows are affine in the output layer: the first Gauss-Newton step is the
    least-squares minimum, the fit says so and stops; a further fit from there gains nothing. The
    pendulum's rows (sin) are not: its fit takes more than one step."""
    first, again = _features_fit(gen, "linear_mimo", 40, 300)
    assert first["iterations"] == 1 and "linear" in first["stop"], first["stop"]
    assert first["loss"] < 0.01 * first["loss_before"]
    assert again["loss"] >= 0.999 * first["loss"]  # no step of the second fit gains anything
    pend, _ = _features_fit(gen, "pendulum", 40, 300)
    assert pend["iterations"] > 1 and "linear" not in pend["stop"], pend


def test_lm_weight_decay_bounds_the_weights_and_is_reported_apart_from_the_loss(gen):
    """LM minimises mean r^2 + weight_decay |p|^2: the entry's objective is its loss plus that
    term at the final weights, and a larger decay ends with smaller weights."""
    g = gen("pendulum")
    base = {
        "optim.method": "mlp",
        "network.hidden": [8],
        "optim.epochs": 1,
        "optim.lm_iterations": 25,
        "optim.lm_polish_iterations": 0,
        "sampling.n_samples": 300,
        "validation.enabled": False,
    }
    norms, entries = {}, {}
    for wd in (0.0, 1e-3):
        sol = seeded_train(g, load_config(None, **base, **{"optim.lm_weight_decay": wd}))
        p = torch.cat([q.detach().reshape(-1) for q in sol.network().parameters() if q.requires_grad])
        entries[wd], norms[wd] = sol.stats["history"][-1], float(p @ p)
        assert entries[wd]["phase"] == "lm" and entries[wd]["weight_decay"] == wd
        assert entries[wd]["objective"] == pytest.approx(entries[wd]["loss"] + wd * norms[wd], rel=1e-9)
    assert norms[1e-3] < 0.9 * norms[0.0]
    assert entries[0.0]["objective"] == entries[0.0]["loss"]


def test_lm_extra_steps_reuse_the_jacobian_and_only_lower_the_objective(gen):
    """optim.lm_extra_steps: after each accepted step LM takes more with the same Jacobian and
    factor on the new residual, each kept only where the objective falls. From one state, 30
    iterations with 2 such steps take some (the count is reported), never raise the objective, and
    end below 30 plain iterations (the extra steps are descent steps, not a relabelling)."""
    from dataclasses import replace

    from regsym.solution.baseline.common import check_square
    from regsym.solution.pinn.loss import Loss
    from regsym.solution.pinn.optimizers import adam_epoch, levenberg_marquardt
    from regsym.solution.pinn.sampling import training_set
    from regsym.solution.pinn.train import build_network

    g = gen("pendulum")
    cfg = load_config(None, **{"network.hidden": [12, 12], "sampling.n_samples": 400, "optim.lm_weight_decay": 0.0})
    form = check_square(g, None, "refuse")["name"]
    w, mu, info = training_set(g, form, cfg.sampling, 0)
    loss = Loss(g, form, cfg.loss, cfg.optim.lie, "cpu")
    W, MU = torch.as_tensor(w), torch.as_tensor(mu)
    with torch_settings(cfg.optim):
        net = build_network(g, form, cfg.network, torch.float64, info["radius"], torch.device("cpu"))
        adam = torch.optim.Adam(net.parameters(), lr=cfg.optim.lr_init)
        for e in range(3):
            adam_epoch(net, loss, W, MU, cfg.optim, 0.0, adam=adam, epoch=e)
        start = {k: v.clone() for k, v in net.state_dict().items()}
        runs = {}
        for extra in (0, 2):
            net.load_state_dict(start)
            runs[extra] = levenberg_marquardt(
                net, loss, W, MU, replace(cfg.optim, lm_iterations=30, lm_extra_steps=extra), 0.0
            )
    plain, modified = runs[0], runs[2]
    assert plain["extra_steps"] == 0 and 0 < modified["extra_steps"] <= 2 * modified["iterations"]
    assert len(modified["losses"]) == modified["iterations"] + modified["extra_steps"] + 1
    for run in runs.values():
        L = np.array(run["losses"])
        assert np.all(np.diff(L) < 0), L  # without the weight term the objective is the loss
    assert modified["loss"] < plain["loss"], (modified["loss"], plain["loss"])


def test_the_sample_reaches_past_the_domains_edges_by_extend(gen):
    """sampling.extend widens the Sobol sample's disc and parameter box (the pendulum: R and the
    Omega range); 0 keeps it inside the domain, and a positive lower end stays positive."""
    from regsym.solution.baseline.common import check_square
    from regsym.solution.pinn.sampling import extended, training_set

    g = gen("pendulum")
    form = check_square(g, None)["name"]
    (lo, hi), R = g.meta["exo_param_ranges"]["Omega"], float(g.meta["exo_radius"])
    spread = {}
    for e in (0.0, 0.1):
        cfg = load_config(None, **{"sampling.n_samples": 400, "sampling.extend": e})
        w, mu, info = training_set(g, form, cfg.sampling, cfg.optim.seed)
        spread[e] = (float(np.hypot(w[:, 0], w[:, 1]).max()), float(mu.min()), float(mu.max()))
        assert info["radius"] == R  # the domain (the network's validity) stays the model's
    assert spread[0.0][0] <= R * (1 + 1e-12) and lo <= spread[0.0][1] and spread[0.0][2] <= hi
    assert spread[0.1][0] > R and spread[0.1][1] < lo and spread[0.1][2] > hi
    assert spread[0.1][0] <= 1.1 * R * (1 + 1e-12) and spread[0.1][2] <= hi + 0.1 * (hi - lo) + 1e-12
    assert extended((0.25, 1.5), 0.05) == pytest.approx((0.1875, 1.5625))
    assert extended((0.1, 10.0), 0.5) == (0.05, 14.95)  # halved at most: a frequency stays positive
    assert extended((-1.0, 1.0), 0.1) == pytest.approx((-1.2, 1.2))
