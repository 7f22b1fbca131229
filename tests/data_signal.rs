//! Differentiation, onset/offset detection and resampling, on closed forms and on a synthetic
//! minimum-jerk reach (whose 5 %-of-peak-speed crossings are known analytically).

// Index loops over joints mirror the maths.
#![allow(clippy::needless_range_loop)]

mod data_common;

use data_common::{Reach, LENGTHS};
use moirl::data::dataset::{Subject, TrialEntry, TrialKind};
use moirl::data::signal::{
    central_difference, detect_movement, resample, Interpolant, Interpolation, MovementError,
};
use moirl::data::{process_recording, LengthSource, PipelineConfig, Recording, SpeedSignal};
use moirl::dynamics::human_arm::{ArmAnthropometrics, Sex};

fn subject() -> Subject {
    Subject {
        id: "S01".into(),
        arm: Some(ArmAnthropometrics {
            sex: Sex::Male,
            body_mass: 72.0,
            upper_arm: LENGTHS.upper_arm,
            forearm: LENGTHS.forearm,
            hand: LENGTHS.hand,
        }),
        target: 0.6,
        sources: [LengthSource::Manifest; 4],
    }
}

fn entry() -> TrialEntry {
    TrialEntry {
        subject: "S01".into(),
        posture: "P1".into(),
        trial: 1,
        file: "t.csv".into(),
        kind: TrialKind::Joints,
        target: None,
    }
}

/// Where the min-jerk speed `30τ²(1−τ)²` equals `θ` × its peak 1.875: τ(1−τ) = √(1.875θ/30).
fn min_jerk_crossing(theta: f64) -> f64 {
    let p = (1.875 * theta / 30.0).sqrt();
    0.5 - (0.25 - p).sqrt()
}

#[test]
fn central_difference_is_exact_for_quadratics() {
    // Non-uniform times, including the one-sided ends.
    let t: Vec<f64> = (0..20)
        .map(|i| 0.1 * i as f64 + 0.003 * ((i * 7) % 5) as f64)
        .collect();
    let x: Vec<f64> = t.iter().map(|t| 1.0 - 2.0 * t + 3.0 * t * t).collect();
    let d = central_difference(&t, &x);
    for (ti, di) in t.iter().zip(&d) {
        assert!((di - (-2.0 + 6.0 * ti)).abs() < 1e-9, "at {ti}: {di}");
    }
}

#[test]
fn cubic_spline_reproduces_cubics_and_linear_lines() {
    let t: Vec<f64> = (0..12)
        .map(|i| 0.05 * i as f64 + 0.01 * (i % 3) as f64)
        .collect();
    let f = |s: f64| 0.3 - s + 2.0 * s * s - 1.5 * s * s * s;
    let y: Vec<f64> = t.iter().map(|&s| f(s)).collect();
    let spline = Interpolant::new(&t, &y, Interpolation::Cubic);
    let lin = Interpolant::new(&t, &y, Interpolation::Linear);
    for k in 0..200 {
        let s = t[0] + (t[11] - t[0]) * k as f64 / 199.0;
        assert!((spline.eval(s) - f(s)).abs() < 1e-12, "cubic at {s}");
    }
    // Linear interpolation hits the samples and lies on the chords.
    for i in 0..11 {
        assert_eq!(lin.eval(t[i]), y[i]);
        let mid = 0.5 * (t[i] + t[i + 1]);
        assert!((lin.eval(mid) - 0.5 * (y[i] + y[i + 1])).abs() < 1e-14);
    }
    // Clamped outside the range.
    assert_eq!(spline.eval(-1.0), y[0]);
    assert_eq!(spline.eval(9.0), y[11]);
    assert_eq!(
        resample(&t[..2], &y[..2], &[t[0]], Interpolation::Cubic),
        vec![y[0]]
    );
}

#[test]
fn onset_and_offset_of_a_minimum_jerk_speed_profile() {
    let reach = Reach::standard();
    let rate = 200.0;
    let j = reach.joints(rate, 1.5, true);
    let v = j.v.as_ref().unwrap();
    let speed: Vec<f64> = v.iter().map(|v| v[0].hypot(v[1])).collect();
    let m = detect_movement(&j.time, &speed, 0.05).unwrap();
    let tau = min_jerk_crossing(0.05);
    let onset = reach.start + tau * reach.duration;
    let offset = reach.start + (1.0 - tau) * reach.duration;
    assert!(
        (m.onset - onset).abs() < 2e-4,
        "onset {} vs {onset}",
        m.onset
    );
    assert!(
        (m.offset - offset).abs() < 2e-4,
        "offset {} vs {offset}",
        m.offset
    );
    assert!((m.peak_time - (reach.start + 0.5 * reach.duration)).abs() < 1e-9);
    // A recording that starts mid-movement has no onset.
    let late: Vec<f64> = speed[100..].to_vec();
    assert!(matches!(
        detect_movement(&j.time[100..], &late, 0.05),
        Err(MovementError::NoOnset { .. })
    ));
    assert_eq!(
        detect_movement(&j.time, &vec![0.0; j.time.len()], 0.05),
        Err(MovementError::NoMovement)
    );
}

