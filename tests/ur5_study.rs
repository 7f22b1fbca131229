//! An end-to-end robot study: the UR5 (6 joints), 3-D point targets of its `tool0` frame, a
//! dataset made here from a known two-window schedule (joint CSV `time,q1…q6,v1…v6`, trials cut
//! at movement onset and offset: `[pipeline] segment = false`, per-trial `target = [x, y, z]`),
//! learned back with `moirl learn --protocol sipi --study examples/ur5_reach/study.toml`; the
//! dataset's true profile gives the oracle, and the held-out RMSE of the learned cost must stay
//! within 1.3× the oracle's.

use moirl::cost::WeightSchedule;
use moirl::data::{write_joint_csv, JointSamples, Manifest, SubjectEntry, TrialEntry, TrialKind};
use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus, TargetValue};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// (start posture, rad; tool0 target, m) of each condition.
const CONDITIONS: [([f64; 6], [f64; 3]); 3] = [
    ([0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.35, 0.25, 0.35]),
    ([0.5, -1.0, 1.2, -1.6, -1.57, 0.0], [0.30, 0.35, 0.45]),
    ([-0.4, -1.4, 1.6, -1.8, -1.57, 0.3], [0.40, 0.00, 0.50]),
];

/// The true schedule (columns: the study file's features).
fn truth() -> WeightSchedule {
    WeightSchedule {
        features: vec![
            "joint_acceleration".into(),
            "torque".into(),
            "hand_velocity".into(),
        ],
        windows: vec![vec![1.0, 2e-3, 0.2], vec![0.1, 2e-3, 2.0]],
    }
}

/// One reach of the true DOC: `horizon` knots of 0.02 s from `q0` to `target`, at rest.
fn true_reach(q0: &[f64; 6], target: &[f64; 3], horizon: usize) -> OcpProblem {
    let w = truth();
    let rows: Vec<String> = w.windows.iter().map(|r| format!("{r:?}")).collect();
    let text = format!(
        "robot = \"robots/ur5_robot.urdf\"\nframe = \"tool0\"\ndt = 0.02\nhorizon = {horizon}\nq0 = {q0:?}\n\
         [target]\naxes = [\"x\", \"y\", \"z\"]\nvalue = {target:?}\nrest = true\n\
         [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
         [[features]]\ntype = \"hand_velocity\"\nframe = \"tool0\"\n\
         [weights]\nwindows = [{}]\n",
        rows.join(", ")
    );
    OcpProblem::from_toml_str(&text, "true reach", &root()).unwrap()
}

/// A small normal deviate stream (xorshift + Box–Muller), seeded.
struct Noise(u64);
impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// The dataset: one robot "subject", 3 conditions × 2 trials (horizons 25 and 30 knots),
/// 0.1° white noise on the angles (velocities as solved, with noise of 0.1°/dt·0.1).
fn make_dataset(dir: &Path) {
    std::fs::create_dir_all(dir.join("R1")).unwrap();
    let solver = solver_by_name("sqp").unwrap();
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    let sd = 0.1f64.to_radians();
    let mut manifest: Manifest = toml::from_str(
        "[pipeline]\ndt = 0.02\nfilter_order = 0\nsegment = false\nonset_speed = \"joint\"\n",
    )
    .unwrap();
    // a URDF study's subject needs only its id (every trial has its own target)
    manifest.subjects.push(SubjectEntry {
        id: "R1".into(),
        sex: None,
        body_mass: None,
        upper_arm: None,
        forearm: None,
        hand: None,
        target: None,
    });
    for (c, (q0, target)) in CONDITIONS.iter().enumerate() {
        for (trial, horizon) in [(1u32, 25usize), (2, 30)] {
            let p = true_reach(q0, target, horizon);
            let sol = solver.solve(&p, None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged, "true reach {c} {trial}");
            let xs = &sol.trajectory.xs;
            let samples = JointSamples {
                time: (0..xs.len()).map(|k| k as f64 * 0.02).collect(),
                q: xs
                    .iter()
                    .enumerate()
                    .map(|(k, x)| {
                        (0..6)
                            .map(|j| x[j] + if k == 0 { 0.0 } else { sd * noise.normal() })
                            .collect()
                    })
                    .collect(),
                v: Some(
                    xs.iter()
                        .map(|x| {
                            (6..12)
                                .map(|j| x[j] + 0.1 * sd / 0.02 * noise.normal())
                                .collect()
                        })
                        .collect(),
                ),
            };
            let file = format!("R1/C{}_{trial:02}.csv", c + 1);
            write_joint_csv(&dir.join(&file), &samples).unwrap();
            manifest.trials.push(TrialEntry {
                subject: "R1".into(),
                posture: format!("C{}", c + 1),
                trial,
                file,
                kind: TrialKind::Joints,
                target: Some(TargetValue::Vector(target.to_vec())),
            });
        }
    }
    manifest.save(dir).unwrap();
    std::fs::create_dir_all(dir.join("truth")).unwrap();
    std::fs::write(
        dir.join("truth/profile.json"),
        serde_json::to_string_pretty(&truth()).unwrap(),
    )
    .unwrap();
}

#[test]
fn ur5_reaches_are_learned_back_with_sipi() {
    let tmp = std::env::temp_dir().join(format!("moirl-ur5-study-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let data = tmp.join("data");
    make_dataset(&data);
    let run = tmp.join("run");
    let study = root().join("examples/ur5_reach/study.toml");
    // `validate --study`: the id-only subjects load for the URDF study and its checks pass;
    // without the study (the human arm) the same manifest is refused, naming what is missing
    let validate = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_moirl"))
            .args(["validate", s(&data)])
            .args(extra)
            .output()
            .unwrap()
    };
    let ok = validate(&["--study", s(&study)]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("the trials fit its model and task"));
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
    std::fs::remove_dir_all(&tmp).ok();
}
