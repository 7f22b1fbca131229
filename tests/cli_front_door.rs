//! What a new user meets at the front door (issue 14): every command tells the truth, refuses
//! nonsense and loses nothing. Marker labels and laboratory axes apply to every marker format;
//! `evaluate` and `compare` do not write into folders that are not theirs; an empty dataset is
//! an error; `demo` refuses a changed configuration. Datasets are tiny (1 subject, 1–2
//! postures, 2 trials) so that every test takes seconds.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::moirl;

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

/// `moirl simulate` of 1 subject × `postures` postures × 2 trials in `format`; `--quiet`
/// prints nothing on stdout (as `--help` says).
fn simulate(dir: &Path, postures: &str, format: &str) {
    simulate_with_seed(dir, postures, format, "7")
}

/// [`simulate`] with the seed `seed`.
fn simulate_with_seed(dir: &Path, postures: &str, format: &str, seed: &str) {
    let out = ok(&[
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
        seed,
        "--quiet",
    ]);
    assert!(
        out.stdout.is_empty(),
        "simulate --quiet printed: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// `moirl learn --dataset DATA --protocol P --out OUT --quiet EXTRA…`, its stderr.
fn learn(data: &Path, protocols: &str, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "learn",
        "--dataset",
        s(data),
        "--protocol",
        protocols,
        "--out",
        s(out),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    stderr(&ok(&args))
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
        assert!((x.arm.unwrap().upper_arm - y.arm.unwrap().upper_arm).abs() < 1e-12);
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

#[test]
fn evaluate_and_compare_write_only_into_their_own_folders() {
    let data = temp("own-data");
    simulate(&data, "1", "joints");
    // without the true profile (which adds an oracle case to the run: tests/study_runs.rs)
    std::fs::remove_file(data.join("truth/profile.json")).unwrap();
    let run = temp("own-run");
    let learned = ok(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sdpd,sdpi",
        "--out",
        s(&run),
    ]);
    let warned = stderr(&learned);
    // progress lines in a log (stderr is not a terminal): the fit's name and an ETA
    assert!(
        warned.contains("fits: 1/2 (") && warned.contains(" s, eta ") && warned.contains(" — sd"),
        "{warned}"
    );
    assert!(warned.contains("fits: 2/2 ("), "{warned}");
    // SDPD with 2 trials per posture trains on both: a warning, recorded in run.json
    assert!(warned.contains("sdpd/S01/P1: trains on 2 demonstration(s), fewer than the 3"));
    let manifest: serde_json::Value = serde_json::from_str(&read(&run.join("run.json"))).unwrap();
    let warnings = manifest["warnings"]
        .as_array()
        .expect("warnings in run.json");
    assert!(warnings[0].as_str().unwrap().contains("fewer than the 3"));
    // ... and its held-out cells say there are none, not NaN
    let summary = read(&run.join("summary.md"));
    assert!(
        !summary.contains("| NaN") && summary.contains("—: no held-out trials"),
        "{summary}"
    );
    // ... and the held-out boxplots have no (empty) sdpd entry
    let boxes = read(&run.join("figures/rmse_by_posture.svg"));
    assert!(boxes.contains("sdpi (gradient)") && !boxes.contains("sdpd (gradient)"));
    let weights = run.join("weights.json");
    let rmse = read(&run.join("rmse.csv"));
    // long-format CSV exports beside the JSON: one row per window and feature, per knot
    let fits: serde_json::Value = serde_json::from_str(&read(&weights)).unwrap();
    let cells: usize = fits
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let w = f["schedule"]["windows"].as_array().unwrap();
            w.len() * w[0].as_array().unwrap().len()
        })
        .sum();
    let weights_csv = read(&run.join("weights.csv"));
    assert!(weights_csv.starts_with("protocol,fit,window,feature,weight,share\n"));
    assert_eq!(weights_csv.lines().count(), 1 + cells);
    let knots: usize = std::fs::read_dir(run.join("cases"))
        .unwrap()
        .map(|e| {
            let case: serde_json::Value = serde_json::from_str(&read(&e.unwrap().path())).unwrap();
            case["predictions"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["q"].as_array().unwrap().len())
                .sum::<usize>()
        })
        .sum();
    let predictions_csv = read(&run.join("predictions.csv"));
    assert_eq!(predictions_csv.lines().count(), 1 + knots);
    let row: Vec<&str> = predictions_csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(row.len(), 12, "{row:?}");
    assert_eq!((row[6], row[7]), ("0", "0.000000"));

    // Into a learn run folder: refused before anything is computed; the run is untouched.
    for args in [
        vec![
            "evaluate",
            "--dataset",
            s(&data),
            "--weights",
            s(&weights),
            "--fit",
            "sdpi/S01",
        ],
        vec!["compare", "--dataset", s(&data), "--protocol", "sdpi"],
    ] {
        let mut args = args.clone();
        args.extend_from_slice(&["--out", s(&run)]);
        let e = fails(&args);
        assert!(e.contains("run.json") && e.contains("--force"), "{e}");
        assert_eq!(read(&run.join("rmse.csv")), rmse);
    }
    // Nor into any other non-empty folder.
    let notes = temp("own-notes");
    std::fs::create_dir_all(&notes).unwrap();
    std::fs::write(notes.join("notes.txt"), "mine").unwrap();
    let e = fails(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&weights),
        "--out",
        s(&notes),
    ]);
    assert!(e.contains("notes.txt") && e.contains("not empty"), "{e}");
    let e = fails(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sdpi",
        "--out",
        s(&notes),
    ]);
    assert!(e.contains("notes.txt") && e.contains("--force"), "{e}");

    // A weights.json of several fits: the choice is the user's, and the error lists it.
    let eval = temp("own-eval");
    let e = fails(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&weights),
        "--out",
        s(&eval),
    ]);
    assert!(
        e.contains("--fit") && e.contains("sdpd/S01/P1, sdpi/S01"),
        "{e}"
    );
    let e = fails(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&weights),
        "--fit",
        "sipi",
        "--out",
        s(&eval),
    ]);
    assert!(
        e.contains("--fit sipi") && e.contains("sdpd/S01/P1, sdpi/S01"),
        "{e}"
    );
    assert!(!eval.exists());
    let evaluate = [
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&weights),
        "--fit",
        "sdpi/S01",
        "--out",
        s(&eval),
        "--quiet",
    ];
    ok(&evaluate);
    let described: serde_json::Value =
        serde_json::from_str(&read(&eval.join("evaluation.json"))).unwrap();
    assert_eq!(described["fit"], "sdpi/S01");
    let predictions: serde_json::Value =
        serde_json::from_str(&read(&eval.join("predictions.json"))).unwrap();
    let predictions = predictions["predictions"].as_array().unwrap();
    assert_eq!(predictions.len(), 2);
    assert!(predictions[0]["q"].as_array().unwrap().len() > 10);
    let knots: usize = predictions
        .iter()
        .map(|p| p["q"].as_array().unwrap().len())
        .sum();
    assert_eq!(
        read(&eval.join("predictions.csv")).lines().count(),
        1 + knots
    );
    let summary = read(&eval.join("summary.md"));
    assert_eq!(
        summary.matches("| Initial posture |").count(),
        1,
        "{summary}"
    );
    assert!(!summary.contains("## Fits"), "{summary}");
    // its own folder: written again
    ok(&evaluate);

    // A schedule without "features": refused, naming them.
    let bare = eval.join("bare.json");
    std::fs::write(&bare, r#"{"windows": [[1, 1, 1, 1, 1, 1, 1]]}"#).unwrap();
    let e = fails(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&bare),
        "--out",
        s(&temp("own-bare")),
    ]);
    assert!(e.contains("bare.json") && e.contains("\"features\""), "{e}");

    // compare --protocol baseline would run bilevel twice: refused.
    let e = fails(&[
        "compare",
        "--dataset",
        s(&data),
        "--protocol",
        "baseline",
        "--out",
        s(&temp("own-c")),
    ]);
    assert!(e.contains("--protocol baseline"), "{e}");

    // --force: the learn run's files go (no corrupted run), a user's file stays.
    std::fs::write(run.join("mine.txt"), "mine").unwrap();
    let weights_copy = eval.join("weights.json");
    std::fs::copy(&weights, &weights_copy).unwrap();
    ok(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&weights_copy),
        "--fit",
        "sdpi/S01",
        "--out",
        s(&run),
        "--force",
        "--quiet",
    ]);
    assert!(!run.join("run.json").exists() && !run.join("cases").exists());
    assert!(!run.join("weights.json").exists() && !run.join("figures").exists());
    assert!(run.join("evaluation.json").is_file() && run.join("rmse.csv").is_file());
    assert_eq!(read(&run.join("mine.txt")), "mine");
    for d in [&data, &run, &notes, &eval] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn an_empty_dataset_is_an_error_naming_its_manifest() {
    let data = temp("empty");
    std::fs::create_dir_all(&data).unwrap();
    let schedule = data.join("w.json");
    std::fs::write(
        &schedule,
        r#"{"features": ["hand_velocity", "energy", "geodesic", "joint_acceleration", "torque_change", "joint_velocity", "torque"], "windows": [[1, 1, 1, 1, 1, 1, 1]]}"#,
    )
    .unwrap();
    let subject = "[[subjects]]\nid = \"S01\"\nsex = \"male\"\nbody_mass = 70.0\nupper_arm = 0.3\nforearm = 0.27\n";
    for manifest in ["", subject] {
        std::fs::write(data.join("manifest.toml"), manifest).unwrap();
        let out = temp("empty-out");
        for args in [
            vec!["learn", "--protocol", "sdpi"],
            vec!["evaluate", "--weights", s(&schedule)],
            vec!["compare", "--protocol", "sdpi"],
        ] {
            let mut args = args.clone();
            args.extend_from_slice(&["--dataset", s(&data), "--out", s(&out)]);
            let e = fails(&args);
            assert!(
                e.contains("manifest.toml") && e.contains("no trials"),
                "{args:?}: {e}"
            );
            assert!(!out.join("rmse.csv").exists());
        }
    }
    std::fs::remove_dir_all(&data).ok();
}

