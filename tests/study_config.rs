//! The study file (`study.toml`, `moirl::study::StudyConfig`): the defaults are the reaching
//! study; every mistake (unknown key, axis, feature, frame, model, solver, algorithm, wrong
//! value) is an error naming the file and the key, never a panic.

use moirl::study::{StudyConfig, StudyModel, StudyTask};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn parse(text: &str) -> Result<StudyConfig, String> {
    StudyConfig::from_toml_str(text, "study.toml", &root())
}

#[test]
fn no_study_file_is_the_reaching_study() {
    let d = StudyConfig::load(None).unwrap();
    assert_eq!(d, StudyConfig::default());
    assert!(d.task.is_default());
    assert_eq!(d.task.frame, "hand");
    assert_eq!(d.task.axes, vec![0]);
    assert_eq!(
        d.task.feature_names(),
        moirl::cost::FeatureSet::reaching_study().names()
    );
    // an empty file is the defaults too
    assert_eq!(parse("").unwrap(), StudyConfig::default());
    // the calibration key, and the defaults the commands take from it
    use moirl::study::Calibration;
    assert_eq!(d.calibration, None);
    let off = parse("[model]\ncalibration = \"off\"").unwrap();
    assert_eq!(off.calibration, Some(Calibration::Off));
    assert_eq!(
        parse("[model]\ncalibration = \"end_posture\"")
            .unwrap()
            .calibration,
        Some(Calibration::EndPosture)
    );
}

#[test]
fn a_full_study_file_reads_every_key() {
    let c = parse(
        r#"
[model]
urdf = "robots/ur5_robot.urdf"
frame = "tool0"
[task]
axes = ["x", "y", "z"]
rest = true
[[features]]
type = "energy"
epsilon = 1e-4
[[features]]
type = "hand_velocity"
frame = "tool0"
[[features]]
type = "torque"
[weights]
n_windows = 4
[solver]
name = "sqp"
[algorithm]
name = "moirl"
variant = "literal"
smoothness = 0.5
all_samples = true
"#,
    )
    .unwrap();
    assert!(matches!(&c.task.model, StudyModel::Urdf { path, digest }
        if path.ends_with("ur5_robot.urdf") && digest.len() == 16));
    assert_eq!(c.task.frame, "tool0");
    assert_eq!(c.task.axes, vec![0, 1, 2]);
    assert!(c.rest);
    assert_eq!(
        c.task.feature_names(),
        vec!["energy", "hand_velocity", "torque"]
    );
    // the feature's parameter is kept
    assert_eq!(c.task.features[0]["epsilon"], 1e-4);
    assert_eq!(c.n_windows, Some(4));
    assert_eq!(c.solver.as_deref(), Some("sqp"));
    assert_eq!(c.algorithm.variant.as_deref(), Some("literal"));
    assert_eq!(c.algorithm.smoothness, Some(0.5));
    assert_eq!(c.algorithm.all_samples, Some(true));
    // the task round-trips through run.json
    let json = serde_json::to_string(&c.task).unwrap();
    let back: StudyTask = serde_json::from_str(&json).unwrap();
    assert_eq!(back, c.task);
    assert!(!back.is_default());
}

