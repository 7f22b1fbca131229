//! `moirl::data::simulate`, the `realistic` preset: the arm that makes the reaches differs from
//! the manifest's by the configured σs (and its URDF is the one that made them), the generating
//! DOC's energy ε is the configured one and is recorded, the spline drift and the quiet rests
//! are what the README says, the output is fixed by the seed, bad values name their field.

use moirl::cost::features::Energy;
use moirl::cost::FeatureSet;
use moirl::data::kinematics::hand_position;
use moirl::data::simulate::{
    default_postures, natural_cubic_spline, read_truth_index, read_truth_trajectory, simulate,
    DriftModel, OutputFormat, Preset, SimulateOptions, SimulationConfig, TruthIndex,
};
use moirl::data::Dataset;
use moirl::dynamics::parse_urdf;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "moirl-simulate-realistic-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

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

/// The realistic preset on `subjects` × `postures` × `trials`, joints only.
fn realistic(subjects: usize, postures: usize, trials: usize, seed: u64) -> SimulationConfig {
    SimulationConfig {
        subjects,
        postures: default_postures()[..postures].to_vec(),
        trials,
        seed,
        format: OutputFormat::Joints,
        ..Preset::Realistic.config()
    }
}

fn run(config: &SimulationConfig, name: &str, jobs: usize) -> (PathBuf, TruthIndex) {
    let dir = scratch(name);
    let options = SimulateOptions {
        jobs,
        overwrite: false,
    };
    let summary = simulate(config, &dir, &options, &mut |_, _| {}).unwrap();
    assert!(summary.failed.is_empty(), "{:?}", summary.failed);
    let index = read_truth_index(&dir).unwrap();
    (dir, index)
}

fn sample_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[test]
fn the_realistic_preset_is_what_its_documentation_says() {
    let c = Preset::Realistic.config();
    c.validate().unwrap();
    assert_eq!(c.energy_epsilon, 1e-4);
    assert_eq!(
        (
            c.mismatch.length_sigma,
            c.mismatch.mass_sigma,
            c.mismatch.gyration_sigma
        ),
        (0.03, 0.06, 0.05)
    );
    assert_eq!(c.n_windows, 8);
    assert_eq!((c.subject_weight_sigma, c.trial_weight_sigma), (0.0, 0.15));
    assert_eq!((c.rest_before, c.rest_after), (0.3, 0.3));
    assert_eq!(c.noise.drift, DriftModel::Spline);
    assert_eq!(c.noise.rest_white_deg, Some(0.05));
    // The default preset is today's default.
    assert_eq!(Preset::Default.config(), SimulationConfig::default());
    assert_eq!(SimulationConfig::default().energy_epsilon, 0.01);
    assert!(!SimulationConfig::default().mismatch.is_active());
}

