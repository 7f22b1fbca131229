"""Bad input: wrong shapes and NaN are ValueErrors naming the argument, unknown frames and
features ValueErrors listing the known ones, missing files FileNotFoundErrors with the Rust
error's text; nothing panics into Python."""

import numpy as np
import pytest

import moirl
from conftest import DATA

ARM = DATA / "robots" / "arm2dof.urdf"


@pytest.fixture(scope="module")
def robot():
    return moirl.Robot.from_urdf(ARM)


def kwargs(**changes):
    k = dict(
        robot=ARM, dt=0.01, horizon=50, q0=[0.0, 0.5], target=0.6375,
        features=["torque", "joint_velocity"], weights=[1e-3, 1.0],
    )
    k.update(changes)
    return k


def test_wrong_shapes_name_the_argument(robot):
    with pytest.raises(ValueError, match=r"^q: expected shape \(2,\), got \(3,\)$"):
        robot.mass_matrix([0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match=r"^v: expected shape \(2,\), got \(2, 1\)$"):
        robot.rnea([0.0, 0.1], [[0.0], [0.1]], [0.0, 0.0])
    with pytest.raises(ValueError, match=r"^tau: cannot be read as an array of float64"):
        robot.aba([0.0, 0.1], [0.0, 0.0], ["a", "b"])
    with pytest.raises(ValueError, match=r"^weights: expected shape \(N, 2\), got \(1, 3\)$"):
        moirl.Problem(**kwargs(weights=[1.0, 2.0, 3.0]))
    problem = moirl.Problem(**kwargs())
    with pytest.raises(ValueError, match=r"^us: expected shape \(N, 2\)"):
        moirl.feature_totals(problem, np.zeros((51, 4)), np.zeros((50, 3)))
    with pytest.raises(ValueError, match=r"^xs: 10 states for 50 controls"):
        moirl.feature_totals(problem, np.zeros((10, 4)), np.zeros((50, 2)))
    with pytest.raises(ValueError, match=r"^warm_start xs: expected shape \(51, 4 or 6\)"):
        problem.solve(warm_start=(np.zeros((50, 4)), np.zeros((50, 2))))


def test_nan_is_refused(robot):
    with pytest.raises(ValueError, match=r"^q\[1\]: NaN$"):
        robot.mass_matrix([0.0, np.nan])
    with pytest.raises(ValueError, match=r"^q0\[0\]: NaN$"):
        moirl.Problem(**kwargs(q0=[np.nan, 0.5]))
    with pytest.raises(ValueError, match=r"^weights\[0, 1\]: NaN$"):
        moirl.Problem(**kwargs(weights=[[1.0, np.nan]]))
    with pytest.raises(ValueError, match=r"^v\[0\]: inf \(only finite values"):
        robot.rnea([0.0, 0.0], [np.inf, 0.0], [0.0, 0.0])
    # in bounds, inf means unbounded
    p = moirl.Problem(**kwargs(bounds={"tau_max": [np.inf, np.inf]}))
    assert np.isinf(p.bounds["tau_max"]).all()
    with pytest.raises(ValueError, match=r"^bounds\['v_max'\]\[1\]: NaN$"):
        moirl.Problem(**kwargs(bounds={"v_max": [1.0, np.nan]}))


def test_unknown_frame_and_feature(robot):
    with pytest.raises(ValueError, match="unknown frame 'tool0'.*hand"):
        robot.frame_position([0.0, 0.0], "tool0")
    with pytest.raises(ValueError, match="^frame: unknown frame 'tool0'"):
        moirl.Problem(**kwargs(frame="tool0"))
    with pytest.raises(ValueError, match="features\\[1\\]: unknown variant `jerk`, expected one of .*torque"):
        moirl.Problem(**kwargs(features=["torque", "jerk"]))
    with pytest.raises(ValueError, match="tool0"):
        moirl.Problem(**kwargs(features=[{"type": "hand_velocity", "frame": "tool0"}, "torque"]))
    with pytest.raises(ValueError, match="^solver: "):
        moirl.Problem(**kwargs()).solve(solver="ipopt")


def test_invalid_problems_say_which_field():
    with pytest.raises(ValueError, match="q0\\[0\\].*outside the joint limits"):
        moirl.Problem(**kwargs(q0=[10.0, 0.5]))
    with pytest.raises(ValueError, match="horizon"):
        moirl.Problem(**kwargs(horizon=0))
    with pytest.raises(ValueError, match="axes"):
        moirl.Problem(**kwargs(target=[0.6, 0.1]))


def test_missing_files_are_file_not_found_errors(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        moirl.Robot.from_urdf(missing)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        moirl.Problem.from_toml(tmp_path / "nope.toml")
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        moirl.Problem(**kwargs(robot=missing))
    with pytest.raises(FileNotFoundError, match="no-dataset"):
        moirl.Dataset.load(tmp_path / "no-dataset")
    with pytest.raises(FileNotFoundError, match="no-dataset"):
        moirl.learn(tmp_path / "no-dataset", "sipi", out=tmp_path / "run", quiet=True)
    with pytest.raises(FileNotFoundError, match="no-run"):
        moirl.Run.load(tmp_path / "no-run")


def test_a_malformed_file_is_a_value_error_with_the_rust_text(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('robot = "x.urdf"\ndt = "fast"\n')
    with pytest.raises(ValueError, match="bad.toml"):
        moirl.Problem.from_toml(bad)


def test_arguments_that_were_accepted_wrongly(tmp_path):
    # a horizon the solvers cannot allocate: an error, not an aborted interpreter
    with pytest.raises(ValueError, match="horizon.*at most 100000"):
        moirl.Problem(**kwargs(horizon=10**12))
    # a dict would have given its keys and dropped the parameters; a str its characters
    with pytest.raises(ValueError, match="^features: expected a list of dicts or names, got a dict"):
        moirl.Problem(**kwargs(features={"energy": {"epsilon": 0.5}, "torque": {}}))
    with pytest.raises(ValueError, match="^features: expected a list of dicts or names, got a str"):
        moirl.Problem(**kwargs(features="torque", weights=[1.0]))
    # the keyword's own name in the error
    with pytest.raises(ValueError, match="^mass: 0 kg: must be finite and positive"):
        moirl.human_arm(sex="male", mass=0.0, upper_arm=0.3, forearm=0.25, hand=0.18)
    # a missing study file is a missing file; no protocol is an error, not an empty run
    with pytest.raises(FileNotFoundError, match="^study: .*missing.toml"):
        moirl.learn(tmp_path, "sipi", out=tmp_path / "run", study=tmp_path / "missing.toml", quiet=True)
    with pytest.raises(ValueError, match="name at least one of sdpd"):
        moirl.learn(tmp_path, [], out=tmp_path / "run2", quiet=True)