#[test]
fn every_mistake_names_the_file_and_key() {
    let cases: &[(&str, &[&str])] = &[
        ("[model]\nurfd = \"a.urdf\"", &["study.toml", "urfd"]),
        ("[tsak]\naxes = [\"x\"]", &["study.toml", "tsak"]),
        ("[task]\naxes = [\"w\"]", &["task.axes", "'w'"]),
        ("[task]\naxes = []", &["task.axes", "no axis"]),
        ("[task]\naxes = [\"x\", \"x\"]", &["task.axes", "twice"]),
        ("[task]\naxes = \"x\"", &["study.toml", "axes"]),
        ("[task]\nrest = 1", &["study.toml", "rest"]),
        (
            "[model]\nframe = \"thumb\"",
            &["model.frame", "thumb", "hand"],
        ),
        ("[model]\nframe = \"\"", &["model.frame", "empty"]),
        (
            "[model]\nurdf = \"robots/nope.urdf\"",
            &["model.urdf", "nope.urdf", "relative to the study file"],
        ),
        (
            "[model]\nurdf = \"robots/ur5_robot.urdf\"\nhuman_arm = true",
            &["model.urdf", "not both"],
        ),
        ("[model]\nhuman_arm = false", &["model.human_arm"]),
        (
            "[model]\ncalibration = \"tape\"",
            &["study.toml", "model.calibration", "tape", "end_posture"],
        ),
        (
            "[model]\nurdf = \"robots/ur5_robot.urdf\"\nframe = \"tool0\"\ncalibration = \"end_posture\"",
            &["model.calibration", "URDF"],
        ),
        (
            "[model]\nurdf = \"robots/ur5_robot.urdf\"",
            &["model.frame", "hand", "tool0"],
        ),
        (
            "[[features]]\ntype = \"jerk\"",
            &["study.toml", "features[0]", "jerk"],
        ),
        (
            "[[features]]\ntype = \"energy\"\nepsilon = \"small\"",
            &["study.toml", "features[0]"],
        ),
        (
            "[[features]]\ntype = \"torque\"\n[[features]]\ntype = \"torque\"",
            &["features[1]", "twice"],
        ),
        (
            "[[features]]\ntype = \"hand_velocity\"\nframe = \"tool0\"",
            &["study.toml", "features", "tool0"],
        ),
        ("features = []", &["features", "no feature"]),
        ("[weights]\nn_windows = 0", &["weights.n_windows"]),
        ("[weights]\nn_windows = -2", &["study.toml", "n_windows"]),
        ("[weights]\nwindows = 3", &["study.toml", "windows"]),
        (
            "[solver]\nname = \"ipopt\"",
            &["solver.name", "ipopt", "ddp"],
        ),
        (
            "[solver]\nname = \"ddp\"\nmax_iterations = 0",
            &["solver.max_iterations", "at least 1"],
        ),
        (
            "[solver]\nname = \"ddp\"\nmax_iterations = \"many\"",
            &["solver.max_iterations", "ddp"],
        ),
        (
            "[solver]\nname = \"ddp\"\nqp_tolerance = 1e-6",
            &["solver.qp_tolerance", "unknown field", "ddp"],
        ),
        (
            "[solver]\nname = \"sqp\"\narmijo = 2.0",
            &["solver.armijo", "between 0 and 1"],
        ),
        (
            "[solver]\nname = \"sqp\"\nqp_tolerance = 1e-2",
            &["solver.qp_tolerance", "qp_tolerance_loose"],
        ),
        (
            "[solver]\nname = \"ddp\"\nregularization_min = 1e-3",
            &["solver.regularization_initial", "regularization_min"],
        ),
        (
            "[solver]\nname = \"ddp\"\nstationarity_tolerance = -1e-8",
            &["solver.stationarity_tolerance", "> 0"],
        ),
        ("[solver]\nmax_iterations = 3", &["solver.name", "missing"]),
        ("[solver]\nname = 3", &["solver.name"]),
        ("[algorithm]\nname = \"ppo\"", &["algorithm.name", "ppo"]),
        (
            "[algorithm]\nname = \"bilevel\"\nvariant = \"robust\"",
            &["algorithm.variant", "MO-IRL"],
        ),
        (
            "[algorithm]\nvariant = \"sloppy\"",
            &["algorithm.variant", "sloppy"],
        ),
        ("[algorithm]\nsmoothness = -1.0", &["algorithm.smoothness"]),
        ("[algorithm]\nsmoothness = nan", &["algorithm.smoothness"]),
        (
            "[algorithm]\nname = \"moirl\"\n[algorithm.gradient]\nlength_scale = 0.2",
            &["algorithm.gradient", "gradient IRL"],
        ),
        (
            "[algorithm.gradient]\nlenght_scale = 0.2",
            &["algorithm.gradient", "lenght_scale"],
        ),
        (
            "[algorithm.gradient]\nvelocity_weight = { duration = -0.3 }",
            &["algorithm.gradient.velocity_weight"],
        ),
        (
            "[algorithm.gradient]\nvelocity_weight = { speed = 0.3 }",
            &["algorithm.gradient.velocity_weight", "speed"],
        ),
        (
            "[algorithm.gradient]\nmax_iterations = 0",
            &["algorithm.gradient.max_iterations", "at least 1"],
        ),
        (
            "[algorithm.gradient]\nshrinkage = { validated = [0.1, -1.0] }",
            &["algorithm.gradient.shrinkage"],
        ),
        // settings of another algorithm than the named one
        (
            "[algorithm]\nname = \"gradient\"\nall_samples = true",
            &["algorithm.all_samples", "MO-IRL"],
        ),
        (
            "[algorithm]\nname = \"bilevel\"\nsmoothness = 0.5",
            &["algorithm.smoothness", "gradient IRL"],
        ),
        // the sensitivity settings of gradient IRL are checked
        (
            "[algorithm.gradient]\nsensitivity = { stationarity_tolerance = -1.0 }",
            &["algorithm.gradient", "sensitivity.stationarity_tolerance"],
        ),
        (
            "[algorithm.gradient]\nsensitivity = { hessian_step = 0.0 }",
            &["algorithm.gradient", "sensitivity.hessian_step"],
        ),
        (
            "[algorithm.gradient]\nsensitivity = { pivot_tolerance = nan }",
            &["algorithm.gradient", "sensitivity.pivot_tolerance"],
        ),
        // a misspelt key inside the K-fold selection
        (
            "[algorithm.gradient]\nselection = { k_fold = { folds = 3, one_standard_eror = true } }",
            &["algorithm.gradient", "one_standard_eror"],
        ),
        // a non-finite feature parameter: the feature's own check, with its index
        (
            "[[features]]\ntype = \"torque\"\n[[features]]\ntype = \"energy\"\nepsilon = nan",
            &["features", "epsilon", "NaN"],
        ),
        (
            "[[features]]\ntype = \"energy\"\nepsilon = inf",
            &["features", "epsilon", "inf"],
        ),
        ("[simulate]\nseed = 1", &["study.toml", "simulate"]),
        ("not toml at all", &["study.toml"]),
    ];
    for (text, needles) in cases {
        let err = parse(text).expect_err(text);
        assert!(err.starts_with("study.toml"), "{text}: {err}");
        for n in *needles {
            assert!(err.contains(n), "{text}: '{n}' not in: {err}");
        }
    }
}

