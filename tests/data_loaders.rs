//! Readers and writers on small files the tests write: joint and marker CSV round trips, a C3D
//! file written with c3dio and read back (millimetres, laboratory axes, prefixed labels), a TRC
//! file from c3dio's writer, and a whole dataset loaded and turned into demonstrations.

// Index loops over joints mirror the maths.
#![allow(clippy::needless_range_loop)]

mod data_common;

use data_common::{scratch, Reach, LENGTHS};
use moirl::data::dataset::{write_trial, MANIFEST_FILE};
use moirl::data::{
    read_c3d, read_joint_csv, read_marker_csv, read_trc, write_c3d, write_joint_csv,
    write_marker_csv, write_trc, Axis, Dataset, LengthSource, LengthUnit, Manifest, MarkerConfig,
    MarkerSamples, PipelineConfig, Recording, SubjectEntry, TrialEntry, TrialKind,
};
use moirl::dynamics::human_arm::Sex;

fn assert_markers_close(a: &MarkerSamples, b: &MarkerSamples, tol: f64) {
    assert_eq!(a.len(), b.len());
    let pairs = [
        (&a.shoulder, &b.shoulder),
        (&a.elbow, &b.elbow),
        (&a.wrist, &b.wrist),
        (a.finger.as_ref().unwrap(), b.finger.as_ref().unwrap()),
    ];
    for (pa, pb) in pairs {
        for (x, y) in pa.iter().zip(pb.iter()) {
            for k in 0..3 {
                assert!((x[k] - y[k]).abs() < tol, "{x:?} vs {y:?}");
            }
        }
    }
}

#[test]
fn joint_csv_round_trip() {
    let dir = scratch("joint-csv");
    let reach = Reach::standard();
    for with_v in [false, true] {
        let j = reach.joints(100.0, 1.2, with_v);
        let path = dir.join(format!("j{with_v}.csv"));
        write_joint_csv(&path, &j).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let header = text.lines().next().unwrap();
        assert_eq!(
            header,
            if with_v {
                "time,q1,q2,v1,v2"
            } else {
                "time,q1,q2"
            }
        );
        // Round-trip precision: the values read back are bit-identical.
        assert_eq!(read_joint_csv(&path).unwrap(), j);
    }
    // Columns in any order, spaces and comment lines are accepted.
    let path = dir.join("reordered.csv");
    std::fs::write(
        &path,
        "# exported by hand\nq2, time, q1\n1.0, 0.00, 0.5\n1.1, 0.01, 0.6\n1.2, 0.02, 0.7\n1.3, 0.03, 0.8\n",
    )
    .unwrap();
    let j = read_joint_csv(&path).unwrap();
    assert_eq!(j.time, vec![0.0, 0.01, 0.02, 0.03]);
    assert_eq!(j.q[3], [0.8, 1.3]);
    assert!(j.v.is_none());
}

#[test]
fn marker_csv_round_trip() {
    let dir = scratch("marker-csv");
    let m = Reach::standard().markers(100.0, 1.2, [0.1, -0.2, 1.05]);
    let path = dir.join("m.csv");
    write_marker_csv(&path, &m).unwrap();
    let header = std::fs::read_to_string(&path).unwrap();
    assert!(header.starts_with(
        "time,shoulder_x,shoulder_y,shoulder_z,elbow_x,elbow_y,elbow_z,wrist_x,wrist_y,wrist_z,\
         finger_x,finger_y,finger_z\n"
    ));
    assert_eq!(read_marker_csv(&path).unwrap(), m);
    let no_finger = MarkerSamples {
        finger: None,
        ..m.clone()
    };
    write_marker_csv(&path, &no_finger).unwrap();
    assert_eq!(read_marker_csv(&path).unwrap(), no_finger);
}

