"""PINN training: the loss on the generated residual rows, the two methods, the validation.

``optim.method`` picks how the network is trained:

* ``"features"``: one wide tanh layer drawn at random, the output layer solved by Gauss-Newton
  least squares (features.py) -- seconds, and round-off residuals on smooth steady states;
* ``"mlp"``: ``network.hidden`` trained by Adam, then optional L-BFGS and Levenberg-Marquardt
  -- slower, with the capacity for sharp steady states;
* ``"auto"`` (default): features first, kept if the validation finds every node of its error map
  within tol; otherwise mlp too, and the Solution whose map is better is kept.

``train`` is pure numerics: progress goes to a callback, the only I/O is the
optional checkpoint folder (written atomically after every epoch, so an
interrupted, failed or killed run leaves the last good state resumable). A checkpoint's
solution.json says it is one (``unfinished``): every command but ``--resume`` refuses it, and the
finished Solution, saved over it at the end, does not say so.

``device`` (``train --device``): every tensor of the training lives there -- the points, the
network, the loss and the residual rows, Adam, L-BFGS, Levenberg-Marquardt and the features'
Gauss-Newton solves. What is seeded is drawn on the CPU and then moved (the network's
initialisation, the random features, the batch permutations), so a seed gives the same draws on
every device and the CPU's results are those of a training without the option. The validation
(numpy and CasADi orbit collocation) runs on the CPU, with the network rebuilt there from the
Solution's arrays; the arrays, and the optimizer state in ``checkpoint.pt``, are saved as the
CPU's, so a Solution trained on a GPU loads on any machine.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ...allocator import keep_freed_memory
from ...errors import InputError, NumericalError
from ...symbolic.generated import Generated
from ..accuracy import cached_references
from ..baseline.common import check_square
from ..loader import load_solution
from ..steady import trim, trim_null_space
from .config import Network, Optim, TrainConfig, Validation, check_against_model
from .features import default_width, fit_output_layer, randomize_hidden_layer
from .loss import Loss
from .network import RegulatorNet
from .optimizers import LossNotFinite, adam_epoch, lbfgs, levenberg_marquardt
from .row_sensitivity import row_weights
from .sampling import training_set
from .solution import PINNSolution
from .validation import all_within, better, refine_kept, validate

DTYPES = {"float32": torch.float32, "float64": torch.float64}


def input_log_flags(gen: Generated, mu_input: str) -> list[float]:
    """1 for each network input that enters as its logarithm: with ``mu_input = "log"``, every
    exosystem parameter whose range is positive. A frequency's steady state depends on it through
    factors 1 / (i k Omega - lambda); for a real lambda (a non-oscillating internal mode) their
    poles sit on the imaginary axis at |lambda| / k, close to a range that starts near 0, and in
    log Omega they lie at distance pi/2 from the real axis whatever lambda is: a smoother input."""
    ranges = [gen.meta["exo_param_ranges"][n] for n in gen.meta["exo_params"]]
    return [0.0] * len(gen.meta["exo_states"]) + [float(mu_input == "log" and lo > 0) for lo, _ in ranges]
    # "auto" builds a linear-input network here; the features fit tries both (_features_solution)


def exo_input_scaling(gen: Generated, radius) -> tuple[list[float], list[float]]:
    """(shift, scale) of each exosystem state as a network input: a tone's states 0 and its radius
    (``radius``: one tone's number, or one per tone), a bias its range's middle and half-width."""
    nw = len(gen.meta["exo_states"])
    radii = np.atleast_1d(np.asarray(radius, dtype=float))
    shift, scale = [0.0] * nw, [1.0] * nw
    for (i, j), R in zip(gen.tones, radii):
        scale[i] = scale[j] = float(R)
    for b, (lo, hi) in zip(gen.biases, gen.bias_ranges):
        shift[b], scale[b] = (lo + hi) / 2, (hi - lo) / 2 if hi > lo else 1.0  # a fixed bias: a unit scale
    return shift, scale


def _scaling(gen: Generated, form: str, radius, in_log: list[float]):
    """Input shift/scale from the model's ranges (in log units where ``in_log``); output offset =
    trim at mid-range, and output scale = the size of the linearised steady state on the domain
    (at least 1e-3)."""
    meta = gen.meta
    ranges = [meta["exo_param_ranges"][n] for n in meta["exo_params"]]
    flags = in_log[len(meta["exo_states"]) :]
    ranges = [(float(np.log(lo)), float(np.log(hi))) if f else (lo, hi) for (lo, hi), f in zip(ranges, flags)]
    w_shift, w_scale = exo_input_scaling(gen, radius)
    in_shift = w_shift + [(lo + hi) / 2 for lo, hi in ranges]
    in_scale = w_scale + [max((hi - lo) / 2, 1e-12) for lo, hi in ranges]
    nw = len(w_scale)
    extent = np.abs(np.asarray(w_shift)) + np.asarray(w_scale)  # the largest |w_j| on the domain
    t = trim(gen, None, form, anchor="min-norm")  # a scale: any member of a family serves
    sigma = gen.formulation(form)["sigma"]
    offset = np.array([t[n] for n in sigma])
    scale = np.maximum(np.abs(offset), 1e-3)
    lin = None
    try:
        from ..baseline.taylor import solve_taylor

        lin = solve_taylor(gen, order=1, formulation=form, warn=False, anchor="min-norm").arrays["sig_1"]  # [K, nw]
        size = np.abs(lin).sum(axis=1) * float(w_scale[0]) if gen.one_tone else np.abs(lin) @ extent
        scale = np.maximum(size, 1e-3)
    except (InputError, NumericalError):
        pass
    skip = None
    if lin is not None:  # d sigma / d x_scaled of the linearised steady state, mu column zero
        skip = np.zeros((len(sigma), len(in_shift)))
        skip[:, :nw] = lin * np.asarray(w_scale)[None, :] / scale[:, None]
    return in_shift, in_scale, offset, scale, skip


def build_network(
    gen: Generated,
    form: str,
    network: Network,
    dtype: torch.dtype,
    radius: float | list[float],
    device: str | torch.device = "cpu",
) -> RegulatorNet:
    """The network of the ``network`` section in ``dtype``, initialised on the CPU (torch's global
    generator, which the caller seeds) and then moved to ``device``."""
    in_log = input_log_flags(gen, network.mu_input)
    in_shift, in_scale, offset, scale, skip = _scaling(gen, form, radius, in_log)
    n_in = len(gen.meta["exo_states"]) + len(gen.meta["exo_params"])
    n_out = len(gen.formulation(form)["sigma"])
    if not network.linear_skip:
        skip = None
    elif skip is None:
        skip = np.zeros((n_out, n_in))
    return RegulatorNet(
        n_in,
        n_out,
        list(network.hidden),
        in_shift=in_shift,
        in_scale=in_scale,
        out_offset=offset,
        out_scale=scale,
        skip_init=skip,
        in_log=in_log,
        dtype=dtype,
    ).to(device)


def _cpu(state):
    """An optimizer's state dict with its tensors on the CPU (those already there unchanged)."""
    if isinstance(state, torch.Tensor):
        return state.cpu()
    if isinstance(state, dict):
        return {k: _cpu(v) for k, v in state.items()}
    if isinstance(state, (list, tuple)):
        return type(state)(_cpu(v) for v in state)
    return state


def _solution(gen, form, net, cfg: TrainConfig, info, history, stats, opt_state=None) -> PINNSolution:
    arrays = {f"net.{k}": v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    device = next(net.parameters()).device
    ranges = [gen.meta["exo_param_ranges"][n] for n in gen.meta["exo_params"]]
    arrays["radius"] = np.array(info["radius"])
    arrays["mu_lo"] = np.array([lo for lo, _ in ranges])
    arrays["mu_hi"] = np.array([hi for _, hi in ranges])
    if not gen.one_tone:  # several tones: the biases' ranges (the domain: discs x ranges x box)
        arrays["bias_lo"] = np.array([lo for lo, _ in gen.bias_ranges], dtype=float)
        arrays["bias_hi"] = np.array([hi for _, hi in gen.bias_ranges], dtype=float)
    extra = {"anchor": info["anchor"]} if "anchor" in info else {}
    sol = PINNSolution(
        gen=gen,
        formulation=form,
        arrays=arrays,
        config={
            "method": "pinn",
            "train": cfg.as_dict(),
            "sampling": {k: v for k, v in info.items() if k != "anchor"},
            **extra,
        },
        stats=dict(stats, device=device.type, history=history),
    )
    sol.metrics = {
        "final_loss": history[-1]["loss"] if history else None,
        "epochs": sum(1 for h in history if h.get("phase") == "adam"),
    }  # Adam epochs; phases in stats
    sol.checkpoint_state = {"optimizer": _cpu(opt_state)} if opt_state is not None else None
    # the Solution's own network is the CPU's (the validation's, a caller's sol.jet): elsewhere it is
    # rebuilt from the arrays on first use
    sol.net = net if device.type == "cpu" else None
    return sol


def train(
    gen: Generated,
    cfg: TrainConfig,
    *,
    formulation: str | None = None,
    out: Path | None = None,
    resume: Path | None = None,
    progress=None,
    device: str | torch.device = "cpu",
) -> PINNSolution:
    """Train the network by ``optim.method``; ``progress(dict)`` is called after every epoch and
    every later phase (features fit, L-BFGS, LM, validation). ``device``: where the training's
    tensors live (a torch.device or its name; the module docstring says what stays on the CPU).

    The seed and the thread count are the caller's (:func:`regsym.solution.pinn.config.torch_settings`):
    the network's initialisation draws from torch's global generator as the caller left it, and
    the network that method "auto" trains after the features starts from that same state (it is
    the network method "mlp" trains).

    Where the trim is not unique (a steady state that is a family), ``validation.anchor`` "refuse"
    raises NotUnique before anything is trained; "min-norm" trains as usual (the loss does not see
    the free part), then evaluates the network projected on the minimum-norm member (the null space
    of the trim's Jacobian, with zero mean on each orbit: :meth:`PINNSolution.tensor_jet`) and validates it
    against orbit collocation's minimum-norm member, which also checks that projection.

    The orbit references of the validation are computed once per training (the candidates share
    their nodes: :func:`regsym.solution.accuracy.cached_references`). The process's allocator is set
    to keep freed memory for reuse first (:func:`regsym.allocator.keep_freed_memory`: the
    Levenberg-Marquardt iterations' Jacobians are not page-faulted in anew)."""
    keep_freed_memory()
    with cached_references():
        return _train(gen, cfg, formulation, out, resume, progress, device)


def _train(gen, cfg, formulation, out, resume, progress, device) -> PINNSolution:
    """:func:`train`'s body."""
    t0 = time.perf_counter()
    square = check_square(gen, formulation, cfg.validation.anchor)  # a non-square plant's min_norm rows, anchored
    if not gen.one_tone and cfg.validation.anchor != "refuse" and square["name"] != "min_norm":
        raise InputError(
            "config",
            "validation.anchor",
            f"{gen.name} has several tones or biases: its PINN is validated against torus collocation, which "
            "solves unique steady states only (anchor refuse)",
        )
    if not gen.one_tone and cfg.validation.enabled:
        from ..torus_map import MAX_BASE_NODES

        fixed = sum(1 for lo, hi in gen.bias_ranges if lo == hi)
        fixed += sum(1 for p in gen.meta["exo_params"] if np.ptp(gen.meta["exo_param_ranges"][p]) == 0)
        axes = len(gen.tones) + len(gen.biases) + len(gen.meta["exo_params"]) - fixed
        if cfg.validation.n_torus**axes > MAX_BASE_NODES:
            raise InputError(
                "config",
                "validation.n_torus",
                f"{cfg.validation.n_torus} per axis on {gen.name}'s {axes} axes (tones, biases, parameters) is "
                f"{cfg.validation.n_torus**axes} tori to solve, above {MAX_BASE_NODES}: take fewer per axis",
            )
    rng_state = torch.get_rng_state()  # the caller's: the mlp network of method "auto" starts from it
    dev = torch.device(device)
    form = square["name"]
    check_against_model(cfg.sampling, gen, "config")
    o = cfg.optim
    dt = DTYPES[o.dtype]
    anchor = cfg.validation.anchor
    mid = trim(gen, None, form, anchor=anchor)  # the solvability screen: NotUnique unless anchored
    w_np, mu_np, info = training_set(gen, form, cfg.sampling, o.seed)
    if mid.get("null_dim"):
        info["anchor"] = {"rule": anchor, **trim_null_space(gen, None, form)}
    net = build_network(gen, form, cfg.network, dt, info["radius"], dev)
    opt = torch.optim.Adam(net.parameters(), lr=o.lr_init)
    loss_fn = Loss(gen, form, cfg.loss, o.lie, dev)
    history: list = []
    start = 0
    W = torch.as_tensor(w_np, dtype=dt, device=dev)
    MU = torch.as_tensor(mu_np, dtype=dt, device=dev)
    if cfg.loss.row_scaling == "initial":  # from the seeded initial network, also on resume
        with torch.no_grad():
            r, _ = loss_fn.rows(net, W, MU)
            loss_fn.row_scale = r.pow(2).mean(0).sqrt().clamp_min(1e-12)
    if resume is not None:
        prev = load_solution(resume, allow_unfinished=True)  # a checkpoint, or a finished training to go on with
        if not isinstance(prev, PINNSolution):
            raise InputError(resume, "kind", "resuming needs a PINN Solution folder")
        if prev.gen.name != gen.name or prev.gen.code_hash != gen.code_hash or prev.formulation != form:
            raise InputError(
                resume,
                "model",
                f"the checkpoint is a training of {prev.gen.name} ({prev.formulation} formulation, generated code "
                f"{prev.gen.code_hash[:12]}), not of {gen.name} ({form}, {gen.code_hash[:12]}): resume it with its "
                "own model, or train again",
            )
        if o.method == "features" or prev.metrics.get("method") == "features":
            raise InputError(
                resume,
                "optim.method",
                "random features are solved, not trained by epochs: there is nothing to resume; train again",
            )
        ck = Path(resume) / "checkpoint.pt"
        if not ck.is_file():
            raise InputError(ck, "checkpoint", "missing: cannot resume")
        try:
            # weights_only: the optimizer state is tensors and numbers; a pickle that would
            # construct anything else (and so could run code) is refused, not executed
            state = torch.load(ck, weights_only=True, map_location="cpu")  # Adam's load moves it to the network
            net.load_state_dict(prev.network().state_dict())
            opt.load_state_dict(state["optimizer"])
        except Exception as exc:
            raise InputError(ck, "checkpoint", f"corrupt or does not match this configuration ({exc})") from None
        history = list(prev.stats.get("history", []))
        start = len(history)
    fsol = None
    others: list = []
    if o.method == "features" or (o.method == "auto" and resume is None and cfg.validation.enabled):
        fsol, others = _features_solution(gen, form, cfg, info, loss_fn, W, MU, t0, progress)
        if o.method == "features" or all_within(fsol):
            refine_kept(fsol, cfg.validation, progress)
            _record_candidates(fsol, others, t0)
            if out is not None:
                fsol.save(out)
            return fsol
        torch.set_rng_state(rng_state)  # the network trained next is the one method "mlp" trains
        net = build_network(gen, form, cfg.network, dt, info["radius"], dev)
        opt = torch.optim.Adam(net.parameters(), lr=o.lr_init)

    def snapshot():
        return _solution(
            gen, form, net, cfg, info, history, {"seconds": time.perf_counter() - t0}, opt_state=opt.state_dict()
        )

    def checkpoint():  # only where there is a folder to keep it in; marked unfinished: only a resume reads it
        if out is not None:
            snapshot().save(out, unfinished=_checkpoint_note(gen, history, o))

    for epoch in range(start, o.epochs):
        if cfg.sampling.resample:
            w_np, mu_np, _ = training_set(
                gen, form, cfg.sampling, o.seed, rng=np.random.default_rng(o.seed * 100003 + epoch)
            )
            W, MU = torch.as_tensor(w_np, dtype=dt, device=dev), torch.as_tensor(mu_np, dtype=dt, device=dev)
        try:
            entry = adam_epoch(net, loss_fn, W, MU, o, t0, adam=opt, epoch=epoch)
        except LossNotFinite as exc:
            raise NumericalError(
                f"{exc}; "
                + (
                    f"the last good checkpoint (epoch {len(history)}) is in {out}"
                    if out is not None and history
                    else "no checkpoint kept"
                )
            ) from None
        _record(history, entry)
        if not all(bool(torch.isfinite(p).all()) for p in net.parameters()):  # never checkpoint it as good
            raise NumericalError(
                f"the network's weights became non-finite in epoch {epoch + 1}; "
                + (
                    f"the last good checkpoint (epoch {len(history) - 1}) is in {out}"
                    if out is not None and len(history) > 1
                    else "nothing was saved"
                )
            )
        checkpoint()
        if progress is not None:
            progress(history[-1])
    if o.lbfgs_iterations > 0:
        _record(history, lbfgs(net, loss_fn, W, MU, o, t0), progress)
    if o.lm_iterations > 0:
        _record(history, levenberg_marquardt(net, loss_fn, W, MU, o, t0), progress)
    if o.polish_iterations > 0:
        _record(history, sensitivity_polish(gen, form, net, loss_fn, W, MU, o, t0), progress)
    sol = snapshot()
    if fsol is None:
        return _finish(sol, net, loss_fn, W, MU, cfg.validation, t0, progress, out, "mlp")
    # auto, and the features were not within tol everywhere: keep the better error map (the
    # candidates' coarse maps rank them; only the one kept is refined)
    _finish(sol, net, loss_fn, W, MU, cfg.validation, t0, progress, None, "mlp", refine=False)
    keep, other = (sol, fsol) if better(sol, fsol) else (fsol, sol)
    refine_kept(keep, cfg.validation, progress)
    _record_candidates(keep, [other] + others, t0)
    if out is not None:
        keep.save(out)
    return keep


def sensitivity_polish(gen, form, net, loss_fn, W, MU, optim: Optim, t0) -> dict:
    """``optim.lm_polish_iterations`` Levenberg-Marquardt iterations with each row weighted by the
    error a unit residual of it makes in the states and inputs (:func:`row_sensitivity.row_weights`),
    after the plain ones (none where there are none): its history entry (phase "lm_polish", the
    weights; ``loss`` and ``loss_before`` unweighted over the training points, as the other phases
    report it; ``weighted_loss``, ``weighted_loss_before`` and ``weighted_losses`` the polish's
    own). Weighted from the start, the helicopter's LM stalled (off-band median 2.8e-4 against
    6.6e-6 unweighted); from the network of 250 plain iterations, 100 weighted ones reach 2.8e-6
    where 100 more plain ones reach 4.6e-6 (docs/pinn.md)."""
    weights = row_weights(gen, form)
    polish = replace(optim, lm_iterations=optim.polish_iterations)

    def unweighted():  # the loss as the other phases report it, without the polish's weights
        with torch.no_grad():
            r = loss_fn.weighted_rows(net, W, MU)[0]
        return float((r * r).sum(dim=1).mean())

    before = unweighted()
    entry = levenberg_marquardt(net, loss_fn.reweighted(weights), W, MU, polish, t0)
    weighted = {
        "weighted_loss_before": entry.pop("loss_before"),
        "weighted_loss": entry.pop("loss"),
        "weighted_losses": entry.pop("losses"),
    }
    entry.update(phase="lm_polish", loss_before=before, loss=unweighted(), **weighted, row_weights=weights)
    return entry


def _checkpoint_note(gen: Generated, history: list, optim: Optim) -> str:
    """What a checkpoint's solution.json records as why it is not finished (Solution.save's ``unfinished``)."""
    done = sum(1 for h in history if h.get("phase") == "adam")
    later = [
        n
        for n, k in (
            ("L-BFGS", optim.lbfgs_iterations),
            ("LM", optim.lm_iterations),
            ("the weighted LM polish", optim.polish_iterations),
        )
        if k > 0
    ]
    return (
        f"the checkpoint of a {gen.name} training saved after Adam epoch {done} of {optim.epochs}"
        + (f" ({' and '.join(later)} to follow)" if later else "")
        + ", not validated, no error map"
    )


def _record(history: list, entry: dict, progress=None) -> None:
    """Append a phase's history entry, numbered (``epoch``: its place in the history), and report
    it to ``progress``."""
    history.append({"epoch": len(history) + 1, **entry})
    if progress is not None:
        progress(history[-1])


def _record_candidates(keep: PINNSolution, others: list, t0: float) -> None:
    """The trainings that were validated and not kept, in ``metrics.candidates``."""
    if others:
        keep.metrics["candidates"] = [
            {
                "method": c.metrics["method"],
                "mu_input": c.config["train"]["network"]["mu_input"],
                "kept": False,
                "nodes_within_tol": c.metrics["validation"].get("nodes_within_tol"),
                "worst": c.metrics["validation"].get("worst"),
                "final_loss": c.metrics.get("final_loss"),
            }
            for c in others
        ]
    keep.stats["seconds"] = time.perf_counter() - t0


def _features_solution(gen, form, cfg: TrainConfig, info, loss_fn, W, MU, t0, progress):
    """The random-feature Solution, finished (metrics, validation if enabled), and the other
    candidates. With ``network.mu_input = "auto"`` the features are fitted with the linear input
    first; where the validation finds that fit within tol at some nodes but not all, and at least
    half of them, they are fitted again with the log input (where a parameter's range is
    positive) and the better error map is kept. Below half the nodes the miss is the features'
    capacity, not the input (helicopter: 16 of 39 nodes linear, 3 log; poly_cascade's general
    formulation: 1.2e-2 linear, 1.1e-2 log), and the trained network comes next. Without the
    validation there is nothing to choose by: linear."""
    choice = cfg.network.mu_input
    sols = []
    for mu_input in ["linear", "log"] if choice == "auto" else [choice]:
        if mu_input == "log" and choice == "auto" and not worth_the_log_input(gen, cfg.validation, sols[0]):
            break
        ccfg = replace(cfg, network=replace(cfg.network, mu_input=mu_input))  # what this candidate saves
        fnet, fhist = _random_features(gen, form, ccfg.network, cfg.optim, info["radius"], loss_fn, W, MU, t0, progress)
        fsol = _solution(gen, form, fnet, ccfg, info, fhist, {"seconds": time.perf_counter() - t0})
        sols.append(_finish(fsol, fnet, loss_fn, W, MU, cfg.validation, t0, progress, None, "features", refine=False))
    best = sols[0]
    for c in sols[1:]:
        best = c if better(c, best) else best
    return best, [c for c in sols if c is not best]


def _finish(sol, net, loss_fn, W, MU, validation: Validation, t0, progress, out, method, refine=True) -> PINNSolution:
    """Training metrics, the validation (if enabled; its map refined unless ``refine`` is false:
    a candidate's coarse map ranks it, :func:`refine_kept` finishes the one kept), and the save."""
    with torch.no_grad():
        r, sig = loss_fn.rows(net, W, MU)
    sol.metrics.update(
        {
            "method": method,
            "train_residual_max": float(r.abs().max()),
            "train_residual_mean": float(r.abs().mean()),
            "n_train": int(len(W)),
            "parameters": sum(p.numel() for p in net.parameters()),
        }
    )
    sol.stats["training_seconds"] = time.perf_counter() - t0
    if validation.enabled:
        validate(sol, validation, progress, refine=refine)
    sol.stats["seconds"] = time.perf_counter() - t0
    if out is not None:
        sol.save(out)
    return sol


def _random_features(
    gen, form, network: Network, optim: Optim, radius: float | list[float], loss_fn, W, MU, t0, progress
):
    """(network, history): the random-feature network of the ``network`` section (one wide tanh
    layer drawn at random by ``optim.seed``, see features.py) with its output layer solved by
    Gauss-Newton least squares on the training points."""
    width = network.features or default_width(len(gen.formulation(form)["sigma"]))
    fnet = replace(network, hidden=(int(width),), linear_skip=False)
    net = build_network(gen, form, fnet, DTYPES[optim.dtype], radius, W.device)
    randomize_hidden_layer(net, float(network.feature_scale), int(optim.seed))
    history: list = []
    _record(history, fit_output_layer(net, loss_fn, W, MU, optim, t0), progress)
    return net, history


def worth_the_log_input(gen: Generated, validation: Validation, linear: PINNSolution) -> bool:
    """Whether the auto input fits the features again with log mu: a parameter with a positive
    range, the validation on, and the linear fit within tol on at least half the nodes, not all."""
    v = linear.metrics.get("validation", {})
    have, within = v.get("nodes_with_reference", 0), v.get("nodes_within_tol", 0)
    return validation.enabled and any(input_log_flags(gen, "log")) and have > 0 and 2 * within >= have and within < have