#[test]
fn a_study_file_on_disk_resolves_its_urdf_beside_it() {
    let dir = std::env::temp_dir().join(format!("moirl-study-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(root().join("robots/ur5_robot.urdf"), dir.join("ur5.urdf")).unwrap();
    let file = dir.join("study.toml");
    std::fs::write(
        &file,
        "[model]\nurdf = \"ur5.urdf\"\nframe = \"tool0\"\n[task]\naxes = [\"x\", \"z\"]\n[[features]]\ntype = \"torque\"\n",
    )
    .unwrap();
    let c = StudyConfig::from_file(&file).unwrap();
    assert_eq!(c.file.as_deref(), Some(file.as_path()));
    assert!(c.label().contains("study.toml"));
    let model = c.task.urdf_model().unwrap().unwrap();
    assert_eq!(model.nv(), 6);
    // an edited URDF is another study (its digest)
    let before = c.task.clone();
    let mut text = std::fs::read_to_string(dir.join("ur5.urdf")).unwrap();
    text.push_str("\n<!-- edited -->\n");
    std::fs::write(dir.join("ur5.urdf"), text).unwrap();
    assert_ne!(StudyConfig::from_file(&file).unwrap().task, before);
    // a missing file names itself
    let err = StudyConfig::from_file(Path::new("/nonexistent/study.toml")).unwrap_err();
    assert!(err.contains("/nonexistent/study.toml"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

// ---- through the binary: learn, evaluate and compare under a study file ----

mod common;
use common::moirl;

fn ok(args: &[&str]) -> String {
    let out = moirl(args);
    assert!(
        out.status.success(),
        "moirl {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn refused(args: &[&str]) -> String {
    let out = moirl(args);
    assert!(!out.status.success(), "moirl {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-study-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// 1 subject × 1 posture × 2 trials of `moirl simulate` (seed 5), without its true profile.
fn tiny_dataset(name: &str) -> PathBuf {
    let dir = temp(name);
    ok(&[
        "simulate",
        "--out",
        s(&dir),
        "--subjects",
        "1",
        "--postures",
        "1",
        "--trials",
        "2",
        "--seed",
        "5",
        "--format",
        "joints",
        "--quiet",
    ]);
    std::fs::remove_file(dir.join("truth/profile.json")).unwrap();
    dir
}

/// `learn`, `evaluate` and `compare` take the study's features and windows; the run records
/// the study's task, a changed study is refused as another run (unless --force), and a
/// schedule of other features is refused by `evaluate` naming the study's.
#[test]
fn learn_and_evaluate_use_the_study_file() {
    let data = tiny_dataset("features");
    let dir = temp("features-study");
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("study.toml");
    std::fs::write(
        &study,
        "[task]\nrest = true\n[[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"energy\"\nepsilon = 1e-3\n[[features]]\ntype = \"torque\"\n[weights]\nn_windows = 2\n[solver]\nname = \"ddp\"\n[algorithm.gradient]\nvelocity_weight = { fixed = 0.5 }\nlength_scale = 0.2\n",
    )
    .unwrap();
    let run = dir.join("run");
    ok(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&run),
        "--quiet",
    ]);
    let manifest = json(&run.join("run.json"));
    let task = &manifest["settings"]["task"];
    assert_eq!(task["frame"], "hand");
    assert_eq!(task["features"].as_array().unwrap().len(), 3);
    assert_eq!(task["features"][1]["epsilon"], 1e-3);
    assert_eq!(manifest["settings"]["rest"], true);
    // the default algorithm with the [algorithm.gradient] table's keys
    let gradient = &manifest["settings"]["algorithm"]["gradient"];
    assert_eq!(
        gradient["velocity_weight"],
        serde_json::json!({"fixed": 0.5})
    );
    assert_eq!(gradient["length_scale"], 0.2);
    assert_eq!(gradient["path_iterations"], 8);
    let weights = json(&run.join("weights.json"));
    let schedule = &weights[0]["schedule"];
    assert_eq!(
        schedule["features"],
        serde_json::json!(["joint_acceleration", "energy", "torque"])
    );
    assert_eq!(schedule["windows"].as_array().unwrap().len(), 2);
    // another study in the same folder is another run
    let other = dir.join("other.toml");
    std::fs::write(
        &other,
        "[task]\nrest = true\n[[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"energy\"\nepsilon = 1e-2\n[[features]]\ntype = \"torque\"\n[weights]\nn_windows = 2\n[algorithm.gradient]\nvelocity_weight = { fixed = 0.5 }\nlength_scale = 0.2\n",
    )
    .unwrap();
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&other),
        "--out",
        s(&run),
        "--quiet",
    ]);
    assert!(err.contains("settings") && err.contains("epsilon"), "{err}");
    // without a study file the run is also another one (the reaching study's features)
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--rest",
        "--windows",
        "2",
        "--out",
        s(&run),
        "--quiet",
    ]);
    assert!(err.contains("settings"), "{err}");
    // evaluate with the learned schedule under the same study
    let eval = dir.join("eval");
    ok(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&run.join("weights.json")),
        "--study",
        s(&study),
        "--out",
        s(&eval),
        "--quiet",
    ]);
    let rows = std::fs::read_to_string(eval.join("rmse.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3, "{rows}");
    assert!(!rows.contains("NaN"), "{rows}");
    assert_eq!(
        json(&eval.join("evaluation.json"))["task"]["axes"],
        serde_json::json!([0])
    );
    // ... and refused under the reaching study, whose features differ
    let err = refused(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&run.join("weights.json")),
        "--out",
        s(&temp("eval-default")),
        "--quiet",
    ]);
    assert!(err.contains("hand_velocity"), "{err}");
    // a study file's mistake stops the command before anything runs, naming the key
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[task]\naxes = [\"x\", \"q\"]\n").unwrap();
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&bad),
        "--out",
        s(&temp("bad-run")),
        "--quiet",
    ]);
    assert!(
        err.contains("bad.toml") && err.contains("task.axes"),
        "{err}"
    );
    let err = refused(&[
        "compare",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&bad),
        "--out",
        s(&temp("bad-compare")),
        "--quiet",
    ]);
    assert!(err.contains("task.axes"), "{err}");
    std::fs::remove_dir_all(&data).ok();
    std::fs::remove_dir_all(&dir).ok();
}

