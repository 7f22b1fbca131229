"""Problem and Solution against the reference optima of tests/data/ocp_solutions.json (the
tolerances of tests/solver_ddp.rs), feature totals against the reference feature integrals,
sensitivities against re-solved problems, and the keyword constructor against a problem file."""

import numpy as np
import pytest

import moirl
from conftest import DATA, REPO, reference

# tests/solver_ddp.rs: relative cost, max |q − q_ref|, |v − v_ref|, max |u − u_ref|
COST_TOL, QV_TOL, U_TOL = 5e-9, 5e-6, 1e-5
STUDY_FEATURES = [
    "hand_velocity", "energy", "geodesic", "joint_acceleration",
    "torque_change", "joint_velocity", "torque",
]
REFERENCE_NAMES = [
    "hand_vel", "energy", "geodesic", "joint_acc", "torque_change", "joint_vel", "torque",
]

DOC = reference("ocp_solutions.json")
ROWS = [r for r in DOC["results"] if r["solver"] == "reference"]


def problem_of(row, **changes):
    b = DOC["problem"]["bounds"]
    kwargs = dict(
        robot=DATA / "robots" / "arm2dof.urdf",
        frame="hand",
        dt=0.01,
        horizon=100,
        q0=row["q0"],
        target=0.6375,
        rest=row["variant"] == "rest",
        bounds=dict(q_lower=b["q_lb"], q_upper=b["q_ub"], v_max=b["v_max"], tau_max=b["tau_max"]),
        features=[{"type": f} for f in STUDY_FEATURES],
        weights=np.array(row["weights"]),
    )
    kwargs.update(changes)
    return moirl.Problem(**kwargs)


def label(row):
    return f"{row['variant']} q0={row['q0']} Nw={len(row['weights'])}"


@pytest.mark.parametrize("row", ROWS, ids=label)
def test_ddp_reaches_the_reference_optimum(row):
    problem = problem_of(row)
    sol = problem.solve(solver="ddp")
    assert sol.status == "converged" and sol.converged
    assert sol.xs.shape == (101, 4) and sol.us.shape == (100, 2)
    assert sol.kkt["stationarity"] < 1e-7 and sol.kkt["constraints"] < 1e-8
    ref = row["cost_recomputed"]
    assert abs(sol.cost - ref) / ref < COST_TOL
    assert np.abs(sol.xs - np.array(row["xs"])[:, :4]).max() < QV_TOL
    assert np.abs(sol.us - np.array(row["us"])).max() < U_TOL
    assert sol.time_s > 0 and sol.iterations > 0


def test_sqp_reaches_the_reference_optimum_and_a_warm_start_is_used():
    row = ROWS[0]
    problem = problem_of(row)
    sol = problem.solve(solver="sqp")
    assert sol.converged and sol.solver == "sqp"
    assert abs(sol.cost - row["cost_recomputed"]) / row["cost_recomputed"] < 1e-6
    warm = problem.solve(solver="ddp", warm_start=(np.array(row["xs"])[:, :4], np.array(row["us"])))
    cold = problem.solve(solver="ddp")
    assert warm.converged and warm.iterations < cold.iterations
    again = problem.solve(solver="ddp", warm_start=cold)
    assert again.converged and again.iterations <= 1


def test_feature_totals_match_the_reference_integrals():
    row = ROWS[0]
    problem = problem_of(row)
    xs, us = np.array(row["xs"]), np.array(row["us"])
    totals = moirl.feature_totals(problem, xs, us)
    assert totals.shape == (1, 7)
    expected = [row["feature_integrals"][n] for n in REFERENCE_NAMES]
    np.testing.assert_allclose(totals[0], expected, rtol=1e-9)
    per_knot = moirl.feature_totals(problem, xs[:, :4], us, per_knot=True)
    assert per_knot.shape == (100, 7)
    np.testing.assert_allclose(per_knot.sum(axis=0) * 0.01, totals[0], rtol=1e-12)
    # the cost is Σ W Φ
    assert float((totals * problem.weights).sum()) == pytest.approx(row["cost_recomputed"], rel=1e-9)


def test_the_problem_file_and_the_keyword_constructor_give_the_same_solve():
    from_file = moirl.Problem.from_toml(REPO / "examples" / "reach.toml")
    row = {"q0": [0.0, 0.5], "variant": "free", "weights": [DOC["problem"]["uniform_weights"]]}
    by_keywords = problem_of(row, robot=REPO / "robots" / "human_arm_planar.urdf")
    a, b = from_file.solve(), by_keywords.solve()
    assert a.converged and b.converged
    np.testing.assert_array_equal(a.xs, b.xs)
    assert from_file.feature_names == STUDY_FEATURES
    assert from_file.axes == ["x"] and from_file.frame == "hand"


def test_sensitivities_match_re_solved_problems():
    row = ROWS[0]
    problem = problem_of(row)
    sol = problem.solve()
    s = sol.sensitivities()
    assert s["features"] == STUDY_FEATURES
    assert s["weights"]["dxs"].shape == (1, 7, 101, 4)
    assert s["weights"]["dus"].shape == (1, 7, 100, 2)
    assert s["target"]["dxs"].shape == (1, 101, 4)
    assert s["q0"]["dxs"].shape == (2, 101, 4)
    # central differences of re-solved problems in the target and in one weight
    h = 1e-4
    plus = problem_of(row, target=0.6375 + h).solve()
    minus = problem_of(row, target=0.6375 - h).solve()
    fd = (plus.xs - minus.xs) / (2 * h)
    np.testing.assert_allclose(s["target"]["dxs"][0], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
    w = np.array(row["weights"])
    dw = np.zeros_like(w)
    dw[0, 2] = h * w[0, 2]
    plus = problem.with_weights(w + dw).solve()
    minus = problem.with_weights(w - dw).solve()
    fd = (plus.xs - minus.xs) / (2 * dw[0, 2])
    np.testing.assert_allclose(s["weights"]["dxs"][0, 2], fd, atol=1e-4 * max(1.0, np.abs(fd).max()))


def test_an_unconverged_solution_has_no_sensitivities():
    row = ROWS[0]
    # an unreachable target: the arm is 0.75 m long
    sol = problem_of(row, target=2.0).solve()
    assert sol.status != "converged"
    with pytest.raises(moirl.MoirlError, match="only a converged solution"):
        sol.sensitivities()


def test_features_lists_the_built_in_features_with_their_parameters():
    f = moirl.features()
    assert sorted(f) == sorted(STUDY_FEATURES)
    assert f["energy"]["parameters"] == {"epsilon": 0.01}
    assert f["hand_velocity"]["parameters"] == {"frame": "hand"}
    assert f["torque"]["unit"] == "(N*m)^2"
