//! Bad input: every error names the file, the line (or C3D frame) and the field at fault, and a
//! dataset is validated whole — all its errors are reported before anything is computed.

// Index loops over joints mirror the maths.
#![allow(clippy::needless_range_loop)]

mod data_common;

use data_common::{manifest_with, scratch, Reach};
use moirl::data::dataset::MANIFEST_FILE;
use moirl::data::{
    read_c3d, read_joint_csv, read_marker_csv, read_trc, write_c3d, write_joint_csv,
    write_marker_csv, write_trc, Anthropometrics, Axis, DataError, Dataset, LengthUnit, Location,
    MarkerConfig, MarkerSamples, PipelineConfig,
};
use std::path::{Path, PathBuf};

/// Asserts that `e` names a file ending in `file`, `location`, `field`, and a reason
/// containing `reason`.
#[track_caller]
fn assert_error(e: &DataError, file: &str, location: Location, field: &str, reason: &str) {
    let msg = e.to_string();
    assert!(
        e.file().is_some_and(|f| f.ends_with(file)),
        "file: expected …{file}, got {msg}"
    );
    assert_eq!(e.location(), location, "location in: {msg}");
    assert_eq!(e.field(), Some(field), "field in: {msg}");
    assert!(
        msg.to_lowercase().contains(&reason.to_lowercase()),
        "reason: expected '{reason}' in: {msg}"
    );
    // The message itself names all three.
    assert!(msg.contains(field));
    if let Location::Line(n) = location {
        assert!(msg.contains(&format!("line {n}")), "{msg}");
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A valid joint CSV body (header + 20 rows at 100 Hz).
fn joint_rows(n: usize) -> Vec<String> {
    (0..n)
        .map(|i| format!("{},{},{}", i as f64 * 0.01, 0.3 + 0.01 * i as f64, 1.2))
        .collect()
}

fn joint_file(dir: &Path, name: &str, header: &str, rows: &[String]) -> PathBuf {
    write(dir, name, &format!("{header}\n{}\n", rows.join("\n")))
}

#[test]
fn joint_csv_column_errors() {
    let dir = scratch("err-joint-columns");
    let rows = joint_rows(20);
    let p = joint_file(&dir, "a.csv", "time,q1,q3", &rows);
    let e = read_joint_csv(&p).unwrap_err();
    assert_error(&e, "a.csv", Location::Line(1), "q3", "unexpected column");
    let p = joint_file(
        &dir,
        "b.csv",
        "time,q1",
        &rows
            .iter()
            .map(|r| r.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>(),
    );
    // one joint angle is a one-joint recording (checked against the model's joints when a
    // study loads it); a gap in the joint columns is an error
    assert_eq!(read_joint_csv(&p).unwrap().q[0].len(), 1);
    let p = joint_file(
        &dir,
        "b2.csv",
        "time,q2",
        &rows
            .iter()
            .map(|r| r.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>(),
    );
    assert_error(
        &read_joint_csv(&p).unwrap_err(),
        "b2.csv",
        Location::Line(1),
        "q1",
        "missing column",
    );
    let p = joint_file(
        &dir,
        "c.csv",
        "time,q1,q2,v1",
        &rows.iter().map(|r| format!("{r},0.0")).collect::<Vec<_>>(),
    );
    assert_error(
        &read_joint_csv(&p).unwrap_err(),
        "c.csv",
        Location::Line(1),
        "v2",
        "come together",
    );
    let p = joint_file(&dir, "d.csv", "time,q1,q1", &rows);
    assert_error(
        &read_joint_csv(&p).unwrap_err(),
        "d.csv",
        Location::Line(1),
        "q1",
        "duplicate column",
    );
    let p = write(&dir, "empty.csv", "");
    assert!(read_joint_csv(&p).is_err());
}

#[test]
fn joint_csv_value_errors() {
    let dir = scratch("err-joint-values");
    // Row i is on line i + 2 (the header is line 1).
    let case = |name: &str, edit: &dyn Fn(&mut Vec<String>)| -> DataError {
        let mut rows = joint_rows(20);
        edit(&mut rows);
        read_joint_csv(&joint_file(&dir, name, "time,q1,q2", &rows)).unwrap_err()
    };
    let e = case("nonmonotone.csv", &|r| r[5] = "0.035,0.35,1.2".into());
    assert_error(&e, "nonmonotone.csv", Location::Line(7), "time", "increase");
    let e = case("nan.csv", &|r| r[3] = "0.03,NaN,1.2".into());
    assert_error(
        &e,
        "nan.csv",
        Location::Line(5),
        "q1",
        "not a finite number",
    );
    let e = case("empty-field.csv", &|r| r[8] = "0.08,0.38,".into());
    assert_error(
        &e,
        "empty-field.csv",
        Location::Line(10),
        "q2",
        "missing sample",
    );
    let e = case("gap.csv", &|r| {
        r.remove(10);
        r.remove(10);
    });
    assert_error(&e, "gap.csv", Location::Line(12), "time", "gap");
    let e = case("text.csv", &|r| r[2] = "0.02,abc,1.2".into());
    assert_error(
        &e,
        "text.csv",
        Location::Line(4),
        "q1",
        "'abc' is not a number",
    );
    let e = case("fields.csv", &|r| r[4] = "0.04,0.34,1.2,9".into());
    assert_error(&e, "fields.csv", Location::Line(6), "row", "4 fields");
    let e = case("degrees.csv", &|r| r[6] = "0.06,35.0,1.2".into());
    assert_error(&e, "degrees.csv", Location::Line(8), "q1", "degrees");
    let e = case("short.csv", &|r| r.truncate(2));
    assert_error(&e, "short.csv", Location::File, "time", "at least");
    // Time in milliseconds.
    let rows: Vec<String> = (0..20).map(|i| format!("{},0.3,1.2", 10 * i)).collect();
    let e = read_joint_csv(&joint_file(&dir, "ms.csv", "time,q1,q2", &rows)).unwrap_err();
    assert_error(&e, "ms.csv", Location::File, "time", "milliseconds");
    // Velocities in deg/s.
    let rows: Vec<String> = (0..20)
        .map(|i| format!("{},0.3,1.2,{},0", 0.01 * i as f64, 90.0))
        .collect();
    let e = read_joint_csv(&joint_file(&dir, "degs.csv", "time,q1,q2,v1,v2", &rows)).unwrap_err();
    assert_error(&e, "degs.csv", Location::Line(2), "v1", "deg/s");
}

fn markers() -> MarkerSamples {
    Reach::standard().markers(100.0, 1.2, [0.02, 0.0, 1.2])
}

#[test]
fn marker_csv_errors() {
    let dir = scratch("err-marker-csv");
    let m = markers();
    let p = dir.join("ok.csv");
    write_marker_csv(&p, &m).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    // Drop the elbow columns (4, 5, 6): a missing marker.
    let drop = |lines: &[String], cols: &[usize]| -> String {
        lines
            .iter()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| !cols.contains(i))
                    .map(|(_, f)| f)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    let p = write(&dir, "no-elbow.csv", &drop(&lines, &[4, 5, 6]));
    assert_error(
        &read_marker_csv(&p).unwrap_err(),
        "no-elbow.csv",
        Location::Line(1),
        "elbow",
        "missing marker",
    );
    let p = write(&dir, "no-finger-y.csv", &drop(&lines, &[11]));
    assert_error(
        &read_marker_csv(&p).unwrap_err(),
        "no-finger-y.csv",
        Location::Line(1),
        "finger_y",
        "missing column",
    );
    // Millimetres.
    let mm = MarkerSamples {
        shoulder: m.shoulder.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        elbow: m.elbow.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        wrist: m.wrist.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        finger: None,
        time: m.time.clone(),
    };
    let p = dir.join("mm.csv");
    write_marker_csv(&p, &mm).unwrap();
    assert_error(
        &read_marker_csv(&p).unwrap_err(),
        "mm.csv",
        Location::Line(2),
        "shoulder_x",
        "millimetres",
    );
    // Swapped labels: elbow = shoulder gives an implausible upper arm.
    let swapped = MarkerSamples {
        elbow: m.shoulder.clone(),
        ..m.clone()
    };
    let p = dir.join("swapped.csv");
    write_marker_csv(&p, &swapped).unwrap();
    assert_error(
        &read_marker_csv(&p).unwrap_err(),
        "swapped.csv",
        Location::File,
        "shoulder-elbow distance",
        "swapped",
    );
    // A NaN marker sample.
    let mut f: Vec<&str> = lines[30].split(',').collect();
    f[9] = "nan";
    lines[30] = f.join(",");
    let p = write(&dir, "nan.csv", &lines.join("\n"));
    assert_error(
        &read_marker_csv(&p).unwrap_err(),
        "nan.csv",
        Location::Line(31),
        "wrist_z",
        "not a finite number",
    );
}

#[test]
fn c3d_and_trc_errors() {
    let dir = scratch("err-mocap");
    let m = markers();
    let cfg = MarkerConfig {
        shoulder: "RSHO".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        ..MarkerConfig::default()
    };
    let p = dir.join("a.c3d");
    write_c3d(&p, &m, &cfg, LengthUnit::Millimetre).unwrap();
    // Labels that are not in the file.
    let e = read_c3d(&p, &MarkerConfig::default()).unwrap_err();
    assert_error(&e, "a.c3d", Location::File, "shoulder", "missing marker");
    assert!(
        e.to_string().contains("RSHO"),
        "lists the file's labels: {e}"
    );
    // A gap: the elbow is not reconstructed in frame 13 (written as residual −1).
    let mut gappy = m.clone();
    gappy.elbow[12] = [f64::NAN; 3];
    let p = dir.join("gap.c3d");
    write_c3d(&p, &gappy, &cfg, LengthUnit::Millimetre).unwrap();
    assert_error(
        &read_c3d(&p, &cfg).unwrap_err(),
        "gap.c3d",
        Location::Frame(13),
        "RELB",
        "gap",
    );
    // Millimetre values in a file that says metres.
    let mm = MarkerSamples {
        shoulder: m.shoulder.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        elbow: m.elbow.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        wrist: m.wrist.iter().map(|p| p.map(|x| 1000.0 * x)).collect(),
        finger: None,
        time: m.time.clone(),
    };
    let p = dir.join("mm.c3d");
    write_c3d(&p, &mm, &cfg, LengthUnit::Metre).unwrap();
    assert_error(
        &read_c3d(&p, &cfg).unwrap_err(),
        "mm.c3d",
        Location::Frame(1),
        "RSHO X",
        "millimetres",
    );
    // the file's column is named, not the world axis (the laboratory's Y forward here)
    let y_forward = MarkerConfig {
        forward: Axis::Y,
        ..cfg.clone()
    };
    write_c3d(&p, &mm, &y_forward, LengthUnit::Metre).unwrap();
    assert_error(
        &read_c3d(&p, &y_forward).unwrap_err(),
        "mm.c3d",
        Location::Frame(1),
        "RSHO Y",
        "millimetres",
    );
    // Not a C3D file, and a truncated one: errors, not panics.
    let p = write(&dir, "junk.c3d", "this is not a c3d file");
    assert_eq!(
        read_c3d(&p, &cfg).unwrap_err().file(),
        Some(p.display().to_string().as_str())
    );
    let bytes = std::fs::read(dir.join("a.c3d")).unwrap();
    let p = dir.join("truncated.c3d");
    std::fs::write(&p, &bytes[..700]).unwrap();
    assert!(read_c3d(&p, &cfg).is_err());
    // A missing file.
    let e = read_c3d(&dir.join("none.c3d"), &cfg).unwrap_err();
    assert!(matches!(e, DataError::Io { .. }), "{e}");

    // TRC: an empty field is a gap; the error names the line and the marker coordinate.
    let p = dir.join("t.trc");
    write_trc(&p, &m, &cfg, LengthUnit::Millimetre).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let data_start = lines.iter().position(|l| l.starts_with("1\t")).unwrap();
    let row = data_start + 20;
    let mut f: Vec<String> = lines[row].split('\t').map(str::to_string).collect();
    f[2 + 3 + 1].clear(); // RELB Y
    lines[row] = f.join("\t");
    let p = write(&dir, "gap.trc", &lines.join("\n"));
    assert_error(
        &read_trc(&p, &cfg).unwrap_err(),
        "gap.trc",
        Location::Line(row + 1),
        "RELB Y",
        "gap",
    );
    // a gap written by moirl's TRC writer reads back as a gap (c3dio wrote it as 0 0 0, a
    // valid marker at the laboratory's origin)
    let p = dir.join("written-gap.trc");
    write_trc(&p, &gappy, &cfg, LengthUnit::Millimetre).unwrap();
    let e = read_trc(&p, &cfg).unwrap_err();
    assert!(
        e.to_string().contains("RELB") && e.to_string().contains("gap"),
        "{e}"
    );
    // a byte-order mark before the first line is not part of it
    let p = write(&dir, "bom.trc", &format!("\u{feff}{text}"));
    assert_eq!(
        read_trc(&p, &cfg).unwrap(),
        read_trc(&dir.join("t.trc"), &cfg).unwrap()
    );
    let p = write(&dir, "bad.trc", "hello\n");
    assert_error(
        &read_trc(&p, &cfg).unwrap_err(),
        "bad.trc",
        Location::Line(1),
        "PathFileType",
        "not a TRC file",
    );
}

/// The 1-based line of the first line of `text` containing `needle` at or after line `from`.
fn line_of(text: &str, needle: &str, from: usize) -> usize {
    text.lines()
        .enumerate()
        .skip(from - 1)
        .find(|(_, l)| l.contains(needle))
        .map(|(i, _)| i + 1)
        .unwrap_or_else(|| panic!("'{needle}' not in the manifest"))
}

/// Writes a dataset folder with `manifest` and one valid joint file `good.csv`.
fn dataset(name: &str, manifest: &str) -> PathBuf {
    let dir = scratch(name);
    write_joint_csv(
        &dir.join("good.csv"),
        &Reach::standard().joints(100.0, 1.5, false),
    )
    .unwrap();
    write(&dir, MANIFEST_FILE, manifest);
    dir
}

fn trial(subject: &str, trial: u32, file: &str, kind: &str) -> String {
    format!(
        "[[trials]]\nsubject = \"{subject}\"\nposture = \"P1\"\ntrial = {trial}\nfile = \"{file}\"\nkind = \"{kind}\"\n"
    )
}

const LENGTHS_TOML: &str = "upper_arm = 0.31\nforearm = 0.27\nhand = 0.19\n";

/// A URDF study's subject needs only its id (`Anthropometrics::Optional`); the human arm still
/// refuses a subject without `body_mass`, naming the manifest and the field.
#[test]
fn anthropometrics_optional_only_for_a_urdf_model() {
    let joints = |pipeline: &str, subject: &str| {
        format!(
            "[pipeline]\n{pipeline}\n[[subjects]]\n{subject}\n{}",
            trial("R1", 1, "good.csv", "joints")
        )
    };
    // id only: loads for a URDF model, with no arm and no subject target
    let dir = dataset(
        "anthro-id-only",
        &joints("onset_speed = \"joint\"", "id = \"R1\""),
    );
    let ds = Dataset::load_for(&dir, Anthropometrics::Optional).unwrap();
    assert_eq!(ds.subjects[0].arm, None);
    assert!(ds.subjects[0].target.is_nan());
    assert!(ds.subjects[0].model().is_err());
    let demos = ds.demonstrations().unwrap();
    assert_eq!(demos.len(), 1);
    assert_eq!(demos[0].arm, None);
    assert!(demos[0].final_hand_x().is_nan());
    // … but not for the human arm: the first missing field is named
    let e = Dataset::load(&dir).unwrap_err();
    let text = std::fs::read_to_string(dir.join(MANIFEST_FILE)).unwrap();
    let line = line_of(&text, "[[subjects]]", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].sex",
        "missing",
    );
    // the human arm refuses a subject without body_mass, naming the field
    let text = manifest_with(
        "upper_arm = 0.31\nforearm = 0.27\n",
        &trial("S01", 1, "good.csv", "joints"),
    )
    .replace("body_mass = 72.0\n", "");
    let dir = dataset("anthro-no-mass", &text);
    let e = Dataset::load(&dir).unwrap_err();
    let line = line_of(&text, "[[subjects]]", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].body_mass",
        "missing",
    );
    // … which a URDF model does not need
    let ds = Dataset::load_for(&dir, Anthropometrics::Optional).unwrap();
    assert_eq!(ds.subjects[0].arm, None);
    // fields given are still validated for a URDF model
    let text = joints("onset_speed = \"joint\"", "id = \"R1\"\nbody_mass = 7000.0");
    let dir = dataset("anthro-bad-mass", &text);
    let e = Dataset::load_for(&dir, Anthropometrics::Optional).unwrap_err();
    let line = line_of(&text, "body_mass", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].body_mass",
        "",
    );
    // the hand-speed onset needs the lengths: the trial file is named
    let dir = dataset("anthro-hand-speed", &joints("", "id = \"R1\""));
    let ds = Dataset::load_for(&dir, Anthropometrics::Optional).unwrap();
    let e = ds.demonstrations().unwrap_err();
    assert_eq!(e.field(), Some("pipeline.onset_speed"), "{e}");
    assert!(e.to_string().contains("segment lengths"), "{e}");
    // a marker trial is turned into angles of the planar arm: its subject needs the arm
    let text = format!(
        "[[subjects]]\nid = \"R1\"\n{}",
        trial("R1", 1, "m.csv", "markers")
    );
    let dir = dataset("anthro-markers", &text);
    write_marker_csv(&dir.join("m.csv"), &markers()).unwrap();
    let e = Dataset::load_for(&dir, Anthropometrics::Optional).unwrap_err();
    assert_eq!(e.field(), Some("subjects[0].sex"), "{e}");
    assert!(e.to_string().contains("missing"), "{e}");
}

#[test]
fn manifest_errors_name_line_and_key() {
    let load_err =
        |name: &str, text: &str| -> DataError { Dataset::load(dataset(name, text)).unwrap_err() };
    // A trial naming an unknown subject.
    let text = manifest_with(LENGTHS_TOML, &trial("S99", 1, "good.csv", "joints"));
    let e = load_err("m-unknown", &text);
    let line = line_of(&text, "subject = \"S99\"", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "trials[0].subject",
        "unknown subject 'S99'",
    );
    // A missing trial file.
    let text = manifest_with(LENGTHS_TOML, &trial("S01", 1, "missing.csv", "joints"));
    let e = load_err("m-missing-file", &text);
    let line = line_of(&text, "missing.csv", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "trials[0].file",
        "does not exist",
    );
    // Segment lengths in millimetres.
    let text = manifest_with(
        "upper_arm = 310.0\nforearm = 0.27\n",
        &trial("S01", 1, "good.csv", "joints"),
    );
    let e = load_err("m-mm", &text);
    let line = line_of(&text, "upper_arm", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].upper_arm",
        "millimetres",
    );
    // The bar distance in millimetres, and out of reach.
    let text = manifest_with(
        &format!("{LENGTHS_TOML}target = 650.0\n"),
        &trial("S01", 1, "good.csv", "joints"),
    );
    let e = load_err("m-target-mm", &text);
    let line = line_of(&text, "target", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].target",
        "millimetres",
    );
    let text = manifest_with(
        &format!("{LENGTHS_TOML}target = 0.8\n"),
        &trial("S01", 1, "good.csv", "joints"),
    );
    let e = load_err("m-target-reach", &text);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].target",
        "out of reach",
    );
    // A length that is missing with nothing to estimate it from: the subject's table.
    let text = format!(
        "[pipeline]\ndt = 0.01\n\n{}",
        manifest_with("forearm = 0.27\n", &trial("S01", 1, "good.csv", "joints"))
    );
    let e = load_err("m-no-estimate", &text);
    let line = line_of(&text, "[[subjects]]", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].upper_arm",
        "no marker trial",
    );
    // Duplicate subjects and trials.
    let text = format!(
        "{}\n[[subjects]]\nid = \"S01\"\nsex = \"male\"\nbody_mass = 80.0\n{LENGTHS_TOML}",
        manifest_with(
            LENGTHS_TOML,
            &format!(
                "{}{}",
                trial("S01", 1, "good.csv", "joints"),
                trial("S01", 1, "good.csv", "joints")
            )
        )
    );
    let errors = load_err("m-duplicates", &text);
    let all = errors.errors();
    assert_eq!(all.len(), 2, "{errors}");
    let dup_trial = line_of(&text, "trial = 1", line_of(&text, "trial = 1", 1) + 1);
    assert_error(
        all[0],
        MANIFEST_FILE,
        Location::Line(line_of(
            &text,
            "id = \"S01\"",
            line_of(&text, "id = \"S01\"", 1) + 1,
        )),
        "subjects[1].id",
        "duplicate subject",
    );
    assert_error(
        all[1],
        MANIFEST_FILE,
        Location::Line(dup_trial),
        "trials[1].trial",
        "duplicate trial",
    );
    // '/' would make trial and fit ids ambiguous.
    let text = manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "joints"))
        .replace("posture = \"P1\"", "posture = \"P/1\"");
    let e = load_err("m-slash", &text);
    let line = line_of(&text, "P/1", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "trials[0].posture",
        "contains '/'",
    );
    // A trial's own target beyond ±3 m: millimetres, named with the hint (it was accepted,
    // and the fits failed or scaled the arm by ×925).
    let text = format!(
        "{}target = 650.0\n",
        manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "joints"))
    );
    let e = load_err("m-trial-target", &text).to_string();
    assert!(
        e.contains("trials[0].target") && e.contains("did you mean 0.65 m"),
        "{e}"
    );
    // '--' stands for '/' in the case file names, and the CSV tables write ids unquoted.
    for (from, to, field, needle) in [
        (
            "posture = \"P1\"",
            "posture = \"P1--P1\"",
            "trials[0].posture",
            "'--'",
        ),
        (
            "posture = \"P1\"",
            "posture = \"P,1\"",
            "trials[0].posture",
            "','",
        ),
        (
            "id = \"S01\"",
            "id = \"S\\\"01\"",
            "subjects[0].id",
            r#"'"'"#,
        ),
        ("id = \"S01\"", "id = \"S01\\t\"", "subjects[0].id", r"'\t'"),
    ] {
        let mut text = manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "joints"))
            .replacen(from, to, 1);
        if from.starts_with("id") {
            text = text.replace("subject = \"S01\"", &to.replace("id = ", "subject = "));
        }
        assert!(text.contains(to), "{to}");
        let e = load_err("m-id", &text).to_string();
        assert!(e.contains(field) && e.contains(needle), "{to}: {e}");
    }
    // Type and key errors come from the TOML parser with their line.
    let text = manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "video"));
    let e = load_err("m-kind", &text);
    let line = line_of(&text, "video", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "trials[0].kind",
        "unknown variant",
    );
    let text = manifest_with(&format!("{LENGTHS_TOML}heigth = 1.8\n"), "");
    let e = load_err("m-unknown-key", &text);
    let line = line_of(&text, "heigth", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].heigth",
        "unknown field",
    );
    let text = manifest_with("upper_arm = \n", "");
    let e = load_err("m-syntax", &text);
    let line = line_of(&text, "upper_arm", 1);
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(line),
        "subjects[0].upper_arm",
        "",
    );
    // [markers] and [pipeline] values.
    let text = format!(
        "[markers]\nforward = \"z\"\n\n[pipeline]\nonset_threshold = 5.0\n\n{}",
        manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "joints"))
    );
    let errors = load_err("m-config", &text);
    let all = errors.errors();
    assert_eq!(all.len(), 2, "{errors}");
    assert_error(
        all[0],
        MANIFEST_FILE,
        Location::Line(1),
        "markers.up",
        "different axes",
    );
    assert_error(
        all[1],
        MANIFEST_FILE,
        Location::Line(5),
        "pipeline.onset_threshold",
        "between 0 and 1",
    );
    // No manifest at all.
    let dir = scratch("m-none");
    let e = Dataset::load(&dir).unwrap_err();
    assert!(matches!(e, DataError::Io { .. }));
    assert!(e.file().unwrap().ends_with(MANIFEST_FILE));
}