/// Per-trial targets: with the task fixing the hand's x and z, each trial's manifest `target`
/// (its recorded end point) is where the learned cost's predictions end; a trial without a
/// target of that length is refused before fitting, naming the manifest and the trial.
#[test]
fn per_trial_targets_on_two_axes() {
    use moirl::data::{Dataset, Manifest};
    use moirl::ocp::TargetValue;
    let data = tiny_dataset("targets");
    let dataset = Dataset::load(&data).unwrap();
    let demos = dataset.demonstrations().unwrap();
    let model = dataset.subjects[0].model().unwrap();
    let hand = model.frame_id("hand").unwrap();
    let mut work = moirl::dynamics::Data::<f64>::new(&model);
    let end_of = |q: &[f64], work: &mut moirl::dynamics::Data<f64>| {
        model.forward_kinematics(work, q);
        let p = model.frame_position(work, hand);
        [p[0], p[2]]
    };
    let mut manifest: Manifest =
        toml::from_str(&std::fs::read_to_string(data.join("manifest.toml")).unwrap()).unwrap();
    let mut targets = Vec::new();
    for (entry, d) in manifest.trials.iter_mut().zip(&demos) {
        let end = end_of(d.q.last().unwrap(), &mut work);
        entry.target = Some(TargetValue::Vector(end.to_vec()));
        targets.push(end);
    }
    manifest.save(&data).unwrap();
    let dir = temp("targets-study");
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("study.toml");
    // SQP: on the planar arm x, z and rest fix the whole terminal state, and the DDP's cold
    // start does not converge on one of the two predictions (observed), the SQP does
    std::fs::write(
        &study,
        "[task]\naxes = [\"x\", \"z\"]\nrest = true\n[weights]\nn_windows = 1\n[solver]\nname = \"sqp\"\n[algorithm]\nname = \"gradient\"\n",
    )
    .unwrap();
    let run = dir.join("run");
    ok(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&run),
        "--quiet",
    ]);
    let case = json(&run.join("cases/sipi.json"));
    let predictions = case["predictions"].as_array().unwrap();
    assert_eq!(predictions.len(), 2);
    for (p, want) in predictions.iter().zip(&targets) {
        let q: Vec<f64> = p["q"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let got = end_of(&q, &mut work);
        for a in 0..2 {
            assert!((got[a] - want[a]).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }
    // one trial's target of the wrong length
    manifest.trials[1].target = Some(TargetValue::Scalar(0.5));
    manifest.save(&data).unwrap();
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&temp("targets-bad")),
        "--quiet",
    ]);
    assert!(
        err.contains("manifest.toml") && err.contains("S01/P1/2") && err.contains("x, z"),
        "{err}"
    );
    // no target at all: the subject's is one coordinate
    manifest.trials[1].target = None;
    manifest.save(&data).unwrap();
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&temp("targets-none")),
        "--quiet",
    ]);
    assert!(
        err.contains("S01/P1/2") && err.contains("target = [...]"),
        "{err}"
    );
    std::fs::remove_dir_all(&data).ok();
    std::fs::remove_dir_all(&dir).ok();
}

