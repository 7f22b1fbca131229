//! `moirl::data::simulate`: a small Berret-protocol dataset is written whole, loads, goes
//! through the pipeline to demonstrations that start at their posture and end at the bar; the
//! ground truth parses and satisfies the DOC's terminal constraint and rest; the output is
//! determined by the seed alone.

use moirl::cost::WeightSchedule;
use moirl::data::kinematics::hand_position;
use moirl::data::kinematics::SegmentLengths;
use moirl::data::simulate::{
    check_posture, default_postures, read_truth_index, read_truth_trajectory, simulate,
    OutputFormat, SimulateOptions, SimulationConfig, JOINTS_DIR,
};
use moirl::data::Dataset;
use moirl::dynamics::human_arm::{ArmAnthropometrics, Sex};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A fresh scratch folder under cargo's target tmp dir (removed first if a previous run left it).
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("moirl-simulate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// 2 subjects × 2 postures × 2 trials.
fn small(seed: u64) -> SimulationConfig {
    SimulationConfig {
        subjects: 2,
        postures: default_postures()[..2].to_vec(),
        trials: 2,
        seed,
        ..Default::default()
    }
}

/// Every file under `dir` (relative path → bytes).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The dataset of seed 7, simulated once for the tests that only read it (2 threads).
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("shared");
        let mut calls = Vec::new();
        let options = SimulateOptions {
            jobs: 2,
            overwrite: false,
        };
        let summary = simulate(&small(7), &dir, &options, &mut |d, t| calls.push((d, t))).unwrap();
        assert_eq!(summary.trials_requested, 8);
        assert_eq!(summary.trials_written, 8, "{:?}", summary.failed);
        assert!(summary.failed.is_empty());
        assert_eq!(calls.len(), 8);
        assert_eq!(calls.last(), Some(&(8, 8)));
        assert!(summary.max_terminal_error <= 1e-6 && summary.max_terminal_speed <= 1e-6);
        eprintln!(
            "simulate: {} trials in {:.2} s ({:.3} s per trial), {} solves, accepted by {:?}, \
             mean shares {:?}",
            summary.trials_written,
            summary.seconds,
            summary.seconds_per_trial,
            summary.solves,
            summary.accepted_by,
            summary
                .mean_shares
                .iter()
                .map(|s| (s * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>()
        );
        dir
    })
}

#[test]
fn the_dataset_loads_and_its_demonstrations_start_at_the_posture_and_end_at_the_bar() {
    let dir = dataset();
    let postures = default_postures();
    for (sub, kind) in [("", "markers"), (JOINTS_DIR, "joints")] {
        let ds = Dataset::load(dir.join(sub)).unwrap();
        assert_eq!(ds.subjects.len(), 2);
        assert_eq!(ds.trials.len(), 8);
        let demos = ds.demonstrations().unwrap();
        for d in &demos {
            let q0 = postures.iter().find(|p| p.label == d.posture).unwrap().q0;
            let start = &d.q[0];
            // Markers: 1 mm noise; joints: 0.3° white + 1° drift.
            let tol_q = if kind == "markers" { 0.015 } else { 0.04 };
            for j in 0..2 {
                assert!(
                    (start[j] - q0[j]).abs() < tol_q,
                    "{kind} {}: q{} starts at {} rad, posture {}",
                    d.id(),
                    j + 1,
                    start[j],
                    q0[j]
                );
            }
            let end = [d.q[d.t_d()][0], d.q[d.t_d()][1]];
            let arm = d.arm.unwrap();
            let x = hand_position(end, arm.upper_arm, arm.forearm + arm.hand)[0];
            let tol_x = if kind == "markers" { 0.004 } else { 0.02 };
            assert!(
                (x - d.target).abs() < tol_x,
                "{kind} {}: the fingertip ends at x = {x} m, the bar is at {} m",
                d.id(),
                d.target
            );
            assert!(
                (0.5..1.0).contains(&d.duration()),
                "{kind} {}: {} s",
                d.id(),
                d.duration()
            );
        }
    }
}

