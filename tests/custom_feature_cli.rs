//! User features in the protocols: the plugin of `examples/custom_feature_cli.rs` linked into
//! this test, and the `moirl` command run in-process through `moirl::cli::run_args`:
//! `simulate` → `learn --study` (the plugin among the study's features) → `evaluate --study`
//! with the learned schedule. The shipped `moirl` binary, which does not link the plugin,
//! refuses the same study naming the unknown feature.

#[path = "../examples/custom_feature_cli.rs"]
mod plugin;

use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-plugin-cli-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn run(args: &[&str]) {
    let mut all = vec!["moirl"];
    all.extend_from_slice(args);
    if let Err(e) = moirl::cli::run_args(&all) {
        panic!("moirl {args:?}: {e}");
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const STUDY: &str = r#"
[task]
rest = true
[[features]]
type = "weighted_joint_velocity"
gains = [1.0, 0.5]
[[features]]
type = "joint_acceleration"
[[features]]
type = "torque"
[weights]
n_windows = 2
"#;

#[test]
fn a_plugin_feature_runs_through_simulate_learn_and_evaluate() {
    let root = temp("root");
    std::fs::create_dir_all(&root).unwrap();
    let data = root.join("data");
    run(&[
        "simulate",
        "--out",
        s(&data),
        "--subjects",
        "1",
        "--postures",
        "2",
        "--trials",
        "1",
        "--seed",
        "3",
        "--format",
        "joints",
        "--quiet",
    ]);
    let study = root.join("study.toml");
    std::fs::write(&study, STUDY).unwrap();
    let out = root.join("run");
    run(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&out),
        "--quiet",
    ]);
    let manifest = json(&out.join("run.json"));
    let features = &manifest["settings"]["task"]["features"];
    assert_eq!(features[0]["type"], "weighted_joint_velocity");
    assert_eq!(features[0]["gains"], serde_json::json!([1.0, 0.5]));
    let weights = json(&out.join("weights.json"));
    let sipi = weights
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["protocol"] == "sipi")
        .unwrap();
    assert_eq!(
        sipi["schedule"]["features"],
        serde_json::json!(["weighted_joint_velocity", "joint_acceleration", "torque"])
    );
    let eval = root.join("eval");
    run(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&out.join("weights.json")),
        "--fit",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&eval),
        "--quiet",
    ]);
    let rows = std::fs::read_to_string(eval.join("rmse.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3, "{rows}");
    for line in rows.lines().skip(1) {
        let rmse: f64 = line.split(',').nth(5).unwrap().parse().unwrap();
        assert!(rmse.is_finite() && rmse < 10.0, "{line}");
    }
    // a wrong parameter of the plugin is a study-file error naming the feature's field
    let bad = root.join("bad.toml");
    std::fs::write(&bad, STUDY.replace("[1.0, 0.5]", "[1.0, 0.5, 2.0]")).unwrap();
    let err = moirl::cli::run_args([
        "moirl",
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&bad),
        "--out",
        s(&root.join("bad-run")),
        "--quiet",
    ])
    .unwrap_err()
    .to_string();
    assert!(err.contains("bad.toml") && err.contains("gains"), "{err}");
    // the shipped binary does not link the plugin: the study names an unknown feature
    let shipped = std::process::Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args([
            "learn",
            "--dataset",
            s(&data),
            "--protocol",
            "sipi",
            "--study",
            s(&study),
            "--out",
            s(&root.join("shipped")),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(!shipped.status.success());
    let err = String::from_utf8_lossy(&shipped.stderr);
    assert!(
        err.contains("weighted_joint_velocity") && err.contains("features[0]"),
        "{err}"
    );
    std::fs::remove_dir_all(&root).ok();
}
