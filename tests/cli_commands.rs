//! The commands without a test elsewhere, through the binary: `solve` with both solvers on
//! `examples/reach.toml` (against the reference optimum), `simulate` (its flags are the
//! library's configuration: the same files), `learn --algorithm bilevel`, `--solver sqp`,
//! `--rest` on a tiny dataset (what run.json records and what the fits produce), `merge` of two
//! different runs refused, `merge --allow-partial`, and a run of an older moirl resumed.

mod common;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

fn ok(args: &[&str]) -> Output {
    let out = moirl(args);
    assert!(
        out.status.success(),
        "moirl {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `args`, expects a failure, returns its stderr.
fn refused(args: &[&str]) -> String {
    let out = moirl(args);
    assert!(!out.status.success(), "moirl {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-cli-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every file under `dir`, relative path → bytes.
fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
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
    let mut out = Default::default();
    walk(dir, dir, &mut out);
    out
}

/// A dataset made by `moirl simulate`: 1 subject, `postures` × `trials`, seed 5.
fn simulated(name: &str, postures: &str, trials: &str) -> PathBuf {
    let dir = temp(name);
    ok(&[
        "simulate",
        "--out",
        s(&dir),
        "--subjects",
        "1",
        "--postures",
        postures,
        "--trials",
        trials,
        "--seed",
        "5",
        "--quiet",
    ]);
    dir
}

/// A simulated dataset without its true profile: the learn and merge tests are about the
/// commands, and a dataset with one adds an oracle case to every plan and table (tested in
/// tests/study_runs.rs).
fn simulated_without_truth(name: &str, postures: &str, trials: &str) -> PathBuf {
    let dir = simulated(name, postures, trials);
    std::fs::remove_file(dir.join("truth/profile.json")).unwrap();
    dir
}

/// The dataset of [`dataset`], without its true profile, for the learn tests.
fn learn_dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| simulated_without_truth("learn-dataset", "2", "2"))
}

/// A tiny dataset (1 subject × 2 postures × 2 trials), shared by the tests of this file.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| simulated("dataset", "2", "2"))
}

#[test]
fn solve_reaches_the_reference_optimum_of_the_example_with_both_solvers() {
    let problem = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/reach.toml");
    // the example is the reference row "free, q0 (0, 0.5), uniform weights" (on arm2dof, the
    // same URDF under another name)
    let reference = load_json("ocp_solutions.json")["results"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| {
            r["solver"] == "reference"
                && r["variant"] == "free"
                && vec_of(&r["q0"]) == [0.0, 0.5]
                && r["weights"].as_array().unwrap().len() == 1
        })
        .cloned()
        .expect("the reference row");
    let want = reference["cost_recomputed"].as_f64().unwrap();
    let out_file = temp("solution").with_extension("json");
    let ddp = ok(&[
        "solve",
        "--problem",
        s(&problem),
        "--solver",
        "ddp",
        "--out",
        s(&out_file),
    ]);
    assert!(ddp.stdout.is_empty(), "--out: nothing on stdout");
    let ddp = json(&out_file);
    let sqp: Value = serde_json::from_slice(&ok(&["solve", "--problem", s(&problem)]).stdout)
        .expect("JSON on stdout");
    assert_eq!(sqp["solver"], "sqp", "the default solver");
    assert_eq!(ddp["solver"], "ddp");
    let rows = |v: &Value, key: &str| -> Vec<Vec<f64>> {
        v[key].as_array().unwrap().iter().map(vec_of).collect()
    };
    for sol in [&ddp, &sqp] {
        let name = sol["solver"].as_str().unwrap();
        assert_eq!(sol["status"], "converged", "{name}");
        let cost = sol["cost"].as_f64().unwrap();
        // observed: ddp +2.6e-12, sqp −6.9e-9 (tests/solver_ddp.rs, tests/solver_sqp.rs)
        assert!(
            ((cost - want) / want).abs() <= 1e-6,
            "{name}: cost {cost} vs the reference {want}"
        );
        let (xs, us) = (rows(sol, "xs"), rows(sol, "us"));
        assert_eq!((xs.len(), us.len()), (101, 100), "{name}: knots");
        assert!(xs.iter().all(|x| x.len() == 4) && us.iter().all(|u| u.len() == 2));
        assert_eq!(xs[0], [0.0, 0.5, 0.0, 0.0], "{name}: the start at rest");
        let want_xs: Vec<Vec<f64>> = reference["xs"]
            .as_array()
            .unwrap()
            .iter()
            .map(vec_of)
            .collect();
        let dq = xs
            .iter()
            .zip(&want_xs)
            .flat_map(|(a, b)| (0..4).map(move |i| (a[i] - b[i]).abs()))
            .fold(0.0, f64::max);
        assert!(dq <= 1e-5, "{name}: max |x − x_ref| = {dq}");
        for key in ["stationarity", "dynamics", "constraints"] {
            assert!(
                sol["kkt"][key].as_f64().unwrap() <= 1e-6,
                "{name}: kkt {key}"
            );
        }
        assert_eq!(sol["terminal_multipliers"].as_array().unwrap().len(), 1);
        assert!(sol["time_s"].as_f64().unwrap() > 0.0);
    }
    // errors name the flag or the file
    let e = refused(&["solve", "--problem", s(&problem), "--solver", "newton"]);
    assert!(e.contains("--solver") && e.contains("newton"), "{e}");
    let missing = problem.with_file_name("no-such-problem.toml");
    let e = refused(&["solve", "--problem", s(&missing)]);
    assert!(e.contains("no-such-problem.toml"), "{e}");
    std::fs::remove_file(&out_file).ok();
}