#[test]
fn the_truth_files_exist_parse_and_satisfy_the_terminal_constraint_and_rest() {
    let dir = dataset();
    let index = read_truth_index(dir).unwrap();
    assert_eq!(index.trials.len(), 8);
    assert_eq!(index.subjects.len(), 2);
    assert_eq!(index.features.len(), 7);
    assert!(dir.join("truth/README.md").is_file());
    let profile = WeightSchedule::from_file(dir.join(&index.profile)).unwrap();
    assert_eq!(profile.n_windows(), 10);
    assert_eq!(profile.features, index.features);
    for s in &index.subjects {
        let w = WeightSchedule::from_file(dir.join(&s.weights)).unwrap();
        assert_eq!(w.n_windows(), 10);
        let total = s.arm.upper_arm + s.arm.forearm + s.arm.hand;
        assert!((s.target - 0.85 * total).abs() < 1e-12);
    }
    for t in &index.trials {
        let w = WeightSchedule::from_file(dir.join(&t.weights)).unwrap();
        assert_eq!(w.features, index.features);
        assert_eq!(w.n_windows(), 10);
        assert!(w.windows.iter().flatten().all(|x| *x > 0.0));
        assert!(dir.join(t.markers.as_ref().unwrap()).is_file());
        assert!(dir.join(t.joints.as_ref().unwrap()).is_file());
        let traj = read_truth_trajectory(&dir.join(&t.trajectory)).unwrap();
        let subject = index.subjects.iter().find(|s| s.id == t.subject).unwrap();
        let arm = &subject.arm;
        assert!((0.6..=0.9 + 1e-9).contains(&t.duration));
        assert_eq!(traj.horizon, t.horizon);
        assert_eq!(traj.q.len(), t.horizon + 1);
        assert_eq!(traj.v.len(), t.horizon + 1);
        assert_eq!(traj.u.len(), t.horizon);
        assert_eq!(traj.time.len(), t.horizon + 1);
        assert!((traj.onset - 0.2).abs() < 1e-12);
        assert_eq!(traj.q[0], traj.q0);
        assert_eq!(traj.v[0], [0.0, 0.0]);
        let x = hand_position(traj.q[t.horizon], arm.upper_arm, arm.forearm + arm.hand)[0];
        assert!(
            (x - subject.target).abs() < 1e-6,
            "{}: hand x {x}",
            t.trajectory
        );
        let v_t = traj.v[t.horizon];
        assert!(
            v_t[0].abs() < 1e-6 && v_t[1].abs() < 1e-6,
            "{}: v_T {v_t:?}",
            t.trajectory
        );
        // The semi-implicit Euler integrator links q and v: q_{k+1} = q_k + v_{k+1} dt.
        for k in 0..t.horizon {
            for j in 0..2 {
                let dq = traj.q[k + 1][j] - traj.q[k][j] - traj.v[k + 1][j] * traj.dt;
                assert!(dq.abs() < 1e-9, "{}: knot {k}", t.trajectory);
            }
        }
        // Joint acceleration dominates the ground-truth cost.
        let ja = index
            .features
            .iter()
            .position(|f| f == "joint_acceleration")
            .unwrap();
        let top = traj
            .shares
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0;
        assert_eq!(top, ja, "{}: shares {:?}", t.trajectory, traj.shares);
    }
}

#[test]
fn the_same_seed_gives_the_same_files_whatever_the_threads_and_another_seed_differs() {
    let reference = files(dataset());
    let again = scratch("again");
    let one_thread = SimulateOptions {
        jobs: 1,
        overwrite: false,
    };
    simulate(&small(7), &again, &one_thread, &mut |_, _| {}).unwrap();
    let same = files(&again);
    assert_eq!(
        reference.keys().collect::<Vec<_>>(),
        same.keys().collect::<Vec<_>>()
    );
    for (k, v) in &reference {
        assert!(
            same[k] == *v,
            "{k} differs between two runs of the same seed"
        );
    }
    let other = scratch("other");
    simulate(
        &small(8),
        &other,
        &SimulateOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    let different = files(&other);
    assert_ne!(reference["manifest.toml"], different["manifest.toml"]);
    assert_ne!(reference["S01/P1_01.csv"], different["S01/P1_01.csv"]);
    std::fs::remove_dir_all(&again).unwrap();
    std::fs::remove_dir_all(&other).unwrap();
}

#[test]
fn an_existing_folder_is_kept_unless_overwrite_and_a_bad_config_writes_nothing() {
    let dir = scratch("existing");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("keep.txt"), "mine").unwrap();
    let config = SimulationConfig {
        subjects: 1,
        postures: default_postures()[..1].to_vec(),
        trials: 1,
        ..Default::default()
    };
    let err = simulate(&config, &dir, &SimulateOptions::default(), &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("exists"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("keep.txt")).unwrap(),
        "mine"
    );

    let bad = SimulationConfig {
        duration_range: [0.9, 0.6],
        ..config.clone()
    };
    let fresh = scratch("bad");
    let err = simulate(&bad, &fresh, &SimulateOptions::default(), &mut |_, _| {}).unwrap_err();
    assert_eq!(err.field(), Some("duration_range"), "{err}");
    assert!(!fresh.exists());
    let parent = fresh.parent().unwrap();
    let stem = fresh.file_name().unwrap().to_string_lossy().to_string();
    let leftovers = std::fs::read_dir(parent)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(&stem))
        .count();
    assert_eq!(leftovers, 0, "a temporary folder was left behind");

    let overwrite = SimulateOptions {
        jobs: 0,
        overwrite: true,
    };
    let summary = simulate(&config, &dir, &overwrite, &mut |_, _| {}).unwrap();
    assert_eq!(summary.trials_written, 1);
    assert!(!dir.join("keep.txt").exists());
    assert!(dir.join("manifest.toml").is_file());
    Dataset::load(&dir).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_config_round_trips_through_toml_and_rejects_unknown_keys() {
    let config = small(3);
    let text = config.to_toml_string();
    let back = SimulationConfig::from_toml_str(&text, "sim.toml").unwrap();
    assert_eq!(back, config);
    let partial =
        SimulationConfig::from_toml_str("subjects = 4\n[noise]\nmarker_mm = 2.0\n", "x").unwrap();
    assert_eq!(partial.subjects, 4);
    assert_eq!(partial.noise.marker_mm, 2.0);
    assert_eq!(partial.noise.joint_white_deg, 0.3);
    assert_eq!(partial.trials, 20);
    let err = SimulationConfig::from_toml_str("subjets = 4\n", "sim.toml").unwrap_err();
    assert_eq!(err.file(), Some("sim.toml"));
    assert_eq!(err.line(), Some(1));
    let err =
        SimulationConfig::from_toml_str("trials = 2\n[noise]\nmarker_mm = \"a\"\n", "sim.toml")
            .unwrap_err();
    assert_eq!(
        (err.line(), err.field()),
        (Some(3), Some("noise.marker_mm")),
        "{err}"
    );
    SimulationConfig::default().validate().unwrap();
}

