"""The error map refined where its estimate is not local: a synthetic network error (an accurate
network with a steep singular band at large r and high mu, and a strip without a reference) in
place of orbit collocation, so the map's rule is tested alone, in milliseconds."""

from typing import Any

import numpy as np
import pytest

import regsym.solution.accuracy as accuracy

TOL = 1e-4
NO_SOLUTION: Any = None  # orbit_error is replaced: the map never reads the Solution
R, LO, HI = 6.0, 0.25, 1.5


def true_error(r, om):
    """1e-6 off the band, rising as 1 / distance to the band's point (6, 1.5); no steady state
    (no reference) on r > 5.9 at om < 0.4."""
    if r > 5.9 and om < 0.4:
        return None
    return 1e-6 + 2e-6 / max(1e-3, np.hypot((r - 6.0) / 6.0, (om - 1.5) / 1.25)) ** 3


@pytest.fixture
def synthetic(monkeypatch):
    """accuracy.orbit_error answering true_error, counting its calls."""
    calls = []

    def fake(sol, radius, mu, n_phase=96):
        calls.append((float(radius), float(mu[0])))
        e = true_error(float(radius), float(mu[0]))
        entry = {"radius": float(radius), "mu": [float(mu[0])]}
        if e is None:
            return {**entry, "error": None, "worst": None, "reason": "no reference"}
        return {**entry, "error": {"x": e}, "worst": e, "where": {"name": "x", "w": [radius, 0.0]}}

    monkeypatch.setattr(accuracy, "orbit_error", fake)
    monkeypatch.setattr(accuracy, "steady_state_names", lambda sol: ["x"])
    return calls


def cells():
    return [(r, om) for r in np.arange(0.25, 6.01, 0.25) for om in np.arange(0.25, 1.51, 0.125)]


def verdicts(emap):
    w = np.array([[r, 0.0] for r, _ in cells()])
    mu = np.array([[om] for _, om in cells()])
    est = accuracy.estimate(emap, w, mu)
    return np.isfinite(est) & (est <= TOL)


def counts(emap):
    """(certified and accurate, certified though wrong, refused though certifiable): a cell within
    tol / SAFETY everywhere near it is what a map of max-corner x SAFETY can certify."""
    ok = verdicts(emap)
    truth = [true_error(r, om) for r, om in cells()]
    acc = np.array([t is not None and t <= TOL for t in truth])
    wrong = np.array([t is not None and t > TOL for t in truth])
    certifiable = np.array([t is not None and t <= TOL / accuracy.SAFETY for t in truth])
    return int((ok & acc).sum()), int((ok & wrong).sum()), int((~ok & certifiable).sum())


def test_refinement_certifies_accurate_cells_the_coarse_map_refused(synthetic):
    coarse = accuracy.error_map(NO_SOLUTION, R, [LO], [HI], 6, 6)
    synthetic.clear()
    fine = accuracy.error_map(NO_SOLUTION, R, [LO], [HI], 6, 6, refine_tol=TOL, max_nodes=160)
    c_ok, c_wrong, c_lost = counts(coarse)
    f_ok, f_wrong, f_lost = counts(fine)
    assert c_wrong == 0 and f_wrong == 0  # never valid where wrong, before or after
    assert f_ok > c_ok and f_lost < c_lost / 3, (c_ok, c_lost, f_ok, f_lost)
    assert fine["refined"]["base_nodes"] == 42 and 42 < fine["refined"]["nodes"] <= 160
    assert int(accuracy.base_nodes(fine).sum()) == 42 and accuracy.base_nodes(coarse).all()
    assert len(set(synthetic)) == len(synthetic)  # every node measured once
    # the map keeps its format: a tensor grid whose axes grew, the node values where they were
    assert len(fine["worst"]) == len(fine["radii"]) and len(fine["worst"][0]) == len(fine["mu_axes"][0])
    assert set(coarse["radii"]) <= set(fine["radii"]) and set(coarse["mu_axes"][0]) <= set(fine["mu_axes"][0])
    accuracy.check_error_map(fine, "test")


def test_no_refinement_without_a_budget(synthetic):
    emap = accuracy.error_map(NO_SOLUTION, R, [LO], [HI], 6, 6, refine_tol=TOL, max_nodes=0)
    assert (emap["refined"]["nodes"], emap["refined"]["rounds"], len(synthetic)) == (42, 0, 42)


def test_a_split_goes_along_the_axis_where_corners_disagree():
    axes = [[0.0, 1.0, 2.0], [0.0, 1.0]]
    vals = np.array([[1e-6, 1e-6], [1e-6, 1e-6], [1e-2, 1e-2]])  # the error rises along r only
    picks = accuracy.refinements(axes, vals, TOL / 3, 100)
    assert picks == [(0, 1.5)]
    assert accuracy.refinements(axes, np.full((3, 2), 1e-2), TOL / 3, 100) == []  # nothing to gain
    assert accuracy.refinements(axes, vals, TOL / 3, 6) == []  # a row would pass the budget
    # an axis of one value (a fixed parameter or bias) between them: the same split, never along it
    fixed = [axes[0], [0.3], axes[1]]
    assert accuracy.refinements(fixed, vals.reshape(3, 1, 2), TOL / 3, 100) == [(0, 1.5)]


def test_a_planted_sliver_in_the_jet_is_a_kink_and_its_cells_are_not_valid(gen, monkeypatch):
    """Orbit collocation on the pendulum is smooth; the same Solution with a sliver planted in
    L_s sigma (a bump 1e-2 high, 1e-3 rad wide, about the sampling step: like the near-step units
    of an over-grown network) has a kink indicator above the limit, and a map that lists the node
    refuses its cells."""
    from regsym.solution.baseline.orbit import solve_orbit

    sol = solve_orbit(gen("pendulum"), mu={"Omega": 0.75}, radius=1.0)
    smooth = accuracy.kink_indicator(sol, 1.0, [0.75])
    jet = sol.jet

    def planted(w, mu):
        s, d1, d2 = jet(w, mu)
        th = np.arctan2(-w[:, 1], w[:, 0])
        return s, d1 + 1e-2 * np.exp(-(((th - 1.0) / 1e-3) ** 2))[:, None], d2

    monkeypatch.setattr(sol, "jet", planted)
    assert smooth < 100 < accuracy.KINK_LIMIT < accuracy.kink_indicator(sol, 1.0, [0.75])
    emap = {"radii": [0.0, 1.0], "mu_axes": [[0.5, 1.0]], "worst": [[1e-7, 1e-7], [1e-7, 1e-7]], "kinks": [[1.0, 1.0]]}
    est = accuracy.estimate(emap, np.array([[0.9, 0.0], [0.9, 0.0]]), np.array([[0.75], [0.75]]))
    assert np.all(np.isposinf(est))
    emap["kinks"] = []
    assert np.all(accuracy.estimate(emap, np.array([[0.9, 0.0]]), np.array([[0.75]])) <= 1e-6)
