"""The grid's typed config (regsym.closed_loop.grid.config, issue 16 item 3): each section checks its own
values, naming the key; as_dict() is the JSON a grid folder saved before the sections were typed."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from regsym.closed_loop.estimator import EstimatorGains
from regsym.closed_loop.grid.config import (
    MAX_AXIS,
    Estimator,
    GridConfig,
    Lqr,
    OmegaAxis,
    Sim,
    Stabilizer,
    W1Axis,
    load_grid_config,
)
from regsym.errors import InputError

# GRID_DEFAULTS as regsym/closed_loop/grid/run.py wrote it before the typed sections (with ESTIMATOR_DEFAULTS):
# the defaults' config.json must stay this, key order included.
OLD_DEFAULTS = {
    "w1": {"start": 0.25, "stop": 6.0, "step": 0.25},
    "Omega": {"start": 0.25, "stop": 1.5, "step": 0.125},
    "sim": {"T": 30.0, "dt": 0.01, "state_bound": 1e3},
    "lqr": {"q": 1.0, "r": 10.0},
    "stabilizer": {"kind": "lqr"},
    "estimator": {
        "enabled": False,
        "omega0": None,
        "omega0_factor": None,
        "noise": 0.0,
        "seed": 0,
        "compare_known": True,
        "gain": 1.0,
        "filter_bandwidth": 1.0,
        "observer_bandwidth": 1.0,
    },
}

BAD = [
    (W1Axis, {"start": "one"}, "w1.start: must be a finite number, got 'one'"),
    (W1Axis, {"stop": math.inf}, "w1.stop: must be a finite number, got inf"),
    (W1Axis, {"step": True}, "w1.step: must be a finite number, got True"),
    (OmegaAxis, {"step": 0.0}, "Omega.step: must be positive, got 0.0"),
    (OmegaAxis, {"start": 2.0}, "Omega.stop: 1.5 is below start 2.0: the axis is empty"),
    (W1Axis, {"step": 1e-4}, f"w1.step: gives 5.75e+04 values; at most {MAX_AXIS} are allowed"),
    (Sim, {"T": -1.0}, "sim.T: must be a finite positive number, got -1.0"),
    (Sim, {"dt": math.nan}, "sim.dt: must be a finite positive number, got nan"),
    (Sim, {"state_bound": "big"}, "sim.state_bound: must be a finite positive number, got 'big'"),
    (Sim, {"T": 1e5, "dt": 1e-3}, "sim.dt: T / dt gives 1e+08 steps; between 1 and 1e+06 are allowed"),
    (Sim, {"T": 1e-3}, "sim.dt: T / dt gives 0.1 steps"),
    (Lqr, {"q": 0.0}, "lqr.q: must be a positive finite number or a list of them, got 0.0"),
    (Lqr, {"q": [1.0, math.inf]}, "lqr.q: must be a positive finite number or a list of them, got [1.0, inf]"),
    (Lqr, {"r": []}, "lqr.r: must be a positive finite number or a list of them, got []"),
    (Lqr, {"r": "ten"}, "lqr.r: must be a positive finite number or a list of them, got 'ten'"),
    (Stabilizer, {"kind": "pid"}, "stabilizer.kind: 'pid' is not one of lqr, paper, paper-relative"),
    (Stabilizer, {"kind": 1}, "stabilizer.kind: 1 is not one of"),
    (Estimator, {"enabled": 1}, "estimator.enabled: must be true or false, got 1"),
    (Estimator, {"compare_known": "yes"}, "estimator.compare_known: must be true or false, got 'yes'"),
    (Estimator, {"omega0": -0.5}, "estimator.omega0: must be a finite positive number, got -0.5"),
    (Estimator, {"omega0_factor": math.inf}, "estimator.omega0_factor: must be a finite positive number, got inf"),
    (
        Estimator,
        {"omega0": 1.0, "omega0_factor": 1.5},
        "estimator.omega0_factor: give omega0 or omega0_factor, not both",
    ),
    (Estimator, {"noise": -1e-3}, "estimator.noise: must be a finite number >= 0 (metres), got -0.001"),
    (Estimator, {"seed": 1.5}, "estimator.seed: must be an integer >= 0, got 1.5"),
    (Estimator, {"seed": -1}, "estimator.seed: must be an integer >= 0, got -1"),
    (Estimator, {"gain": 0}, "estimator.gain: must be a finite positive number, got 0"),
    (Estimator, {"filter_bandwidth": math.nan}, "estimator.filter_bandwidth: must be a finite positive number"),
    (Estimator, {"observer_bandwidth": "fast"}, "estimator.observer_bandwidth: must be a finite positive number"),
]


@pytest.mark.parametrize("cls, values, needle", BAD, ids=[f"{c.__name__}-{v}" for c, v, _ in BAD])
def test_each_section_refuses_a_bad_value_naming_the_key(cls, values, needle):
    with pytest.raises(InputError) as built:  # built directly: where is "config"
        cls(**values)
    assert str(built.value).startswith("config: ") and needle in str(built.value)
    with pytest.raises(InputError) as read:  # from a file's table: where is the file
        cls.from_mapping(values, "g.toml")
    assert str(read.value).startswith("g.toml: ") and needle in str(read.value)
    assert read.value.where == "g.toml"
    with pytest.raises(InputError) as whole:  # within a whole config
        GridConfig.from_mapping({cls._name: values}, "g.toml")
    assert str(whole.value) == str(read.value)


@pytest.mark.parametrize("cls", [W1Axis, OmegaAxis, Sim, Lqr, Stabilizer, Estimator])
def test_an_unknown_key_is_refused_naming_the_section_and_key(cls):
    with pytest.raises(InputError) as exc:
        cls.from_mapping({"nonsense": 1}, "g.toml")
    keys = ", ".join(f.name for f in dataclasses.fields(cls))
    assert str(exc.value) == f"g.toml: {cls._name}.nonsense: unknown key (have {keys})"


def test_an_unknown_section_is_refused():
    have = r"\(have w1, Omega, axes, mismatch, sim, lqr"
    with pytest.raises(InputError, match=r"g.toml: simulation: unknown config section " + have):
        GridConfig.from_mapping({"simulation": {"T": 1.0}}, "g.toml")
    with pytest.raises(InputError, match="sim: unknown config section"):
        GridConfig.from_mapping({"sim": 5.0}, "g.toml")  # a section must be a table


def test_the_defaults_save_as_before():
    assert json.dumps(GridConfig().as_dict(), indent=2) == json.dumps(OLD_DEFAULTS, indent=2)
    assert json.dumps(load_grid_config(None).as_dict(), indent=2) == json.dumps(OLD_DEFAULTS, indent=2)
    assert len(GridConfig().w1.values()) == 24 and len(GridConfig().Omega.values()) == 11  # the paper's 264 cells


def test_as_dict_round_trips_and_keeps_the_values_as_given():
    cfg = GridConfig(
        w1=W1Axis(start=1, stop=2, step=0.5),
        sim=Sim(T=5, dt=0.02),
        lqr=Lqr(q=(10.0, 1, 2.5), r=3),
        stabilizer=Stabilizer(kind="paper-relative"),
        estimator=Estimator(enabled=True, omega0_factor=1.5, noise=1e-3, seed=4, compare_known=False, gain=2.0),
    )
    d = cfg.as_dict()
    assert d["lqr"] == {"q": [10.0, 1, 2.5], "r": 3} and type(d["lqr"]["q"][1]) is int  # lists, as the file gave them
    assert d["w1"] == {"start": 1, "stop": 2, "step": 0.5} and type(d["sim"]["T"]) is int
    back = GridConfig.from_mapping(json.loads(json.dumps(d)))
    assert back == cfg and json.dumps(back.as_dict()) == json.dumps(d)
    assert cfg.lqr.q == (10.0, 1, 2.5)  # frozen all the way down
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sim.T = 1.0  # pyright: ignore[reportAttributeAccessIssue]
    assert GridConfig.from_mapping({"sim": {"T": 2.0}}) == GridConfig(sim=Sim(T=2.0))  # the rest: defaults


def test_the_estimator_section_gives_its_gains():
    g = Estimator(gain=2.0, filter_bandwidth=3.0, observer_bandwidth=4.0).gains()
    assert (g.gain, g.filter_bandwidth, g.observer_bandwidth) == (2.0, 3.0, 4.0)
    assert (g.omega_min, g.omega_max, g.rho) == (EstimatorGains.omega_min, EstimatorGains.omega_max, EstimatorGains.rho)


def test_load_grid_config_merges_the_file_over_the_axes_and_defaults(tmp_path):
    p = tmp_path / "g.toml"
    axes = {"w1": W1Axis(start=0.5, stop=1.5, step=0.5), "Omega": OmegaAxis(start=0.75, stop=0.75, step=1.0)}
    p.write_text("[w1]\nstop = 3.0\n[sim]\nT = 5.0\n[lqr]\nq = [1.0, 2.0]\n")
    cfg = load_grid_config(p, axes=axes)
    assert cfg.w1 == W1Axis(start=0.5, stop=3.0, step=0.5) and cfg.Omega == axes["Omega"]
    assert cfg.sim == Sim(T=5.0) and cfg.lqr == Lqr(q=(1.0, 2.0)) and not cfg.estimator.enabled
    p.write_text("[estimator]\nnoise = 0.001\n")  # an [estimator] section turns the estimator on ...
    assert load_grid_config(p).estimator == Estimator(enabled=True, noise=0.001)
    p.write_text("[estimator]\nenabled = false\nnoise = 0.001\n")  # ... unless it says false
    assert not load_grid_config(p).estimator.enabled
    p.write_text("[sim]\ndt = 0\n")
    with pytest.raises(InputError, match=f"^{p}: sim.dt: must be a finite positive number, got 0$"):
        load_grid_config(p)
    p.write_text("[sim]\nsteps = 10\n")
    with pytest.raises(InputError, match=r"sim.steps: unknown key \(have T, dt, state_bound\)"):
        load_grid_config(p)


def test_the_report_reads_a_grid_folders_config_back(tmp_path):
    from regsym.closed_loop.report import load_grid

    for name, text in (("summary.json", "{}"), ("cells.json", "[]")):
        (tmp_path / name).write_text(text)
    (tmp_path / "config.json").write_text(json.dumps({"grid": {"sim": {"T": 1.0, "dt": 0.01}}, "solution": "x"}))
    grid = load_grid(tmp_path)
    assert grid["grid"] == GridConfig(sim=Sim(T=1.0, dt=0.01)) and grid["config"]["solution"] == "x"
    (tmp_path / "config.json").write_text(json.dumps({"grid": {**OLD_DEFAULTS, "sim": {"T": "long"}}}))
    with pytest.raises(InputError, match="config.json: sim.T: must be a finite positive number, got 'long'"):
        load_grid(tmp_path)