#[test]
fn c3d_written_with_c3dio_reads_back() {
    let dir = scratch("c3d");
    let m = Reach::standard().markers(200.0, 1.2, [0.3, 0.15, 0.9]);
    // Default labels, metres.
    let path = dir.join("default.c3d");
    write_c3d(&path, &m, &MarkerConfig::default(), LengthUnit::Metre).unwrap();
    let back = read_c3d(&path, &MarkerConfig::default()).unwrap();
    assert_markers_close(&back, &m, 1e-6); // stored as f32
    for (i, t) in back.time.iter().enumerate() {
        assert!((t - i as f64 / 200.0).abs() < 1e-12);
    }
    // A laboratory with y forward, millimetres, and labels with a subject prefix.
    let lab = MarkerConfig {
        shoulder: "Sub01:RSHO".into(),
        elbow: "Sub01:RELB".into(),
        wrist: "Sub01:RWRI".into(),
        finger: "Sub01:RFIN".into(),
        forward: Axis::Y,
        up: Axis::Z,
    };
    let path = dir.join("lab.c3d");
    write_c3d(&path, &m, &lab, LengthUnit::Millimetre).unwrap();
    // The raw file holds millimetres along the laboratory axes.
    let raw = c3dio::C3d::load_path(path.clone()).unwrap();
    assert_eq!(raw.points.labels[1].trim(), "Sub01:RELB");
    let units: String = raw.points.units.iter().collect();
    assert_eq!(units.trim(), "mm");
    let p = raw.points.points[(0, 1)];
    assert!(
        (f64::from(p[1]) - 1000.0 * m.elbow[0][0]).abs() < 1e-3,
        "lab y = world x"
    );
    let read_cfg = MarkerConfig {
        shoulder: "rsho".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        forward: Axis::Y,
        up: Axis::Z,
    };
    let back = read_c3d(&path, &read_cfg).unwrap();
    assert_markers_close(&back, &m, 1e-6);
    // Without a finger label the finger marker is simply absent.
    let no_finger = MarkerConfig {
        finger: "RFIN2".into(),
        ..read_cfg
    };
    assert!(read_c3d(&path, &no_finger).unwrap().finger.is_none());
}

#[test]
fn trc_written_with_c3dio_reads_back() {
    let dir = scratch("trc");
    let m = Reach::standard().markers(100.0, 1.2, [0.0, 0.0, 1.0]);
    let cfg = MarkerConfig {
        shoulder: "RSHO".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        forward: Axis::NegX,
        up: Axis::Z,
    };
    let path = dir.join("t.trc");
    write_trc(&path, &m, &cfg, LengthUnit::Millimetre).unwrap();
    let back = read_trc(&path, &cfg).unwrap();
    assert_markers_close(&back, &m, 1e-6);
    // c3dio's writer numbers frames from 1: Time = (i + 1)/rate.
    for (i, t) in back.time.iter().enumerate() {
        assert!((t - (i + 1) as f64 / 100.0).abs() < 1e-6);
    }
}

/// A dataset with one subject per kind of trial file, written with the library's writers.
fn write_dataset(dir: &std::path::Path) -> Manifest {
    let reach = Reach::standard();
    let cfg = MarkerConfig {
        shoulder: "RSHO".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        ..MarkerConfig::default()
    };
    let markers = reach.markers(100.0, 1.5, [0.02, 0.0, 1.2]);
    let manifest = Manifest {
        markers: cfg.clone(),
        pipeline: PipelineConfig::default(),
        subjects: vec![
            SubjectEntry {
                id: "S01".into(),
                sex: Some(Sex::Male),
                body_mass: Some(72.0),
                upper_arm: Some(LENGTHS.upper_arm),
                forearm: Some(LENGTHS.forearm),
                hand: Some(LENGTHS.hand),
                target: Some(0.62),
            },
            // Lengths estimated from markers.
            SubjectEntry {
                id: "S02".into(),
                sex: Some(Sex::Female),
                body_mass: Some(60.0),
                upper_arm: None,
                forearm: None,
                hand: None,
                target: None,
            },
        ],
        trials: vec![
            TrialEntry {
                subject: "S01".into(),
                posture: "P1".into(),
                trial: 1,
                file: "S01/P1_1.csv".into(),
                kind: TrialKind::Joints,
                target: None,
            },
            TrialEntry {
                subject: "S02".into(),
                posture: "P1".into(),
                trial: 1,
                file: "S02/P1_1.csv".into(),
                kind: TrialKind::Markers,
                target: None,
            },
            TrialEntry {
                subject: "S02".into(),
                posture: "P1".into(),
                trial: 2,
                file: "S02/P1_2.c3d".into(),
                kind: TrialKind::C3d,
                target: None,
            },
            TrialEntry {
                subject: "S02".into(),
                posture: "P2".into(),
                trial: 1,
                file: "S02/P2_1.trc".into(),
                kind: TrialKind::Trc,
                target: None,
            },
        ],
    };
    let joints = Recording::Joints(reach.joints(100.0, 1.5, true));
    let marks = Recording::Markers(markers);
    for (t, rec) in manifest
        .trials
        .iter()
        .zip([&joints, &marks, &marks, &marks])
    {
        write_trial(dir, t, rec, &cfg).unwrap();
    }
    // A wrong pairing of kind and recording is refused.
    assert!(write_trial(dir, &manifest.trials[0], &marks, &cfg).is_err());
    manifest.save(dir).unwrap();
    manifest
}

