"""Training configuration: defaults, TOML files, validation.

The defaults are the accurate setting measured in docs/pinn.md (a [32, 32] network, 3000
quasi-random points over the whole (w, mu) domain, 10 Adam epochs, then 300
Levenberg-Marquardt iterations, then the error map); the paper's setting is
``configs/paper.toml``."""
from __future__ import annotations

import copy
from pathlib import Path

from ..errors import InputError
from ..tomlconfig import merge, read_toml

DEFAULTS = {
    "network": {"hidden": [32, 32],
                "linear_skip": False,        # True: add a linear path from the inputs, started at the
                                             # linearised (degree-1 Taylor) solution
                "stage_hidden": None},       # hidden layers of each correction stage (None: as hidden)
    "sampling": {
        "kind": "sobol",             # "polar": the paper's circles at mu_values; "sobol": quasi-random
                                     # (w, mu) over the whole disc and mu box (continuous mu)
        "radius_step": 0.5,          # r in {0, 0.5, ..., radius}
        "radius": None,              # None: the model's exo_radius
        "mu_values": None,           # None: the model's default training values (see sampling.py)
        "n_samples": 3000,           # polar: angular samples grow with r (the paper: 24 499)
        "resample": False,           # True: fresh uniform (w, mu) samples every epoch
        "margin": 0.2,               # sobol: keep (w, mu) only if (1 + margin) w is feasible at the trim too
    },
    "loss": {
        "kind": "squared",           # "norm": sum of per-row mean |r| (the paper); "squared": mean r^2
        "row_scaling": "none",       # "none" | "initial": divide each row by its RMS at initialisation
        "lambda_bc": 0.1,            # weight of the input-bound penalty
        "row_weights": None,         # None, or one weight per generated row (after row_scaling)
    },
    "validation": {                  # at the end of training: the error map against orbit collocation
        "enabled": True,
        "n_radius": 6, "n_mu": 6,    # nodes r in {0, R/n, ..., R} x n_mu values of each parameter
        "tol": 1e-4,                 # points whose estimated error exceeds tol are not valid
        "min_share": 0.75,           # fewer map nodes within tol than this share: the training failed
    },
    "optim": {
        "epochs": 10, "batch_size": 128, "lr_init": 1e-3, "lr_final": 1e-6,
        "lbfgs_iterations": 0, "lbfgs_batch": 3000,
        "lm_iterations": 300,          # Levenberg-Marquardt polish after L-BFGS (small networks; on lbfgs_batch points)
        "stages": 0,                 # correction stages after the first network (multi-stage training)
        "stage_lm_iterations": 200, "stage_points": 2000, "stage_frequency": 2.0,
        "dtype": "float64", "seed": 0, "threads": 1, "lie": "jet",
    },
}

_CHOICES = {("sampling", "kind"): ("polar", "sobol"), ("loss", "kind"): ("norm", "squared"), ("loss", "row_scaling"): ("none", "initial"),
            ("optim", "dtype"): ("float32", "float64"), ("optim", "lie"): ("jet", "jvp")}


def load_config(path: str | Path | None = None, **overrides) -> dict:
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


def validate(cfg: dict, where: str) -> None:
    for (section, key), choices in _CHOICES.items():
        if cfg[section][key] not in choices:
            raise InputError(where, f"{section}.{key}", f"{cfg[section][key]!r} is not one of {', '.join(choices)}")
    o = cfg["optim"]
    nonneg = ("seed", "lbfgs_iterations", "lm_iterations", "stages")
    for key in ("epochs", "batch_size", "seed", "threads", "lbfgs_iterations", "lbfgs_batch", "lm_iterations",
                "stages", "stage_lm_iterations", "stage_points"):
        if not isinstance(o[key], int) or isinstance(o[key], bool) or o[key] < (0 if key in nonneg else 1):
            raise InputError(where, f"optim.{key}", f"must be a {'non-negative' if key in nonneg else 'positive'} integer, got {o[key]!r}")
    if not (0 < o["lr_final"] <= o["lr_init"]):
        raise InputError(where, "optim.lr_final", "need 0 < lr_final <= lr_init")
    h = cfg["network"]["hidden"]
    if not (isinstance(h, list) and h and all(isinstance(k, int) and k > 0 for k in h)):
        raise InputError(where, "network.hidden", "must be a list of positive layer widths")
    rw = cfg["loss"]["row_weights"]
    if rw is not None and not (isinstance(rw, list) and rw and all(isinstance(v, (int, float)) and v > 0 for v in rw)):
        raise InputError(where, "loss.row_weights", "must be a list of positive numbers, one per row")
    v = cfg["validation"]
    for key in ("n_radius", "n_mu"):
        if not isinstance(v[key], int) or isinstance(v[key], bool) or v[key] < 1:
            raise InputError(where, f"validation.{key}", f"must be a positive integer, got {v[key]!r}")
    if not isinstance(v["enabled"], bool):
        raise InputError(where, "validation.enabled", f"must be true or false, got {v['enabled']!r}")
    for key, lo, hi in (("tol", 0.0, float("inf")), ("min_share", 0.0, 1.0)):
        x = v[key]
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not (lo < x <= hi) or x != x:
            raise InputError(where, f"validation.{key}", f"must be a number in ({lo:g}, {hi:g}], got {x!r}")
    if not cfg["sampling"]["n_samples"] > 0:
        raise InputError(where, "sampling.n_samples", "must be positive")


def to_toml(cfg: dict) -> str:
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