#[test]
fn the_true_arms_differ_from_the_manifests_by_the_configured_sigmas_and_made_the_reaches() {
    // 40 subjects, one reach each: 120 length, 80 mass and 80 gyration factors.
    let config = realistic(40, 1, 1, 3);
    let (dir, index) = run(&config, "sigmas", 2);
    let (mut lengths, mut masses, mut gyration) = (Vec::new(), Vec::new(), Vec::new());
    let mut far_from_manifest = 0;
    for s in &index.subjects {
        let t = s
            .true_arm
            .as_ref()
            .expect("a true arm under the realistic preset");
        let manifest = [s.arm.upper_arm, s.arm.forearm, s.arm.hand];
        for ((l, m), f) in t.lengths.iter().zip(manifest).zip(t.factors.lengths) {
            assert!((l - m * f).abs() < 1e-12);
            lengths.push(f - 1.0);
        }
        masses.extend(t.factors.masses.iter().map(|f| f - 1.0));
        gyration.extend(t.factors.gyration.iter().map(|f| f - 1.0));
        // The URDF written is the true arm: its masses, inertias and elbow position.
        let text = std::fs::read_to_string(dir.join(&t.urdf)).unwrap();
        let model = parse_urdf(&text, &t.urdf).unwrap();
        assert_eq!(model.nv(), 2);
        for (b, link) in ["upper_arm", "forearm"].iter().enumerate() {
            let at = text.find(&format!("<link name=\"{link}\">")).unwrap();
            let mass: f64 = text[at..]
                .split("<mass value=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap()
                .parse()
                .unwrap();
            assert!(
                (mass - t.masses[b]).abs() <= 1e-12 * mass,
                "{}: {link}",
                s.id
            );
            let iyy: f64 = text[at..]
                .split("iyy=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap()
                .parse()
                .unwrap();
            assert!(
                (iyy - t.inertias[b]).abs() <= 1e-12 * iyy,
                "{}: {link}",
                s.id
            );
        }
        // The reach ends at the bar with the true arm's fingertip, not the manifest's.
        let trial = index.trials.iter().find(|x| x.subject == s.id).unwrap();
        let traj = read_truth_trajectory(&dir.join(&trial.trajectory)).unwrap();
        let q_t = traj.q[traj.horizon];
        let x_true = hand_position(q_t, t.lengths[0], t.lengths[1] + t.lengths[2])[0];
        assert!((x_true - s.target).abs() < 1e-6, "{}: {x_true}", s.id);
        let x_manifest = hand_position(q_t, manifest[0], manifest[1] + manifest[2])[0];
        if (x_manifest - s.target).abs() > 1e-3 {
            far_from_manifest += 1;
        }
    }
    assert!(far_from_manifest >= 20, "{far_from_manifest} of 40");
    // Sample σs within 25 % of the configured ones (≈ 3–4 standard errors), means near 0.
    for (name, x, sigma) in [
        ("lengths", &lengths, config.mismatch.length_sigma),
        ("masses", &masses, config.mismatch.mass_sigma),
        ("gyration", &gyration, config.mismatch.gyration_sigma),
    ] {
        let (mean, sd) = sample_sd(x);
        assert!(
            (sd / sigma - 1.0).abs() < 0.25,
            "{name}: sample sd {sd}, configured {sigma}"
        );
        assert!(
            mean.abs() < 4.0 * sigma / (x.len() as f64).sqrt(),
            "{name}: mean {mean}"
        );
        let limit = config.anthropometrics.truncation * sigma + 1e-12;
        assert!(x.iter().all(|v| v.abs() <= limit), "{name}: truncation");
    }
    // Without mismatch there is no true arm and no robots folder.
    let plain = SimulationConfig {
        mismatch: Default::default(),
        ..realistic(1, 1, 1, 3)
    };
    let (dir2, index2) = run(&plain, "no-mismatch", 1);
    assert!(index2.subjects[0].true_arm.is_none());
    assert!(!dir2.join("truth/robots").exists());
    // The same seed gives the same subjects' arms: subject 1 of 40 is subject 1 of 1.
    assert_eq!(index2.subjects[0].arm, index.subjects[0].arm);
}

#[test]
fn the_generating_energy_epsilon_is_recorded_and_is_the_one_the_reaches_were_solved_with() {
    let config = realistic(1, 2, 1, 5);
    let (dir, index) = run(&config, "epsilon", 1);
    assert_eq!(index.config.energy_epsilon, 1e-4);
    let readme = std::fs::read_to_string(dir.join("truth/README.md")).unwrap();
    assert!(readme.contains("epsilon = 0.0001"), "{readme}");
    assert!(readme.contains("truth/robots/<subject>.urdf"));
    assert!(readme.contains("natural cubic spline"));
    let s = &index.subjects[0];
    let urdf = s.true_arm.as_ref().unwrap().urdf.clone();
    let model = parse_urdf(&std::fs::read_to_string(dir.join(&urdf)).unwrap(), &urdf).unwrap();
    let energy = FeatureSet::reaching_study()
        .names()
        .iter()
        .position(|n| n == "energy")
        .unwrap();
    for trial in &index.trials {
        let traj = read_truth_trajectory(&dir.join(&trial.trajectory)).unwrap();
        let xs: Vec<Vec<f64>> = traj
            .q
            .iter()
            .zip(&traj.v)
            .map(|(q, v)| vec![q[0], q[1], v[0], v[1]])
            .collect();
        let us: Vec<Vec<f64>> = traj.u.iter().map(|u| u.to_vec()).collect();
        let totals = |epsilon: f64| {
            let mut f = FeatureSet::reaching_study();
            f.features[energy] = Box::new(Energy { epsilon });
            f.prepare(&model).unwrap();
            f.totals(&model, traj.dt, &xs, &us, &traj.u_init, config.n_windows)
                .unwrap()
                .per_window
        };
        let recorded: f64 = traj.feature_totals.iter().map(|r| r[energy]).sum();
        let with = |e: f64| totals(e).column(energy).sum();
        assert!(
            (with(1e-4) - recorded).abs() <= 1e-9 * recorded.abs().max(1e-12),
            "ε = 1e-4: {} vs recorded {recorded}",
            with(1e-4)
        );
        assert!((with(1e-2) - recorded).abs() > 1e-6 * recorded.abs());
    }
}

#[test]
fn the_same_seed_gives_byte_identical_files_and_another_seed_differs() {
    let (a, _) = run(&realistic(2, 1, 2, 11), "seed-a", 1);
    let (b, _) = run(&realistic(2, 1, 2, 11), "seed-b", 2);
    let (c, _) = run(&realistic(2, 1, 2, 12), "seed-c", 2);
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert!(fa.keys().any(|k| k.starts_with("truth/robots/")));
    assert_eq!(fa, fb);
    assert_ne!(
        fa.get("truth/robots/S01.urdf"),
        fc.get("truth/robots/S01.urdf")
    );
    assert_ne!(fa.get("S01/P1_01.csv"), fc.get("S01/P1_01.csv"));
}

#[test]
fn the_recordings_have_quiet_rests_and_a_smooth_drift_and_load_through_the_pipeline() {
    let config = realistic(1, 2, 2, 9);
    let (dir, index) = run(&config, "noise", 1);
    let ds = Dataset::load(&dir).unwrap();
    let demos = ds.demonstrations().unwrap();
    assert_eq!(demos.len(), 4);
    for trial in &index.trials {
        let traj = read_truth_trajectory(&dir.join(&trial.trajectory)).unwrap();
        let d = demos
            .iter()
            .find(|d| d.posture == trial.posture && d.trial == trial.trial)
            .unwrap();
        let text = std::fs::read_to_string(dir.join(trial.joints.as_ref().unwrap())).unwrap();
        let q1: Vec<f64> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        // The 30 rest samples before onset: white 0.05° about a smooth drift, so successive
        // differences are ≈ 0.05° √2 ≈ 0.0012 rad; the movement's white noise is 0.3°.
        let n_pre = (config.rest_before / config.dt).round() as usize;
        let diffs: Vec<f64> = q1[..n_pre].windows(2).map(|w| w[1] - w[0]).collect();
        let (_, sd) = sample_sd(&diffs);
        assert!(sd < 0.003, "rest: {sd} rad");
        // The rest holds the drift of the movement's first sample (the devset's model): the
        // samples scatter by the rest's white 0.05° only (a drift over the rests, ~0.4°, not).
        let (_, rest_sd) = sample_sd(&q1[..n_pre]);
        assert!(rest_sd < 0.15f64.to_radians(), "rest sd {rest_sd} rad");
        // The recording is not the noiseless one at rest: the drift moves it by ~1°.
        let offset = q1[..n_pre].iter().sum::<f64>() / n_pre as f64 - traj.q0[0];
        assert!(offset.abs() < 0.1, "{offset}");
        // The demonstration starts where the pipeline finds the onset, not at the true one.
        assert!(d.movement.onset.is_finite() && d.movement.offset > d.movement.onset);
    }
    let shifted = demos
        .iter()
        .filter(|d| (d.movement.onset - config.rest_before).abs() > config.dt / 2.0)
        .count();
    assert!(shifted > 0, "every detected onset is the true one");
}

#[test]
fn bad_values_are_refused_naming_the_field() {
    let base = Preset::Realistic.config();
    let cases: Vec<(&str, SimulationConfig)> = vec![
        ("energy_epsilon", {
            let mut c = base.clone();
            c.energy_epsilon = 0.0;
            c
        }),
        ("energy_epsilon", {
            let mut c = base.clone();
            c.energy_epsilon = f64::NAN;
            c
        }),
        ("mismatch.length_sigma", {
            let mut c = base.clone();
            c.mismatch.length_sigma = -0.01;
            c
        }),
        ("mismatch.mass_sigma", {
            let mut c = base.clone();
            c.mismatch.mass_sigma = 0.5;
            c
        }),
        ("mismatch.gyration_sigma", {
            let mut c = base.clone();
            c.mismatch.gyration_sigma = f64::INFINITY;
            c
        }),
        ("mismatch", {
            let mut c = base.clone();
            c.mismatch.length_sigma = 0.2;
            c.anthropometrics.truncation = 5.0;
            c
        }),
        ("noise.drift_knot_spacing_s", {
            let mut c = base.clone();
            c.noise.drift_knot_spacing_s = 0.0;
            c
        }),
        ("noise.rest_white_deg", {
            let mut c = base.clone();
            c.noise.rest_white_deg = Some(-1.0);
            c
        }),
    ];
    for (field, c) in cases {
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
        // Nothing is written.
        let dir = scratch(&format!("bad-{}", field.replace('.', "-")));
        let opts = SimulateOptions::default();
        assert!(simulate(&c, &dir, &opts, &mut |_, _| {}).is_err());
        assert!(!dir.exists());
    }
    let e =
        SimulationConfig::from_toml_str_over(&base, "[mismatch]\nlength_sgima = 0.1\n", "c.toml")
            .unwrap_err()
            .to_string();
    assert!(
        e.contains("c.toml") && e.contains("mismatch.length_sgima"),
        "{e}"
    );
    let e = SimulationConfig::from_toml_str_over(&base, "[noise]\ndrift = \"wobble\"\n", "c.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("noise.drift"), "{e}");
    // A file merged over the preset keeps the preset's other keys.
    let c = SimulationConfig::from_toml_str_over(&base, "[noise]\nmarker_mm = 2.0\n", "c.toml")
        .unwrap();
    assert_eq!(c.noise.marker_mm, 2.0);
    assert_eq!(c.noise.drift, DriftModel::Spline);
    assert_eq!(c.energy_epsilon, 1e-4);
    // And round-trips through TOML.
    let back = SimulationConfig::from_toml_str(&base.to_toml_string(), "x").unwrap();
    assert_eq!(back, base);
}

#[test]
fn the_natural_cubic_spline_interpolates_is_exact_on_lines_and_flat_in_curvature_at_the_ends() {
    let t = [0.0, 0.2, 0.45, 0.6, 1.0];
    let y = [0.3, -1.0, 0.5, 2.0, -0.2];
    let at = natural_cubic_spline(&t, &y, &t);
    for (a, b) in at.iter().zip(y) {
        assert!((a - b).abs() < 1e-12);
    }
    let line: Vec<f64> = t.iter().map(|x| 2.0 * x - 1.0).collect();
    let x: Vec<f64> = (0..=100).map(|i| i as f64 / 100.0).collect();
    for (xi, v) in x.iter().zip(natural_cubic_spline(&t, &line, &x)) {
        assert!((v - (2.0 * xi - 1.0)).abs() < 1e-12);
    }
    // Second differences at the ends vanish (natural end conditions), not in the middle.
    let h = 1e-3;
    let s = |x: f64| natural_cubic_spline(&t, &y, &[x])[0];
    let curv = |x: f64| (s(x + h) - 2.0 * s(x) + s(x - h)) / (h * h);
    assert!(
        curv(h).abs() < 0.05 * curv(0.3).abs(),
        "{} {}",
        curv(h),
        curv(0.3)
    );
    assert!(curv(1.0 - h).abs() < 0.05 * curv(0.3).abs());
    // C¹ at an interior knot.
    let d = |x: f64| (s(x + 1e-7) - s(x - 1e-7)) / 2e-7;
    assert!((d(0.45 - 1e-4) - d(0.45 + 1e-4)).abs() < 1e-2);
}

#[test]
fn the_cli_preset_and_flags_map_to_the_config_and_a_bad_flag_names_its_field() {
    let moirl = env!("CARGO_BIN_EXE_moirl");
    let out = std::process::Command::new(moirl)
        .args(["simulate", "--preset", "realistic", "--mass-sigma", "0.1"])
        .args(["--energy-epsilon", "0.001", "--print-config"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let c = SimulationConfig::from_toml_str(&text, "printed").unwrap();
    let mut want = Preset::Realistic.config();
    want.mismatch.mass_sigma = 0.1;
    want.energy_epsilon = 1e-3;
    assert_eq!(c, want);
    let dir = scratch("cli-bad");
    let out = std::process::Command::new(moirl)
        .args([
            "simulate",
            "--preset",
            "realistic",
            "--gyration-sigma=-0.1",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("mismatch.gyration_sigma"), "{err}");
    assert!(!dir.exists());
}

/// RMS (rad) over every knot of every demonstration of the pipeline's angles against the
/// noiseless truth at the same instants (the truth linearly interpolated between its knots,
/// held at its first and last posture during the rests).
fn angle_error_rms(dir: &Path, index: &TruthIndex) -> f64 {
    let ds = Dataset::load(dir).unwrap();
    let demos = ds.demonstrations().unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for trial in &index.trials {
        let traj = read_truth_trajectory(&dir.join(&trial.trajectory)).unwrap();
        let d = demos
            .iter()
            .find(|d| {
                d.subject == trial.subject && d.posture == trial.posture && d.trial == trial.trial
            })
            .unwrap();
        let truth_at = |t: f64, j: usize| {
            let (t0, step) = (traj.time[0], traj.dt);
            let x = ((t - t0) / step).clamp(0.0, traj.horizon as f64);
            let k = (x.floor() as usize).min(traj.horizon.saturating_sub(1));
            let a = x - k as f64;
            (1.0 - a) * traj.q[k][j] + a * traj.q[k + 1][j]
        };
        for (k, q) in d.q.iter().enumerate() {
            let t = d.movement.onset + k as f64 * d.dt;
            for (j, qj) in q.iter().enumerate() {
                sum += (qj - truth_at(t, j)).powi(2);
                n += 1;
            }
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn the_realistic_markers_carry_the_joint_drift_and_the_default_markers_do_not() {
    // Marker recordings through the pipeline (IK, filter, onset): with the realistic preset
    // the drift of 1° (spline knots N(0, 1°)) moves the markers too, so the angles the
    // pipeline finds are off the truth by about the drift's RMS; without it only the 1 mm
    // marker noise remains, which the IK and the filter reduce to a few hundredths of a degree.
    let markers = |marker_drift: bool| SimulationConfig {
        format: OutputFormat::Markers,
        noise: moirl::data::simulate::NoiseConfig {
            marker_drift,
            ..Preset::Realistic.config().noise
        },
        ..realistic(1, 2, 3, 5)
    };
    assert!(Preset::Realistic.config().noise.marker_drift);
    assert!(!SimulationConfig::default().noise.marker_drift);
    let (with_dir, with_index) = run(&markers(true), "marker-drift", 2);
    let (without_dir, without_index) = run(&markers(false), "marker-exact", 2);
    let with = angle_error_rms(&with_dir, &with_index).to_degrees();
    let without = angle_error_rms(&without_dir, &without_index).to_degrees();
    eprintln!("pipeline angles against the truth: {with}° with the drift, {without}° without");
    assert!(with > 0.4 && with < 2.0, "with the drift: {with}°");
    assert!(without < 0.2, "without the drift: {without}°");
}