#[test]
fn merge_refuses_an_empty_run_and_names_what_differs_between_runs() {
    let data = temp("merge-data");
    simulate(&data, "1", "joints");
    let (a, b) = (temp("merge-a"), temp("merge-b"));
    learn(&data, "sdpi", &a, &["--seed", "1"]);
    learn(&data, "sdpi", &b, &["--seed", "2"]);
    // learn into a folder of another run: the setting and both values
    let e = fails(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sdpi",
        "--out",
        s(&a),
        "--seed",
        "2",
    ]);
    assert!(
        e.contains("settings.seed: 1 in") && e.contains("2 requested"),
        "{e}"
    );
    // merge of two different runs: not a matter of --force
    let merged = temp("merge-out");
    let e = fails(&["merge", s(&a), s(&b), "--out", s(&merged)]);
    assert!(
        e.contains("cannot be merged") && e.contains("settings.seed"),
        "{e}"
    );
    assert!(!e.contains("--force"), "{e}");
    // a run of no trials
    let run_file = a.join("run.json");
    let mut manifest: serde_json::Value = serde_json::from_str(&read(&run_file)).unwrap();
    manifest["trials"] = serde_json::json!([]);
    manifest["cases"] = serde_json::json!([]);
    std::fs::write(&run_file, manifest.to_string()).unwrap();
    let e = fails(&["merge", s(&a), "--out", s(&merged)]);
    assert!(e.contains("run.json") && e.contains("no trials"), "{e}");
    for d in [&data, &a, &b, &merged] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn a_target_that_no_reach_comes_near_is_a_warning() {
    let data = temp("target");
    simulate(&data, "1", "joints");
    let manifest = data.join("manifest.toml");
    let text = read(&manifest);
    let start = text.find("target = ").unwrap();
    let end = start + text[start..].find('\n').unwrap();
    std::fs::write(
        &manifest,
        format!("{}target = 0.40{}", &text[..start], &text[end..]),
    )
    .unwrap();
    let schedule = data.join("w.json");
    std::fs::write(
        &schedule,
        r#"{"features": ["hand_velocity", "energy", "geodesic", "joint_acceleration", "torque_change", "joint_velocity", "torque"], "windows": [[1, 1, 1, 1, 1, 1, 1]]}"#,
    )
    .unwrap();
    let out = moirl(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&schedule),
        "--out",
        s(&data.join("eval")),
        "--quiet",
    ]);
    let e = stderr(&out);
    assert!(
        e.contains("warning") && e.contains("subject 'S01'") && e.contains("target 0.400 m"),
        "{e}"
    );
    // `moirl validate`: one row per trial, the end point against the target, nothing fitted
    let out = ok(&["validate", s(&data)]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert_eq!(table.matches("| S01/P1/").count(), 2, "{table}");
    assert_eq!(table.matches("m from the target |").count(), 2, "{table}");
    assert!(
        table.contains("2 trials: 2 usable, 0 refused, 2 with an end point"),
        "{table}"
    );
    // the end-posture length factor the calibration would apply: refused, the target is wrong
    let row = table
        .lines()
        .find(|l| l.starts_with("| S01 | 2 |"))
        .unwrap();
    assert!(row.contains("outside [0.8, 1.25]"), "{table}");
    // a flat trial: its row says why, and the command fails
    let flat: String = std::iter::once("time,q1,q2\n".to_string())
        .chain((0..200).map(|i| format!("{},0.2,0.5\n", i as f64 * 0.01)))
        .collect();
    std::fs::write(data.join("S01/P1_02.csv"), flat).unwrap();
    let out = moirl(&["validate", s(&data)]);
    assert!(!out.status.success());
    let table = String::from_utf8_lossy(&out.stdout);
    let row = table
        .lines()
        .find(|l| l.starts_with("| S01/P1/2 |"))
        .unwrap();
    assert!(row.contains("no movement"), "{table}");
    assert!(stderr(&out).contains("1 of 2 trials cannot be used"));
    std::fs::remove_dir_all(&data).ok();
}

