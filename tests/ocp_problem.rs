//! The TOML problem file: a valid file loads; bad values give errors naming the file and key.

use moirl::ocp::OcpProblem;
use std::path::PathBuf;

const VALID: &str = r#"
robot = "ROBOT"
frame = "hand"
dt = 0.01
horizon = 100
q0 = [0.0, 0.5]
[target]
axis = "x"
value = 0.6375
rest = false
[bounds]
q_lower = [-1.57, 0.0]
q_upper = [3.14, 2.6]
v_max = [10.0, 10.0]
tau_max = [80.0, 80.0]
[[features]]
type = "hand_velocity"
[[features]]
type = "energy"
[[features]]
type = "geodesic"
[[features]]
type = "joint_acceleration"
[[features]]
type = "torque_change"
[[features]]
type = "joint_velocity"
[[features]]
type = "torque"
[weights]
windows = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]]
"#;

fn robot() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("robots/human_arm_planar.urdf")
        .display()
        .to_string()
}

fn load(text: &str) -> Result<OcpProblem, String> {
    let text = text.replace("ROBOT", &robot());
    OcpProblem::from_toml_str(&text, "problem.toml", std::path::Path::new("."))
        .map_err(|e| e.to_string())
}

#[test]
fn the_reference_problem_loads() {
    let p = load(VALID).unwrap();
    assert_eq!(p.horizon, 100);
    assert_eq!(p.features.names().len(), 7);
    assert_eq!(p.target.axes, vec![0]);
    // x0 = (q0, 0, g(q0)); at q = (0, 0.5) only the forearm (1.6 kg, CoM 0.2025 m) is off the
    // vertical: both holding torques are m2·g·c2·sin(0.5)
    let x0 = p.initial_state();
    assert_eq!(&x0[..4], &[0.0, 0.5, 0.0, 0.0]);
    let g = 1.6 * 9.81 * 0.2025 * 0.5f64.sin();
    assert!(
        (x0[4] - g).abs() < 1e-12 && (x0[5] - g).abs() < 1e-12,
        "{x0:?}"
    );
}

#[test]
fn a_problem_file_next_to_its_robot_loads_by_relative_path() {
    let dir = std::env::temp_dir().join(format!("moirl-problem-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(robot(), dir.join("arm.urdf")).unwrap();
    std::fs::write(dir.join("problem.toml"), VALID.replace("ROBOT", "arm.urdf")).unwrap();
    assert!(OcpProblem::from_toml_file(dir.join("problem.toml")).is_ok());
    let missing = OcpProblem::from_toml_file(dir.join("nope.toml"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("nope.toml"), "{missing}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_values_name_the_file_and_key() {
    let cases: &[(&str, &str, &[&str])] = &[
        ("q0 = [0.0, 0.5]", "q0 = [0.0, nan]", &["q0", "not finite"]),
        (
            "q0 = [0.0, 0.5]",
            "q0 = [0.0, 0.5, 0.1]",
            &["q0", "3 entries"],
        ),
        ("q0 = [0.0, 0.5]", "q0 = [0.0, 90.0]", &["q0[1]", "degrees"]),
        ("dt = 0.01", "dt = 10.0", &["dt"]),
        ("dt = 0.01", "dt = -0.01", &["dt"]),
        ("axis = \"x\"", "axis = \"w\"", &["target.axis"]),
        ("value = 0.6375", "value = nan", &["target.value"]),
        (
            "axis = \"x\"",
            "axes = [\"x\", \"z\"]",
            &["target.value", "1 entries for 2 axes (x, z)"],
        ),
        (
            "axis = \"x\"",
            "axes = [\"x\", \"x\"]",
            &["target.axes", "named twice"],
        ),
        ("axis = \"x\"", "axes = []", &["target.axes", "no axis"]),
        ("axis = \"x\"", "axes = [\"w\"]", &["target.axes", "'w'"]),
        (
            "axis = \"x\"",
            "axis = \"x\"\naxes = [\"z\"]",
            &["target.axes", "not both"],
        ),
        (
            "value = 0.6375",
            "value = [0.6375, 0.1]",
            &["target.value", "2 entries for 1 axes"],
        ),
        ("v_max = [10.0, 10.0]", "v_max = [10.0]", &["bounds.v_max"]),
        (
            "tau_max = [80.0, 80.0]",
            "tau_max = [80.0, 0.0]",
            &["bounds.tau_max[1]"],
        ),
        ("frame = \"hand\"", "frame = \"thumb\"", &["frame", "thumb"]),
        (
            "type = \"torque\"",
            "type = \"jerk\"",
            &["features[6]", "jerk", "joint_acceleration"],
        ),
        (
            "0.00307, 0.221, 0.00449]]",
            "0.00307, 0.221]]",
            &["windows[0]", "expected 7"],
        ),
        (
            "0.00307, 0.221, 0.00449]]",
            "0.00307, 0.221, -1.0]]",
            &["windows[0][6]"],
        ),
        ("horizon = 100", "horizon = 100\nhorizn = 3", &["horizn"]),
        ("horizon = 100", "horizon = 0", &["horizon"]),
        // a horizon the solvers could not allocate is refused up front (it aborted before)
        (
            "horizon = 100",
            "horizon = 1000000000000",
            &["horizon", "at most 100000"],
        ),
        (
            "horizon = 100",
            "horizon = 100001",
            &["horizon", "at most 100000"],
        ),
    ];
    for (from, to, needles) in cases {
        assert!(VALID.contains(from), "test case pattern {from}");
        let err = load(&VALID.replace(from, to)).expect_err(to);
        assert!(err.contains("problem.toml"), "{to}: {err}");
        for n in *needles {
            assert!(err.contains(n), "{to}: '{n}' not in: {err}");
        }
    }
    // more windows than knots
    let many = VALID.replace("horizon = 100", "horizon = 1").replace(
        "windows = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]]",
        "windows = [[1, 1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 1, 1, 1]]",
    );
    assert!(load(&many).unwrap_err().contains("windows"));
    // the longest horizon accepted
    let longest = load(&VALID.replace(
        "horizon = 100",
        &format!("horizon = {}", moirl::ocp::MAX_HORIZON),
    ))
    .unwrap();
    assert_eq!(longest.horizon, 100_000);
    // a malformed robot
    let err = load(&VALID.replace("ROBOT", "/nonexistent/arm.urdf")).unwrap_err();
    assert!(err.contains("/nonexistent/arm.urdf"), "{err}");
}

/// `axes` and a vector `value`: several world coordinates of the frame fixed, in the order given.
#[test]
fn several_target_axes_load_in_order() {
    let p = load(&VALID.replace(
        "axis = \"x\"\nvalue = 0.6375",
        "axes = [\"z\", \"x\"]\nvalue = [-0.1, 0.6]",
    ))
    .unwrap();
    assert_eq!(p.target.axes, vec![2, 0]);
    assert_eq!(p.target.values, vec![-0.1, 0.6]);
    assert_eq!(p.n_terminal(), 2);
    let rest = load(&VALID.replace(
        "axis = \"x\"\nvalue = 0.6375\nrest = false",
        "axes = [\"x\", \"y\", \"z\"]\nvalue = [0.5, 0.0, -0.1]\nrest = true",
    ))
    .unwrap();
    assert_eq!(rest.n_terminal(), 3 + 2);
}
