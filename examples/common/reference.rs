//! The reference DOCs of `tests/data/ocp_solutions.json` and `ocp_active_bounds.json` as
//! problems, for the benchmarks (included with `#[path]`).
#![allow(dead_code)]

use moirl::ocp::OcpProblem;
use serde_json::Value;
use std::path::Path;

/// The reaching DOC of a reference row: the planar arm, dt = 0.01 s, T = 100, hand x = 0.6375 m,
/// the row's start posture, variant (free/rest), weights and bounds.
pub fn problem_of(row: &Value, root: &Path) -> OcpProblem {
    let q0: Vec<f64> = row["q0"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let rest = row["variant"].as_str() == Some("rest");
    let weights: Vec<String> = row["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.to_string())
        .collect();
    let bounds = row.get("bounds").map_or(String::new(), |b| {
        format!(
            "[bounds]\nq_lower = {}\nq_upper = {}\nv_max = {}\ntau_max = {}\n",
            b["q_lb"], b["q_ub"], b["v_max"], b["tau_max"]
        )
    });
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
        "robot = \"{}\"\ndt = 0.01\nhorizon = 100\nq0 = {q0:?}\n[target]\nvalue = 0.6375\nrest = {rest}\n{bounds}{features}[weights]\nwindows = [{}]\n",
        root.join("robots/human_arm_planar.urdf").display(),
        weights.join(", ")
    );
    OcpProblem::from_toml_str(&text, "reference", Path::new(".")).expect("problem")
}

/// The `reference` rows of a data file under `tests/data/`, with a short label.
pub fn reference_rows(root: &Path, file: &str) -> Vec<(String, Value)> {
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("tests/data").join(file)).unwrap())
            .unwrap();
    doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["solver"] == "reference")
        .map(|row| {
            let label = format!(
                "{} {} {}{}",
                row.get("case").and_then(|c| c.as_str()).unwrap_or(""),
                row["variant"].as_str().unwrap(),
                row["q0"],
                if row["weights"].as_array().unwrap().len() > 1 {
                    " Nw4"
                } else {
                    ""
                }
            );
            (label, row.clone())
        })
        .collect()
}
