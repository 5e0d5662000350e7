"""Training configuration: typed sections with their defaults, TOML files, validation.

A config is a frozen :class:`TrainConfig` of five sections (:class:`Network`, :class:`Sampling`,
:class:`Loss`, :class:`Validation`, :class:`Optim`); each section checks the types, ranges and
finiteness of its values when it is built (InputError naming where and "section.key"), and each
training function receives the section it reads. The defaults -- the fields' defaults, the one
place they are written -- are the accurate setting measured in docs/pinn.md: 3000 quasi-random
points over the whole (w, mu) domain; method "auto" (random features, kept where the validation
finds them within tol, else a [32, 32] network by 10 Adam epochs, 200 Levenberg-Marquardt
iterations of up to 2 steps each and 100 more with the rows weighted by their sensitivity); then
the error map. The paper's setting is ``configs/paper.toml``.

What a Solution saves (``config["train"]``, ``config.toml``) is :meth:`TrainConfig.as_dict`, plain
JSON with lists where the sections hold tuples. Seeds and thread counts are the caller's
(:func:`torch_settings`): ``train`` sets neither."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...config_checks import Section, Sections, bad, is_int, is_number, show
from ...errors import InputError
from ...tomlconfig import merge, read_toml
from ..solvability import ANCHORS

MAX_SAMPLES = 10_000_000  # the most training points a config may ask for


@dataclass(frozen=True)
class Network(Section):
    """The network: the trained mlp's widths, and the random features' layer."""

    _name = "network"
    _choices = {"mu_input": ("auto", "log", "linear")}

    hidden: tuple[int, ...] = (32, 32)  # method mlp: the hidden layers' widths
    linear_skip: bool = False  # True: add a linear path from the inputs, started at the
    # linearised (degree-1 Taylor) solution
    features: int | None = None  # method features/auto: width of the random tanh layer
    # (None: about 4000 / outputs, in [300, 1500])
    feature_scale: float = 1.0  # its weights ~ N(0, scale^2), biases ~ U(-scale, scale)
    mu_input: str = "auto"  # "log": each exosystem parameter with a positive range enters
    # as log(mu) scaled to [-1, 1]; "linear": as mu itself;
    # "auto": the random features are fitted with both and the
    # validation keeps the better (the mlp: linear)

    def __post_init__(self):
        self._freeze("hidden")
        self._check_choices()
        h = self.hidden
        if not (isinstance(h, tuple) and h and all(is_int(k) and k > 0 for k in h)):
            bad("network.hidden", f"must be a list of positive layer widths, got {show(h)}")
        self._flag("linear_skip")
        if self.features is not None and (not is_int(self.features) or not 1 <= self.features <= 20000):
            bad("network.features", f"must be an integer between 1 and 20000, got {show(self.features)}")
        self._finite("feature_scale")


@dataclass(frozen=True)
class Sampling(Section):
    """The training points."""

    _name = "sampling"
    _choices = {"kind": ("polar", "sobol")}

    kind: str = "sobol"  # "polar": the paper's circles at mu_values; "sobol": quasi-random
    # (w, mu) over the whole disc and mu box (continuous mu)
    radius_step: float = 0.5  # r in {0, 0.5, ..., radius}
    radius: float | None = None  # None: the model's exo_radius
    mu_values: tuple[float | tuple[float, ...], ...] | None = None  # None: the model's default
    # training values (see sampling.py); one number per value (one parameter) or a list of one
    # value per exosystem parameter
    n_samples: int = 3000  # polar: angular samples grow with r (the paper: 24 499)
    resample: bool = False  # True: fresh uniform (w, mu) samples every epoch
    margin: float = 0.3  # sobol: keep (w, mu) only if (1 + margin) w is feasible at the trim too
    boundary: float = 0.1  # sobol: this share of the points on the domain's boundary (|w| = R, mu faces)
    extend: float = 0.05  # sobol: sample discs, bias and mu ranges this share of their size larger
    # than the domain (its edges then lie inside the sample; 0: the domain itself)

    def __post_init__(self):
        self._freeze("mu_values")
        self._check_choices()
        n = self.n_samples
        if not is_int(n) or not 1 <= n <= MAX_SAMPLES:
            bad("sampling.n_samples", f"must be an integer between 1 and {MAX_SAMPLES:.0e}, got {show(n)}")
        self._finite("radius_step")
        self._finite("radius", optional=True)
        self._finite("margin", strict=False)
        e = self.extend
        if not (is_number(e) and 0 <= e <= 0.5):
            bad("sampling.extend", f"must be a number in [0, 0.5], got {show(e)}")
        b = self.boundary
        if not (is_number(b) and 0 <= b <= 0.5):
            bad("sampling.boundary", f"must be a number in [0, 0.5], got {show(b)}")
        self._flag("resample")
        mus = self.mu_values
        if mus is not None:
            entries = mus if isinstance(mus, tuple) else None
            if not entries or not all(
                (not isinstance(m, tuple) and is_number(m) and math.isfinite(m))
                or (isinstance(m, tuple) and all(is_number(v) and math.isfinite(v) for v in m))
                for m in entries
            ):
                bad(
                    "sampling.mu_values",
                    f"must be a non-empty list of finite numbers (one parameter) or of lists "
                    f"of them (one value per exosystem parameter), got {show(mus)}",
                )


@dataclass(frozen=True)
class Loss(Section):
    """The loss on the generated residual rows."""

    _name = "loss"
    _choices = {"kind": ("norm", "squared"), "row_scaling": ("none", "initial")}

    kind: str = "squared"  # "norm": sum of per-row mean |r| (the paper); "squared": mean r^2
    row_scaling: str = "none"  # "none" | "initial": divide each row by its RMS at initialisation
    lambda_bc: float = 0.1  # weight of the input-bound penalty
    row_weights: tuple[float, ...] | None = None  # None, or one weight per generated row (after row_scaling)

    def __post_init__(self):
        self._freeze("row_weights")
        self._check_choices()
        self._finite("lambda_bc", strict=False)
        rw = self.row_weights
        if rw is not None and not (
            isinstance(rw, tuple) and rw and all(is_number(v) and math.isfinite(v) and v > 0 for v in rw)
        ):
            bad("loss.row_weights", f"must be a list of positive finite numbers, one per row, got {show(rw)}")


@dataclass(frozen=True)
class Validation(Section):
    """At the end of training: the error map against orbit collocation."""

    _name = "validation"
    _choices = {"anchor": ANCHORS}

    enabled: bool = True
    n_radius: int = 6
    n_mu: int = 6  # nodes r in {0, R/n, ..., R} x n_mu values of each parameter
    n_torus: int = 3  # several tones: nodes per axis of the torus map (each tone's radius, bias, parameter)
    max_torus_nodes: int = 400  # several tones: the torus map refined up to this many nodes (0: never)
    max_nodes: int = 160  # the map refined where a cell's corners disagree, up to this many nodes (0: never)
    tol: float = 1e-4  # points whose estimated error exceeds tol are not valid
    min_share: float = 0.75  # fewer map nodes within tol than this share: the training failed
    anchor: str = "refuse"  # a steady state that is not unique: "refuse" (exit 3) or "min-norm"
    # (the network's output projected on the minimum-norm member, and
    # validated against orbit collocation's; regsym.solution.solvability)

    def __post_init__(self):
        self._check_choices()
        self._count("n_radius", lo=1)
        self._count("n_mu", lo=1)
        if not is_int(self.n_torus) or self.n_torus < 2:
            bad(
                "validation.n_torus",
                f"must be an integer >= 2 (each axis' two ends at least), got {show(self.n_torus)}",
            )
        self._count("max_nodes", lo=0)
        self._count("max_torus_nodes", lo=0)
        self._flag("enabled")
        self._finite("tol")
        x = self.min_share
        if not (is_number(x) and 0 < x <= 1):
            bad("validation.min_share", f"must be a number in (0, 1], got {show(x)}")


@dataclass(frozen=True)
class Optim(Section):
    """The method and its optimizers; the seed and the thread count (set by the caller,
    :func:`torch_settings`)."""

    _name = "optim"
    _choices = {"dtype": ("float32", "float64"), "lie": ("jet", "jvp"), "method": ("auto", "mlp", "features")}

    epochs: int = 10  # Adam epochs (method mlp)
    batch_size: int = 128
    lr_init: float = 1e-3  # Adam's learning rate, geometric from lr_init to lr_final over the epochs
    lr_final: float = 1e-6
    lbfgs_iterations: int = 0
    lbfgs_batch: int = 3000
    lm_iterations: int = 200  # Levenberg-Marquardt polish after L-BFGS (small networks; on lbfgs_batch points)
    lm_extra_steps: int = 1  # steps per LM iteration after its first, with its Jacobian and factor (modified LM)
    lm_rows: int = 9000  # LM on at most this many residual rows (points x rows of the model)
    lm_weight_decay: float = 1e-12  # LM minimises mean r^2 + this x |parameters|^2: without it LM drove
    # the helicopter's hidden weights to 8e4 (near-step units: slivers where wx was off by 1e-2; docs/pinn.md)
    lm_polish_iterations: int = 100  # LM iterations after lm_iterations (none where lm_iterations is 0) with
    # each row weighted by the error a unit residual of it makes in the states and inputs (row_sensitivity.py)
    dtype: str = "float64"
    seed: int = 0
    threads: int = 2
    lie: str = "jet"  # the Lie derivatives of the network: "jet" (forward jets) or "jvp"
    method: str = "auto"  # "mlp": Adam + LM on network.hidden; "features": random features
    # solved by least squares; "auto": features, kept only if the
    # validation finds every node within tol, else mlp
    feature_iterations: int = 16  # Gauss-Newton steps of the features fit at most (it stops when converged)

    @property
    def polish_iterations(self) -> int:
        """The weighted LM iterations a training runs: lm_polish_iterations, none without plain LM
        before them (weighted from Adam's network, LM stalls: docs/pinn.md)."""
        return self.lm_polish_iterations if self.lm_iterations > 0 else 0

    def __post_init__(self):
        self._check_choices()
        nonneg = ("seed", "lbfgs_iterations", "lm_iterations", "lm_extra_steps", "lm_polish_iterations")
        for key in (
            "epochs",
            "batch_size",
            "seed",
            "threads",
            "lbfgs_iterations",
            "lbfgs_batch",
            "lm_iterations",
            "lm_extra_steps",
            "lm_polish_iterations",
            "feature_iterations",
            "lm_rows",
        ):
            self._count(key, lo=0 if key in nonneg else 1)
        self._finite("lr_init")
        self._finite("lr_final")
        self._finite("lm_weight_decay", strict=False)
        if not self.lr_final <= self.lr_init:
            bad(
                "optim.lr_final",
                f"need 0 < lr_final <= lr_init, got lr_final = {self.lr_final!r}, lr_init = {self.lr_init!r}",
            )


@dataclass(frozen=True)
class TrainConfig(Sections):
    """A training config: its five sections, each checked when built (the fields' defaults are
    the default config). ``as_dict()`` is what a Solution saves; :meth:`from_mapping` reads it
    back (or a TOML file's tables)."""

    network: Network = field(default_factory=Network)
    sampling: Sampling = field(default_factory=Sampling)
    loss: Loss = field(default_factory=Loss)
    validation: Validation = field(default_factory=Validation)
    optim: Optim = field(default_factory=Optim)


def load_config(path: str | Path | None = None, **overrides) -> TrainConfig:
    """The training config: the defaults, merged with the TOML file ``path`` and the dotted
    ``overrides`` (section.key; None leaves a value as it is), checked (InputError naming where:
    the file or "defaults"; an unknown override's: "command line")."""
    values = TrainConfig().as_dict()
    where = "defaults"
    if path is not None:
        where = str(path)
        values = merge(values, read_toml(path, "config"), where)
    for dotted, v in overrides.items():
        if v is None:
            continue
        section, key = dotted.split(".")
        values = merge(values, {section: {key: v}}, "command line")
    return TrainConfig.from_mapping(values, where)


@contextmanager
def torch_settings(optim: Optim) -> Iterator[None]:
    """Within the block, torch's global generator seeded with ``optim.seed`` and ``optim.threads``
    threads; the thread count before it restored after. What a caller of ``train`` sets: the
    training's seeded draws (the network's initialisation) come from torch's global generator,
    which ``train`` does not seed itself."""
    import torch

    before = torch.get_num_threads()
    torch.manual_seed(optim.seed)
    torch.set_num_threads(optim.threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def check_against_model(sampling: Sampling, gen, where: str | Path) -> None:
    """What a section cannot check alone: mu_values must have one value per exosystem parameter
    of the model, each within the range the model declares (the network's domain is that range)."""
    names = gen.meta["exo_params"]
    if not gen.one_tone:
        for key, bad_value in (
            ("kind", sampling.kind != "sobol"),
            ("radius", sampling.radius is not None),
            ("mu_values", sampling.mu_values is not None),
            ("resample", sampling.resample),
        ):
            if bad_value:
                raise InputError(
                    where,
                    f"sampling.{key}",
                    f"{gen.name} has several tones or biases: its training points are drawn over the product of "
                    "its tones' discs (the model's exo_radius), its biases' ranges and its parameters' box "
                    f"(kind sobol); leave sampling.{key} at its default",
                )
    mus = sampling.mu_values
    if mus is None:
        return
    for m in mus:
        vals = m if isinstance(m, tuple) else (m,)
        if len(vals) != len(names):
            raise InputError(
                where,
                "sampling.mu_values",
                f"{show(m)} has {len(vals)} value(s); {gen.name} has "
                f"{len(names)} exosystem parameter(s) ({', '.join(names)})",
            )
        for n, x in zip(names, vals):
            lo, hi = gen.meta["exo_param_ranges"][n]
            if not lo - 1e-12 * max(1.0, abs(lo)) <= x <= hi + 1e-12 * max(1.0, abs(hi)):
                raise InputError(
                    where,
                    "sampling.mu_values",
                    f"{n} = {x:g} is outside the range [{lo:g}, {hi:g}] that {gen.name} declares (exo_params)",
                )


def to_toml(cfg: TrainConfig | Mapping[str, Mapping[str, Any]]) -> str:
    """The config (a TrainConfig, or its as_dict() as a Solution saves it) as TOML text, one table
    per section (None values left out)."""
    values = cfg.as_dict() if isinstance(cfg, TrainConfig) else cfg
    lines = []
    for section, table in values.items():
        lines.append(f"[{section}]")
        for k, v in table.items():
            if v is None:
                continue
            if isinstance(v, bool):
                lines.append(f"{k} = {'true' if v else 'false'}")
            elif isinstance(v, str):
                lines.append(f'{k} = "{v}"')
            else:
                lines.append(f"{k} = {v!r}")
        lines.append("")
    return "\n".join(lines)
