"""The error map refined where its estimate is not local: a synthetic network error (an accurate
network with a steep singular band at large r and high mu, and a strip without a reference) in
place of orbit collocation, so the map's rule is tested alone, in milliseconds."""

import itertools
from typing import Any

import numpy as np
import pytest

import regsym.solution.accuracy as accuracy
from regsym.errors import InputError
from regsym.solution import map_cells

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
    assert len(set(synthetic)) == len(synthetic) == len(fine["nodes"])  # every node measured once
    # the coarse grid stays a tensor (the same nodes for every network); the cells tile the domain
    assert (fine["radii"], fine["mu_axes"], fine["worst"]) == (coarse["radii"], coarse["mu_axes"], coarse["worst"])
    assert len(fine["leaves"]) > len(coarse["leaves"]) == 30
    accuracy.check_error_map(fine, "test")
    # the same budget spent on rows of a tensor grid (the torus map's rule) certifies fewer cells
    axes = [list(coarse["radii"]), list(coarse["mu_axes"][0])]
    nodes = {}

    def measure():
        for key in itertools.product(*axes):
            if key not in nodes:
                nodes[key] = accuracy.orbit_error(NO_SOLUTION, key[0], np.array(key[1:]))

    accuracy.measure_and_refine(axes, nodes, measure, TOL, 160)
    vals = accuracy.node_values(axes, nodes).reshape(len(axes[0]), -1)
    tensor = {"radii": axes[0], "mu_axes": axes[1:], "worst": vals.tolist()}
    t_ok, t_wrong, t_lost = counts(tensor)
    assert t_wrong == 0 and f_ok > t_ok and f_lost < t_lost, (t_ok, t_lost, f_ok, f_lost)


def test_a_cut_measures_the_nodes_of_the_cut_only():
    values: dict[tuple[float, float], float | None] = {(r, m): 1e-6 for r in (0.0, 1.0, 2.0) for m in (0.0, 1.0)}
    values[(2.0, 1.0)] = None  # no reference: the cell [1, 2] x [0, 1] straddles
    measured = []

    def measure(keys):
        measured.append(list(keys))
        for k in keys:
            values[k] = 1e-6

    leaves = map_cells.coarse_leaves([[0.0, 1.0, 2.0], [0.0, 1.0]])
    out, rounds = map_cells.refine(leaves, values, measure, TOL / 2, 9, [2.0, 1.0])
    # the centre of the certified cell [0, 1] x [0, 1] first, then one cut of the other: along the
    # axis where its corners disagree (both do: r first), two nodes; the budget (9) stops there
    assert measured == [[(0.5, 0.5)], [(1.5, 0.0), (1.5, 1.0)]] and rounds == 1
    assert sorted(out) == [((0.0, 1.0), (0.0, 1.0)), ((1.0, 1.5), (0.0, 1.0)), ((1.5, 2.0), (0.0, 1.0))]


def test_a_leaf_counts_every_node_in_it_and_a_face_point_takes_the_better_leaf():
    leaves = [((0.0, 1.0), (0.0, 1.0)), ((1.0, 1.5), (0.0, 1.0)), ((1.5, 2.0), (0.0, 1.0))]
    values = {k: 1e-6 for leaf in leaves for k in map_cells.corners(leaf)}
    values[(0.5, 0.5)] = 3e-6  # a centre probe above the corners
    values[(1.5, 1.0)] = 4e-5  # a node on the faces of the two right leaves only
    got = map_cells.leaf_values(leaves, values, set())
    assert got.tolist() == [3e-6, 4e-5, 4e-5]
    pts = np.array([[0.2, 0.2], [1.0, 0.5], [1.2, 0.5], [3.0, 0.5]])
    est = map_cells.estimate(leaves, values, set(), pts, 2.0)
    assert est[:3].tolist() == [6e-6, 6e-6, 8e-5] and np.isnan(est[3])  # off the map: no estimate
    assert np.isposinf(map_cells.estimate(leaves, values, {(0.5, 0.5)}, pts[:1], 2.0)[0])  # a kink


def test_a_map_whose_cells_do_not_tile_the_grid_is_refused(synthetic):
    emap = accuracy.error_map(NO_SOLUTION, R, [LO], [HI], 6, 6, refine_tol=TOL, max_nodes=80)
    accuracy.check_error_map(emap, "solution.json")
    gap = {**emap, "leaves": emap["leaves"][1:]}
    with pytest.raises(InputError, match="the leaves cover"):
        accuracy.check_error_map(gap, "solution.json")
    lost = {**emap, "nodes": emap["nodes"][:-1]}
    with pytest.raises(InputError, match="corners without a node"):
        accuracy.check_error_map(lost, "solution.json")
    # a map saved before the cells (a tensor grid alone) still gives its estimates
    old = {k: v for k, v in emap.items() if k not in ("leaves", "nodes")}
    accuracy.check_error_map(old, "solution.json")
    assert np.isfinite(accuracy.estimate(old, np.array([[0.3, 0.0]]), np.array([[0.3]]))).all()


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
