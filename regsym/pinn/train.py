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

from ..accuracy import KINK_LIMIT, base_nodes, cached_references, error_map, node_errors
from ..baseline.common import check_square
from ..errors import InputError, NumericalError
from ..generated import Generated
from ..loader import load_solution
from ..steady import trim, trim_null_space
from .config import Loss as LossConfig
from .config import Network, Optim, TrainConfig, Validation, check_against_model
from .features import default_width, fit_output_layer, randomize_hidden_layer
from .network import RegulatorNet, lie_jet
from .sampling import training_set
from .solution import DTYPES, PINNSolution


def input_log_flags(gen: Generated, mu_input: str) -> list[float]:
    """1 for each network input that enters as its logarithm: with ``mu_input = "log"``, every
    exosystem parameter whose range is positive. A frequency's steady state depends on it through
    factors 1 / (i k Omega - lambda); for a real lambda (a non-oscillating internal mode) their
    poles sit on the imaginary axis at |lambda| / k, close to a range that starts near 0, and in
    log Omega they lie at distance pi/2 from the real axis whatever lambda is: a smoother input."""
    ranges = [gen.meta["exo_param_ranges"][n] for n in gen.meta["exo_params"]]
    return [0.0] * len(gen.meta["exo_states"]) + [float(mu_input == "log" and lo > 0) for lo, _ in ranges]
    # "auto" builds a linear-input network here; the features fit tries both (_features_solution)


def _scaling(gen: Generated, form: str, radius: float, in_log: list[float]):
    """Input shift/scale from the model's ranges (in log units where ``in_log``); output offset =
    trim at mid-range, and output scale = the size of the linearised steady state on the domain
    (at least 1e-3)."""
    meta = gen.meta
    ranges = [meta["exo_param_ranges"][n] for n in meta["exo_params"]]
    flags = in_log[len(meta["exo_states"]) :]
    ranges = [(float(np.log(lo)), float(np.log(hi))) if f else (lo, hi) for (lo, hi), f in zip(ranges, flags)]
    in_shift = [0.0, 0.0] + [(lo + hi) / 2 for lo, hi in ranges]
    in_scale = [radius, radius] + [max((hi - lo) / 2, 1e-12) for lo, hi in ranges]
    t = trim(gen, None, form, anchor="min-norm")  # a scale: any member of a family serves
    sigma = gen.formulation(form)["sigma"]
    offset = np.array([t[n] for n in sigma])
    scale = np.maximum(np.abs(offset), 1e-3)
    lin = None
    try:
        from ..baseline.taylor import solve_taylor

        lin = solve_taylor(gen, order=1, formulation=form, warn=False, anchor="min-norm").arrays["sig_1"]  # [K, 2]
        scale = np.maximum(np.abs(lin).sum(axis=1) * radius, 1e-3)
    except (InputError, NumericalError):
        pass
    skip = None
    if lin is not None:  # d sigma / d x_scaled of the linearised steady state, mu column zero
        skip = np.zeros((len(sigma), len(in_shift)))
        skip[:, :2] = lin * radius / scale[:, None]
    return in_shift, in_scale, offset, scale, skip