/// Joint CSV files of any number of joints: `time,q1…qn[,v1…vn]` read back as n-joint rows;
/// a gap in the joint columns or velocities of other joints are refused naming the column; a
/// recording whose joints are not the study model's is refused naming the file.
#[test]
fn joint_files_of_n_joints_are_read_and_checked_against_the_model() {
    use moirl::data::{read_joint_csv, write_joint_csv, JointSamples};
    let dir = temp("n-joints");
    std::fs::create_dir_all(&dir).unwrap();
    let time: Vec<f64> = (0..20).map(|i| i as f64 * 0.01).collect();
    let q: Vec<Vec<f64>> = time
        .iter()
        .map(|t| vec![0.1 * t, -1.2 + t, 1.4, -1.8 + 0.5 * t, -1.57, 0.0])
        .collect();
    let v: Vec<Vec<f64>> = time
        .iter()
        .map(|_| vec![0.1, 1.0, 0.0, 0.5, 0.0, 0.0])
        .collect();
    let file = dir.join("six.csv");
    let samples = JointSamples {
        time: time.clone(),
        q: q.clone(),
        v: Some(v),
    };
    write_joint_csv(&file, &samples).unwrap();
    let header = std::fs::read_to_string(&file).unwrap();
    assert!(
        header.starts_with("time,q1,q2,q3,q4,q5,q6,v1,v2,v3,v4,v5,v6"),
        "{header}"
    );
    let back = read_joint_csv(&file).unwrap();
    assert_eq!(back.q[0].len(), 6);
    assert_eq!(back.v.as_ref().unwrap()[3].len(), 6);
    for (a, b) in back.q.iter().zip(&q) {
        assert_eq!(a, b);
    }
    // a missing joint column, and velocities of fewer joints
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "time,q1,q3\n0,0,0\n0.01,0,0\n0.02,0,0\n0.03,0,0\n").unwrap();
    let err = read_joint_csv(&bad).unwrap_err().to_string();
    assert!(err.contains("bad.csv") && err.contains("q3"), "{err}");
    std::fs::write(
        &bad,
        "time,q1,q2,v1\n0,0,0,0\n0.01,0,0,0\n0.02,0,0,0\n0.03,0,0,0\n",
    )
    .unwrap();
    let err = read_joint_csv(&bad).unwrap_err().to_string();
    assert!(err.contains("v2"), "{err}");
    // the planar arm's 2-joint recordings under a UR5 study
    let data = tiny_dataset("two-joints");
    let study = dir.join("ur5.toml");
    std::fs::copy(root().join("robots/ur5_robot.urdf"), dir.join("ur5.urdf")).unwrap();
    std::fs::write(
        &study,
        "[model]\nurdf = \"ur5.urdf\"\nframe = \"tool0\"\n[[features]]\ntype = \"torque\"\n",
    )
    .unwrap();
    let err = refused(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&temp("two-joints-run")),
        "--quiet",
    ]);
    assert!(
        err.contains("P1_01.csv") && err.contains("2 joint angle(s)") && err.contains("6 joints"),
        "{err}"
    );
    std::fs::remove_dir_all(&data).ok();
    std::fs::remove_dir_all(&dir).ok();
}

/// A UR5 study with a `[simulate]` table: the base of the `[simulate]` mistakes.
const UR5_SIMULATE: &str = r#"
[model]
urdf = "robots/ur5_robot.urdf"
frame = "tool0"
[task]
axes = ["x", "y", "z"]
rest = true
[[features]]
type = "joint_acceleration"
[[features]]
type = "torque"
[simulate]
seed = 3
trials = 2
dt = 0.02
duration = [0.5, 0.6]
[[simulate.conditions]]
id = "C1"
q0 = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]
target = [0.35, 0.25, 0.35]
[[simulate.conditions]]
id = "C2"
q0 = [0.5, -1.0, 1.2, -1.6, -1.57, 0.0]
target = [0.30, 0.35, 0.45]
[[simulate.conditions]]
id = "C3"
q0 = [-0.4, -1.4, 1.6, -1.8, -1.57, 0.3]
target = [0.40, 0.00, 0.50]
"#;

