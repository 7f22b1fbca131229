//! What a new user meets at the front door (issue 14): every command tells the truth, refuses
//! nonsense and loses nothing. Marker labels and laboratory axes apply to every marker format;
//! `evaluate` and `compare` do not write into folders that are not theirs; an empty dataset is
//! an error; `demo` refuses a changed configuration. Datasets are tiny (1 subject, 1–2
//! postures, 2 trials) so that every test takes seconds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn moirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args(args)
        .output()
        .expect("the moirl binary runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn ok(args: &[&str]) -> Output {
    let out = moirl(args);
    assert!(
        out.status.success(),
        "moirl {args:?} failed:\n{}",
        stderr(&out)
    );
    out
}

/// The error of a command that must fail.
fn fails(args: &[&str]) -> String {
    let out = moirl(args);
    assert!(
        !out.status.success(),
        "moirl {args:?} succeeded:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    stderr(&out)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-door-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `moirl simulate` of 1 subject × `postures` postures × 2 trials in `format`.
fn simulate(dir: &Path, postures: &str, format: &str) {
    ok(&[
        "simulate",
        "--out",
        s(dir),
        "--subjects",
        "1",
        "--postures",
        postures,
        "--trials",
        "2",
        "--format",
        format,
        "--seed",
        "7",
        "--quiet",
    ]);
}

/// The `[markers]` table of a manifest replaced by `table`.
fn with_markers_table(manifest: &str, table: &str) -> String {
    let start = manifest.find("[markers]").expect("a [markers] table");
    let end = start + manifest[start..].find("\n\n").expect("its end");
    format!("{}{table}{}", &manifest[..start], &manifest[end..])
}

/// Rewrites a world-frame marker CSV file (x forward, z up) into a laboratory whose forward
/// axis is y (lab = (−y_w, x_w, z_w)), with the columns renamed by `rename`.
fn to_y_forward_lab(text: &str, rename: &dyn Fn(&str) -> String) -> String {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut out = vec![header
        .iter()
        .map(|h| rename(h))
        .collect::<Vec<_>>()
        .join(",")];
    for line in lines {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let mut row = vec![f[0]];
        for p in f[1..].chunks(3) {
            row.extend([-p[1], p[0], p[2]]);
        }
        out.push(
            row.iter()
                .map(|x| format!("{x:e}"))
                .collect::<Vec<_>>()
                .join(","),
        );
    }
    out.join("\n") + "\n"
}

fn rsho(h: &str) -> String {
    h.replace("shoulder", "RSHO")
        .replace("elbow", "RELB")
        .replace("wrist", "RWRI")
        .replace("finger", "RFIN")
}

fn demonstrations(dir: &Path) -> Result<Vec<moirl::data::Demonstration>, String> {
    moirl::data::Dataset::load(dir)
        .and_then(|d| d.demonstrations())
        .map_err(|e| e.to_string())
}

#[test]
fn marker_csv_takes_the_manifests_labels_and_laboratory_axes() {
    let dir = temp("labels");
    simulate(&dir, "1", "markers");
    let reference = demonstrations(&dir).unwrap();
    let manifest_file = dir.join("manifest.toml");
    let manifest = read(&manifest_file);
    let trials: Vec<PathBuf> = ["S01/P1_01.csv", "S01/P1_02.csv"]
        .iter()
        .map(|f| dir.join(f))
        .collect();
    let originals: Vec<String> = trials.iter().map(|t| read(t)).collect();

    // A y-forward laboratory read with the default axes: an exact error naming the axes.
    for (t, text) in trials.iter().zip(&originals) {
        std::fs::write(t, to_y_forward_lab(text, &|h| h.to_string())).unwrap();
    }
    let e = demonstrations(&dir).unwrap_err();
    assert!(
        e.contains("P1_01.csv")
            && e.contains("forward = \"x\"")
            && e.contains("along the laboratory's y axis")
            && !e.contains("offset"),
        "{e}"
    );
    // ... and with `forward = "y"` it reads the same demonstrations.
    let y_forward = "[markers]\nforward = \"y\"\nup = \"z\"";
    std::fs::write(&manifest_file, with_markers_table(&manifest, y_forward)).unwrap();
    let same = demonstrations(&dir).unwrap();
    assert_close(&same, &reference);

    // The README's labels: RSHO_x… columns with [markers] shoulder = "RSHO" ….
    for (t, text) in trials.iter().zip(&originals) {
        std::fs::write(t, to_y_forward_lab(text, &rsho)).unwrap();
    }
    let e = demonstrations(&dir).unwrap_err();
    assert!(
        e.contains("RSHO_x") && e.contains("unexpected column"),
        "{e}"
    );
    let labelled = "[markers]\nshoulder = \"RSHO\"\nelbow = \"RELB\"\nwrist = \"RWRI\"\n\
                    finger = \"RFIN\"\nforward = \"y\"\nup = \"z\"";
    std::fs::write(&manifest_file, with_markers_table(&manifest, labelled)).unwrap();
    assert_close(&demonstrations(&dir).unwrap(), &reference);
    // A missing labelled marker names its columns and the manifest key; no second error.
    for t in &trials {
        let no_elbow: String = read(t)
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                [&f[..4], &f[7..]].concat().join(",")
            })
            .collect::<Vec<_>>()
            .join("\n");
        std::fs::write(t, no_elbow).unwrap();
    }
    let text = with_markers_table(&manifest, labelled).replace("upper_arm = ", "# upper_arm = ");
    std::fs::write(&manifest_file, text).unwrap();
    let e = demonstrations(&dir).unwrap_err();
    assert!(
        e.contains("RELB_x, RELB_y, RELB_z are absent") && e.contains("elbow = \"RELB\""),
        "{e}"
    );
    assert!(!e.contains("upper_arm"), "a second, false error: {e}");
    std::fs::remove_dir_all(&dir).ok();
}

fn assert_close(a: &[moirl::data::Demonstration], b: &[moirl::data::Demonstration]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.id(), y.id());
        assert_eq!(x.q.len(), y.q.len());
        for (p, q) in x.q.iter().zip(&y.q) {
            assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9);
        }
        assert!((x.arm.upper_arm - y.arm.upper_arm).abs() < 1e-12);
    }
}

#[test]
fn c3d_and_trc_in_other_axes_than_the_manifests_are_named() {
    use moirl::data::{read_c3d, read_trc, write_c3d, write_trc, Axis, LengthUnit, MarkerConfig};
    let dir = temp("c3d-axes");
    simulate(&dir, "1", "markers");
    let rec = moirl::data::read_marker_csv(&dir.join("S01/P1_01.csv")).unwrap();
    let lab = MarkerConfig {
        forward: Axis::Y,
        ..MarkerConfig::default()
    };
    let c3d = dir.join("a.c3d");
    let trc = dir.join("a.trc");
    write_c3d(&c3d, &rec, &lab, LengthUnit::Millimetre).unwrap();
    write_trc(&trc, &rec, &lab, LengthUnit::Millimetre).unwrap();
    assert!(read_c3d(&c3d, &lab).is_ok() && read_trc(&trc, &lab).is_ok());
    for e in [
        read_c3d(&c3d, &MarkerConfig::default()).unwrap_err(),
        read_trc(&trc, &MarkerConfig::default()).unwrap_err(),
    ] {
        let e = e.to_string();
        assert!(
            e.contains("forward = \"x\"") && e.contains("sagittal"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