#[test]
fn dataset_loads_and_makes_demonstrations() {
    let dir = scratch("dataset");
    let manifest = write_dataset(&dir);
    let text = std::fs::read_to_string(dir.join(MANIFEST_FILE)).unwrap();
    assert_eq!(
        Manifest::from_toml_str(&text, "m").unwrap(),
        manifest,
        "manifest round trip"
    );
    let ds = Dataset::load(&dir).unwrap();
    assert_eq!(ds.subjects.len(), 2);
    assert_eq!(ds.trials.len(), 4);
    let s1 = ds.subject("S01").unwrap();
    assert_eq!(s1.target, 0.62);
    assert_eq!(s1.sources, [LengthSource::Manifest; 4]);
    let s2 = ds.subject("S02").unwrap();
    assert_eq!(
        s2.sources,
        [
            LengthSource::Markers,
            LengthSource::Markers,
            LengthSource::Markers,
            LengthSource::Default
        ]
    );
    assert!((s2.arm.unwrap().upper_arm - LENGTHS.upper_arm).abs() < 1e-6);
    assert!((s2.arm.unwrap().forearm - LENGTHS.forearm).abs() < 1e-6);
    assert!((s2.arm.unwrap().hand - LENGTHS.hand).abs() < 1e-6);
    assert!((s2.target - 0.85 * LENGTHS.total()).abs() < 1e-6);
    assert!(s2.urdf().unwrap().contains("<robot name=\"human_arm\">"));
    assert_eq!(s2.model().unwrap().nv(), 2);

    let demos = ds.demonstrations().unwrap();
    assert_eq!(demos.len(), 4);
    let reach = Reach::standard();
    for d in &demos {
        assert_eq!(d.dt, 0.01);
        assert_eq!(d.q.len(), d.t_d() + 1);
        // About the trimmed duration of the reach (~0.7 s at 5 % of peak hand speed).
        assert!(
            (60..=80).contains(&d.t_d()),
            "{}: T_d = {}",
            d.id(),
            d.t_d()
        );
        // c3dio's TRC clock starts at one frame (0.01 s).
        let shift = if d.file.extension().unwrap() == "trc" {
            0.01
        } else {
            0.0
        };
        for k in 0..=d.t_d() {
            let (q, _) = reach.at(d.movement.onset - shift + k as f64 * d.dt);
            for j in 0..2 {
                assert!((d.q[k][j] - q[j]).abs() < 3e-3, "{} knot {k}", d.id());
            }
        }
    }
    // The three marker files hold the same movement: the same demonstration up to f32 storage
    // (and the TRC clock's one-frame offset).
    let (a, b) = (&demos[1], &demos[2]);
    assert_eq!(a.t_d(), b.t_d());
    for k in 0..=a.t_d() {
        for j in 0..2 {
            assert!((a.q[k][j] - b.q[k][j]).abs() < 1e-5);
        }
    }
    assert_eq!(demos[3].subject, "S02");
    assert_eq!(demos[3].posture, "P2");
    assert!((demos[3].movement.onset - a.movement.onset - 0.01).abs() < 1e-4);
}

#[test]
fn manifest_pipeline_and_markers_tables_are_read() {
    let dir = scratch("manifest-tables");
    let reach = Reach::standard();
    write_joint_csv(&dir.join("a.csv"), &reach.joints(100.0, 1.5, false)).unwrap();
    std::fs::write(
        dir.join(MANIFEST_FILE),
        r#"
[markers]
shoulder = "RSHO"
forward = "-y"

[pipeline]
dt = 0.02
filter_order = 2
cutoff_hz = 8.0
onset_threshold = 0.1
onset_speed = "joint"
interpolation = "linear"

[[subjects]]
id = "S01"
sex = "female"
body_mass = 58.0
upper_arm = 0.29
forearm = 0.25
hand = 0.17

[[trials]]
subject = "S01"
posture = "P3"
trial = 7
file = "a.csv"
kind = "joints"
"#,
    )
    .unwrap();
    let ds = Dataset::load(&dir).unwrap();
    assert_eq!(ds.manifest.markers.shoulder, "RSHO");
    assert_eq!(ds.manifest.markers.elbow, "elbow");
    assert_eq!(ds.manifest.markers.forward, Axis::NegY);
    assert_eq!(ds.manifest.pipeline.dt, 0.02);
    let d = &ds.demonstrations().unwrap()[0];
    assert_eq!(d.dt, 0.02);
    assert_eq!((d.posture.as_str(), d.trial), ("P3", 7));
    assert!((d.target - 0.85 * (0.29 + 0.25 + 0.17)).abs() < 1e-12);
    assert_eq!(d.movement.threshold, 0.1);
}