#[test]
fn demo_refuses_another_configuration_in_its_folder() {
    let out = temp("demo");
    let demo = |subjects: &str, extra: &[&str]| {
        let mut args = vec![
            "demo",
            "--out",
            s(&out),
            "--subjects",
            subjects,
            "--postures",
            "1",
            "--trials",
            "2",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        moirl(&args)
    };
    // the dataset a demo of 1 × 1 × 2 simulates (the demo's seed 1, default settings)
    simulate_with_seed(&out.join("data"), "1", "both", "1");
    let manifest = read(&out.join("data/manifest.toml"));
    let changed = demo("2", &[]);
    assert!(!changed.status.success());
    let e = stderr(&changed);
    assert!(e.contains("subjects 1 → 2") && e.contains("--force"), "{e}");
    assert_eq!(
        read(&out.join("data/manifest.toml")),
        manifest,
        "not simulated again"
    );
    assert!(!out.join("run.json").exists(), "nothing fitted");
    // a folder that holds no demo
    let other = temp("demo-other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("thesis.tex"), "mine").unwrap();
    let e = fails(&[
        "demo",
        "--out",
        s(&other),
        "--subjects",
        "1",
        "--postures",
        "1",
        "--trials",
        "2",
    ]);
    assert!(e.contains("thesis.tex") && e.contains("--force"), "{e}");
    for d in [&out, &other] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A dataset of one subject and one joint CSV trial with `csv` as its file, loaded.
fn joint_trial(name: &str, csv: &str) -> Result<Vec<moirl::data::Demonstration>, String> {
    let dir = temp(name);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("manifest.toml"),
        "[[subjects]]\nid = \"S01\"\nsex = \"male\"\nbody_mass = 70.0\nupper_arm = 0.3\n\
         forearm = 0.27\n\n[[trials]]\nsubject = \"S01\"\nposture = \"P1\"\ntrial = 1\n\
         file = \"t.csv\"\nkind = \"joints\"\n",
    )
    .unwrap();
    std::fs::write(dir.join("t.csv"), csv).unwrap();
    let loaded = demonstrations(&dir);
    std::fs::remove_dir_all(&dir).ok();
    loaded
}

/// The error of [`joint_trial`].
fn joint_trial_error(name: &str, csv: &str) -> String {
    joint_trial(name, csv).expect_err("the trial is refused")
}

/// A joint CSV of a minimum-jerk reach (q1 0 → 1 rad, q2 0.3 → 1.3 rad over 0.5–1.3 s) at
/// 100 Hz; `v` gives the v columns.
fn reach_csv(header: bool, v: Option<&dyn Fn(f64) -> f64>) -> String {
    let mut out = String::new();
    if header {
        out.push_str(if v.is_some() {
            "time,q1,q2,v1,v2\n"
        } else {
            "time,q1,q2\n"
        });
    }
    for i in 0..200 {
        let t = i as f64 * 0.01;
        let tau = ((t - 0.5) / 0.8).clamp(0.0, 1.0);
        let s = 10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5);
        out.push_str(&format!("{t},{},{}", s, 0.3 + s));
        if let Some(v) = v {
            out.push_str(&format!(",{},{}", v(t), v(t)));
        }
        out.push('\n');
    }
    out
}

#[test]
fn trial_files_get_errors_that_say_what_was_expected() {
    // no header line
    let e = joint_trial_error("no-header", &reach_csv(false, None));
    assert!(
        e.contains("t.csv") && e.contains("no header line") && e.contains("time,q1,q2"),
        "{e}"
    );
    assert!(!e.contains("duplicate column"), "{e}");
    // a flat recording
    let flat: String = std::iter::once("time,q1,q2\n".to_string())
        .chain((0..200).map(|i| format!("{},0.2,0.5\n", i as f64 * 0.01)))
        .collect();
    let e = joint_trial_error("flat", &flat);
    assert!(e.contains("no movement") && e.contains("flat"), "{e}");
    assert!(!e.contains("ends during the movement"), "{e}");
    // velocities of zeros beside moving angles
    let e = joint_trial_error("zero-v", &reach_csv(true, Some(&|_| 0.0)));
    assert!(
        e.contains("v1 contradicts q1") && e.contains("rad/s"),
        "{e}"
    );
    // the same reach with its true velocities loads
    let v = |t: f64| {
        let tau = ((t - 0.5) / 0.8).clamp(0.0, 1.0);
        (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4)) / 0.8
    };
    joint_trial("good-v", &reach_csv(true, Some(&v))).unwrap();
}