#[test]
fn a_joints_only_dataset_is_a_subset_of_a_larger_one_with_the_same_seed() {
    let dir = scratch("joints-only");
    let config = SimulationConfig {
        subjects: 1,
        postures: default_postures()[..1].to_vec(),
        trials: 1,
        seed: 7,
        format: OutputFormat::Joints,
        ..Default::default()
    };
    simulate(&config, &dir, &SimulateOptions::default(), &mut |_, _| {}).unwrap();
    let ds = Dataset::load(&dir).unwrap();
    assert_eq!(ds.trials.len(), 1);
    assert_eq!(ds.trials[0].entry.kind, moirl::data::TrialKind::Joints);
    assert!(!dir.join(JOINTS_DIR).exists());
    ds.demonstrations().unwrap();
    // The same draws as subject 1, P1, trial 1 of the 2 × 2 × 2 dataset of seed 7.
    let big = dataset();
    let read = |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(
        read(dir.join("S01/P1_01.csv")),
        read(big.join("joints/S01/P1_01.csv"))
    );
    for f in [
        "truth/S01/P1_01.trajectory.json",
        "truth/S01/P1_01.weights.json",
        "truth/S01/weights.json",
    ] {
        assert_eq!(read(dir.join(f)), read(big.join(f)), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn postures_are_checked_against_the_limits_and_the_bar() {
    let arm = SegmentLengths {
        upper_arm: 0.3,
        forearm: 0.26,
        hand: 0.19,
    };
    let target = 0.85 * arm.total();
    // The limits of the generated URDF (shoulder −1.57…3.14, elbow 0…2.6 rad).
    let model = moirl::dynamics::human_arm::human_arm_model(&ArmAnthropometrics {
        sex: Sex::Male,
        body_mass: 70.0,
        upper_arm: arm.upper_arm,
        forearm: arm.forearm,
        hand: arm.hand,
    })
    .unwrap();
    let (l, u) = (model.lower_position_limit(), model.upper_position_limit());
    let (lo, hi) = ([l[0], l[1]], [u[0], u[1]]);
    for p in default_postures() {
        check_posture(p.q0, &arm, target, lo, hi).unwrap();
    }
    let err = check_posture([0.0, -0.2], &arm, target, lo, hi).unwrap_err();
    assert!(err.contains("joint limits"), "{err}");
    // Arm stretched forward: the fingertip starts beyond the bar.
    let err = check_posture([1.57, 0.0], &arm, target, lo, hi).unwrap_err();
    assert!(err.contains("short of the bar"), "{err}");
    // A bar beyond the arm's reach.
    let err = check_posture([0.0, 0.5], &arm, 0.8, lo, hi).unwrap_err();
    assert!(err.contains("out of reach"), "{err}");
}

#[test]
fn failed_solves_are_reported_not_fatal() {
    // Movements of 0.05–0.08 s are beyond the arm's torque limits: most (or all) solves fail.
    let config = SimulationConfig {
        subjects: 1,
        postures: vec![default_postures()[0].clone(), default_postures()[3].clone()],
        trials: 2,
        n_windows: 2,
        duration_range: [0.05, 0.08],
        rest_before: 0.3,
        max_duration_draws: 1,
        ..Default::default()
    };
    let dir = scratch("failing");
    match simulate(&config, &dir, &SimulateOptions::default(), &mut |_, _| {}) {
        Ok(summary) => {
            assert_eq!(summary.trials_written + summary.failed.len(), 4);
            assert!(summary.solves >= 4);
            for f in &summary.failed {
                assert_eq!(f.solves, 2, "{f:?}");
                assert!(
                    f.reason.contains("sqp") && f.reason.contains("ddp"),
                    "{f:?}"
                );
            }
            let index = read_truth_index(&dir).unwrap();
            assert_eq!(index.failed, summary.failed);
            let ds = Dataset::load(&dir).unwrap();
            assert_eq!(ds.trials.len(), summary.trials_written);
            std::fs::remove_dir_all(&dir).unwrap();
        }
        Err(e) => {
            assert!(e.to_string().contains("no trial could be simulated"), "{e}");
            assert!(!dir.exists());
        }
    }
}