#[test]
fn simulate_flags_are_the_library_configuration_and_a_full_folder_is_kept() {
    use moirl::data::simulate::{default_postures, simulate, SimulateOptions, SimulationConfig};
    let cli = dataset();
    // the same dataset from the library with the flags' values: the same files
    let lib = temp("library-dataset");
    let config = SimulationConfig {
        subjects: 1,
        postures: default_postures().into_iter().take(2).collect(),
        trials: 2,
        seed: 5,
        ..SimulationConfig::default()
    };
    let summary = simulate(&config, &lib, &SimulateOptions::default(), &mut |_, _| {}).unwrap();
    assert_eq!(summary.trials_written, 4);
    let (a, b) = (files(cli), files(&lib));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the same files"
    );
    for (name, bytes) in &a {
        assert!(b[name] == *bytes, "{name} differs");
    }
    let demos = moirl::data::Dataset::load(cli)
        .unwrap()
        .demonstrations()
        .unwrap();
    assert_eq!(demos.len(), 4);
    // a non-empty folder is kept without --force, replaced with it
    let before = files(cli);
    let e = refused(&[
        "simulate",
        "--out",
        s(cli),
        "--subjects",
        "1",
        "--postures",
        "1",
        "--trials",
        "1",
        "--quiet",
    ]);
    assert!(e.contains(s(cli)), "{e}");
    assert!(files(cli) == before, "nothing was changed");
    let forced = temp("forced");
    std::fs::create_dir_all(&forced).unwrap();
    std::fs::write(forced.join("old.txt"), "old").unwrap();
    let out = ok(&[
        "simulate",
        "--out",
        s(&forced),
        "--subjects",
        "1",
        "--postures",
        "1",
        "--trials",
        "1",
        "--seed",
        "2",
        "--force",
    ]);
    // (without --quiet: a quiet simulate prints nothing on stdout)
    let summary: Value = serde_json::from_slice(&out.stdout).expect("a JSON summary");
    assert_eq!(summary["trials_written"], 1);
    assert_eq!(summary["trials_requested"], 1);
    assert!(forced.join("manifest.toml").is_file() && !forced.join("old.txt").exists());
    // a bad flag writes nothing and names it
    let none = temp("none");
    let e = refused(&["simulate", "--out", s(&none), "--postures", "9"]);
    assert!(e.contains("--postures"), "{e}");
    assert!(!none.exists());
    // --print-config: the effective configuration, which reads back as the same config
    let out = ok(&[
        "simulate",
        "--print-config",
        "--subjects",
        "3",
        "--seed",
        "8",
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    let back = SimulationConfig::from_toml_str(&text, "printed").unwrap();
    assert_eq!((back.subjects, back.seed), (3, 8));
    for dir in [&lib, &forced] {
        std::fs::remove_dir_all(dir).ok();
    }
}

/// `moirl learn --dataset <tiny> --out OUT ARGS…`
fn learn(out: &Path, args: &[&str]) -> Output {
    learn_on(learn_dataset(), out, args)
}

/// `moirl learn --dataset DATA --out OUT ARGS…`
fn learn_on(data: &Path, out: &Path, args: &[&str]) -> Output {
    let mut all = vec!["learn", "--dataset", s(data), "--out", s(out), "--quiet"];
    all.extend_from_slice(args);
    moirl(&all)
}

/// The rows of rmse.csv as (protocol, held_out, q1, q2).
fn rmse_rows(dir: &Path) -> Vec<(String, bool, f64, f64)> {
    read(&dir.join("rmse.csv"))
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[0].to_string(),
                c[4] == "true",
                c[5].parse().unwrap(),
                c[6].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn learn_with_bilevel_sqp_and_rest_records_and_uses_them() {
    // bilevel, one window, DDP, on a single trial (a bilevel fit takes ~400 solves per
    // demonstration): SDPD's one fit
    let single = simulated_without_truth("single", "1", "1");
    let bilevel = temp("bilevel");
    let out = learn_on(
        &single,
        &bilevel,
        &[
            "--protocol",
            "sdpd",
            "--algorithm",
            "bilevel",
            "--windows",
            "1",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json(&bilevel.join("run.json"));
    assert!(
        run["settings"]["algorithm"]["bilevel"].is_object(),
        "{}",
        run["settings"]
    );
    assert_eq!(run["solver"], "ddp");
    assert_eq!(run["settings"]["rest"], false);
    let weights = json(&bilevel.join("weights.json"));
    let fits = weights.as_array().unwrap();
    assert_eq!(fits.len(), 1, "one fit per posture");
    for f in fits {
        assert!(f["error"].is_null(), "{f}");
        let windows = f["schedule"]["windows"].as_array().unwrap();
        assert_eq!(windows.len(), 1, "--windows 1");
        assert!(
            f["ocp_solves"].as_u64().unwrap() > 2,
            "the bilevel search solved DOCs"
        );
    }
    let rows = rmse_rows(&bilevel);
    eprintln!("bilevel: {rows:?}");
    assert_eq!(rows.len(), 1);
    // the trial it learned from, predicted by the learned weights: within a few degrees
    // (observed 1.9° and 2.5°; the recording's noise is 0.3° white plus a 1° drift)
    assert!(
        rows.iter()
            .all(|r| r.0 == "sdpd" && !r.1 && r.2 < 5.0 && r.3 < 5.0),
        "{rows:?}"
    );

    // MO-IRL with SQP and v_T = 0: SDPI's one fit
    let sqp = temp("sqp-rest");
    let out = learn(
        &sqp,
        &[
            "--protocol",
            "sdpi",
            "--solver",
            "sqp",
            "--rest",
            "--windows",
            "2",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json(&sqp.join("run.json"));
    assert_eq!(run["solver"], "sqp");
    assert_eq!(run["settings"]["rest"], true);
    // the default algorithm: gradient IRL with the validated shrinkage
    assert!(run["settings"]["algorithm"]["gradient"]["shrinkage"]["validated"].is_array());
    // and the arm calibrated from the fit's training demonstrations, reported in summary.md
    assert_eq!(run["settings"]["calibration"], "end_posture");
    let summary = read(&sqp.join("summary.md"));
    assert!(summary.contains("## Arm calibration"), "{summary}");
    let weights = json(&sqp.join("weights.json"));
    let fit = &weights.as_array().unwrap()[0];
    assert!(fit["error"].is_null(), "{fit}");
    // the default returns the fixed fit (1 window) or --windows, as validation decides
    let n_w = fit["schedule"]["windows"].as_array().unwrap().len();
    assert!((1..=2).contains(&n_w), "{n_w} windows");
    let rows = rmse_rows(&sqp);
    eprintln!("sqp, rest: {rows:?}");
    assert_eq!(rows.len(), 4);
    assert_eq!(
        rows.iter().filter(|r| r.1).count(),
        2,
        "two held-out trials"
    );
    // the simulated reaches end at rest and were made by SQP: learned with the same DOC, every
    // trial is predicted within a few degrees (observed 0.3°–2.1°)
    for r in &rows {
        assert!(r.2 < 5.0 && r.3 < 5.0, "{r:?}");
    }
    // with --rest every prediction ends at rest: v_T = 0, so (semi-implicit Euler,
    // q_T = q_{T−1} + dt·v_T) its last two knots coincide
    let case = std::fs::read_dir(sqp.join("cases"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .next()
        .unwrap();
    let case = json(&case);
    // the simulated arm is the manifest's: a factor within 1 % of 1
    let k = case["outcome"]["arm_scales"]["S01"].as_f64().unwrap();
    assert!((k - 1.0).abs() < 0.01, "{k}");
    let predictions = case["predictions"].as_array().unwrap();
    assert_eq!(predictions.len(), 4);
    for p in predictions {
        let q: Vec<Vec<f64>> = p["q"].as_array().unwrap().iter().map(vec_of).collect();
        let (last, before) = (&q[q.len() - 1], &q[q.len() - 2]);
        let step = (last[0] - before[0]).abs().max((last[1] - before[1]).abs());
        assert!(
            step <= 1e-6,
            "{}: the last step moves {step} rad",
            p["trial"]
        );
    }

    // unknown names are refused, naming the flag
    let e = String::from_utf8_lossy(
        &learn(
            &temp("bad-algorithm"),
            &["--protocol", "sdpd", "--algorithm", "maxent"],
        )
        .stderr,
    )
    .into_owned();
    assert!(e.contains("--algorithm") && e.contains("maxent"), "{e}");
    // an MO-IRL variant with the default (gradient) algorithm is refused, not ignored
    let e = String::from_utf8_lossy(
        &learn(
            &temp("variant-without-moirl"),
            &["--protocol", "sdpd", "--variant", "literal"],
        )
        .stderr,
    )
    .into_owned();
    assert!(
        e.contains("--variant: a setting of MO-IRL") && e.contains("the algorithm is gradient"),
        "{e}"
    );
    let e = String::from_utf8_lossy(
        &learn(
            &temp("bad-solver"),
            &["--protocol", "sdpd", "--solver", "newton"],
        )
        .stderr,
    )
    .into_owned();
    assert!(e.contains("--solver") && e.contains("newton"), "{e}");
    let e = String::from_utf8_lossy(
        &learn(
            &temp("bad-calibration"),
            &["--protocol", "sdpd", "--calibration", "tape"],
        )
        .stderr,
    )
    .into_owned();
    assert!(e.contains("--calibration") && e.contains("tape"), "{e}");
    for dir in [&single, &bilevel, &sqp] {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn merge_refuses_two_different_runs_and_allow_partial_writes_what_is_there() {
    let (a, b, c) = (temp("shard-a"), temp("shard-b"), temp("shard-c"));
    let shard = |dir: &Path, seed: &str, shard: &str| {
        let out = learn(
            dir,
            &[
                "--protocol",
                "sdpd",
                "--windows",
                "4",
                "--seed",
                seed,
                "--shard",
                shard,
            ],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    shard(&a, "3", "1/2");
    shard(&b, "4", "2/2"); // another run: another seed
    let merged = temp("merged");
    let e = refused(&["merge", s(&a), s(&b), "--out", s(&merged)]);
    assert!(
        e.contains(s(&b.join("run.json")))
            && e.contains(s(&a.join("run.json")))
            && e.contains("'settings'"),
        "{e}"
    );
    assert!(!merged.join("rmse.csv").exists(), "nothing written");

    // one shard of two: refused, unless --allow-partial, which writes the tables of the cases
    // there are and says what is missing
    let e = refused(&["merge", s(&a), "--out", s(&merged)]);
    assert!(e.contains("1 of 2 cases have no result yet"), "{e}");
    let out = ok(&["merge", s(&a), "--out", s(&merged), "--allow-partial"]);
    let warning = String::from_utf8_lossy(&out.stderr);
    assert!(
        warning.contains("warning") && warning.contains("1 of 2 cases have no result yet"),
        "{warning}"
    );
    let rows = rmse_rows(&merged);
    assert_eq!(rows.len(), 2, "the one case's two trials");
    let run = json(&a.join("run.json"));
    let present: Vec<String> = std::fs::read_dir(a.join("cases"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(present.len(), 1);
    let weights = json(&merged.join("weights.json"));
    assert_eq!(weights.as_array().unwrap().len(), 1);
    assert!(run["cases"].as_array().unwrap().len() == 2);
    assert!(read(&merged.join("summary.md")).contains("| sdpd | 1 |"));

    // a run written by an older moirl: resumed (nothing re-fitted) and merged as the same run
    let run_file = a.join("run.json");
    let mut old = json(&run_file);
    assert!(old["generator"].as_str().unwrap().starts_with("moirl "));
    old["generator"] = "moirl 0.0.1".into();
    std::fs::write(&run_file, old.to_string()).unwrap();
    let case_file = a.join("cases").join(&present[0]);
    let case_before = read(&case_file);
    shard(&a, "3", "1/2");
    assert_eq!(read(&case_file), case_before, "the finished case was kept");

    // the second shard of the same run completes it
    shard(&c, "3", "2/2");
    ok(&["merge", s(&a), s(&c), "--out", s(&merged), "--quiet"]);
    assert_eq!(rmse_rows(&merged).len(), 4);
    for dir in [&a, &b, &c, &merged] {
        std::fs::remove_dir_all(dir).ok();
    }
}
