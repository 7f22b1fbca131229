//! The C3D and TRC loaders on files written by other tools (`tests/data/foreign/`), not by
//! moirl's own writers: C3D files (float and integer points, and one with a gap) from the `c3d`
//! package of PyPI (`make_reach_c3d.py`, which also wrote what they hold to
//! `c3d/reach_yforward*.json`), the TRC from a Python script in the OpenSim layout. Read through
//! the dataset loader, the markers and joint angles are the ones written; a manifest label the
//! file does not hold is an error naming the file, the label and the labels the file has; a
//! marker written as not reconstructed is a gap named by its frame.

use moirl::data::{inverse_kinematics, read_c3d, Axis, Dataset, MarkerConfig, Recording};
use std::path::{Path, PathBuf};

fn foreign() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/foreign")
}

/// What `make_reach_c3d.py` wrote.
struct Expected {
    time: Vec<f64>,
    q: Vec<[f64; 2]>,
    /// Laboratory coordinates (mm) per label (with its prefix), per frame.
    lab_mm: serde_json::Map<String, serde_json::Value>,
    lengths: [f64; 3],
    onset: f64,
    offset: f64,
    final_finger: f64,
}

fn expected(stem: &str) -> Expected {
    let text = std::fs::read_to_string(foreign().join(format!("c3d/{stem}.json"))).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let f = |k: &str| v[k].as_f64().unwrap();
    Expected {
        time: v["time_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_f64().unwrap())
            .collect(),
        q: v["q_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|q| [q[0].as_f64().unwrap(), q[1].as_f64().unwrap()])
            .collect(),
        lab_mm: v["markers_lab_mm"].as_object().unwrap().clone(),
        lengths: [f("upper_arm_m"), f("forearm_m"), f("hand_m")],
        onset: f("onset_s"),
        offset: f("offset_s"),
        final_finger: f("final_finger_forward_m"),
    }
}

fn lab_point(e: &Expected, label: &str, i: usize) -> [f64; 3] {
    let p = &e.lab_mm[label][i];
    [0, 1, 2].map(|a| p[a].as_f64().unwrap())
}

#[test]
fn c3d_files_written_by_the_c3d_package_read_as_written() {
    let dir = foreign().join("c3d");
    let dataset = Dataset::load(&dir).unwrap();
    let config = &dataset.manifest.markers;
    assert_eq!((config.forward, config.up), (Axis::Y, Axis::Z));
    assert_eq!(dataset.trials.len(), 2);
    let demos = dataset.demonstrations().unwrap();
    // float points (f32: 1e-4 mm at 1.4 m; observed 5e-7 rad); integer points truncated to
    // 0.1 mm steps: each segment's angle within 0.1 mm · √2 / L (4.6e-4 rad for the upper arm,
    // 5.2e-4 for the forearm), so q2 = φ_forearm − φ_upper within 1e-3 rad (observed 6.4e-4)
    for (trial, stem, q_tol) in [(0, "reach_yforward", 1e-5), (1, "reach_yforward_int", 1e-3)] {
        let e = expected(stem);
        let Recording::Markers(m) = &dataset.trials[trial].recording else {
            panic!("a marker recording")
        };
        check_c3d_trial(m, &e, q_tol, stem);
        let d = &demos[trial];
        // onset/offset at 5 % of the peak speed of a minimum-jerk reach lie inside the motion
        assert!(
            d.movement.onset > e.onset && d.movement.onset < e.onset + 0.1,
            "{stem}: onset {}",
            d.movement.onset
        );
        assert!(
            d.movement.offset < e.offset && d.movement.offset > e.offset - 0.1,
            "{stem}: offset {}",
            d.movement.offset
        );
        assert!((d.final_hand_x() - e.final_finger).abs() < 0.01, "{stem}");
        assert!((d.final_hand_x() - dataset.subjects[0].target).abs() < 0.01);
    }
    // the subject's lengths, estimated from both trials' markers
    let e = expected("reach_yforward");
    let arm = dataset.subjects[0].arm.unwrap();
    let [l1, l2, l3] = e.lengths;
    assert!((arm.upper_arm - l1).abs() < 2e-4, "{}", arm.upper_arm);
    assert!((arm.forearm - l2).abs() < 2e-4, "{}", arm.forearm);
    assert!((arm.hand - l3).abs() < 2e-4, "{}", arm.hand);
}

/// The markers of `m` against those the file holds (`e`, laboratory mm → world m) to 1e-7 m,
/// its joint angles against the reach's to `q_tol` rad.
fn check_c3d_trial(m: &moirl::data::MarkerSamples, e: &Expected, q_tol: f64, stem: &str) {
    assert_eq!(m.time.len(), e.time.len());
    for (i, t) in m.time.iter().enumerate() {
        assert!((t - e.time[i]).abs() < 1e-12, "frame {i}: t = {t}");
    }
    // every marker: laboratory mm (Y forward, Z up) → world m (x forward, y = z × x, z up)
    let finger = m.finger.as_ref().expect("the finger marker is labelled");
    for (label, got) in [
        ("Pat02:RSHO", &m.shoulder),
        ("Pat02:RELB", &m.elbow),
        ("Pat02:RWRI", &m.wrist),
        ("Pat02:RFIN", finger),
    ] {
        for (i, p) in got.iter().enumerate() {
            let lab = lab_point(e, label, i);
            // world x = lab Y, world y = −lab X, world z = lab Z
            let want = [lab[1], -lab[0], lab[2]].map(|x| x * 1e-3);
            for a in 0..3 {
                // the file stores f32: 1e-4 mm at 1.4 m
                assert!(
                    (p[a] - want[a]).abs() < 1e-7,
                    "{stem}: {label} frame {i} axis {a}: {} against {}",
                    p[a],
                    want[a]
                );
            }
        }
    }
    // the joint angles the script moved the arm through
    let mut worst: f64 = 0.0;
    for (i, q) in inverse_kinematics(m).iter().enumerate() {
        let want = e.q[i];
        worst = worst.max((q[0] - want[0]).abs().max((q[1] - want[1]).abs()));
        assert!(
            (q[0] - want[0]).abs() < q_tol && (q[1] - want[1]).abs() < q_tol,
            "{stem}: frame {i}: {q:?} against {want:?}"
        );
    }
    eprintln!("{stem}: largest joint-angle error {worst:.2e} rad");
}

/// A copy of the dataset in `from` into a scratch folder, with `edit` applied to its manifest.
fn edited_copy(from: &Path, name: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl_foreign_{name}_{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let p = entry.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
        }
    }
    let manifest = std::fs::read_to_string(from.join("manifest.toml")).unwrap();
    std::fs::write(dir.join("manifest.toml"), edit(&manifest)).unwrap();
    dir
}

#[test]
fn a_label_the_foreign_files_do_not_hold_is_named_with_the_labels_they_do() {
    for (name, from, file, labels) in [
        (
            "c3d",
            foreign().join("c3d"),
            "reach_yforward.c3d",
            "Pat02:C7, Pat02:RSHO, Pat02:RELB",
        ),
        (
            "trc",
            foreign(),
            "reach_yup.trc",
            "Subj01:C7, Subj01:RSHO, Subj01:RELB",
        ),
    ] {
        let dir = edited_copy(&from, name, |m| {
            m.replace("elbow = \"RELB\"", "elbow = \"LELB\"")
        });
        let e = Dataset::load(&dir).unwrap_err().to_string();
        assert!(
            e.contains(file)
                && e.contains("missing marker")
                && e.contains("'LELB'")
                && e.contains("elbow")
                && e.contains(labels),
            "{name}: {e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn the_foreign_c3d_read_with_the_default_axes_names_the_axes() {
    let e = expected("reach_yforward");
    let config = MarkerConfig {
        shoulder: "RSHO".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        ..MarkerConfig::default()
    };
    // x forward, z up: the arm, which moves in the laboratory's Y–Z plane, lies along world y
    let err = read_c3d(&foreign().join("c3d/reach_yforward.c3d"), &config)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("reach_yforward.c3d")
            && err.contains("sagittal")
            && err.contains("forward = \"x\""),
        "{err}"
    );
    // with the manifest's axes, the first shoulder sample is where the script put it
    let ok = read_c3d(
        &foreign().join("c3d/reach_yforward.c3d"),
        &MarkerConfig {
            forward: Axis::Y,
            ..config
        },
    )
    .unwrap();
    let lab = lab_point(&e, "Pat02:RSHO", 0);
    assert!((ok.shoulder[0][0] - lab[1] * 1e-3).abs() < 1e-9);
}

#[test]
fn a_marker_the_c3d_package_wrote_as_not_reconstructed_is_a_gap_named_by_frame() {
    // gap_yforward.c3d: the elbow's residual is −1 in frames 61–63 (1-based)
    let dataset_config = Dataset::load(foreign().join("c3d"))
        .unwrap()
        .manifest
        .markers;
    let e = read_c3d(&foreign().join("c3d/gap_yforward.c3d"), &dataset_config)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gap_yforward.c3d")
            && e.contains("frame 61")
            && e.contains("RELB")
            && e.contains("elbow marker is missing")
            && e.contains("gap"),
        "{e}"
    );
}

/// A C3D point's fourth word (cameras and residual) read by its sign, as the specification
/// has it: negative is not reconstructed. The foreign files patched byte by byte (Intel order;
/// the offsets from the header: word 1 the parameter block, words 2 and 3 the points and analog
/// samples per frame, word 7 the scale, whose sign marks float points, word 9 the data block):
/// −256.0 and the int16 0x8000 (whose low byte is 0) are gaps, a residual of 200.0 (whose low
/// byte read as signed is −56) is valid; c3dio's own residual called the first two valid and
/// the third a gap. A file cut short of the frames its header declares is an error.
#[test]
fn the_fourth_word_sign_decides_a_gap_and_a_truncated_file_is_refused() {
    let config = Dataset::load(foreign().join("c3d"))
        .unwrap()
        .manifest
        .markers;
    let dir = std::env::temp_dir().join(format!("moirl-c3d-words-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let u16_at = |b: &[u8], word: usize| u16::from_le_bytes([b[2 * word], b[2 * word + 1]]);
    // the byte offset of the fourth word of point `marker` in frame `frame` (from 0)
    let fourth_word = |b: &[u8], frame: usize, marker: usize| {
        let points = usize::from(u16_at(b, 1));
        let analog = usize::from(u16_at(b, 2));
        let scale = f32::from_le_bytes([b[12], b[13], b[14], b[15]]);
        let word = if scale < 0.0 { 4 } else { 2 };
        let start = (usize::from(u16_at(b, 8)) - 1) * 512;
        start + frame * (points * 4 * word + analog * word) + marker * 4 * word + 3 * word
    };
    let source = std::fs::read(foreign().join("c3d/reach_yforward.c3d")).unwrap();
    let reach = read_c3d(&foreign().join("c3d/reach_yforward.c3d"), &config).unwrap();
    // the elbow's point: the files hold C7, RSHO, RELB, … in this order (the errors below
    // name RELB)
    let elbow = 2;
    let read = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        read_c3d(&p, &config)
    };
    // float: −256.0 in frames 61–63 (1-based)
    let mut gap = source.clone();
    for frame in 60..63 {
        let at = fourth_word(&gap, frame, elbow);
        gap[at..at + 4].copy_from_slice(&(-256.0f32).to_le_bytes());
    }
    let e = read("neg256.c3d", &gap).unwrap_err().to_string();
    assert!(
        e.contains("frame 61") && e.contains("RELB") && e.contains("gap"),
        "{e}"
    );
    // float: a residual of 200 in every frame is valid, and the points are the same
    let mut valid = source.clone();
    for frame in 0..reach.len() {
        let at = fourth_word(&valid, frame, elbow);
        valid[at..at + 4].copy_from_slice(&200.0f32.to_le_bytes());
    }
    let read_back = read("res200.c3d", &valid).unwrap();
    assert_eq!(read_back, reach);
    // integer points: 0x8000 in frame 61
    let int = std::fs::read(foreign().join("c3d/reach_yforward_int.c3d")).unwrap();
    let mut gap = int.clone();
    let at = fourth_word(&gap, 60, elbow);
    gap[at..at + 2].copy_from_slice(&0x8000u16.to_le_bytes());
    let e = read("int8000.c3d", &gap).unwrap_err().to_string();
    assert!(e.contains("frame 61") && e.contains("RELB"), "{e}");
    // cut ten frames short of the header's last frame
    let cut = fourth_word(&source, reach.len() - 10, 0) - 12;
    let e = read("cut.c3d", &source[..cut]).unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("cut.c3d"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
