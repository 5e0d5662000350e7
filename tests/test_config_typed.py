"""The typed training config (regsym.solution.pinn.config): each section refuses a bad value itself,
naming the key; as_dict() is the plain JSON a Solution saves, and reads back to the same config."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from regsym.errors import InputError
from regsym.solution.pinn.config import (
    Loss,
    Network,
    Optim,
    Sampling,
    TrainConfig,
    Validation,
    load_config,
    to_toml,
)

# the defaults as the nested dict held them before the typed config (and validation.max_nodes,
# added 2026-12-20 with the refined error map): what config["train"] of a
# Solution trained with the defaults says, key for key and in this order
SAVED_DEFAULTS = {
    "network": {"hidden": [32, 32], "linear_skip": False, "features": None, "feature_scale": 1.0, "mu_input": "auto"},
    "sampling": {
        "kind": "sobol",
        "radius_step": 0.5,
        "radius": None,
        "mu_values": None,
        "n_samples": 3000,
        "resample": False,
        "margin": 0.3,
        "boundary": 0.1,
        "extend": 0.05,
    },
    "loss": {"kind": "squared", "row_scaling": "none", "lambda_bc": 0.1, "row_weights": None},
    "validation": {
        "enabled": True,
        "n_radius": 6,
        "n_mu": 6,
        "n_torus": 3,  # several tones' torus map (2026-12-24): new keys, the old ones as before
        "max_torus_nodes": 400,
        "max_nodes": 160,
        "tol": 1e-4,
        "min_share": 0.75,
        "anchor": "refuse",
    },
    "optim": {
        "epochs": 10,
        "batch_size": 128,
        "lr_init": 1e-3,
        "lr_final": 1e-6,
        "lbfgs_iterations": 0,
        "lbfgs_batch": 3000,
        "lm_iterations": 200,  # 300 of one step each until 2026-12-24, 250 of up to 2 until 2026-12-25
        "lm_extra_steps": 1,
        "lm_rows": 9000,
        "lm_weight_decay": 1e-12,
        "lm_polish_iterations": 100,  # then weighted by the rows' sensitivity (since 2026-12-25)
        "dtype": "float64",
        "seed": 0,
        "threads": 2,
        "lie": "jet",
        "method": "auto",
        "feature_iterations": 16,
    },
}


def test_the_defaults_save_as_before():
    assert json.dumps(TrainConfig().as_dict()) == json.dumps(SAVED_DEFAULTS)
    assert load_config() == TrainConfig()


def test_lists_are_tuples_in_the_sections_and_lists_in_as_dict(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(
        "[network]\nhidden = [8, 4]\n[sampling]\nmu_values = [[0.5], [1.0]]\n[loss]\nrow_weights = [1.0, 2.0]\n"
    )
    cfg = load_config(p)
    assert cfg.network.hidden == (8, 4) and cfg.sampling.mu_values == ((0.5,), (1.0,))
    assert cfg.loss.row_weights == (1.0, 2.0)
    hash(cfg)  # frozen all the way down
    d = cfg.as_dict()
    assert d["network"]["hidden"] == [8, 4] and d["sampling"]["mu_values"] == [[0.5], [1.0]]
    assert d["loss"]["row_weights"] == [1.0, 2.0]
    assert TrainConfig.from_mapping(d) == cfg
    assert TrainConfig.from_mapping(json.loads(json.dumps(d))).as_dict() == d
    # and through the config.toml a Solution writes
    (tmp_path / "back.toml").write_text(to_toml(cfg))
    assert load_config(tmp_path / "back.toml") == cfg
    assert to_toml(cfg) == to_toml(d)


def test_sections_are_frozen_and_replace_checks_again():
    cfg = TrainConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.optim.seed = 3  # pyright: ignore[reportAttributeAccessIssue]
    assert dataclasses.replace(cfg.optim, seed=3).seed == 3
    with pytest.raises(InputError, match=r"config: optim\.seed: must be a non-negative integer, got -1"):
        dataclasses.replace(cfg.optim, seed=-1)


@pytest.mark.parametrize(
    "section, values, needle",
    [
        # types
        (Network, {"hidden": [8, "8"]}, "network.hidden: must be a list of positive layer widths, got [8, '8']"),
        (Network, {"linear_skip": 1}, "network.linear_skip: must be true or false, got 1"),
        (Optim, {"epochs": True}, "optim.epochs: must be a positive integer, got True"),
        (Optim, {"dtype": "float16"}, "optim.dtype: 'float16' is not one of float32, float64"),
        (Loss, {"lambda_bc": "x"}, "loss.lambda_bc: must be a finite number >= 0, got 'x'"),
        (Validation, {"enabled": "yes"}, "validation.enabled: must be true or false"),
        # ranges
        (Network, {"features": 0}, "network.features: must be an integer between 1 and 20000, got 0"),
        (Sampling, {"boundary": 0.6}, "sampling.boundary: must be a number in [0, 0.5], got 0.6"),
        (Sampling, {"extend": -0.1}, "sampling.extend: must be a number in [0, 0.5], got -0.1"),
        (Optim, {"lbfgs_batch": 0}, "optim.lbfgs_batch: must be a positive integer, got 0"),
        (Validation, {"n_mu": 0}, "validation.n_mu: must be a positive integer, got 0"),
        (Validation, {"anchor": "any"}, "validation.anchor: 'any' is not one of"),
        # finiteness
        (Network, {"feature_scale": math.inf}, "network.feature_scale: must be a finite number > 0, got inf"),
        (Sampling, {"radius": math.nan}, "sampling.radius: must be a finite number > 0 (or left out), got nan"),
        (Loss, {"row_weights": [1.0, math.nan]}, "loss.row_weights: must be a list of positive finite numbers"),
        (Optim, {"lr_init": math.inf}, "optim.lr_init: must be a finite number > 0, got inf"),
        (Validation, {"tol": math.nan}, "validation.tol: must be a finite number > 0, got nan"),
        # unknown keys
        (Optim, {"learning_rate": 1e-3}, "optim.learning_rate: unknown key (have epochs, batch_size,"),
        (Sampling, {"points": 3}, "sampling.points: unknown key"),
    ],
)
def test_a_section_refuses_a_bad_value_naming_where_and_the_key(section, values, needle):
    with pytest.raises(InputError) as exc:
        section.from_mapping(values, "my.toml")
    assert str(exc.value).startswith("my.toml: ") and needle in str(exc.value), str(exc.value)


def test_direct_construction_checks_too():
    with pytest.raises(InputError, match=r"config: sampling\.n_samples: must be an integer between 1 and 1e\+07"):
        Sampling(n_samples=0)
    with pytest.raises(InputError, match=r"optim\.lr_final: need 0 < lr_final <= lr_init"):
        Optim(lr_init=1e-4, lr_final=1e-3)


def test_unknown_sections_and_keys_in_a_file_and_on_the_command_line(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[optimizer]\nepochs = 2\n")
    with pytest.raises(InputError, match=r"c\.toml: optimizer: unknown config section \(have network, sampling"):
        load_config(p)
    with pytest.raises(InputError, match=r"unknown config section"):
        TrainConfig.from_mapping({"grid": {}}, "x")
    with pytest.raises(InputError, match=r"command line: optim\.stages: unknown key"):
        load_config(None, **{"optim.stages": 2})
    with pytest.raises(InputError, match=r"defaults: optim\.epochs: must be a positive integer, got 0"):
        load_config(None, **{"optim.epochs": 0})