#[test]
fn pipeline_trims_and_resamples_a_minimum_jerk_reach() {
    let reach = Reach::standard();
    let rate = 200.0;
    let rec = Recording::Joints(reach.joints(rate, 1.5, false));
    let config = PipelineConfig {
        filter_order: 0,
        onset_speed: SpeedSignal::Joint,
        ..PipelineConfig::default()
    };
    let d = process_recording(&rec, &subject(), &entry(), "t.csv", &config).unwrap();
    let tau = min_jerk_crossing(0.05);
    let trimmed = (1.0 - 2.0 * tau) * reach.duration;
    assert!((d.movement.duration() - trimmed).abs() < 5e-4);
    assert_eq!(d.t_d(), (d.movement.duration() / 0.01).round() as usize);
    assert!((d.duration() - trimmed).abs() <= 0.0051);
    assert_eq!(d.q.len(), d.t_d() + 1);
    assert_eq!(d.v.len(), d.t_d() + 1);
    assert!((d.sample_rate_hz - rate).abs() < 1e-9);
    // Knot k is the reach at onset + k·dt; cubic resampling of 200 Hz data is accurate.
    let mut worst_q: f64 = 0.0;
    let mut worst_v: f64 = 0.0;
    for k in 0..=d.t_d() {
        let (q, v) = reach.at(d.movement.onset + k as f64 * d.dt);
        for j in 0..2 {
            worst_q = worst_q.max((d.q[k][j] - q[j]).abs());
            worst_v = worst_v.max((d.v[k][j] - v[j]).abs());
        }
    }
    assert!(worst_q < 1e-6, "q error {worst_q:e}");
    // Central differences at 200 Hz: O(h²) error on a fast reach.
    assert!(worst_v < 2e-3, "v error {worst_v:e}");
    // Windows by phase.
    assert_eq!(d.window(0, 4), 0);
    assert_eq!(d.window(d.t_d() - 1, 4), 3);
    assert_eq!(d.window(d.t_d(), 4), 3);
    assert_eq!(d.window(d.t_d() - d.t_d() / 2, 2), 1);
    assert_eq!(d.window(d.t_d() / 2 - 1, 2), 0);
}

#[test]
fn pipeline_with_filter_and_hand_speed() {
    let reach = Reach::standard();
    let rate = 100.0;
    let rec = Recording::Markers(reach.markers(rate, 1.5, [0.05, 0.0, 1.1]));
    for interpolation in [Interpolation::Cubic, Interpolation::Linear] {
        let config = PipelineConfig {
            interpolation,
            ..PipelineConfig::default()
        };
        let d = process_recording(&rec, &subject(), &entry(), "t.csv", &config).unwrap();
        // The 6 Hz zero-phase filter barely touches a 0.8 s reach.
        let mut worst: f64 = 0.0;
        for k in 0..=d.t_d() {
            let (q, _) = reach.at(d.movement.onset + k as f64 * d.dt);
            for j in 0..2 {
                worst = worst.max((d.q[k][j] - q[j]).abs());
            }
        }
        assert!(worst < 2e-3, "{interpolation:?}: q error {worst:e} rad");
        assert!(d.movement.onset > reach.start && d.movement.onset < reach.start + 0.15);
        assert!(d.movement.offset < reach.start + reach.duration);
        assert!(d.movement.offset > reach.start + reach.duration - 0.15);
        assert!(d.states().iter().all(|x| x.len() == 4));
        let model = d.model().unwrap();
        let tau = d.torques(&model);
        assert_eq!(tau.len(), d.t_d());
        // Near rest at onset, the torque is close to the gravity torque (shoulder > 0 for a
        // forward-flexed arm).
        assert!(tau[0][0] > 0.0);
    }
}

/// `segment = false`: a recording that is the movement already (cut inside the reach, moving at
/// both ends) is taken whole — onset at its first sample, offset at its last, the knots inside
/// it, the first knot's velocity the recorded one — where segmentation would trim it.
#[test]
fn pipeline_without_segmentation_takes_the_recording_whole() {
    let reach = Reach::standard();
    // 200 Hz from 0.35 s to 1.05 s: inside the reach (0.3–1.1 s), so the arm moves at both ends
    let full = reach.joints(200.0, 1.5, true);
    let keep: Vec<usize> = (0..full.time.len())
        .filter(|&i| (0.35 - 1e-9..=1.05 + 1e-9).contains(&full.time[i]))
        .collect();
    let cut = moirl::data::JointSamples {
        time: keep.iter().map(|&i| full.time[i]).collect(),
        q: keep.iter().map(|&i| full.q[i].clone()).collect(),
        v: full
            .v
            .as_ref()
            .map(|v| keep.iter().map(|&i| v[i].clone()).collect()),
    };
    let first = cut.time[0];
    let last = *cut.time.last().unwrap();
    let rec = Recording::Joints(cut.clone());
    let config = PipelineConfig {
        filter_order: 0,
        onset_speed: SpeedSignal::Joint,
        segment: false,
        ..PipelineConfig::default()
    };
    let d = process_recording(&rec, &subject(), &entry(), "t.csv", &config).unwrap();
    assert_eq!(d.movement.onset, first);
    assert_eq!(d.movement.offset, last);
    assert_eq!(d.t_d(), ((last - first) / 0.01 + 1e-6).floor() as usize);
    assert_eq!(d.t_d(), 70);
    for j in 0..2 {
        assert!((d.q[0][j] - cut.q[0][j]).abs() < 1e-12);
        assert!((d.v[0][j] - cut.v.as_ref().unwrap()[0][j]).abs() < 1e-9);
    }
    assert!(
        d.v[0][0].abs() > 0.05,
        "the recording starts moving: {:?}",
        d.v[0]
    );
    // with segmentation the same recording is trimmed to where the speed passes 5 % of its peak
    let segmented = process_recording(
        &rec,
        &subject(),
        &entry(),
        "t.csv",
        &PipelineConfig {
            segment: true,
            ..config.clone()
        },
    );
    if let Ok(s) = segmented {
        assert!(s.movement.onset > first || s.movement.offset < last);
    }
    // the manifest key
    let parsed: PipelineConfig = toml::from_str("segment = false").unwrap();
    assert!(!parsed.segment);
    assert!(PipelineConfig::default().segment);
}