#[test]
fn solve_dynamics_and_plot_say_what_they_expected() {
    let dir = temp("problems");
    std::fs::create_dir_all(&dir).unwrap();
    let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/human_arm_planar.urdf");
    let reach = read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/reach.toml"));
    let start = reach.find("robot = ").unwrap();
    let end = start + reach[start..].find('\n').unwrap();
    let problem = |robot: &str, edit: &dyn Fn(&str) -> String| {
        edit(&format!(
            "{}robot = \"{robot}\"{}",
            &reach[..start],
            &reach[end..]
        ))
    };
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    // a mistyped robot path names the problem file's key
    let p = write("typo.toml", problem("arm.urdfx", &|t| t.to_string()));
    let e = fails(&["solve", "--problem", s(&p)]);
    assert!(
        e.contains("typo.toml")
            && e.contains("'robot'")
            && e.contains("relative to the problem file"),
        "{e}"
    );
    // the problem file named once
    let p = write(
        "p3.toml",
        problem(s(&robots), &|t| {
            t.replacen("type = \"hand_velocity\"", "type = \"hand_velocityx\"", 1)
        }),
    );
    let e = fails(&["solve", "--problem", s(&p)]);
    assert_eq!(e.matches("p3.toml").count(), 1, "{e}");
    // an infeasible problem: the JSON is written, the exit status says so
    let p = write(
        "far.toml",
        problem(s(&robots), &|t| {
            let a = t.find("value = ").unwrap();
            let b = a + t[a..].find('\n').unwrap();
            format!("{}value = 5.0{}", &t[..a], &t[b..])
        }),
    );
    let solution = dir.join("far.json");
    let e = fails(&["solve", "--problem", s(&p), "--out", s(&solution)]);
    assert!(e.contains("Infeasible") && e.contains("far.json"), "{e}");
    let json: serde_json::Value = serde_json::from_str(&read(&solution)).unwrap();
    assert_eq!(json["status"], "infeasible");
    // dynamics input given as a list
    let samples = write(
        "s.json",
        r#"[{"q": [0, 0], "v": [0, 0], "a": [0, 0], "tau": [0, 0]}]"#.into(),
    );
    let e = fails(&[
        "dynamics",
        "--urdf",
        s(&robots),
        "--frames",
        "hand",
        "--input",
        s(&samples),
    ]);
    assert!(
        e.contains("s.json") && e.contains("{\"samples\": [...]}"),
        "{e}"
    );
    // plot of a folder that is not a run folder
    let e = fails(&["plot", s(&dir)]);
    assert!(
        e.contains("not a run folder") && e.contains("run.json"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The reach of `tests/data/foreign/reach_yup.trc`: minimum jerk from (0.1, 0.4) to
/// (1.1, 1.2) rad between 0.2 s and 1.0 s, upper arm 0.30 m, forearm 0.26 m, hand 0.18 m.
fn foreign_reach(t: f64) -> [f64; 2] {
    let tau = ((t - 0.2) / 0.8).clamp(0.0, 1.0);
    let s = 10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5);
    [0.1 + s, 0.4 + 0.8 * s]
}

#[test]
fn a_trc_file_written_by_another_tool_reads_as_recorded() {
    use moirl::data::{inverse_kinematics, read_trc, Axis, MarkerConfig};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/foreign");
    let config = MarkerConfig {
        shoulder: "RSHO".into(),
        elbow: "RELB".into(),
        wrist: "RWRI".into(),
        finger: "RFIN".into(),
        forward: Axis::X,
        up: Axis::Y,
    };
    let m = read_trc(&dir.join("reach_yup.trc"), &config).unwrap();
    assert_eq!(m.time.len(), 140);
    // millimetres to metres, laboratory Y up to world z up
    assert!((m.shoulder[0][2] - 1.4).abs() < 1e-9 && (m.shoulder[0][1] - 0.2).abs() < 1e-9);
    for (t, q) in m.time.iter().zip(inverse_kinematics(&m)) {
        let want = foreign_reach(*t);
        assert!(
            (q[0] - want[0]).abs() < 1e-6 && (q[1] - want[1]).abs() < 1e-6,
            "t = {t}: {q:?} against {want:?}"
        );
    }
    // the dataset around it: lengths from the markers, the movement found
    let dataset = moirl::data::Dataset::load(&dir).unwrap();
    let arm = dataset.subjects[0].arm.unwrap();
    assert!((arm.upper_arm - 0.30).abs() < 1e-6 && (arm.forearm - 0.26).abs() < 1e-6);
    assert!((arm.hand - 0.18).abs() < 1e-6);
    let d = &dataset.demonstrations().unwrap()[0];
    assert!((d.duration() - 0.8).abs() < 0.15, "{}", d.duration());
    assert!((d.final_hand_x() - 0.595).abs() < 0.01);
    // read with the default axes (z up), the arm hangs out of the sagittal plane: named
    let e = read_trc(
        &dir.join("reach_yup.trc"),
        &MarkerConfig {
            up: Axis::Z,
            ..config
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("up = \"z\"") && e.contains("sagittal"), "{e}");
}
