//! The front door end to end, through the binary: `moirl demo` on a tiny dataset writes the
//! tables and every figure; `learn --shard 1/2` + `--shard 2/2` + `merge` gives the same tables
//! as the unsharded run; an interrupted run resumes by re-fitting only the missing case; a run
//! folder refuses a run with other settings; `merge` names missing cases; `plot` redraws.

use moirl::study::Shard;
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::moirl;

fn ok(args: &[&str]) -> Output {
    succeeded(moirl(args))
}

fn succeeded(out: Output) -> Output {
    assert!(
        out.status.success(),
        "moirl failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `moirl merge DIRS… --out OUT EXTRA…`
fn merge(dirs: &[&Path], out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["merge"];
    args.extend(dirs.iter().map(|d| d.to_str().unwrap()));
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    moirl(&args)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Copies a run folder's run files (run.json, recordings.json, cases/) into `to`.
fn copy_run(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("cases")).unwrap();
    for f in ["run.json", "recordings.json"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    for e in std::fs::read_dir(from.join("cases")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join("cases").join(e.file_name())).unwrap();
    }
}

/// Whether `figures` holds the trial figure of `id` (`trial_S01_P1_1.png` for `S01/P1/1`).
fn trial_figure_named(figures: &Path, id: &str) -> bool {
    figures
        .join(format!("trial_{}.png", id.replace('/', "_")))
        .is_file()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-runs-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

#[test]
fn shards_parse_and_partition_the_cases() {
    assert_eq!("2/4".parse::<Shard>(), Shard::new(2, 4));
    assert!(Shard::new(0, 0).is_err() && Shard::new(3, 2).is_err());
    for bad in ["0/4", "5/4", "1/0", "a/b", "3", ""] {
        let e = bad.parse::<Shard>().unwrap_err();
        assert!(e.contains("i/n"), "{bad}: {e}");
    }
    let shards: Vec<Shard> = (1..=3).map(|i| Shard::new(i, 3).unwrap()).collect();
    for k in 0..20 {
        assert_eq!(
            shards.iter().filter(|s| s.contains(k)).count(),
            1,
            "case {k}"
        );
    }
    assert!((0..5).all(|k| Shard::ALL.contains(k)));
}

#[test]
fn demo_shards_merge_resume_and_plot() {
    let demo = temp("demo");
    let d = demo.to_str().unwrap();
    let tiny = [
        "--subjects",
        "1",
        "--postures",
        "2",
        "--trials",
        "2",
        "--seed",
        "3",
    ];
    let mut args = vec!["demo", "--out", d];
    args.extend(tiny);
    let out = ok(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| Initial posture |"), "{stdout}");
    assert!(stdout.contains("baseline (bilevel"), "{stdout}");
    for table in [
        "summary.md",
        "compare.md",
        "rmse.csv",
        "weights.json",
        "history.json",
        "curves.csv",
        "run.json",
        "recordings.json",
    ] {
        assert!(demo.join(table).is_file(), "{table}");
    }
    // predictions.csv (study::export): the documented columns, one row per knot of every
    // converged prediction, knots 0…T_d in order per (fit, trial), t = knot · dt (dt = 0.01 s),
    // and one recorded angle per trial and knot whichever fit predicts it
    let predictions = read(&demo.join("predictions.csv"));
    let mut lines = predictions.lines();
    assert_eq!(
        lines.next(),
        Some("protocol,fit,subject,posture,trial,held_out,knot,t_s,q1,q2,recorded_q1,recorded_q2")
    );
    let mut next_knot: std::collections::BTreeMap<String, usize> = Default::default();
    let mut recorded: std::collections::BTreeMap<String, String> = Default::default();
    let mut rows = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 12, "{line}");
        let knot: usize = f[6].parse().unwrap();
        let key = format!("{}/{}/{}/{}", f[1], f[2], f[3], f[4]);
        let want = next_knot.entry(key).or_insert(0);
        assert_eq!(knot, *want, "{line}");
        *want += 1;
        let t: f64 = f[7].parse().unwrap();
        assert!((t - knot as f64 * 0.01).abs() < 1e-9, "{line}");
        let trial = format!("{}/{}/{}/{knot}", f[2], f[3], f[4]);
        let angles = format!("{},{}", f[10], f[11]);
        assert_eq!(
            recorded.entry(trial).or_insert(angles.clone()),
            &angles,
            "{line}"
        );
        rows += 1;
    }
    assert!(
        rows > 0 && next_knot.len() >= 4,
        "{} fits × trials",
        next_knot.len()
    );
    // the intent inference with the SIPI schedule: its rows, figures and summary section
    let summary = read(&demo.join("summary.md"));
    assert!(summary.contains("## Intent inference"), "{summary}");
    assert!(summary.contains("| moirl_prior | 0.5 |"), "{summary}");
    let intent = read(&demo.join("intent/intent.csv"));
    // SIPI learns from one trial per posture: 2 held-out trials × 3 fractions × 6 methods
    assert_eq!(intent.lines().count(), 1 + 2 * 3 * 6, "{intent}");
    for ext in ["png", "svg"] {
        assert!(demo
            .join(format!("intent/figures/intent_error.{ext}"))
            .is_file());
    }
    let figures = demo.join("figures");
    let stems = [
        "weights_sdpd",
        "weights_sdpi",
        "weights_sipi",
        "weights_baseline",
        "weights_truth",
        "rmse_by_posture",
        "rmse_by_subject",
        "merit",
    ];
    for stem in stems {
        for ext in ["png", "svg"] {
            let f = figures.join(format!("{stem}.{ext}"));
            assert!(f.is_file(), "{}", f.display());
        }
    }
    let trial_figures = std::fs::read_dir(&figures)
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_string_lossy();
            name.starts_with("trial_") && name.ends_with(".png")
        })
        .count();
    assert_eq!(trial_figures, 1);
    // The trial figure draws the chosen trial's recording and, per protocol, that protocol's
    // prediction of exactly that trial (not another trial of the same subject, posture or
    // number). The figure written is the chosen trial's; then, for each trial in turn (the
    // recordings narrowed to it, so it is the one shown), every trace equals, to the bit, its
    // recorded angles or a stored prediction of that subject/posture/trial in degrees, and
    // none equals a prediction of another trial.
    let run = moirl::study::load_run(&demo).unwrap();
    let (shown, _) = moirl::study::trial_figure(&run).expect("a trial figure");
    assert!(trial_figure_named(&figures, &shown), "{shown}");
    let degrees = |q: &[Vec<f64>]| -> Vec<[f64; 2]> {
        q.iter()
            .map(|q| [q[0].to_degrees(), q[1].to_degrees()])
            .collect()
    };
    let predictions: Vec<(String, Vec<[f64; 2]>)> = run
        .cases
        .iter()
        .flat_map(|c| &c.predictions)
        .map(|p| {
            (
                format!("{}/{}/{}", p.subject, p.posture, p.trial),
                degrees(&p.q),
            )
        })
        .collect();
    assert_eq!(run.recordings.trials.len(), 4);
    for rec in &run.recordings.trials {
        let mut narrowed = run.clone();
        narrowed.recordings.trials = vec![rec.clone()];
        let (id, traces) = moirl::study::trial_figure(&narrowed).expect("a trial figure");
        assert_eq!(id, rec.id);
        assert_eq!(traces[0].name, "recorded");
        assert_eq!(traces[0].q_deg, degrees(&rec.q));
        // sdpd, sdpi, sipi, the baseline and the oracle each predict every trial of this tiny
        // dataset
        let names: Vec<&String> = traces.iter().map(|t| &t.name).collect();
        assert_eq!(traces.len(), 6, "{names:?}");
        for trace in &traces[1..] {
            let mine = predictions
                .iter()
                .any(|(of, q)| *of == rec.id && *q == trace.q_deg);
            let others = predictions
                .iter()
                .any(|(of, q)| *of != rec.id && *q == trace.q_deg);
            assert!(
                mine && !others,
                "{}: not {}'s prediction",
                trace.name,
                rec.id
            );
            // named "… (trained on it)" exactly when the fit that made it trained on the trial
            let fit = run
                .cases
                .iter()
                .find(|c| {
                    c.predictions.iter().any(|p| {
                        p.subject == rec.subject
                            && p.posture == rec.posture
                            && p.trial == rec.trial
                            && degrees(&p.q) == trace.q_deg
                    })
                })
                .unwrap();
            let held_out = fit
                .errors
                .iter()
                .find(|e| {
                    e.subject == rec.subject && e.posture == rec.posture && e.trial == rec.trial
                })
                .unwrap()
                .held_out;
            assert_eq!(
                trace.name.ends_with("(trained on it)"),
                !held_out,
                "{} of {}",
                trace.name,
                rec.id
            );
        }
    }
    let rmse = read(&demo.join("rmse.csv"));
    // 2 postures × 2 trials: sdpd 4 rows, sdpi 4, sipi 4, baseline 4, and the oracle's 4 (the
    // simulated dataset has a ground truth)
    assert_eq!(rmse.lines().count(), 1 + 20, "{rmse}");
    assert_eq!(rmse.matches("oracle,").count(), 4, "{rmse}");
    let summary = read(&demo.join("summary.md"));
    assert!(summary.contains("## Against the truth"), "{summary}");
    assert!(summary.contains("| oracle | "), "{summary}");
    assert!(!rmse.contains("NaN"), "{rmse}");

    // The same run in two shards, merged, gives the same tables.
    let data = demo.join("data");
    let (a, b, merged) = (temp("a"), temp("b"), temp("merged"));
    // `moirl learn --dataset DATA --out OUT EXTRA…`
    let learn = |out: &Path, extra: &[&str]| {
        let mut args = vec!["learn", "--dataset", data.to_str().unwrap()];
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        args.extend_from_slice(extra);
        moirl(&args)
    };
    const ALL: &str = "sdpd,sdpi,sipi,baseline";
    let shard = |out: &Path, shard: &str| {
        succeeded(learn(
            out,
            &[
                "--protocol",
                ALL,
                "--seed",
                "3",
                "--shard",
                shard,
                "--quiet",
            ],
        ))
    };
    shard(&a, "1/2");
    assert!(
        !a.join("rmse.csv").exists(),
        "a shard alone writes no tables"
    );
    let partial = merge(&[&a], &merged, &[]);
    assert!(!partial.status.success());
    let message = String::from_utf8_lossy(&partial.stderr);
    assert!(message.contains("cases have no result yet"), "{message}");
    shard(&b, "2/2");
    succeeded(merge(&[&a, &b], &merged, &["--quiet"]));
    assert_eq!(read(&merged.join("rmse.csv")), rmse);
    assert!(merged.join("figures/merit.png").is_file());

    // A failed fit (injected into a copy of shard 1): merge lists it and fails once the tables
    // are written; a successful copy of the case in another folder wins; resuming retries it.
    let failing = temp("failing");
    copy_run(&a, &failing);
    let victim = std::fs::read_dir(failing.join("cases"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .min()
        .unwrap();
    let good_case = read(&victim);
    let mut case: serde_json::Value = serde_json::from_str(&good_case).unwrap();
    case["outcome"]["error"] = "injected failure".into();
    std::fs::write(&victim, case.to_string()).unwrap();
    // One folder shared by the shards (the README's cluster recipe), shard 1's copy of a case
    // failed: the task of shard 2, which completes the run, still succeeds (the merge job
    // reports the failure); it failed before.
    let shared = temp("shared");
    copy_run(&failing, &shared);
    for e in std::fs::read_dir(b.join("cases")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), shared.join("cases").join(e.file_name())).unwrap();
    }
    let last = learn(
        &shared,
        &[
            "--protocol",
            ALL,
            "--seed",
            "3",
            "--shard",
            "2/2",
            "--quiet",
        ],
    );
    let message = String::from_utf8_lossy(&last.stderr);
    assert!(last.status.success(), "{message}");
    assert!(message.contains("injected failure"), "{message}");
    assert!(shared.join("rmse.csv").is_file(), "the tables are written");
    let merged_failing = temp("merged-failing");
    let with_failure = merge(&[&failing, &b], &merged_failing, &["--quiet"]);
    assert!(!with_failure.status.success());
    let message = String::from_utf8_lossy(&with_failure.stderr);
    let run: serde_json::Value = serde_json::from_str(&read(&failing.join("run.json"))).unwrap();
    let n_cases = run["cases"].as_array().unwrap().len();
    assert!(
        message.contains(&format!("1 of {n_cases} fits failed"))
            && message.contains("injected failure"),
        "{message}"
    );
    assert!(merged_failing.join("rmse.csv").is_file(), "tables written");
    succeeded(merge(&[&failing, &a, &b], &merged_failing, &["--quiet"]));
    assert_eq!(read(&merged_failing.join("rmse.csv")), rmse);
    // the merge job run again with the failed shard: --out's successful copy is kept (it was
    // overwritten by the failed one, and the tables lost the fit)
    succeeded(merge(&[&failing, &b], &merged_failing, &["--quiet"]));
    assert_eq!(read(&merged_failing.join("rmse.csv")), rmse);
    let kept: serde_json::Value = serde_json::from_str(&read(
        &merged_failing
            .join("cases")
            .join(victim.file_name().unwrap()),
    ))
    .unwrap();
    assert!(kept["outcome"]["error"].is_null(), "{kept}");
    let resumed = learn(
        &failing,
        &["--protocol", ALL, "--seed", "3", "--shard", "1/2"],
    );
    let message = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{message}");
    let n_shard = std::fs::read_dir(a.join("cases")).unwrap().count();
    assert!(
        message.contains(&format!("resuming, {} of {n_shard} cases", n_shard - 1)),
        "{message}"
    );
    let refit: serde_json::Value = serde_json::from_str(&read(&victim)).unwrap();
    let good: serde_json::Value = serde_json::from_str(&good_case).unwrap();
    assert!(refit["outcome"]["error"].is_null());
    assert_eq!(refit["errors"], good["errors"]);

    // An interrupted run: one case file gone; the demo re-fits only that case.
    let case = demo.join("cases/sdpd--S01--P2.json");
    let before = read(&case);
    std::fs::remove_file(&case).unwrap();
    std::fs::remove_file(demo.join("rmse.csv")).unwrap();
    let mut args = vec!["demo", "--out", d];
    args.extend(tiny);
    let out = ok(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("reusing the dataset"), "{stderr}");
    assert!(
        // sdpd 2, sdpi, sipi, baseline and the oracle (the dataset has a ground truth)
        stderr.contains("resuming, 5 of 6 cases already done"),
        "{stderr}"
    );
    assert_eq!(read(&demo.join("rmse.csv")), rmse);
    let after: serde_json::Value = serde_json::from_str(&read(&case)).unwrap();
    let before: serde_json::Value = serde_json::from_str(&before).unwrap();
    assert_eq!(after["errors"], before["errors"]);
    assert_eq!(after["outcome"]["schedule"], before["outcome"]["schedule"]);

    // Other settings into the same folder: refused, naming run.json and the field.
    let other = learn(&a, &["--protocol", ALL, "--seed", "4"]);
    assert!(!other.status.success());
    let message = String::from_utf8_lossy(&other.stderr);
    assert!(
        message.contains("run.json") && message.contains("'settings'"),
        "{message}"
    );

    // Tables over part of a run say so at the top of summary.md.
    let partial = temp("partial");
    succeeded(merge(&[&a], &partial, &["--allow-partial", "--quiet"]));
    let summary = read(&partial.join("summary.md"));
    assert!(summary.starts_with("**Partial results: "), "{summary}");
    // `moirl infer` from RUN's PROTOCOL fits, refused: its error
    let refused_inference = |run: &Path, protocol: &str, out: &str| {
        let intent = moirl(&[
            "infer",
            "--dataset",
            data.to_str().unwrap(),
            "--run",
            run.to_str().unwrap(),
            "--protocol",
            protocol,
            "--out",
            temp(out).to_str().unwrap(),
        ]);
        assert!(!intent.status.success());
        String::from_utf8_lossy(&intent.stderr).into_owned()
    };
    // infer on the partial run: refused, naming the fits without a result
    let message = refused_inference(&a, "sdpd", "intent-partial");
    assert!(message.contains("have no result"), "{message}");

    // The case files an interrupted discard leaves (no run.json): --force fits them again
    // rather than taking them up under the new run's settings.
    let leftover = temp("leftover");
    copy_run(&a, &leftover);
    std::fs::remove_file(leftover.join("run.json")).unwrap();
    let forced = learn(&leftover, &["--protocol", "sdpd", "--seed", "3", "--force"]);
    let message = String::from_utf8_lossy(&forced.stderr);
    assert!(forced.status.success(), "{message}");
    assert!(!message.contains("resuming"), "{message}");

    // --force with --shard would delete the other shards' results: refused.
    let run_file = read(&a.join("run.json"));
    let cases_before = std::fs::read_dir(a.join("cases")).unwrap().count();
    let forced = learn(&a, &["--protocol", "sdpd", "--shard", "1/2", "--force"]);
    assert!(!forced.status.success());
    assert!(String::from_utf8_lossy(&forced.stderr).contains("--force with --shard"));
    assert_eq!(read(&a.join("run.json")), run_file, "nothing was deleted");
    assert_eq!(
        std::fs::read_dir(a.join("cases")).unwrap().count(),
        cases_before
    );

    // Merging into a folder that holds another run: refused, unless --force.
    let other = temp("other");
    succeeded(learn(
        &other,
        &["--protocol", "sdpd", "--seed", "4", "--quiet"],
    ));
    let into_other = merge(&[&a, &b], &other, &[]);
    assert!(!into_other.status.success());
    let message = String::from_utf8_lossy(&into_other.stderr);
    assert!(message.contains("another run"), "{message}");
    // --force discards the other run's files, and only those.
    let mine = other.join("figures/notes.txt");
    std::fs::write(&mine, "a user's file").unwrap();
    succeeded(merge(&[&a, &b], &other, &["--force", "--quiet"]));
    assert_eq!(read(&other.join("rmse.csv")), rmse);
    assert_eq!(read(&mine), "a user's file");

    // --windows beyond a demonstration's knots: refused before any fit, naming the flag.
    let windows = learn(
        &temp("windows"),
        &["--protocol", "sdpd", "--windows", "100000"],
    );
    assert!(!windows.status.success());
    assert!(String::from_utf8_lossy(&windows.stderr).contains("--windows: 100000 windows"));

    // Figures redrawn from the saved results alone.
    let redrawn = demo.join("redrawn");
    let out = ok(&["plot", d, "--out", redrawn.to_str().unwrap()]);
    let listed = String::from_utf8_lossy(&out.stdout);
    assert_eq!(listed.lines().count(), 2 * (stems.len() + 1), "{listed}");
    for line in listed.lines() {
        assert!(Path::new(line).is_file(), "{line}");
    }
    // A changed dataset is another run: resuming it is refused, naming the digest.
    let manifest = data.join("manifest.toml");
    let text = read(&manifest);
    let changed = text.replacen("body_mass = ", "body_mass = 1", 1);
    assert_ne!(changed, text);
    std::fs::write(&manifest, changed).unwrap();
    let stale = learn(&merged, &["--protocol", ALL, "--seed", "3"]);
    assert!(!stale.status.success());
    let message = String::from_utf8_lossy(&stale.stderr);
    assert!(message.contains("'dataset_digest'"), "{message}");
    // so is an inference from that run on it (the same trial ids, other arms)
    let message = refused_inference(&merged, "sipi", "intent-stale");
    assert!(message.contains("dataset_digest"), "{message}");
    for dir in [
        &demo,
        &a,
        &b,
        &merged,
        &other,
        &failing,
        &merged_failing,
        &shared,
        &partial,
        &leftover,
    ] {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn a_failed_fit_reports_its_trials_and_survives_a_json_round_trip() {
    use moirl::data::simulate::{default_postures, simulate, SimulateOptions, SimulationConfig};
    use moirl::study::{self, CaseResult, Protocol, StudySettings};
    let dir = temp("failed");
    let config = SimulationConfig {
        subjects: 1,
        postures: default_postures().into_iter().take(1).collect(),
        trials: 2,
        seed: 5,
        ..SimulationConfig::default()
    };
    simulate(&config, &dir, &SimulateOptions::default(), &mut |_, _| {}).unwrap();
    let demos = moirl::data::Dataset::load(&dir)
        .unwrap()
        .demonstrations()
        .unwrap();
    let settings = StudySettings::default();
    let case = &study::plan(Protocol::Sdpd, &demos, &settings)[0];
    let solver = moirl::ocp::solver_by_name("ddp").unwrap();
    // no arm model for the subject: the fit fails, as a result and not a panic
    let result = study::fit_case(
        case,
        &demos,
        &Default::default(),
        &settings,
        solver.as_ref(),
        &(),
    );
    let error = result.outcome.error.as_deref().unwrap();
    assert!(error.contains("no model for subject S01"), "{error}");
    assert_eq!(result.errors.len(), case.covered.len());
    assert!(result.errors.iter().all(|e| e.rmse_q1_deg.is_nan()));
    let json = serde_json::to_string(&result).unwrap();
    assert!(json.contains("\"rmse_q1_deg\":null"), "{json}");
    let back: CaseResult = serde_json::from_str(&json).unwrap();
    assert!(back.errors.iter().all(|e| e.rmse_q2_deg.is_nan()));
    assert_eq!(back.outcome.case, result.outcome.case);
    let csv = study::rmse_csv(&back.errors);
    assert_eq!(csv.matches("NaN").count(), 2 * case.covered.len(), "{csv}");
    std::fs::remove_dir_all(&dir).ok();
}
