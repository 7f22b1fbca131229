//! An end-to-end robot study from the command line: the UR5 (6 joints), 3-D point targets of
//! its `tool0` frame, `moirl simulate --study examples/ur5_reach/study.toml` (the study's
//! `[simulate]` table: three conditions, two trials each, a known two-window schedule; joint CSV
//! `time,q1…q6,v1…v6`, trials that are the movement, `[pipeline] segment = false`, per-trial
//! `target = [x, y, z]`), learned back with `moirl learn --protocol sipi --rest --study …`; the
//! dataset's true profile gives the oracle, and the held-out RMSE of the learned cost must stay
//! within 1.3× the oracle's; `moirl evaluate --weights truth/profile.json` predicts as the
//! run's oracle does.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn moirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn ur5_reaches_are_learned_back_with_sipi() {
    let tmp = std::env::temp_dir().join(format!("moirl-ur5-study-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let data = tmp.join("data");
    let run = tmp.join("run");
    let study = root().join("examples/ur5_reach/study.toml");
    ok(moirl(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&data),
        "--quiet",
    ]));
    let manifest = std::fs::read_to_string(data.join("manifest.toml")).unwrap();
    assert_eq!(manifest.matches("[[trials]]").count(), 6, "{manifest}");
    assert!(manifest.contains("segment = false"), "{manifest}");
    assert!(
        manifest.contains("target = [0.35, 0.25, 0.35]"),
        "{manifest}"
    );
    let header = std::fs::read_to_string(data.join("R1/C2_01.csv")).unwrap();
    assert!(
        header.starts_with("time,q1,q2,q3,q4,q5,q6,v1,v2,v3,v4,v5,v6"),
        "{}",
        &header[..80]
    );
    let profile = std::fs::read_to_string(data.join("truth/profile.json")).unwrap();
    assert!(profile.contains("hand_velocity"), "{profile}");
    // `validate --study`: the id-only subjects load for the URDF study and its checks pass;
    // without the study (the human arm) the same manifest is refused, naming what is missing
    let validate = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_moirl"))
            .args(["validate", s(&data)])
            .args(extra)
            .output()
            .unwrap()
    };
    let valid = ok(validate(&["--study", s(&study)]));
    assert!(String::from_utf8_lossy(&valid.stdout).contains("the trials fit its model and task"));
    let refused = validate(&[]);
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && e.contains("missing") && e.contains("human-arm"),
        "{e}"
    );
    let start = std::time::Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args([
            "learn",
            "--dataset",
            s(&data),
            "--protocol",
            "sipi",
            "--rest",
            "--study",
            s(&study),
            "--out",
            s(&run),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let wall = start.elapsed().as_secs_f64();
    // rmse.csv has q1 and q2; every joint's RMSE is in the case files
    let csv = std::fs::read_to_string(run.join("rmse.csv")).unwrap();
    assert_eq!(
        csv.lines().filter(|l| l.starts_with("sipi,")).count(),
        6,
        "{csv}"
    );
    let case = |id: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(run.join(format!("cases/{id}.json"))).unwrap(),
        )
        .unwrap()
    };
    let held_out_mean = |c: &serde_json::Value| {
        let rows: Vec<f64> = c["errors"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["held_out"] == true)
            .map(|e| {
                let all = e["rmse_joints_deg"].as_array().unwrap();
                assert_eq!(all.len(), 6);
                all.iter().map(|v| v.as_f64().unwrap()).sum::<f64>() / 6.0
            })
            .collect();
        rows.iter().sum::<f64>() / rows.len() as f64
    };
    let sipi = case("sipi");
    let oracle = case("oracle");
    let (learned, truth_rmse) = (held_out_mean(&sipi), held_out_mean(&oracle));
    println!(
        "UR5 SIPI: held-out RMSE {learned:.3}° against the oracle's {truth_rmse:.3}° ({:.2}×), {} OCP solves, fit {:.1} s, command {wall:.1} s",
        learned / truth_rmse,
        sipi["outcome"]["ocp_solves"],
        sipi["outcome"]["time_s"].as_f64().unwrap()
    );
    assert!(
        learned <= 1.3 * truth_rmse,
        "{learned} vs oracle {truth_rmse}"
    );
    let summary = std::fs::read_to_string(run.join("summary.md")).unwrap();
    assert!(summary.contains("oracle"), "{summary}");
    // the run's page draws the UR5 in 3-D, from the base to tool0, at its 3-D targets
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    let start = r#"<script type="application/json" id="moirl-data">"#;
    let a = html.find(start).unwrap() + start.len();
    let page: serde_json::Value =
        serde_json::from_str(&html[a..a + html[a..].find("</script>").unwrap()]).unwrap();
    assert_eq!(page["dims"], 3);
    assert_eq!(page["target_axes"], serde_json::json!([0, 1, 2]));
    let sk = &page["skeletons"][0];
    let names = sk["names"].as_array().unwrap();
    assert_eq!(names.len(), 8, "six joints, the tool, the base: {names:?}");
    let trial = &page["trials"][0];
    let knots = trial["knots"].as_u64().unwrap() as usize;
    assert_eq!(
        trial["recorded"]["p"].as_array().unwrap().len(),
        knots * 8 * 3
    );
    assert_eq!(trial["recorded"]["q"].as_array().unwrap().len(), knots * 6);
    // `evaluate --weights` the true schedule predicts every trial as the run's oracle does
    let eval = tmp.join("oracle");
    ok(moirl(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&data.join("truth/profile.json")),
        "--study",
        s(&study),
        "--out",
        s(&eval),
        "--quiet",
    ]));
    let rows = |csv: &str, protocol: &str| -> Vec<(String, f64, f64)> {
        csv.lines()
            .filter(|l| l.starts_with(protocol))
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (
                    format!("{}/{}", f[2], f[3]),
                    f[5].parse().unwrap(),
                    f[6].parse().unwrap(),
                )
            })
            .collect()
    };
    let evaluated = rows(
        &std::fs::read_to_string(eval.join("rmse.csv")).unwrap(),
        "fixed,",
    );
    let oracle_rows = rows(&csv, "oracle,");
    assert_eq!(evaluated.len(), 6);
    for (e, o) in evaluated.iter().zip(&oracle_rows) {
        assert_eq!(e.0, o.0);
        assert!(
            (e.1 - o.1).abs() < 1e-9 && (e.2 - o.2).abs() < 1e-9,
            "{e:?} vs {o:?}"
        );
    }
    std::fs::remove_dir_all(&tmp).ok();
}