#[test]
fn dataset_is_validated_whole_before_processing() {
    let dir = scratch("whole");
    let reach = Reach::standard();
    write_joint_csv(&dir.join("good.csv"), &reach.joints(100.0, 1.5, false)).unwrap();
    write(&dir, "bad1.csv", "time,q1,q2\n0,0.1,0.2\n0.01,0.1\n");
    write(&dir, "bad2.csv", "time,shoulder_x\n0,0\n");
    let trials = [
        trial("S01", 1, "good.csv", "joints"),
        trial("S01", 2, "bad1.csv", "joints"),
        trial("S01", 3, "bad2.csv", "markers"),
        trial("S02", 4, "good.csv", "joints"),
        trial("S01", 5, "nowhere.csv", "joints"),
    ]
    .concat();
    let text = manifest_with(LENGTHS_TOML, &trials);
    write(&dir, MANIFEST_FILE, &text);
    let e = Dataset::load(&dir).unwrap_err();
    assert!(matches!(e, DataError::Many { .. }));
    let all = e.errors();
    assert_eq!(all.len(), 4, "{e}");
    assert_error(all[0], "bad1.csv", Location::Line(3), "row", "fields");
    assert_error(
        all[1],
        "bad2.csv",
        Location::Line(1),
        "shoulder_y",
        "missing column",
    );
    assert_error(
        all[2],
        MANIFEST_FILE,
        Location::Line(line_of(&text, "S02", 1)),
        "trials[3].subject",
        "unknown subject",
    );
    assert_error(
        all[3],
        MANIFEST_FILE,
        Location::Line(line_of(&text, "nowhere", 1)),
        "trials[4].file",
        "does not exist",
    );
    // The message lists every error.
    let msg = e.to_string();
    assert!(msg.starts_with("4 errors in dataset"), "{msg}");
}

