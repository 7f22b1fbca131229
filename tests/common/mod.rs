//! Helpers shared by the integration tests.
#![allow(dead_code)]

use serde_json::Value;
use std::path::PathBuf;

/// Path of a file under `tests/data/`.
pub fn data_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Parses a JSON file under `tests/data/`.
pub fn load_json(name: &str) -> Value {
    let text = std::fs::read_to_string(data_path(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A JSON array of numbers as a vector.
pub fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// A JSON list of rows as a row-major matrix (rows, cols, data).
pub fn mat_of(v: &Value) -> (usize, usize, Vec<f64>) {
    let rows: Vec<Vec<f64>> = v.as_array().expect("rows").iter().map(vec_of).collect();
    let r = rows.len();
    let c = rows.first().map(|x| x.len()).unwrap_or(0);
    (r, c, rows.concat())
}

/// `|a − b| ≤ abs + rel·|b|` elementwise, with a message naming the quantity.
pub fn assert_close(what: &str, got: &[f64], want: &[f64], rel: f64, abs: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= abs + rel * w.abs(),
            "{what}[{i}]: got {g:.17e}, want {w:.17e} (diff {:.3e})",
            (g - w).abs()
        );
    }
}

/// The reaching DOC of a row of `ocp_solutions.json` / `ocp_active_bounds.json`: arm2dof,
/// dt = 0.01, T = 100, hand x = 0.6375 m at knot T, the row's start posture, variant, weights and
/// (when present) bounds.
pub fn reference_problem(row: &Value) -> moirl::ocp::OcpProblem {
    reference_problem_with_horizon(row, 100)
}

/// [`reference_problem`] with `horizon` knots instead of 100 (the weight windows spread over
/// them).
pub fn reference_problem_with_horizon(row: &Value, horizon: usize) -> moirl::ocp::OcpProblem {
    let q0 = vec_of(&row["q0"]);
    let rest = row["variant"].as_str() == Some("rest");
    let weights: Vec<Vec<f64>> = row["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(vec_of)
        .collect();
    let rows: Vec<String> = weights.iter().map(|w| format!("{w:?}")).collect();
    let bounds = match row.get("bounds") {
        Some(b) => format!(
            "[bounds]\nq_lower = {:?}\nq_upper = {:?}\nv_max = {:?}\ntau_max = {:?}\n",
            vec_of(&b["q_lb"]),
            vec_of(&b["q_ub"]),
            vec_of(&b["v_max"]),
            vec_of(&b["tau_max"])
        ),
        None => String::new(),
    };
    let features: String = [
        "hand_velocity",
        "energy",
        "geodesic",
        "joint_acceleration",
        "torque_change",
        "joint_velocity",
        "torque",
    ]
    .iter()
    .map(|f| format!("[[features]]\ntype = \"{f}\"\n"))
    .collect();
    let text = format!(
        "robot = \"{}\"\nframe = \"hand\"\ndt = 0.01\nhorizon = {horizon}\nq0 = {q0:?}\n[target]\naxis = \"x\"\nvalue = 0.6375\nrest = {rest}\n{bounds}{features}[weights]\nwindows = [{}]\n",
        data_path("robots/arm2dof.urdf").display(),
        rows.join(", ")
    );
    moirl::ocp::OcpProblem::from_toml_str(&text, "reference problem", std::path::Path::new("."))
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The `xs` and `us` of a reference row as a trajectory.
pub fn reference_trajectory(row: &Value) -> moirl::ocp::Trajectory {
    let rows = |key: &str| -> Vec<nalgebra::DVector<f64>> {
        row[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| nalgebra::DVector::from_vec(vec_of(r)))
            .collect()
    };
    moirl::ocp::Trajectory {
        xs: rows("xs"),
        us: rows("us"),
    }
}

/// A reaching problem on arm2dof (dt = 0.01, T = `horizon`, hand x = 0.6375 m) with the given
/// start posture, feature types and weight rows; URDF bounds.
pub fn arm_problem(
    q0: &[f64],
    features: &[&str],
    weights: &[Vec<f64>],
    horizon: usize,
    rest: bool,
) -> moirl::ocp::OcpProblem {
    let rows: Vec<String> = weights.iter().map(|w| format!("{w:?}")).collect();
    let feats: String = features
        .iter()
        .map(|f| format!("[[features]]\ntype = \"{f}\"\n"))
        .collect();
    let text = format!(
        "robot = \"{}\"\ndt = 0.01\nhorizon = {horizon}\nq0 = {q0:?}\n[target]\nvalue = 0.6375\nrest = {rest}\n{feats}[weights]\nwindows = [{}]\n",
        data_path("robots/arm2dof.urdf").display(),
        rows.join(", ")
    );
    moirl::ocp::OcpProblem::from_toml_str(&text, "test problem", std::path::Path::new("."))
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The `reference` rows of a data file, with a label.
pub fn reference_rows(file: &str) -> Vec<(String, Value)> {
    let doc = load_json(file);
    doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["solver"] == "reference")
        .map(|r| {
            let label = format!(
                "{} {} q0 {} Nw {}",
                r.get("case").and_then(|c| c.as_str()).unwrap_or("-"),
                r["variant"].as_str().unwrap(),
                r["q0"],
                r["weights"].as_array().unwrap().len()
            );
            (label, r.clone())
        })
        .collect()
}

/// Runs the `moirl` binary built for the tests with `args`; its output (status, stdout,
/// stderr), whatever the exit status.
pub fn moirl(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args(args)
        .output()
        .expect("the moirl binary runs")
}
