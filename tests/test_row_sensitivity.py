"""The rows' sensitivity weights (regsym/solution/pinn/row_sensitivity.py) against finite differences of
the generated functions and the exosystem's closed form, and the weighted LM polish's wiring."""

import numpy as np
import torch
from seeded import seeded_train

from regsym.solution.pinn.config import load_config
from regsym.solution.pinn.row_sensitivity import error_per_residual, excited_frequencies, row_weights
from regsym.solution.steady import mu_vector, trim


def test_static_sensitivity_is_the_finite_difference_of_the_trim(gen):
    """At omega = 0, a residual eps in one row moves the trim: solve F(sigma) = eps e_j by Newton with
    a finite-difference Jacobian (no autograd) and difference the reconstructed states and inputs."""
    g = gen("helicopter")
    form = g.formulation(None)
    t = trim(g, None, form["name"])
    s0 = np.array([t[n] for n in form["sigma"]])
    mu = torch.as_tensor(mu_vector(g, None))[None]
    w0 = torch.zeros((1, 2), dtype=torch.float64)
    z = torch.zeros((1, len(s0)), dtype=torch.float64)

    def rows(s):
        return g.residual_fn(form["name"])(torch.as_tensor(s)[None], z, z, w0, mu)[0].numpy()

    def outputs(s):
        pi, c = g.reconstruct_fn(form["name"])(torch.as_tensor(s)[None], z, z, w0, mu)
        return np.concatenate([pi[0].numpy(), c[0].numpy()])

    h, eps = 1e-7, 1e-6
    J = np.column_stack([(rows(s0 + h * e) - rows(s0 - h * e)) / (2 * h) for e in np.eye(len(s0))])
    M = error_per_residual(g, form["name"], 0.0)
    y0 = outputs(s0)
    for j in range(len(form["rows"])):
        target = eps * np.eye(len(s0))[j]
        s = s0.copy()
        for _ in range(6):
            s = s - np.linalg.solve(J, rows(s) - target)
        fd = np.abs(outputs(s) - y0) / eps / np.maximum(1.0, np.abs(y0))
        assert np.allclose(fd, M[:, j], rtol=1e-3, atol=1e-6 * M[:, j].max())
    # the yaw balance F3 (wz' = (l_T u_TT - Q_M ...) / J_z) pins the tail-rotor thrust: its residual is
    # u_TT's error times J_z / l_T, on the metric's scale |u_TT|
    names = g.meta["states"] + g.meta["inputs"]
    assert names[int(np.argmax(M[:, 2]))] == "u_TT"
    assert np.isclose(M[names.index("u_TT"), 2], 0.2714 / (0.8715 * abs(t["u_TT"])), rtol=0.05)


def test_frequencies_are_the_harmonics_of_the_tone(gen):
    g = gen("helicopter")  # w' = Omega (w2, -w1): eigenvalues +-i Omega, Omega in [0.25, 1.5], mid 0.875
    expect = {0.0} | {k * om for om in (0.25, 0.875, 1.5) for k in (1, 2, 3)}
    assert np.allclose(excited_frequencies(g), sorted(expect))


def test_weights_put_the_largest_on_the_row_whose_residual_is_an_input_error(gen):
    """F3's residual is u_TT's error (above); F1's grows with the frequency through wx, so over the
    tone's harmonics F3 weighs 7.2 times F1 (35 times at omega = 0: the static test's ratio)."""
    g = gen("helicopter")
    w = row_weights(g, "reduced")
    assert np.allclose(w, [1.0, 2.0, 7.2], rtol=0.02)
    static = error_per_residual(g, "reduced", 0.0).max(axis=0)
    assert 30 < static[2] / static[0] < 40


def test_polish_weights_the_rows_after_the_plain_lm(gen):
    g = gen("pendulum")
    cfg = load_config(
        None,
        **{
            "network.hidden": [16, 16],
            "sampling.n_samples": 300,
            "optim.epochs": 2,
            "optim.batch_size": 64,
            "optim.method": "mlp",
            "optim.lm_iterations": 5,
            "optim.lm_polish_iterations": 3,
            "validation.enabled": False,
        },
    )
    sol = seeded_train(g, cfg)
    plain, polish = sol.stats["history"][-2:]
    assert plain["phase"] == "lm" and polish["phase"] == "lm_polish"
    w = np.array(polish["row_weights"])
    assert np.allclose(w, row_weights(g, g.formulation(None)["name"])) and w.max() > 2
    # the LM's points are all 300 here: the polish starts where the plain LM ended, unweighted as
    # every phase reports it, and its weighted loss there lies between the weights' extremes
    assert np.isclose(polish["loss_before"], plain["loss"], rtol=1e-9)
    assert plain["loss"] * w.min() ** 2 < polish["weighted_loss_before"] < plain["loss"] * w.max() ** 2
    assert polish["weighted_losses"][0] == polish["weighted_loss_before"]