#[test]
fn pipeline_errors_name_the_trial_file() {
    let reach = Reach::standard();
    // A recording that starts during the movement: no onset.
    let dir = scratch("pipeline-err");
    let mut j = reach.joints(100.0, 1.5, false);
    let cut = 60; // 0.6 s: mid-reach
    j.time = j.time[cut..].iter().map(|t| t - 0.6).collect();
    j.q = j.q[cut..].to_vec();
    write_joint_csv(&dir.join("late.csv"), &j).unwrap();
    let text = manifest_with(LENGTHS_TOML, &trial("S01", 1, "late.csv", "joints"));
    write(&dir, MANIFEST_FILE, &text);
    let ds = Dataset::load(&dir).unwrap();
    let e = ds.demonstrations().unwrap_err();
    assert_error(
        &e,
        "late.csv",
        Location::File,
        "hand speed",
        "no movement onset",
    );
}

/// `PipelineConfig::validate` against its documented bounds, at and just past each one:
/// `0 < dt ≤ 0.1` s, `filter_order ≤ 12`, a finite positive `cutoff_hz` when filtering (and any
/// cutoff without a filter, which then reads none), `0 < onset_threshold < 1`; and a bad cutoff
/// in a manifest is reported at its line.
#[test]
fn pipeline_settings_are_checked_at_their_bounds() {
    let field = |c: PipelineConfig| c.validate().map_err(|(f, _)| f).err();
    let d = PipelineConfig::default();
    assert_eq!(field(d.clone()), None);
    for dt in [0.1, 1e-4] {
        assert_eq!(field(PipelineConfig { dt, ..d.clone() }), None, "dt {dt}");
    }
    for dt in [0.0, -0.01, 0.1000001, f64::NAN, f64::INFINITY] {
        let got = field(PipelineConfig { dt, ..d.clone() });
        assert_eq!(got.as_deref(), Some("dt"), "dt {dt}");
    }
    assert_eq!(
        field(PipelineConfig {
            filter_order: 12,
            ..d.clone()
        }),
        None
    );
    let got = field(PipelineConfig {
        filter_order: 13,
        ..d.clone()
    });
    assert_eq!(got.as_deref(), Some("filter_order"));
    for cutoff_hz in [0.0, -6.0, f64::INFINITY, f64::NAN] {
        let filtered = PipelineConfig {
            cutoff_hz,
            ..d.clone()
        };
        assert_eq!(
            field(filtered).as_deref(),
            Some("cutoff_hz"),
            "{cutoff_hz} Hz"
        );
        let unfiltered = PipelineConfig {
            cutoff_hz,
            filter_order: 0,
            ..d.clone()
        };
        assert_eq!(field(unfiltered), None, "{cutoff_hz} Hz without a filter");
    }
    for onset_threshold in [0.0, 1.0, -0.05, f64::NAN] {
        let got = field(PipelineConfig {
            onset_threshold,
            ..d.clone()
        });
        assert_eq!(got.as_deref(), Some("onset_threshold"), "{onset_threshold}");
    }
    assert_eq!(
        field(PipelineConfig {
            onset_threshold: 0.999,
            ..d.clone()
        }),
        None
    );
    // In a manifest: the line of the key.
    let text = format!(
        "[pipeline]\nfilter_order = 4\ncutoff_hz = -6.0\n\n{}",
        manifest_with(LENGTHS_TOML, &trial("S01", 1, "good.csv", "joints"))
    );
    let e = Dataset::load(dataset("m-cutoff", &text)).unwrap_err();
    assert_error(
        &e,
        MANIFEST_FILE,
        Location::Line(3),
        "pipeline.cutoff_hz",
        "must be positive",
    );
}