def build_network(
    gen: Generated,
    form: str,
    network: Network,
    dtype: torch.dtype,
    radius: float,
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


class Loss:
    """J = J_PDE + lambda J_BC on the generated rows, with the options of the ``loss`` section and
    the Lie derivatives by ``lie`` (optim.lie); its row weights on ``device`` (the training's)."""

    def __init__(
        self, gen: Generated, form: str, loss: LossConfig, lie: str = "jet", device: str | torch.device = "cpu"
    ):
        self.res = gen.residual_fn(form)
        self.exo_jet = gen.torch.exo_jet
        self.kind = loss.kind
        self.lam = float(loss.lambda_bc)
        self.lie = lie
        self.row_scale = None
        rows = gen.formulation(form)["rows"]
        self.n_rows = len(rows)
        rw = loss.row_weights
        if rw is not None and len(rw) != len(rows):
            raise InputError(
                "config", "loss.row_weights", f"needs {len(rows)} weights (rows {', '.join(rows)}), got {len(rw)}"
            )
        self.row_weights = None if rw is None else torch.tensor(rw, dtype=torch.float64, device=device)
        sigma_vars = gen.formulation(form)["sigma_vars"]
        self.bounds = [
            (k, lo, hi)
            for k, n in enumerate(sigma_vars)
            for b_name, (lo, hi) in gen.meta["input_bounds"].items()
            if b_name == n
        ]

    def rows(self, net, w, mu):
        """(residual rows, sigma) of the network at w, mu: its jet through the generated residual."""
        sig, d1, d2 = lie_jet(net, w, mu, self.exo_jet, self.lie)
        return self.res(sig, d1, d2, w, mu), sig

    def rows_from_jet(self, sig, d1, d2, w, mu):
        """The weighted rows as a function of sigma, L_s sigma, L_s^2 sigma."""
        return self._weigh(self.res(sig, d1, d2, w, mu))

    def weighted_rows(self, net, w, mu):
        """The rows as the loss sees them: scaled by row_scaling, then by row_weights."""
        r, sig = self.rows(net, w, mu)
        return self._weigh(r), sig

    def _weigh(self, r):
        if self.row_scale is not None:
            r = r / self.row_scale
        if self.row_weights is not None:
            r = r * self.row_weights.to(dtype=r.dtype, device=r.device)
        return r

    def __call__(self, net, w, mu):
        r, sig = self.weighted_rows(net, w, mu)
        pde = r.abs().mean(dim=0).sum() if self.kind == "norm" else (r * r).sum(dim=1).mean()
        bc = torch.zeros((), dtype=w.dtype, device=w.device)
        for k, lo, hi in self.bounds:
            if hi is not None:
                bc = bc + torch.relu(sig[:, k] - hi).mean()
            if lo is not None:
                bc = bc + torch.relu(lo - sig[:, k]).mean()
        return pde + self.lam * bc, pde, bc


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

    The seed and the thread count are the caller's (:func:`regsym.pinn.config.torch_settings`):
    the network's initialisation draws from torch's global generator as the caller left it, and
    the network that method "auto" trains after the features starts from that same state (it is
    the network method "mlp" trains).

    Where the trim is not unique (a steady state that is a family), ``validation.anchor`` "refuse"
    raises NotUnique before anything is trained; "min-norm" trains as usual (the loss does not see
    the free part), then evaluates the network projected on the minimum-norm member (the null space
    of the trim's Jacobian, with zero mean on each orbit: :meth:`PINNSolution.tensor_jet`) and validates it
    against orbit collocation's minimum-norm member, which also checks that projection.

    The orbit references of the validation are computed once per training (the candidates share
    their nodes: :func:`regsym.accuracy.cached_references`)."""
    with cached_references():
        return _train(gen, cfg, formulation, out, resume, progress, device)


def _train(gen, cfg, formulation, out, resume, progress, device) -> PINNSolution:
    """:func:`train`'s body."""
    t0 = time.perf_counter()
    rng_state = torch.get_rng_state()  # the caller's: the mlp network of method "auto" starts from it
    dev = torch.device(device)
    form = check_square(gen, formulation)["name"]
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
        if o.method == "features" or _all_within(fsol):
            _refine(fsol, cfg.validation, progress)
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
            entry = _adam_epoch(net, loss_fn, W, MU, o, t0, adam=opt, epoch=epoch)
        except _LossNotFinite as exc:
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
        _record(history, _lbfgs(net, loss_fn, W, MU, o, t0), progress)
    if o.lm_iterations > 0:
        _record(history, _levenberg_marquardt(net, loss_fn, W, MU, o, t0), progress)
    sol = snapshot()
    if fsol is None:
        return _finish(sol, net, loss_fn, W, MU, cfg.validation, t0, progress, out, "mlp")
    # auto, and the features were not within tol everywhere: keep the better error map (the
    # candidates' coarse maps rank them; only the one kept is refined)
    _finish(sol, net, loss_fn, W, MU, cfg.validation, t0, progress, None, "mlp", refine=False)
    keep, other = (sol, fsol) if _better(sol, fsol) else (fsol, sol)
    _refine(keep, cfg.validation, progress)
    _record_candidates(keep, [other] + others, t0)
    if out is not None:
        keep.save(out)
    return keep


def _checkpoint_note(gen: Generated, history: list, optim: Optim) -> str:
    """What a checkpoint's solution.json records as why it is not finished (Solution.save's ``unfinished``)."""
    done = sum(1 for h in history if h.get("phase") == "adam")
    later = [n for n, k in (("L-BFGS", optim.lbfgs_iterations), ("LM", optim.lm_iterations)) if k > 0]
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


class _LossNotFinite(NumericalError):
    """An Adam batch whose loss is not finite; train() adds where the last good checkpoint is."""


# The training phases: phase(net, loss_fn, W, MU, optim, t0) -> dict. Each trains ``net`` in
# place on the training points (W, MU) (choosing its own subset by ``optim``'s seed where it
# uses one) with the settings of ``optim``, and returns its history entry (phase, loss, its
# figures, ``seconds`` since t0); the caller numbers it, appends it and reports it (_record).
# Adam's epoch also takes its optimizer and the epoch's index (keyword-only): its state lasts
# over the epochs and the checkpoints.


def _seeded_permutation(n: int, seed: int, device: torch.device, m: int | None = None) -> torch.Tensor:
    """A permutation of range(n) (its first ``m``) drawn by a CPU generator seeded with ``seed``,
    then moved to ``device``: the same batches and subsets on every device."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    return (perm if m is None else perm[:m]).to(device)


def _adam_epoch(net, loss_fn, W, MU, optim: Optim, t0: float, *, adam: torch.optim.Optimizer, epoch: int) -> dict:
    """One Adam epoch over the points in batches of ``optim.batch_size`` (a permutation seeded by
    the epoch), at the learning rate of the epoch (geometric from lr_init to lr_final)."""
    lr = optim.lr_init * (optim.lr_final / optim.lr_init) ** (epoch / max(optim.epochs - 1, 1))
    for g in adam.param_groups:
        g["lr"] = lr
    n = len(W)
    bs = min(optim.batch_size, n)
    perm = _seeded_permutation(n, optim.seed * 1000003 + epoch, W.device)
    total, count = 0.0, 0
    for i in range(0, n, bs):
        idx = perm[i : i + bs]
        adam.zero_grad()
        loss, pde, bc = loss_fn(net, W[idx], MU[idx])
        if not torch.isfinite(loss):
            raise _LossNotFinite(f"loss became {loss.item()} at epoch {epoch + 1}, batch {i // bs + 1}")
        loss.backward()
        adam.step()
        total += float(loss.detach()) * len(idx)
        count += len(idx)
    return {"phase": "adam", "loss": total / count, "lr": lr, "seconds": time.perf_counter() - t0}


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
        if mu_input == "log" and choice == "auto" and not _worth_the_log_input(gen, cfg.validation, sols[0]):
            break
        ccfg = replace(cfg, network=replace(cfg.network, mu_input=mu_input))  # what this candidate saves
        fnet, fhist = _random_features(gen, form, ccfg.network, cfg.optim, info["radius"], loss_fn, W, MU, t0, progress)
        fsol = _solution(gen, form, fnet, ccfg, info, fhist, {"seconds": time.perf_counter() - t0})
        sols.append(_finish(fsol, fnet, loss_fn, W, MU, cfg.validation, t0, progress, None, "features", refine=False))
    best = sols[0]
    for c in sols[1:]:
        best = c if _better(c, best) else best
    return best, [c for c in sols if c is not best]


def _finish(sol, net, loss_fn, W, MU, validation: Validation, t0, progress, out, method, refine=True) -> PINNSolution:
    """Training metrics, the validation (if enabled; its map refined unless ``refine`` is false:
    a candidate's coarse map ranks it, :func:`_refine` finishes the one kept), and the save."""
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


def _random_features(gen, form, network: Network, optim: Optim, radius: float, loss_fn, W, MU, t0, progress):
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


def _refine(sol: PINNSolution, validation: Validation, progress=None) -> None:
    """The kept candidate's map refined (validated again with the refinement; within the training's
    :func:`cached_references` its coarse nodes' collocation is not repeated). The verdict and the
    node counts are the coarse grid's, so they do not change."""
    if validation.enabled and validation.max_nodes > 0 and "error_map" in sol.metrics:
        t = sol.metrics["validation"]["seconds"]
        validate(sol, validation, progress)
        sol.metrics["validation"]["seconds"] += t


def validate(sol: PINNSolution, validation: Validation, progress=None, refine: bool = True) -> str:
    """Measure the trained network against orbit collocation on the error-map grid of the
    ``validation`` section and store the map and its summary in ``sol.metrics`` (``error_map``,
    ``validation``); returns the status. With ``refine`` false the map stays on the coarse grid
    (the verdict and the counts are the coarse grid's either way)."""
    t = time.perf_counter()
    a = sol.arrays
    try:
        emap = error_map(
            sol,
            float(a["radius"]),
            a["mu_lo"],
            a["mu_hi"],
            validation.n_radius,
            validation.n_mu,
            refine_tol=validation.tol if refine else None,
            max_nodes=validation.max_nodes,
            kink_limit=KINK_LIMIT,
        )
    except InputError as exc:  # e.g. an exosystem without circular orbits: no reference
        sol.metrics["validation"] = {"status": "not validated", "reason": str(exc)}
        return "not validated"
    # the verdict and the counts on the coarse grid's nodes, the same for every candidate of one
    # config (the refinement adds nodes where a network straddles tol: counting them would rank
    # networks on different nodes); the worst over every node
    every = node_errors(emap)
    node = every[base_nodes(emap)]
    have = np.isfinite(node)
    within = have & (node <= validation.tol)
    status = "ok" if have.any() and within.sum() >= validation.min_share * have.sum() else "above tolerance"
    sol.metrics["error_map"] = emap
    sol.metrics["validation"] = {
        "status": status,
        "tol": validation.tol,
        "nodes": int(node.size),
        "nodes_with_reference": int(have.sum()),
        "nodes_within_tol": int(within.sum()),
        "worst": float(np.nanmax(every)) if np.isfinite(every).any() else None,
        "worst_by_name": emap["worst_by_name"],
        "refined": emap["refined"],
        "kinks": len(emap["kinks"]),
        "kink_indicator_max": emap["kink_indicator_max"],
        "seconds": time.perf_counter() - t,
    }
    if progress is not None:
        progress(
            {"phase": "validation", **{k: v for k, v in sol.metrics["validation"].items() if k != "worst_by_name"}}
        )
    return status


def _worth_the_log_input(gen: Generated, validation: Validation, linear: PINNSolution) -> bool:
    """Whether the auto input fits the features again with log mu: a parameter with a positive
    range, the validation on, and the linear fit within tol on at least half the nodes, not all."""
    v = linear.metrics.get("validation", {})
    have, within = v.get("nodes_with_reference", 0), v.get("nodes_within_tol", 0)
    return validation.enabled and any(input_log_flags(gen, "log")) and have > 0 and 2 * within >= have and within < have


def _all_within(sol: PINNSolution) -> bool:
    v = sol.metrics.get("validation", {})
    return v.get("nodes_with_reference", 0) > 0 and v.get("nodes_within_tol") == v.get("nodes_with_reference")


def _better(a: PINNSolution, b: PINNSolution) -> bool:
    """Whether a's error map is better than b's: more nodes within tol, then a smaller worst node."""

    def rank(sol):
        v = sol.metrics.get("validation", {})
        worst = v.get("worst")
        return v.get("nodes_within_tol", -1), -(np.inf if worst is None else worst)

    return rank(a) > rank(b)


def _lbfgs(net, loss_fn, W, MU, optim: Optim, t0: float) -> dict:
    """Full-batch L-BFGS polish (``optim.lbfgs_iterations``) with strong Wolfe line search on
    ``optim.lbfgs_batch`` of the points (a subset drawn by the seed); its entry says why it
    stopped."""
    iterations = optim.lbfgs_iterations
    n = len(W)
    idx = _seeded_permutation(n, optim.seed + 7, W.device, min(n, optim.lbfgs_batch))
    Wb, MUb = W[idx], MU[idx]
    opt = torch.optim.LBFGS(
        net.parameters(),
        lr=1.0,
        max_iter=iterations,
        history_size=50,
        tolerance_grad=1e-14,
        tolerance_change=1e-16,
        line_search_fn="strong_wolfe",
    )
    evals = {"n": 0}

    def closure():
        opt.zero_grad()
        loss, _, _ = loss_fn(net, Wb, MUb)
        if not torch.isfinite(loss):
            raise NumericalError("loss became non-finite during L-BFGS")
        loss.backward()
        evals["n"] += 1
        return loss

    before = float(closure().detach())
    opt.step(closure)
    after = float(closure().detach())
    state = opt.state[next(iter(net.parameters()))]
    its = int(state.get("n_iter", 0))
    reason = "max_iter reached" if its >= iterations else "gradient or change below tolerance"
    return {
        "phase": "lbfgs",
        "loss": after,
        "loss_before": before,
        "iterations": its,
        "evaluations": evals["n"],
        "stop": reason,
        "seconds": time.perf_counter() - t0,
    }


GRAM_BLOCKS = 4  # J^T J by this many block rows of its lower triangle (bench: 0.24 s for 0.40 s at 8742 x 1283)


def gram(J: torch.Tensor) -> torch.Tensor:
    """J^T J, symmetric, computed by block rows of its lower triangle (each block of columns against
    the columns up to it) and mirrored: 5/8 of a full product's flops with 4 blocks. Its entries
    differ from ``J.T @ J``'s only by the order of the sums (round-off)."""
    n = J.shape[1]
    edges = [round(i * n / GRAM_BLOCKS) for i in range(GRAM_BLOCKS + 1)]
    A = torch.empty((n, n), dtype=J.dtype, device=J.device)
    for lo, hi in zip(edges, edges[1:]):
        block = J[:, lo:hi].T @ J[:, :hi]  # rows lo:hi of the lower triangle and the diagonal block
        A[lo:hi, :hi] = block
        A[:lo, lo:hi] = block[:, :lo].T
    return A


def _levenberg_marquardt(net, loss_fn, W, MU, optim: Optim, t0: float) -> dict:
    """Levenberg-Marquardt (``optim.lm_iterations``) on the weighted residual rows (squared loss,
    input-bound penalty left out) at a subset of the points drawn by the seed: at most
    ``optim.lbfgs_batch`` points and ``optim.lm_rows`` residual rows in all (J^T J costs rows x
    parameters^2; at least 200 points), over the trainable parameters of ``net`` (frozen ones
    stay). The objective is mean r^2 + ``optim.lm_weight_decay`` |p|^2 over the parameters p: a
    Tikhonov term that keeps the weights bounded (without it, saturated hidden units, whose
    columns of J vanish and so are barely damped, grew to 8e4 on the helicopter: near-step units,
    slivers of phase where the jet was wrong by 1e-2 between the error map's nodes; docs/pinn.md).
    Per-point Jacobians by vmap(jacrev); the damped normal equations (J^T J + c I + lam diag(J^T J
    + c I)) dp = -(J^T r + c p), c = m x weight decay, are solved by Cholesky. For small networks
    only: the normal matrix is parameters x parameters. The entry's ``loss`` is mean r^2 (as every
    phase's), ``objective`` with the weight term."""
    iterations = optim.lm_iterations
    n = len(W)
    m = min(n, optim.lbfgs_batch, max(200, optim.lm_rows // loss_fn.n_rows))
    idx = _seeded_permutation(n, optim.seed + 11, W.device, m)
    Wb, MUb = W[idx], MU[idx]
    trainable = [(k, p) for k, p in net.named_parameters() if p.requires_grad]
    names = [k for k, _ in trainable]
    shapes = [p.shape for _, p in trainable]
    sizes = [p.numel() for _, p in trainable]
    buffers = dict(net.named_buffers())

    def unflat(theta):
        return {k: t.view(sh) for k, t, sh in zip(names, torch.split(theta, sizes), shapes)}

    class _Rows(torch.nn.Module):  # forward = weighted residual rows, for functional_call
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, w, mu):
            return loss_fn.weighted_rows(self.net, w, mu)[0]

    rows_mod = _Rows()

    def point_rows(theta, w, mu):
        state = {f"net.{k}": v for k, v in unflat(theta).items()}
        state.update({f"net.{k}": v for k, v in buffers.items()})
        return torch.func.functional_call(rows_mod, state, (w[None], mu[None]))[0]

    def residual(theta):
        return torch.func.vmap(point_rows, in_dims=(None, 0, 0))(theta, Wb, MUb).reshape(-1)

    jac = torch.func.vmap(torch.func.jacrev(point_rows), in_dims=(None, 0, 0))
    theta = torch.cat([p.detach().reshape(-1) for _, p in trainable])
    with torch.no_grad():
        r = residual(theta)
    c_wd = m * optim.lm_weight_decay  # the weight term, in the sum of squares' units

    def objective(r, theta):
        return (float(r @ r) + c_wd * float(theta @ theta)) / m

    cost = objective(r, theta)
    before, lam, its, reason = float(r @ r) / m, 1e-3, 0, "max_iter reached"
    for its in range(1, iterations + 1):  # noqa: B007 (its: the count of iterations, read after the loop)
        with torch.no_grad():
            J = jac(theta, Wb, MUb).reshape(len(r), -1)
            A = gram(J)
            g = J.T @ r
            if c_wd:
                A = A + c_wd * torch.eye(len(theta), dtype=A.dtype, device=A.device)
                g = g + c_wd * theta
            d = torch.diagonal(A).clamp_min(1e-12)
            while True:
                L, info = torch.linalg.cholesky_ex(A + lam * torch.diag(d))
                if int(info) == 0:
                    step = -torch.cholesky_solve(g[:, None], L)[:, 0]
                    r_new = residual(theta + step)
                    c_new = objective(r_new, theta + step)
                    if np.isfinite(c_new) and c_new < cost:
                        break
                lam *= 4.0
                if lam > 1e12:
                    break
        if lam > 1e12:
            reason = "no decrease at any damping"
            break
        rel = (cost - c_new) / cost
        theta, r, cost, lam = theta + step, r_new, c_new, max(lam / 3.0, 1e-12)
        if rel < 1e-12:
            reason = "relative decrease below 1e-12"
            break
    with torch.no_grad():
        for (_, p), v in zip(trainable, torch.split(theta, sizes)):
            p.copy_(v.view(p.shape))
    return {
        "phase": "lm",
        "loss": float(r @ r) / m,
        "objective": cost,
        "weight_decay": optim.lm_weight_decay,
        "points": m,
        "loss_before": before,
        "iterations": its,
        "stop": reason,
        "damping": lam,
        "seconds": time.perf_counter() - t0,
    }
