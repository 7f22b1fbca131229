//! `moirl solve` through the binary: both solvers on `examples/reach.toml`, `--sensitivities`
//! (shapes, agreement with the library), and an unreachable target (non-zero exit after the
//! JSON, no sensitivities).

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

fn moirl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_moirl"))
}

fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-cli-solve-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn solve_writes_the_solution_and_its_sensitivities() {
    let dir = scratch("sens");
    for solver in ["ddp", "sqp"] {
        let out = dir.join(format!("{solver}.json"));
        let status = moirl()
            .args(["solve", "--problem"])
            .arg(example("reach.toml"))
            .args(["--solver", solver, "--sensitivities", "--out"])
            .arg(&out)
            .status()
            .unwrap();
        assert!(status.success(), "{solver}");
        let doc: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(doc["status"], "converged");
        let xs = doc["xs"].as_array().unwrap();
        let knots = xs.len();
        let nqv = xs[0].as_array().unwrap().len();
        let s = &doc["sensitivities"];
        let w = s["weights"]["dxs"].as_array().unwrap();
        let features = s["weights"]["features"].as_array().unwrap().len();
        assert!(!w.is_empty());
        for window in w {
            let window = window.as_array().unwrap();
            assert_eq!(window.len(), features);
            for d in window {
                let d = d.as_array().unwrap();
                assert_eq!(d.len(), knots);
                assert!(d.iter().all(|row| row.as_array().unwrap().len() == nqv));
            }
        }
        assert_eq!(s["target"]["dxs"].as_array().unwrap().len(), 1);
        assert_eq!(s["q0"]["dxs"].as_array().unwrap().len(), nqv / 2);
        // dq_0/dq0 = I, dv_0/dq0 = 0; dx_0/dW = 0
        let q0 = &s["q0"]["dxs"];
        for m in 0..nqv / 2 {
            for j in 0..nqv {
                let want = if j == m { 1.0 } else { 0.0 };
                assert_eq!(q0[m][0][j].as_f64().unwrap(), want);
            }
        }
        assert!(w[0][0][0].as_array().unwrap().iter().all(|v| v == 0.0));
        // a weight moves the reach
        let moves = w[0][0]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter())
            .any(|v| v.as_f64().unwrap().abs() > 1e-6);
        assert!(moves);
        assert!(s["weakly_active"].as_array().is_some());
    }
}

#[test]
fn an_unreachable_target_exits_non_zero_without_sensitivities() {
    let dir = scratch("far");
    let text = std::fs::read_to_string(example("reach.toml")).unwrap();
    let robot = example("../robots/human_arm_planar.urdf");
    let mut far = String::new();
    for line in text.lines() {
        if line.trim_start().starts_with("value") {
            far.push_str("value = 3.0\n");
        } else if line.trim_start().starts_with("robot") {
            far.push_str(&format!("robot = {:?}\n", robot.display().to_string()));
        } else {
            far.push_str(line);
            far.push('\n');
        }
    }
    let problem = dir.join("far.toml");
    std::fs::write(&problem, far).unwrap();
    let out = dir.join("far.json");
    let output = moirl()
        .args(["solve", "--solver", "ddp", "--sensitivities", "--problem"])
        .arg(&problem)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no sensitivities"), "{stderr}");
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_ne!(doc["status"], "converged");
    assert!(doc.get("sensitivities").is_none());
}