#[test]
fn the_simulate_table_is_read_and_every_mistake_names_its_key() {
    let c = parse(UR5_SIMULATE).unwrap();
    let sim = c.task_simulation().unwrap();
    assert_eq!((sim.seed, sim.trials, sim.dt), (3, 2, 0.02));
    assert_eq!(sim.duration, [0.5, 0.6]);
    assert_eq!(sim.conditions.len(), 3);
    assert_eq!(sim.conditions[2].q0[5], 0.3);
    assert_eq!(sim.axes, vec![0, 1, 2]);
    assert!(sim.rest && sim.profile.is_none());
    let swap = |from: &str, to: &str| {
        assert!(UR5_SIMULATE.contains(from), "{from}");
        UR5_SIMULATE.replacen(from, to, 1)
    };
    let cases: Vec<(String, &[&str])> = vec![
        (
            swap(
                "q0 = [-0.4, -1.4, 1.6, -1.8, -1.57, 0.3]",
                "q0 = [-0.4, -1.4, 1.6]",
            ),
            &["simulate.conditions[2].q0", "wrong length", "6 joints"],
        ),
        (
            swap("target = [0.40, 0.00, 0.50]", "target = [0.40, 0.00]"),
            &["simulate.conditions[2].target", "2 value", "x, y, z"],
        ),
        (
            swap("duration = [0.5, 0.6]", "duration = [-0.5, 0.6]"),
            &["simulate.duration", "positive"],
        ),
        (
            swap("duration = [0.5, 0.6]", "duration = [0.6, 0.5]"),
            &["simulate.duration", "lo ≤ hi"],
        ),
        (
            swap("duration = [0.5, 0.6]", "duration = [0.5]"),
            &["simulate.duration", "[lo, hi]"],
        ),
        (
            swap("duration = [0.5, 0.6]", "duration = [0.02, 0.04]"),
            &["simulate.duration", "knots"],
        ),
        (
            swap("seed = 3", "seeds = 3"),
            &["simulate", "unknown field", "seeds"],
        ),
        (
            swap("trials = 2", "trials = 0"),
            &["simulate.trials", "1…999"],
        ),
        (swap("dt = 0.02", "dt = 0.5"), &["simulate.dt"]),
        (
            swap("trials = 2", "trials = \"two\""),
            &["simulate.trials", "invalid type"],
        ),
        (
            swap("q0 = [0.0, -1.2,", "q0 = [0.0, \"x\","),
            &["simulate.conditions[0].q0", "invalid type"],
        ),
        (swap("dt = 0.02", "dt = 1e-9"), &["simulate.dt", "knots"]),
        (
            swap("id = \"C2\"", "id = \"C1\""),
            &["simulate.conditions[1].id", "duplicate"],
        ),
        (
            swap("id = \"C2\"", "id = \"C 2\""),
            &["simulate.conditions[1].id", "names files"],
        ),
        (
            swap("id = \"C2\"", "id = \"C2\"\nspeed = 2"),
            &["simulate.conditions[1]", "unknown field", "speed"],
        ),
        (
            swap("target = [0.35, 0.25, 0.35]\n", ""),
            &["simulate.conditions[0]", "target"],
        ),
        (
            swap("q0 = [0.0, -1.2,", "q0 = [9.0, -1.2,"),
            &["simulate.conditions[0].q0", "limits"],
        ),
        (
            swap("target = [0.40, 0.00, 0.50]", "target = [0.40, nan, 0.50]"),
            &["simulate.conditions[2].target", "finite"],
        ),
        (
            swap("[simulate]\n", "[simulate]\nnoise_deg = -1.0\n"),
            &["simulate.noise_deg"],
        ),
        (
            swap("[simulate]\n", "[simulate]\ntrial_weight_sigma = inf\n"),
            &["simulate.trial_weight_sigma"],
        ),
        (
            swap("[simulate]\n", "[simulate]\nsolver = \"ipopt\"\n"),
            &["simulate.solver", "ipopt"],
        ),
        (
            swap("[simulate]\n", "[simulate]\nprofile = \"nope.json\"\n"),
            &["simulate.profile", "nope.json"],
        ),
        (
            swap(
                "[simulate]\n",
                "[simulate]\nprofile = \"examples/ur5_reach/profile.json\"\n",
            ),
            &["simulate.profile", "hand_velocity"],
        ),
        (
            UR5_SIMULATE
                .split("[[simulate.conditions]]")
                .next()
                .unwrap()
                .to_string(),
            &["simulate.conditions", "at least one"],
        ),
    ];
    for (text, needles) in &cases {
        let err = parse(text).expect_err(text);
        assert!(err.starts_with("study.toml"), "{text}: {err}");
        for n in *needles {
            assert!(err.contains(n), "'{n}' not in: {err}");
        }
    }
    // the human arm's study has no [simulate]
    let err = parse("[simulate]\nseed = 1\n").unwrap_err();
    assert!(
        err.contains("simulate") && err.contains("model.urdf"),
        "{err}"
    );
}

