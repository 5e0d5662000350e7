"""Training configuration: defaults, TOML files, validation.

The defaults are the accurate setting measured in docs/pinn.md: 3000 quasi-random points over
the whole (w, mu) domain; method "auto" (random features, kept where the validation finds them
within tol, else a [32, 32] network by 10 Adam epochs and 300 Levenberg-Marquardt iterations);
then the error map. The paper's setting is ``configs/paper.toml``."""

from __future__ import annotations

import copy
import math
from pathlib import Path

from ..errors import InputError
from ..solvability import ANCHORS
from ..tomlconfig import merge, read_toml

DEFAULTS = {
    "network": {
        "hidden": [32, 32],
        "linear_skip": False,  # True: add a linear path from the inputs, started at the
        # linearised (degree-1 Taylor) solution
        "features": None,  # method features/auto: width of the random tanh layer
        # (None: about 4000 / outputs, in [300, 1500])
        "feature_scale": 1.0,  # its weights ~ N(0, scale^2), biases ~ U(-scale, scale)
        "mu_input": "auto",
    },  # "log": each exosystem parameter with a positive range enters
    # as log(mu) scaled to [-1, 1]; "linear": as mu itself;
    # "auto": the random features are fitted with both and the
    # validation keeps the better (the mlp: linear)
    "sampling": {
        "kind": "sobol",  # "polar": the paper's circles at mu_values; "sobol": quasi-random
        # (w, mu) over the whole disc and mu box (continuous mu)
        "radius_step": 0.5,  # r in {0, 0.5, ..., radius}
        "radius": None,  # None: the model's exo_radius
        "mu_values": None,  # None: the model's default training values (see sampling.py)
        "n_samples": 3000,  # polar: angular samples grow with r (the paper: 24 499)
        "resample": False,  # True: fresh uniform (w, mu) samples every epoch
        "margin": 0.3,  # sobol: keep (w, mu) only if (1 + margin) w is feasible at the trim too
        "boundary": 0.1,  # sobol: this share of the points on the domain's boundary (|w| = R, mu faces)
    },
    "loss": {
        "kind": "squared",  # "norm": sum of per-row mean |r| (the paper); "squared": mean r^2
        "row_scaling": "none",  # "none" | "initial": divide each row by its RMS at initialisation
        "lambda_bc": 0.1,  # weight of the input-bound penalty
        "row_weights": None,  # None, or one weight per generated row (after row_scaling)
    },
    "validation": {  # at the end of training: the error map against orbit collocation
        "enabled": True,
        "n_radius": 6,
        "n_mu": 6,  # nodes r in {0, R/n, ..., R} x n_mu values of each parameter
        "tol": 1e-4,  # points whose estimated error exceeds tol are not valid
        "min_share": 0.75,  # fewer map nodes within tol than this share: the training failed
        "anchor": "refuse",  # a steady state that is not unique: "refuse" (exit 3) or "min-norm"
        # (the network's output projected on the minimum-norm member, and
        # validated against orbit collocation's; regsym.solvability)
    },
    "optim": {
        "epochs": 10,
        "batch_size": 128,
        "lr_init": 1e-3,
        "lr_final": 1e-6,
        "lbfgs_iterations": 0,
        "lbfgs_batch": 3000,
        "lm_iterations": 300,  # Levenberg-Marquardt polish after L-BFGS (small networks; on lbfgs_batch points)
        "lm_rows": 9000,  # LM on at most this many residual rows (points x rows of the model)
        "dtype": "float64",
        "seed": 0,
        "threads": 2,
        "lie": "jet",
        "method": "auto",  # "mlp": Adam + LM on network.hidden; "features": random features
        # solved by least squares; "auto": features, kept only if the
        # validation finds every node within tol, else mlp
        "feature_iterations": 16,  # Gauss-Newton steps of the features fit at most (it stops when converged)
    },
}

_CHOICES = {
    ("sampling", "kind"): ("polar", "sobol"),
    ("loss", "kind"): ("norm", "squared"),
    ("loss", "row_scaling"): ("none", "initial"),
    ("optim", "dtype"): ("float32", "float64"),
    ("optim", "lie"): ("jet", "jvp"),
    ("optim", "method"): ("auto", "mlp", "features"),
    ("network", "mu_input"): ("auto", "log", "linear"),
    ("validation", "anchor"): ANCHORS,
}


def load_config(path: str | Path | None = None, **overrides) -> dict:
    """The training config: the defaults, merged with the TOML file ``path`` and the dotted
    ``overrides`` (section.key; None leaves a value as it is), validated (InputError naming where)."""
    cfg = copy.deepcopy(DEFAULTS)
    where = "defaults"
    if path is not None:
        where = str(path)
        cfg = merge(cfg, read_toml(path, "config"), where)
    for dotted, v in overrides.items():
        if v is None:
            continue
        section, key = dotted.split(".")
        cfg = merge(cfg, {section: {key: v}}, "command line")
    validate(cfg, where)
    return cfg


