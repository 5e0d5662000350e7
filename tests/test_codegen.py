"""Generated torch, CasADi (Python and compiled C) and a sympy-lambdified numpy
evaluation agree; generated files are fresh, deterministic and written atomically."""

import subprocess

import casadi as ca
import numpy as np
import pytest
import sympy as sp
import torch

from regsym.symbolic.codegen import generate, write_generated
from regsym.symbolic.codegen.exprs import functions_for
from regsym.symbolic.generated import load_generated

MODELS = ["helicopter", "pendulum", "linear_mimo", "underactuated", "ball_beam", "maglev"]


def _random_args(fn, rng, model):
    vals = []
    for name, syms in fn.args:
        if name == "mu":
            v = np.array([rng.uniform(*model.exo_params[s]) for s in syms])
        elif name in ("sig", "x", "u"):
            v = rng.uniform(-0.02, 0.02, len(syms))
            for k, s in enumerate(syms):  # thrusts near hover, as in the model's real domain
                if str(s) == "u_TM":
                    v[k] = 48.0
                if str(s) == "u_TT":
                    v[k] = 2.4
                if str(s) == "phi":
                    v[k] = 0.05
        else:
            v = rng.uniform(-1, 1, len(syms))
        vals.append(v)
    return vals


@pytest.mark.parametrize("name", MODELS)
def test_generated_dir_is_fresh_and_byte_identical(name, derived):
    files = generate(derived(name))
    gen = load_generated(name)
    for rel, data in files.items():
        assert (gen.folder / rel).read_bytes() == data, f"generated/{name}/{rel} is stale: run regsym derive {name}"
    assert generate(derived(name)) == files


@pytest.mark.parametrize("name", MODELS)
def test_torch_casadi_c_numpy_agree(name, derived, tmp_path):
    eqs = derived(name)
    gen = load_generated(name)
    so = tmp_path / f"{name}.so"
    subprocess.run(["gcc", "-O1", "-shared", "-fPIC", str(gen.c_source()), "-o", str(so), "-lm"], check=True)
    rng = np.random.default_rng(3)
    for fn in functions_for(eqs):
        syms = [s for _, group in fn.args for s in group]
        flat = [e for _, exprs in fn.outputs for e in exprs]
        ref = sp.lambdify(syms, flat, "numpy")
        f_casadi = gen.casadi(fn.name)
        f_c = ca.external(fn.name, str(so))
        f_torch = getattr(gen.torch, fn.name)
        for _ in range(5):
            args = _random_args(fn, rng, eqs.model)
            expected = np.array(ref(*np.concatenate(args)), dtype=float)
            t_out = f_torch(*[torch.tensor(a) for a in args])
            t_out = t_out if isinstance(t_out, tuple) else (t_out,)
            got_t = np.concatenate([o.numpy() for o in t_out])
            got_ca = np.concatenate([np.array(o).ravel() for o in f_casadi.call([ca.DM(a) for a in args])])
            got_c = np.concatenate([np.array(o).ravel() for o in f_c.call([ca.DM(a) for a in args])])
            assert np.all(np.isfinite(expected))
            scale = 1 + np.abs(expected)
            for got in (got_t, got_ca, got_c):
                assert np.max(np.abs(got - expected) / scale) < 1e-12, fn.name


@pytest.mark.parametrize("name", ["helicopter", "pendulum", "linear_mimo"])
def test_exo_jet_is_the_field_and_its_derivative_along_the_flow(name, gen):
    g = gen(name)
    nw, nmu = len(g.meta["exo_states"]), len(g.meta["exo_params"])
    torch.manual_seed(1)
    w = torch.randn(9, nw, dtype=torch.float64)
    mu = torch.rand(9, nmu, dtype=torch.float64) + 0.25
    s, ds = g.torch.exo_jet(w, mu)
    assert torch.equal(s, g.torch.exo_field(w, mu))
    # independent: forward-mode AD of the generated field along itself
    ds_ad = torch.func.jvp(lambda x: g.torch.exo_field(x, mu), (w,), (s,))[1]
    assert (ds - ds_ad).abs().max() < 1e-13 * (1 + ds_ad.abs().max())


def test_torch_code_batches_float32_and_autograd(gen):
    g = gen("helicopter")
    res = g.torch.reduced_residual
    B = 7
    for dtype in (torch.float32, torch.float64):
        sig = torch.tensor([0.044, 0.018, 0.0061], dtype=dtype).expand(B, 3).clone().requires_grad_(True)
        d = torch.zeros(B, 3, dtype=dtype)
        w = torch.randn(B, 2, dtype=dtype)
        mu = torch.full((B, 1), 0.75, dtype=dtype)
        r = res(sig, d, d, w, mu)
        assert r.shape == (B, 3) and r.dtype == dtype
        r.sum().backward()
        assert sig.grad is not None and torch.all(torch.isfinite(sig.grad))
    # one point without batch, and torch.func.jacrev agreeing with finite differences
    sig = torch.tensor([0.044, 0.018, 0.0061], dtype=torch.float64)
    z, w, mu = (
        torch.zeros(3, dtype=torch.float64),
        torch.tensor([1.0, 0.5], dtype=torch.float64),
        torch.tensor([0.8], dtype=torch.float64),
    )
    J = torch.func.jacrev(lambda s: res(s, z, z, w, mu))(sig)
    h = 1e-6
    for k in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[k] = h
        fd = (res(sig + e, z, z, w, mu) - res(sig - e, z, z, w, mu)) / (2 * h)
        assert torch.allclose(J[:, k], fd, rtol=1e-6, atol=1e-6)


def test_failed_derive_leaves_old_folder_untouched(tmp_path, derived, monkeypatch):
    eqs = derived("pendulum")
    target = write_generated(eqs, root=tmp_path)
    before = {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()}

    import regsym.symbolic.codegen as cg

    def broken(_eqs):
        files = generate(_eqs)
        files["casadi/\0bad"] = b"x"  # an impossible file name makes the write fail midway
        return files

    monkeypatch.setattr(cg, "generate", broken)
    with pytest.raises(ValueError):
        cg.write_generated(eqs, root=tmp_path)
    after = {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir()] == ["pendulum"]


def test_stale_generated_code_is_refused(tmp_path, derived):
    import shutil

    from regsym.errors import InputError

    model_file = tmp_path / "pendulum.py"
    shutil.copy(derived("pendulum").model.path, model_file)
    from regsym.symbolic.derive import derive
    from regsym.symbolic.model import load_model

    write_generated(derive(load_model(model_file)), root=tmp_path / "gen")
    load_generated(model_file, root=tmp_path / "gen")
    model_file.write_text(model_file.read_text() + "\n# edited\n")
    with pytest.raises(InputError, match="stale"):
        load_generated(model_file, root=tmp_path / "gen")


def test_equations_md_is_valid_and_names_every_symbol(derived, gen):
    for name in MODELS:
        eqs = derived(name)
        text = (gen(name).folder / "equations.md").read_text()
        body = text.replace("$$", "")
        assert body.count("$") % 2 == 0
        assert text.count("$$") % 2 == 0
        assert text.count("{") == text.count("}")
        table = text[text.index("## Symbols") :]
        used = set()
        for f in eqs.formulations():
            for e in list(f.rows) + list(f.pi) + list(f.c):
                used |= {str(s) for s in sp.sympify(e).free_symbols}
        for s in used:
            assert f"`{s}`" in table, f"{name}: symbol {s} not in the table"