#[test]
fn simulate_study_makes_a_dataset_with_the_default_profile_that_learn_reads() {
    let dir = temp("simulate-default-profile");
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("study.toml");
    let urdf = root().join("robots/ur5_robot.urdf");
    let text = UR5_SIMULATE
        .replace("robots/ur5_robot.urdf", s(&urdf))
        .replace("trials = 2", "trials = 1");
    std::fs::write(&study, &text).unwrap();
    let data = dir.join("data");
    ok(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&data),
        "--quiet",
    ]);
    // the default profile: the study's features as columns, 4 windows, positive weights
    let profile = json(&data.join("truth/profile.json"));
    assert_eq!(
        profile["features"],
        serde_json::json!(["joint_acceleration", "torque"])
    );
    let windows = profile["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 4);
    for row in windows {
        for w in row.as_array().unwrap() {
            assert!(w.as_f64().unwrap() > 0.0, "{profile}");
        }
    }
    // the first feature weighs most at the ends, the second mid-movement
    let w = |s: usize, i: usize| windows[s][i].as_f64().unwrap();
    assert!(w(0, 0) > w(1, 0) && w(3, 0) > w(2, 0));
    assert!(w(1, 1) > w(0, 1) && w(2, 1) > w(3, 1));
    let index = json(&data.join("truth/index.json"));
    assert_eq!(index["trials"].as_array().unwrap().len(), 3);
    let traj = json(&data.join(index["trials"][0]["trajectory"].as_str().unwrap()));
    let q_t = traj["q"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(q_t.as_array().unwrap().len(), 6);
    for (p, t) in traj["terminal_position"]
        .as_array()
        .unwrap()
        .iter()
        .zip([0.35, 0.25, 0.35])
    {
        assert!((p.as_f64().unwrap() - t).abs() < 1e-6, "{traj}");
    }
    // the same seed twice: the same files; the existing folder is refused without --force
    let again = dir.join("again");
    ok(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&again),
        "--quiet",
    ]);
    for f in ["R1/C2_01.csv", "truth/profile.json", "manifest.toml"] {
        assert_eq!(
            std::fs::read(data.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }
    let err = refused(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&data),
        "--quiet",
    ]);
    assert!(err.contains("--force"), "{err}");
    // flags of the Berret protocol do not apply to a study's simulation
    let err = refused(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&dir.join("x")),
        "--subjects",
        "3",
    ]);
    assert!(
        err.contains("--subjects") && err.contains("--study"),
        "{err}"
    );
    let err = refused(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&dir.join("x")),
        "--trials",
        "0",
    ]);
    assert!(err.contains("--trials"), "{err}");
    // `validate --study` and `evaluate --study` read it with no further flags
    ok(&["validate", s(&data), "--study", s(&study)]);
    ok(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&data.join("truth/profile.json")),
        "--study",
        s(&study),
        "--out",
        s(&dir.join("eval")),
        "--quiet",
    ]);
    let rows = std::fs::read_to_string(dir.join("eval/rmse.csv")).unwrap();
    assert_eq!(rows.lines().count(), 4, "{rows}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `[solver]` settings beyond the name: read into the solver's settings, applied by `learn`
/// and `evaluate`, recorded in `run.json` (`solver_settings`) and `evaluation.json`; a changed
/// setting is another run; a `--solver` naming the other solver takes none of them.
#[test]
fn solver_settings_of_the_study_are_used_and_recorded() {
    let c = parse("[solver]\nname = \"sqp\"\nmax_iterations = 40\narmijo = 1e-3\n").unwrap();
    assert_eq!(c.solver.as_deref(), Some("sqp"));
    match c.solver_choice("sqp").unwrap() {
        moirl::ocp::SolverChoice::Sqp(s) => {
            assert_eq!((s.max_iterations, s.armijo), (40, 1e-3));
            assert_eq!(s.qp_max_iterations, 100, "the others at their defaults");
        }
        other => panic!("{other:?}"),
    }
    assert!(c.solver_choice("ddp").unwrap().is_default());
    // only the name: the defaults, which a run does not record
    assert!(parse("[solver]\nname = \"ddp\"\n")
        .unwrap()
        .solver_choice("ddp")
        .unwrap()
        .is_default());

    let data = tiny_dataset("solver-settings");
    let dir = temp("solver-settings-study");
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("study.toml");
    let text = "[[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n[weights]\nn_windows = 2\n[solver]\nname = \"ddp\"\nmax_iterations = 300\nregularization_initial = 1e-8\n";
    std::fs::write(&study, text).unwrap();
    let run = dir.join("run");
    let learn = |study: &Path, extra: &[&str]| {
        let mut args = vec![
            "learn",
            "--dataset",
            s(&data),
            "--protocol",
            "sipi",
            "--study",
            s(study),
            "--out",
            s(&run),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        args.iter().map(|a| a.to_string()).collect::<Vec<_>>()
    };
    let args = learn(&study, &[]);
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let manifest = json(&run.join("run.json"));
    assert_eq!(manifest["solver"], "ddp");
    assert_eq!(manifest["solver_settings"]["name"], "ddp");
    assert_eq!(manifest["solver_settings"]["max_iterations"], 300);
    assert_eq!(manifest["solver_settings"]["regularization_initial"], 1e-8);
    // the same study again resumes (nothing to do); a changed setting is another run
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let changed = dir.join("changed.toml");
    std::fs::write(
        &changed,
        text.replace("max_iterations = 300", "max_iterations = 250"),
    )
    .unwrap();
    let args = learn(&changed, &[]);
    let err = refused(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        err.contains("solver_settings") && err.contains("--force"),
        "{err}"
    );
    // `evaluate` records the settings it solved with
    let eval = dir.join("eval");
    ok(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&run.join("weights.json")),
        "--fit",
        "sipi",
        "--study",
        s(&study),
        "--out",
        s(&eval),
        "--quiet",
    ]);
    let description = json(&eval.join("evaluation.json"));
    assert_eq!(description["solver_settings"]["max_iterations"], 300);
    // a one-iteration limit is applied: every prediction stops short (NaN rows, a warning)
    let strict = dir.join("strict.toml");
    std::fs::write(
        &strict,
        text.replace("max_iterations = 300", "max_iterations = 1"),
    )
    .unwrap();
    let out = moirl(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&run.join("weights.json")),
        "--fit",
        "sipi",
        "--study",
        s(&strict),
        "--out",
        s(&dir.join("strict-eval")),
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("did not converge"), "{stderr}");
    // --solver sqp takes none of the study's DDP settings: nothing recorded
    let eval2 = dir.join("eval-sqp");
    ok(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&run.join("weights.json")),
        "--fit",
        "sipi",
        "--study",
        s(&study),
        "--solver",
        "sqp",
        "--out",
        s(&eval2),
        "--quiet",
    ]);
    let description = json(&eval2.join("evaluation.json"));
    assert_eq!(description["solver"], "sqp");
    assert!(description["solver_settings"].is_null(), "{description}");
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&data).ok();
}