MAX_SAMPLES = 10_000_000  # the most training points a config may ask for


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def validate(cfg: dict, where: str) -> None:
    """Every key's type and range; InputError naming ``where`` and the key. What needs the
    model (mu_values within its declared ranges) is :func:`check_against_model`."""

    def bad(key, problem):
        raise InputError(where, key, problem)

    def finite(section, key, *, lo=0.0, strict=True, optional=False):
        x = cfg[section][key]
        if x is None and optional:
            return
        ok = x is not None and _number(x) and math.isfinite(x) and (x > lo if strict else x >= lo)
        if not ok:
            bad(
                f"{section}.{key}",
                f"must be a finite number {'>' if strict else '>='} {lo:g}"
                f"{' (or left out)' if optional else ''}, got {x!r}",
            )

    def flag(section, key):
        if not isinstance(cfg[section][key], bool):
            bad(f"{section}.{key}", f"must be true or false, got {cfg[section][key]!r}")

    def widths(section, key):
        h = cfg[section][key]
        if not (isinstance(h, list) and h and all(_int(k) and k > 0 for k in h)):
            bad(f"{section}.{key}", f"must be a list of positive layer widths, got {h!r}")

    for (section, key), choices in _CHOICES.items():
        if not isinstance(cfg[section][key], str) or cfg[section][key] not in choices:
            bad(f"{section}.{key}", f"{cfg[section][key]!r} is not one of {', '.join(choices)}")
    o = cfg["optim"]
    nonneg = ("seed", "lbfgs_iterations", "lm_iterations")
    for key in (
        "epochs",
        "batch_size",
        "seed",
        "threads",
        "lbfgs_iterations",
        "lbfgs_batch",
        "lm_iterations",
        "feature_iterations",
        "lm_rows",
    ):
        if not _int(o[key]) or o[key] < (0 if key in nonneg else 1):
            bad(f"optim.{key}", f"must be a {'non-negative' if key in nonneg else 'positive'} integer, got {o[key]!r}")
    finite("optim", "lr_init")
    finite("optim", "lr_final")
    if not o["lr_final"] <= o["lr_init"]:
        bad(
            "optim.lr_final",
            f"need 0 < lr_final <= lr_init, got lr_final = {o['lr_final']!r}, lr_init = {o['lr_init']!r}",
        )
    widths("network", "hidden")
    flag("network", "linear_skip")
    if cfg["network"]["features"] is not None and (
        not _int(cfg["network"]["features"]) or not 1 <= cfg["network"]["features"] <= 20000
    ):
        bad("network.features", f"must be an integer between 1 and 20000, got {cfg['network']['features']!r}")
    finite("network", "feature_scale")
    sc = cfg["sampling"]
    if not _int(sc["n_samples"]) or not 1 <= sc["n_samples"] <= MAX_SAMPLES:
        bad("sampling.n_samples", f"must be an integer between 1 and {MAX_SAMPLES:.0e}, got {sc['n_samples']!r}")
    finite("sampling", "radius_step")
    finite("sampling", "radius", optional=True)
    finite("sampling", "margin", strict=False)
    b = sc["boundary"]
    if not (_number(b) and 0 <= b <= 0.5):
        bad("sampling.boundary", f"must be a number in [0, 0.5], got {b!r}")
    flag("sampling", "resample")
    mus = sc["mu_values"]
    if mus is not None:
        entries = mus if isinstance(mus, list) else None
        if not entries or not all(
            (_number(m) and math.isfinite(m))
            or (isinstance(m, list) and all(_number(v) and math.isfinite(v) for v in m))
            for m in entries
        ):
            bad(
                "sampling.mu_values",
                f"must be a non-empty list of finite numbers (one parameter) or of lists "
                f"of them (one value per exosystem parameter), got {mus!r}",
            )
    finite("loss", "lambda_bc", strict=False)
    rw = cfg["loss"]["row_weights"]
    if rw is not None and not (
        isinstance(rw, list) and rw and all(_number(v) and math.isfinite(v) and v > 0 for v in rw)
    ):
        bad("loss.row_weights", f"must be a list of positive finite numbers, one per row, got {rw!r}")
    v = cfg["validation"]
    for key in ("n_radius", "n_mu"):
        if not _int(v[key]) or v[key] < 1:
            bad(f"validation.{key}", f"must be a positive integer, got {v[key]!r}")
    flag("validation", "enabled")
    finite("validation", "tol")
    x = v["min_share"]
    if not (_number(x) and 0 < x <= 1):
        bad("validation.min_share", f"must be a number in (0, 1], got {x!r}")


def check_against_model(cfg: dict, gen, where: str) -> None:
    """What validate() cannot know: mu_values must have one value per exosystem parameter of the
    model, each within the range the model declares (the network's domain is that range)."""
    names = gen.meta["exo_params"]
    mus = cfg["sampling"]["mu_values"]
    if mus is None:
        return
    for m in mus:
        vals = m if isinstance(m, list) else [m]
        if len(vals) != len(names):
            raise InputError(
                where,
                "sampling.mu_values",
                f"{m!r} has {len(vals)} value(s); {gen.name} has "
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


def to_toml(cfg: dict) -> str:
    """The config as TOML text, one table per section (None values left out)."""
    lines = []
    for section, values in cfg.items():
        lines.append(f"[{section}]")
        for k, v in values.items():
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
