"""Robot against the Pinocchio 4 reference numbers of tests/data (the tolerances of the Rust
test tests/dynamics_reference.rs: 1e-9 relative, 1e-12 absolute)."""

import numpy as np
import pytest

import moirl
from conftest import DATA, reference

REL, ABS = 1e-9, 1e-12


def close(got, expected, what):
    np.testing.assert_allclose(got, np.asarray(expected), rtol=REL, atol=ABS, err_msg=what)


@pytest.mark.parametrize(
    "name", ["arm2dof", "ur5", "double_pendulum", "tree_test"]
)
def test_dynamics_match_pinocchio(name):
    doc = reference(f"{name}_dynamics.json")
    robot = moirl.Robot.from_urdf(DATA / "robots" / doc["urdf"])
    assert robot.joint_names == doc["joint_names"]
    assert robot.nq == robot.nv == len(doc["joint_names"])
    close(robot.gravity, doc["gravity"], "gravity")
    for s, sample in enumerate(doc["samples"]):
        q, v, a, tau = (np.array(sample[k]) for k in ("q", "v", "a", "tau"))
        tag = f"{name} sample {s}"
        m = robot.mass_matrix(q)
        assert m.shape == (robot.nv, robot.nv) and m.dtype == np.float64
        close(m, sample["mass_matrix"], f"{tag} mass_matrix")
        close(robot.rnea(q, v, a), sample["rnea"], f"{tag} rnea")
        close(robot.aba(q, v, tau), sample["aba"], f"{tag} aba")
        close(robot.nonlinear_effects(q, v), sample["nle"], f"{tag} nle")
        close(robot.gravity_torque(q), sample["gravity_torque"], f"{tag} gravity_torque")
        dq, dv, dtau = robot.aba_derivatives(q, v, tau)
        close(dq, sample["daba_dq"], f"{tag} daba_dq")
        close(dv, sample["daba_dv"], f"{tag} daba_dv")
        close(dtau, sample["daba_dtau"], f"{tag} daba_dtau")
        for frame, values in sample["frames"].items():
            close(robot.frame_position(q, frame), values["position"], f"{tag} {frame} position")
            close(
                robot.frame_velocity(q, v, frame),
                values["linear_velocity"],
                f"{tag} {frame} velocity",
            )


def test_lists_and_integer_arrays_are_read_as_float64():
    robot = moirl.Robot.from_urdf(DATA / "robots" / "arm2dof.urdf")
    np.testing.assert_array_equal(
        robot.mass_matrix([0, 1]), robot.mass_matrix(np.array([0.0, 1.0]))
    )


def test_human_arm_is_the_generator_s_model():
    arm = moirl.human_arm(sex="male", mass=72.0, upper_arm=0.31, forearm=0.27, hand=0.19)
    assert arm.joint_names == ["shoulder", "elbow"]
    assert "hand" in arm.frame_names
    # straight arm pointing down: the fingertip 0.31 + 0.27 + 0.19 m below the shoulder
    np.testing.assert_allclose(arm.frame_position([0.0, 0.0], "hand"), [0, 0, -0.77], atol=1e-12)
    with pytest.raises(ValueError, match="body_mass"):
        moirl.human_arm(sex="male", mass=72000.0, upper_arm=0.31, forearm=0.27, hand=0.19)
    with pytest.raises(ValueError, match="sex"):
        moirl.human_arm(sex="other", mass=72.0, upper_arm=0.31, forearm=0.27, hand=0.19)