/// `[algorithm.gradient]`: its keys over gradient IRL's defaults, the others untouched; the
/// run's settings are the defaults without the table.
#[test]
fn a_gradient_table_sets_gradient_irl_over_its_defaults() {
    use moirl::irl::{GradientIrlSettings, Selection, Shrinkage, VelocityWeight};
    let read = |text: &str| parse(text).unwrap().algorithm.gradient;
    assert_eq!(read("[algorithm]\nname = \"gradient\""), None);
    // gradient IRL has a smoothness too
    let smooth = parse("[algorithm]\nname = \"gradient\"\nsmoothness = 0.5").unwrap();
    assert_eq!(smooth.algorithm.smoothness, Some(0.5));
    let set = read(
        "[algorithm]\nname = \"gradient\"\n[algorithm.gradient]\n\
         velocity_weight = { fixed = 1.0 }\nshrinkage = { fixed = 0.1 }\n\
         selection = \"approximate_leave_one_out\"\nlength_scale = 0.25\n",
    )
    .unwrap();
    let default = GradientIrlSettings::default();
    assert_eq!(
        set,
        GradientIrlSettings {
            velocity_weight: VelocityWeight::Fixed(1.0),
            shrinkage: Shrinkage::Fixed(0.1),
            selection: Selection::ApproximateLeaveOneOut,
            length_scale: 0.25,
            ..default.clone()
        }
    );
    // an empty table is the default algorithm, not the pre-prior one serde's defaults give
    assert_eq!(read("[algorithm.gradient]\n").unwrap(), default);
    assert_ne!(default, GradientIrlSettings::unregularised());
}

/// A study file's algorithm settings that the algorithm which runs would not use are refused
/// by `learn`, naming the key (or the flag) and the algorithm; they were ignored or blamed on
/// a flag nobody passed before.
#[test]
fn learn_refuses_settings_of_another_algorithm() {
    let data = tiny_dataset("algorithm-checks");
    let dir = temp("algorithm-checks-study");
    std::fs::create_dir_all(&dir).unwrap();
    let cases: &[(&str, &[&str], &[&str])] = &[
        // no name: the default, gradient IRL, runs
        (
            "[algorithm]\nvariant = \"literal\"\n",
            &[],
            &["study.toml: algorithm.variant", "MO-IRL", "gradient"],
        ),
        (
            "[algorithm]\nall_samples = true\n",
            &[],
            &["study.toml: algorithm.all_samples", "MO-IRL"],
        ),
        (
            "[algorithm.gradient]\nlength_scale = 0.2\n",
            &["--algorithm", "moirl"],
            &[
                "study.toml: algorithm.gradient",
                "gradient IRL",
                "--algorithm",
            ],
        ),
        (
            "[algorithm]\nname = \"moirl\"\nsmoothness = 0.5\n",
            &["--algorithm", "bilevel"],
            &["study.toml: algorithm.smoothness", "bilevel"],
        ),
        (
            "[task]\nrest = true\n",
            &["--all-samples"],
            &["--all-samples", "MO-IRL"],
        ),
        (
            "[task]\nrest = true\n",
            &["--algorithm", "bilevel", "--smoothness", "0.5"],
            &["--smoothness", "bilevel"],
        ),
    ];
    for (i, (text, flags, needles)) in cases.iter().enumerate() {
        let study = dir.join("study.toml");
        std::fs::write(&study, text).unwrap();
        let out = dir.join(format!("run{i}"));
        let mut args = vec![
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
        ];
        args.extend_from_slice(flags);
        let err = refused(&args);
        for n in *needles {
            assert!(err.contains(n), "{text} {flags:?}: '{n}' not in: {err}");
        }
        assert!(!out.join("run.json").exists(), "{text}: a run was started");
    }
}
