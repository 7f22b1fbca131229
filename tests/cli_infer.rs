//! `moirl infer` through the binary on a tiny simulated dataset with its true profile: the
//! columns of intent.csv, one row per trial × fraction × method, the DOC-based estimate near
//! the truth; bad fractions, unknown methods and a foreign output folder refused.

use std::path::{Path, PathBuf};

mod common;
use common::moirl;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-infer-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A joint-angle dataset of `subjects` subjects × 1 posture × 3 trials (seed 5) simulated into
/// `temp(name)`, with its truth.
fn simulated(name: &str, subjects: usize) -> PathBuf {
    let data = temp(name);
    let subjects = subjects.to_string();
    let out = moirl(&[
        "simulate",
        "--out",
        s(&data),
        "--subjects",
        &subjects,
        "--postures",
        "1",
        "--trials",
        "3",
        "--seed",
        "5",
        "--format",
        "joints",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    data
}

#[test]
fn infer_scores_three_methods_and_refuses_bad_input() {
    let data = simulated("data", 1);
    let profile = data.join("truth/profile.json");
    let dir = temp("out");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "infer",
            "--dataset",
            s(&data),
            "--weights",
            s(&profile),
            "--rest",
            "--out",
            s(&dir),
        ]
        .iter()
        .map(|x| x.to_string())
        .collect();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        moirl(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let out = run(&["--fractions", "0.5"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("intent.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "subject,posture,trial,fraction,method,target_est,target_true,target_error,end_time_est_s,end_time_true_s,remainder_rmse_deg,latency_ms,status"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 3 trials × 6 methods (the DOC fit with and without the prior, the prior's mean, the
    // three baselines)
    assert_eq!(rows.len(), 3 * 6);
    let methods: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[4]).collect();
    assert_eq!(
        methods.into_iter().collect::<Vec<_>>(),
        [
            "min_jerk",
            "moirl",
            "moirl_prior",
            "prior_mean",
            "promp",
            "promp_all"
        ]
    );
    for r in &rows {
        let err: f64 = r[7]
            .parse()
            .unwrap_or_else(|_| panic!("no estimate: {r:?}"));
        if r[4].starts_with("moirl") {
            assert!(err < 0.02, "{r:?}");
        }
        // the prior's mean has no completion to score
        assert_eq!(r[10].is_empty(), r[4] == "prior_mean", "{r:?}");
    }
    for f in ["intent_error", "intent_S01_P1_1"] {
        for ext in ["png", "svg"] {
            let path = dir.join("figures").join(format!("{f}.{ext}"));
            assert!(path.is_file(), "{} missing", path.display());
        }
    }
    assert!(std::fs::read_to_string(dir.join("intent.md"))
        .unwrap()
        .contains("| moirl | 0.5 |"));
    // the DOC methods' completion starts at the last observed sample (--completion replan, the
    // default); the fitted reach from the onset (--completion fit) passes near it, not through it
    let demos = moirl::data::Dataset::load(&data)
        .unwrap()
        .demonstrations()
        .unwrap();
    let gap_at_cut = |method: &str| -> f64 {
        let text = std::fs::read_to_string(dir.join("completions.csv")).unwrap();
        let mut worst = 0.0f64;
        for line in text.lines().skip(1) {
            let c: Vec<&str> = line.split(',').collect();
            let (observed, knot): (usize, usize) = (c[5].parse().unwrap(), c[6].parse().unwrap());
            if c[4] != method || knot + 1 != observed {
                continue;
            }
            let d = demos
                .iter()
                .find(|d| d.subject == c[0] && d.posture == c[1] && d.trial.to_string() == c[2])
                .unwrap();
            for (j, x) in c[8..].iter().enumerate() {
                worst = worst.max((x.parse::<f64>().unwrap() - d.q[knot][j]).abs());
            }
        }
        worst
    };
    for m in ["moirl", "moirl_prior"] {
        // written with 6 decimals
        assert!(gap_at_cut(m) < 1e-6, "{m}: {}", gap_at_cut(m));
    }
    let out = run(&[
        "--fractions",
        "0.5",
        "--completion",
        "fit",
        "--methods",
        "moirl",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(gap_at_cut("moirl") > 1e-4, "{}", gap_at_cut("moirl"));
    for (extra, want) in [
        (&["--fractions", "1.2"][..], "not in (0, 1)"),
        (&["--methods", "oracle"][..], "not one of"),
        (&["--completion", "sideways"][..], "expected replan or fit"),
        (&["--correlation-time=-1"][..], "not a non-negative time"),
    ] {
        let out = run(extra);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{err}");
    }
    // a foreign, non-empty output folder is refused
    let foreign = temp("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let out = moirl(&[
        "infer",
        "--dataset",
        s(&data),
        "--weights",
        s(&profile),
        "--out",
        s(&foreign),
    ]);
    assert!(!out.status.success());
    assert_eq!(
        std::fs::read_to_string(foreign.join("notes.txt")).unwrap(),
        "mine"
    );
}

/// `--calibration end_posture` scales the subject's arm to its training trials: on a dataset
/// whose manifest understates every segment by 5 %, the prior's mean end point (forward
/// kinematics of the training trials' last samples) is on the bar with it and about 3 cm short
/// of it with `--calibration off` — the default, as the calibration reads the training trials'
/// targets, here the inferred trial's own.
#[test]
fn infer_calibrates_the_arm_from_the_training_trials() {
    let data = simulated("short-arm", 1);
    let manifest = data.join("manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let shorter: Vec<String> = text
        .lines()
        .map(|l| match l.split_once(" = ") {
            Some((key @ ("upper_arm" | "forearm" | "hand"), v)) => {
                format!("{key} = {}", 0.95 * v.parse::<f64>().unwrap())
            }
            _ => l.to_string(),
        })
        .collect();
    assert_eq!(
        shorter
            .iter()
            .zip(text.lines())
            .filter(|(a, b)| a != b)
            .count(),
        3,
        "three lengths scaled"
    );
    std::fs::write(&manifest, shorter.join("\n")).unwrap();
    let profile = data.join("truth/profile.json");
    let error = |calibration: &str| -> Vec<f64> {
        let dir = temp(&format!("short-arm-{calibration}"));
        let mut args = vec![
            "infer",
            "--dataset",
            s(&data),
            "--weights",
            s(&profile),
            "--rest",
            "--out",
            s(&dir),
            "--methods",
            "prior_mean",
            "--fractions",
            "0.5",
        ];
        if !calibration.is_empty() {
            args.extend(["--calibration", calibration]);
        }
        let out = moirl(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let csv = std::fs::read_to_string(dir.join("intent.csv")).unwrap();
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').nth(7).unwrap().parse().unwrap())
            .collect()
    };
    let (on, off) = (error("end_posture"), error("off"));
    // observed: 2e-6–1e-5 m calibrated, 3.3–3.5 cm off
    eprintln!("prior_mean target error (m): calibrated {on:?}, off {off:?}");
    assert_eq!(on.len(), 3);
    assert!(on.iter().all(|e| e.abs() < 0.003), "{on:?}");
    assert!(off.iter().all(|e| e.abs() > 0.015), "{off:?}");
    assert_eq!(error(""), off, "off by default");
    let dir = temp("short-arm-bad");
    let out = moirl(&[
        "infer",
        "--dataset",
        s(&data),
        "--weights",
        s(&profile),
        "--out",
        s(&dir),
        "--calibration",
        "tape",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--calibration") && err.contains("tape"),
        "{err}"
    );
}

/// What a review of `moirl infer` found, each refused or mended:
/// - a trial's own manifest target is what its estimate is scored against (it was the subject's);
/// - a weights file is read by feature name (its columns reversed give the same estimates; a
///   missing column is an error naming the file);
/// - `--fractions` given twice and `--protocol oracle` (no training trials) are refused;
/// - with `--run`, the DOC the run learned with is used (its `--rest`; `--rest` on a run learned
///   without it is an error);
/// - a second inference into the same folder removes the first one's figures.
#[test]
fn infer_scores_own_targets_reads_weights_by_name_and_follows_the_run() {
    let data = simulated("review", 2);
    // S01's subject target moved 10 cm, its trials given the true bar as their own target
    let manifest = data.join("manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let bar: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("target = "))
        .unwrap()
        .parse()
        .unwrap();
    let mut edited = Vec::new();
    let mut subject = String::new();
    let mut first_target = true;
    for l in text.lines() {
        if let Some(v) = l.strip_prefix("subject = ") {
            subject = v.to_string();
        }
        if l.starts_with("target = ") && first_target {
            first_target = false;
            edited.push(format!("target = {}", bar - 0.1));
            continue;
        }
        edited.push(l.to_string());
        if l == "kind = \"joints\"" && subject == "\"S01\"" {
            edited.push(format!("target = {bar}"));
        }
    }
    std::fs::write(&manifest, edited.join("\n")).unwrap();
    let profile = data.join("truth/profile.json");
    let infer = |dir: &Path, extra: &[&str]| {
        let mut a = vec!["infer", "--dataset", s(&data), "--out", s(dir)];
        a.extend_from_slice(extra);
        moirl(&a)
    };
    let dir = temp("review-out");
    let base = [
        "--weights",
        s(&profile),
        "--rest",
        "--methods",
        "prior_mean",
        "--fractions",
        "0.5",
    ];
    let out = infer(&dir, &base);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let column = |dir: &Path, name: &str| -> Vec<(String, f64)> {
        let csv = std::fs::read_to_string(dir.join("intent.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let at = header.iter().position(|h| *h == name).unwrap();
        lines
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                (c[0].to_string(), c[at].parse().unwrap_or(f64::NAN))
            })
            .collect()
    };
    for (subject, target) in column(&dir, "target_true") {
        if subject == "S01" {
            assert!(
                (target - bar).abs() < 1e-6,
                "{subject}: {target} against the bar {bar}"
            );
        }
    }
    assert!(dir.join("figures/intent_S01_P1_1.svg").is_file());
    // the same profile with its columns reversed: the same estimates
    let raw: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&profile).unwrap()).unwrap();
    let mut features: Vec<serde_json::Value> = raw["features"].as_array().unwrap().clone();
    features.reverse();
    let windows: Vec<serde_json::Value> = raw["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            let mut w = w.as_array().unwrap().clone();
            w.reverse();
            serde_json::Value::Array(w)
        })
        .collect();
    let reversed = data.join("reversed.json");
    std::fs::write(
        &reversed,
        serde_json::json!({"features": features, "windows": windows}).to_string(),
    )
    .unwrap();
    let dir2 = temp("review-reversed");
    let mut args = base.to_vec();
    args[1] = s(&reversed);
    args[4] = "moirl";
    let mut first = base.to_vec();
    first[4] = "moirl";
    let a = infer(&dir2, &first);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let estimates = column(&dir2, "target_est");
    let b = infer(&dir2, &args);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    assert_eq!(column(&dir2, "target_est"), estimates);
    // a weights file without one of the features: an error naming the file
    let partial = data.join("partial.json");
    std::fs::write(
        &partial,
        serde_json::json!({"features": ["energy"], "windows": [[1.0]]}).to_string(),
    )
    .unwrap();
    let mut args = base.to_vec();
    args[1] = s(&partial);
    let out = infer(&temp("review-partial"), &args);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("partial.json") && err.contains("no column 'hand_velocity'"),
        "{err}"
    );
    for (extra, want) in [
        (&["--fractions", "0.5,0.5"][..], "0.5 is given twice"),
        (&["--protocol", "oracle"][..], "'oracle' is not one of"),
    ] {
        let mut args = base.to_vec();
        args.retain(|a| *a != "--fractions" && *a != "0.5");
        args.extend_from_slice(extra);
        let out = infer(&temp("review-refused"), &args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{err}");
    }
    // a second inference into the folder, drawing no trial: the first one's figure is gone
    let mut args = base.to_vec();
    args.extend_from_slice(&["--figure-trials", "0"]);
    let out = infer(&dir, &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!dir.join("figures/intent_S01_P1_1.svg").exists());
    // a run learned with --rest is inferred with it
    let run = temp("review-run");
    let out = moirl(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--rest",
        "--out",
        s(&run),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let with_run = [
        "--run",
        s(&run),
        "--methods",
        "prior_mean",
        "--fractions",
        "0.5",
    ];
    let out = infer(&temp("review-run-infer"), &with_run);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("learned with --rest: inferring with v_T = 0"),
        "{err}"
    );
    let md = std::fs::read_to_string(temp_keep("review-run-infer").join("intent.md")).unwrap();
    assert!(md.contains(", rest at T"), "{md}");
    // the same run as if learned without --rest: --rest is refused
    let run_json = run.join("run.json");
    let text = std::fs::read_to_string(&run_json).unwrap();
    assert!(text.contains("\"rest\":true"), "{text}");
    std::fs::write(&run_json, text.replace("\"rest\":true", "\"rest\":false")).unwrap();
    let mut args = with_run.to_vec();
    args.push("--rest");
    let out = infer(&temp("review-run-rest"), &args);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--rest: the run") && err.contains("learned without --rest"),
        "{err}"
    );
}

/// The temporary folder `temp(name)` names, without removing it.
fn temp_keep(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("moirl-infer-{}-{name}", std::process::id()))
}
