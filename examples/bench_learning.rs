//! The learning benchmark (issue 13): every protocol × algorithm against the truth, on data as
//! hard as real data.
//!
//! Datasets: a realistic simulated one (`moirl simulate --preset realistic`: model mismatch,
//! energy ε = 1e-4, per-trial weight factors, white noise + spline drift, rests; 4 subjects × 5
//! postures × 6 trials, seed 7, written to `moirl-out/bench_learning/realistic`) and, when it is
//! there, the development set `../shared/devset` (made outside moirl). For each dataset and DOC
//! variant (`--rest`: v_T = 0, the DOC the data were made with; `free`: the study's), the oracle
//! (the true profile) and the fixed-weight bilevel baseline are run once, then every algorithm
//! runs SDPD, SDPI and SIPI. Printed per row: held-out RMSE (deg, mean of q1 and q2), its ratio
//! to the oracle and to the baseline, in-sample RMSE, profile correlation with the truth (mean
//! and lowest over fits), OCP solves per fit and in all (SIPI is one fit, the baseline one per
//! subject) with the baseline's over them, time per fit, the subjects for whom the
//! protocol's held-out RMSE is above the baseline's (by how much; each over its own held-out
//! trials), and those above it on the trials both hold out (the paired mean difference ± its
//! standard error, `*` beyond two standard errors: `moirl::study::PairedDifference`). The same
//! table goes to `moirl-out/bench_learning/report.md`, and one boxplot figure per dataset ×
//! variant (held-out RMSE per trial, by protocol, one box per algorithm, baseline and oracle).
//!
//! Run: `cargo run --release --example bench_learning [-- OPTIONS]`
//! - `--datasets realistic,devset` (default both; `PATH` for any dataset folder with `truth/`)
//! - `--algorithms gradient,moirl,literal` (default `gradient,moirl`; `literal` is the study's
//!   MO-IRL, `moirl` the robust default variant, `gradient` the gradient IRL default,
//!   `gradient_loo` it with λ chosen by approximate leave-one-out instead of held-out
//!   demonstrations, `gradient_kfold` by 5-fold cross-validation, its folds scored until 5
//!   demonstrations are held out (leave-one-out for SDPD and SDPI, whose fits have 3 and 5
//!   demonstrations; 2 folds of 4 for SIPI's 20), `gradient_kfold_1se` that with the
//!   one-standard-error rule, `gradient_grid` with the denser candidate grid λ ∈ {1, 0.3, 0.1,
//!   0.03, 0.01} (and the fixed fit) instead of {1, 0.1, 0.01}, `gradient_unregularised` without
//!   the prior and the early stop (with the default's velocity weight), `gradient_lambda_X` with the prior's strength fixed at λ = X instead of validated,
//!   `gradient_candidates_A-B-…` with λ validated among A, B, … (and the fixed fit) instead of
//!   {1, 0.1, 0.01},
//!   `gradient_ell_X` with the prior's correlation length ℓ = X instead of 0.1,
//!   `gradient_vw_X` with the merit's velocity weight β = X s², `gradient_vd_X` with β = (X · the
//!   demonstration's duration)², `gradient_mtol_X` with the merit tolerance X instead of 1e-4 (the early stop's
//!   `c / D` still applies: `gradient_dtol_0_mtol_X` for X alone), `gradient_dtol_X`
//!   with the early stop's `demonstration_tolerance` c = X instead of 0.1,
//!   `gradient_path_X` with X iterations at most per candidate λ of the path instead of 8,
//!   `gradient_ptol_X` with the fit's predictions solved to stationarity X instead of 1e-6
//!   (`gradient_ptol_0`: to the solver's own 1e-8, as before), `gradient_titer_X` with the
//!   trial predictions capped at X iterations instead of 50 (0: the solver's own limit),
//!   `gradient_ddec_X` / `gradient_dinc_X` with the Levenberg–Marquardt damping multiplied by
//!   X after an accepted step instead of 0.3 / after a rejected one instead of 10,
//!   `gradient_kfold_kheld_N` K-fold scored until N demonstrations are held out instead of 5,
//!   `gradient_vfrac_X` with a share X of the demonstrations held out to choose λ instead of
//!   0.25, `gradient_vseed_S` with the held-out choice seeded by S instead of 1,
//!   a `_<setting>_X` suffix changes one setting of any gradient variant, e.g.
//!   `gradient_kfold_mtol_0.001`)
//! - `--variants rest,free` (default both)
//! - `--protocols sdpd,sdpi,sipi` (default all three)
//! - `--calibration end_posture|off` (default end_posture: every fit's arms scaled to its
//!   training demonstrations' end postures, the oracle's to every trial's; `study::calibration`)
//!
//! A full run (both datasets, both variants, gradient and MO-IRL) takes about an hour on two
//! cores; `--algorithms gradient --variants rest` about ten minutes.

use moirl::data::simulate::{read_truth_index, simulate, SimulateOptions, SimulationConfig};
use moirl::data::Dataset;
use moirl::irl::{GradientIrlSettings, MoIrlSettings, Selection, Shrinkage, VelocityWeight};
use moirl::ocp::solver_by_name;
use moirl::plot::{box_figure, BoxSeries};
use moirl::study::{self, Algorithm, Calibration, CaseResult, Protocol, StudySettings, TruthRow};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

fn list(args: &[String], flag: &str, default: &str) -> Vec<String> {
    let v = args
        .iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |s| s.as_str());
    v.split(',').map(str::to_string).collect()
}

fn algorithm(name: &str) -> Result<Algorithm, String> {
    Ok(match name {
        "gradient" => Algorithm::Gradient(GradientIrlSettings::default()),
        "gradient_unregularised" => Algorithm::Gradient(GradientIrlSettings {
            velocity_weight: VelocityWeight::Duration(0.3),
            ..GradientIrlSettings::unregularised()
        }),
        "gradient_grid" => Algorithm::Gradient(GradientIrlSettings {
            shrinkage: Shrinkage::Validated(vec![1.0, 0.3, 0.1, 0.03, 0.01]),
            ..GradientIrlSettings::default()
        }),
        "gradient_loo" => Algorithm::Gradient(GradientIrlSettings {
            selection: Selection::ApproximateLeaveOneOut,
            ..GradientIrlSettings::default()
        }),
        "gradient_kfold" => Algorithm::Gradient(GradientIrlSettings {
            selection: Selection::KFold {
                folds: 5,
                one_standard_error: false,
                min_held: 5,
            },
            ..GradientIrlSettings::default()
        }),
        "gradient_kfold_1se" => Algorithm::Gradient(GradientIrlSettings {
            selection: Selection::KFold {
                folds: 5,
                one_standard_error: true,
                min_held: 5,
            },
            ..GradientIrlSettings::default()
        }),
        "moirl" => Algorithm::Moirl(MoIrlSettings::robust()),
        other if other.starts_with("gradient_candidates_") => {
            // gradient_candidates_A-B-…: λ validated among A, B, … (and the fixed fit)
            let list = &other["gradient_candidates_".len()..];
            let candidates = list
                .split('-')
                .map(|x| x.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| format!("--algorithms {other}: {e}"))?;
            Algorithm::Gradient(GradientIrlSettings {
                shrinkage: Shrinkage::Validated(candidates),
                ..GradientIrlSettings::default()
            })
        }
        other if other.starts_with("gradient_") => {
            // <gradient variant>_<setting>_<number>: that variant (the default when it is
            // `gradient`) with one setting changed
            let bad = || format!("--algorithms: unknown '{other}'");
            let (head, value) = other.rsplit_once('_').ok_or_else(bad)?;
            let (base, setting) = head.rsplit_once('_').ok_or_else(bad)?;
            let x: f64 = value
                .parse()
                .map_err(|e| format!("--algorithms {other}: {e}"))?;
            let Algorithm::Gradient(base) =
                algorithm(base).map_err(|e| format!("--algorithms {other}: {e}"))?
            else {
                return Err(bad());
            };
            Algorithm::Gradient(match setting {
                "lambda" => GradientIrlSettings {
                    shrinkage: Shrinkage::Fixed(x),
                    ..base
                },
                "ell" => GradientIrlSettings {
                    length_scale: x,
                    ..base
                },
                "vd" => GradientIrlSettings {
                    velocity_weight: VelocityWeight::Duration(x),
                    ..base
                },
                "vw" => GradientIrlSettings {
                    velocity_weight: VelocityWeight::Fixed(x),
                    ..base
                },
                "mtol" => GradientIrlSettings {
                    merit_tolerance: x,
                    ..base
                },
                "dtol" => GradientIrlSettings {
                    demonstration_tolerance: x,
                    ..base
                },
                "ptol" => GradientIrlSettings {
                    prediction_tolerance: x,
                    ..base
                },
                "kheld" => GradientIrlSettings {
                    selection: match base.selection {
                        Selection::KFold {
                            folds,
                            one_standard_error,
                            ..
                        } => Selection::KFold {
                            folds,
                            one_standard_error,
                            min_held: value
                                .parse()
                                .map_err(|e| format!("--algorithms {other}: {e}"))?,
                        },
                        _ => return Err(format!("--algorithms {other}: not a K-fold variant")),
                    },
                    ..base
                },
                "vfrac" => GradientIrlSettings {
                    validation_fraction: x,
                    ..base
                },
                "vseed" => GradientIrlSettings {
                    validation_seed: value
                        .parse()
                        .map_err(|e| format!("--algorithms {other}: {e}"))?,
                    ..base
                },
                "ddec" => GradientIrlSettings {
                    damping_decrease: x,
                    ..base
                },
                "dinc" => GradientIrlSettings {
                    damping_increase: x,
                    ..base
                },
                "titer" => GradientIrlSettings {
                    trial_iterations: value
                        .parse()
                        .map_err(|e| format!("--algorithms {other}: {e}"))?,
                    ..base
                },
                "path" => GradientIrlSettings {
                    path_iterations: value
                        .parse()
                        .map_err(|e| format!("--algorithms {other}: {e}"))?,
                    ..base
                },
                _ => return Err(bad()),
            })
        }
        "literal" => Algorithm::Moirl(MoIrlSettings::literal()),
        other => return Err(format!("--algorithms: unknown '{other}'")),
    })
}

fn cell(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "–".into()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = Path::new("moirl-out/bench_learning");
    std::fs::create_dir_all(out)?;
    let mut datasets: Vec<(String, PathBuf)> = Vec::new();
    for d in list(&args, "--datasets", "realistic,devset") {
        match d.as_str() {
            "realistic" => {
                let dir = out.join("realistic");
                let config = SimulationConfig {
                    subjects: 4,
                    trials: 6,
                    seed: 7,
                    ..SimulationConfig::realistic()
                };
                // made again when missing or made by another configuration (an older preset)
                let current = read_truth_index(&dir).is_ok_and(|index| index.config == config);
                if !current {
                    let options = SimulateOptions {
                        overwrite: true,
                        ..SimulateOptions::default()
                    };
                    simulate(&config, &dir, &options, &mut |_, _| {})?;
                }
                datasets.push(("realistic".into(), dir));
            }
            "devset" => {
                let dir = PathBuf::from("../shared/devset");
                if dir.join("manifest.toml").exists() {
                    datasets.push(("devset".into(), dir));
                } else {
                    eprintln!("../shared/devset is not there: skipped");
                }
            }
            path => datasets.push((path.into(), PathBuf::from(path))),
        }
    }
    let algorithms = list(&args, "--algorithms", "gradient,moirl");
    // every name is checked before anything runs
    for name in &algorithms {
        algorithm(name)?;
    }
    let variants = list(&args, "--variants", "rest,free");
    let protocols: Vec<Protocol> = list(&args, "--protocols", "sdpd,sdpi,sipi")
        .iter()
        .map(|p| p.parse())
        .collect::<Result<_, _>>()?;
    let solver = solver_by_name("ddp")?;
    let calibration: Calibration = list(&args, "--calibration", "end_posture")[0]
        .parse()
        .map_err(|e| format!("--calibration: {e}"))?;
    let mut per_subject = String::from(
        "| dataset | DOC | algorithm | protocol | per subject |\n|---|---|---|---|---|\n",
    );
    let mut report = String::from(
        "| dataset | DOC | algorithm | protocol | held-out RMSE | / oracle | / baseline | in-sample RMSE | profile r (lowest) | solves per fit | baseline / it | solves in all | baseline / it | time per fit (s) | subjects above baseline | above baseline on the same trials (± se; `*`: > 2 se) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, dir) in &datasets {
        let dataset = Dataset::load(dir)?;
        let demos = dataset.demonstrations()?;
        let models: BTreeMap<_, _> = dataset
            .subjects
            .iter()
            .map(|s| Ok((s.id.clone(), Arc::new(s.model()?))))
            .collect::<Result<_, Box<dyn std::error::Error>>>()?;
        let truth = study::truth_profile(dir)?
            .ok_or_else(|| format!("{}: no truth/profile.json", dir.display()))?;
        for variant in &variants {
            let rest = match variant.as_str() {
                "rest" => true,
                "free" => false,
                other => return Err(format!("--variants: unknown '{other}'").into()),
            };
            let base = StudySettings {
                rest,
                truth: Some(truth.clone()),
                calibration,
                ..StudySettings::default()
            };
            let fixed_cases: Vec<_> = [Protocol::Oracle, Protocol::Baseline]
                .iter()
                .flat_map(|&p| study::plan(p, &demos, &base))
                .collect();
            let t = Instant::now();
            let fixed =
                study::fit_cases(&fixed_cases, &demos, &models, &base, solver.as_ref(), &());
            eprintln!(
                "{name} {variant}: oracle + baseline in {:.0} s",
                t.elapsed().as_secs_f64()
            );
            let mut boxes: Vec<BoxSeries> = Vec::new();
            let groups: Vec<String> = protocols.iter().map(|p| p.name().to_string()).collect();
            let held = |cases: &[CaseResult], p: Protocol| -> Vec<f64> {
                cases
                    .iter()
                    .flat_map(|c| &c.errors)
                    .filter(|e| e.protocol == p && e.held_out)
                    .map(|e| e.mean_deg())
                    .collect()
            };
            for fixed_protocol in [Protocol::Oracle, Protocol::Baseline] {
                let v = held(&fixed, fixed_protocol);
                boxes.push(BoxSeries {
                    name: fixed_protocol.name().into(),
                    values: protocols.iter().map(|_| v.clone()).collect(),
                });
            }
            for alg in &algorithms {
                let settings = StudySettings {
                    algorithm: algorithm(alg)?,
                    ..base.clone()
                };
                let cases: Vec<_> = protocols
                    .iter()
                    .flat_map(|&p| study::plan(p, &demos, &settings))
                    .collect();
                let t = Instant::now();
                let mut all = fixed.clone();
                all.extend(study::fit_cases(
                    &cases,
                    &demos,
                    &models,
                    &settings,
                    solver.as_ref(),
                    &(),
                ));
                eprintln!("{name} {variant} {alg}: {:.0} s", t.elapsed().as_secs_f64());
                let rows = study::truth_rows(&all).ok_or("no oracle case")?;
                let baseline = rows.iter().find(|r| r.protocol == Protocol::Baseline);
                let oracle = rows.iter().find(|r| r.protocol == Protocol::Oracle);
                let print_row = |r: &TruthRow, label: &str| {
                    let above: Vec<String> = match baseline {
                        Some(b)
                            if r.protocol != Protocol::Baseline
                                && r.protocol != Protocol::Oracle =>
                        {
                            r.per_subject
                                .iter()
                                .zip(&b.per_subject)
                                .filter_map(|((s, v), (_, bv))| match (v, bv) {
                                    (Some(v), Some(bv)) if v > bv => {
                                        Some(format!("{s} (+{:.2})", v - bv))
                                    }
                                    _ => None,
                                })
                                .collect()
                        }
                        _ => Vec::new(),
                    };
                    // the paired comparison on the trials both hold out
                    let paired: Vec<String> = r
                        .paired_vs_baseline
                        .iter()
                        .filter(|(_, d)| d.above())
                        .map(|(s, d)| {
                            let mark = if d.resolved_above() { "*" } else { "" };
                            format!(
                                "{s} (+{:.2} ± {:.2}, {} trials){mark}",
                                d.mean, d.standard_error, d.n
                            )
                        })
                        .collect();
                    let paired = if r.paired_vs_baseline.is_empty() {
                        String::new()
                    } else if paired.is_empty() {
                        "none".to_string()
                    } else {
                        paired.join(" ")
                    };
                    let ratio = baseline.map_or(f64::NAN, |b| b.solves_per_fit / r.solves_per_fit);
                    let ratio_all =
                        baseline.map_or(f64::NAN, |b| b.solves_in_all / r.solves_in_all);
                    format!(
                        "| {name} | {variant} | {label} | {} | {} | {} | {} | {} | {} ({}) | {:.0} | {} | {:.0} | {} | {:.1} | {} | {paired} |\n",
                        r.protocol.name(),
                        cell(r.held_out_rmse),
                        cell(r.vs_oracle),
                        cell(r.vs_baseline),
                        cell(r.in_sample_rmse),
                        cell(r.correlation.0),
                        cell(r.correlation.1),
                        r.solves_per_fit,
                        if r.protocol == Protocol::Baseline || r.protocol == Protocol::Oracle {
                            String::new()
                        } else {
                            format!("{ratio:.1}×")
                        },
                        r.solves_in_all,
                        if r.protocol == Protocol::Baseline || r.protocol == Protocol::Oracle {
                            String::new()
                        } else {
                            format!("{ratio_all:.1}×")
                        },
                        r.time_per_fit_s,
                        if above.is_empty() { "none".to_string() } else { above.join(" ") },
                    )
                };
                if alg == &algorithms[0] {
                    for r in [oracle, baseline].into_iter().flatten() {
                        let line = print_row(r, "");
                        print!("{line}");
                        report.push_str(&line);
                    }
                }
                for r in rows.iter().filter(|r| protocols.contains(&r.protocol)) {
                    let line = print_row(r, alg);
                    print!("{line}");
                    report.push_str(&line);
                }
                for r in rows.iter().filter(|r| {
                    protocols.contains(&r.protocol)
                        || (alg == &algorithms[0]
                            && matches!(r.protocol, Protocol::Baseline | Protocol::Oracle))
                }) {
                    let label = if protocols.contains(&r.protocol) {
                        alg.as_str()
                    } else {
                        ""
                    };
                    let cells: Vec<String> = r
                        .per_subject
                        .iter()
                        .map(|(s, v)| format!("{s} {}", v.map_or("—".into(), cell)))
                        .collect();
                    per_subject.push_str(&format!(
                        "| {name} | {variant} | {label} | {} | {} |\n",
                        r.protocol.name(),
                        cells.join(", ")
                    ));
                }
                boxes.push(BoxSeries {
                    name: alg.clone(),
                    values: protocols.iter().map(|&p| held(&all, p)).collect(),
                });
            }
            // a dataset given by its path: the figure's file name from the path's characters
            let stem: String = name
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            let stem = match stem.trim_matches('_') {
                "" => "dataset",
                s => s,
            };
            box_figure(
                &out.join(format!("heldout_{stem}_{variant}")),
                &format!("{name}, DOC {variant}: held-out RMSE per trial"),
                "RMSE (deg)",
                &groups,
                &boxes,
            )?;
        }
    }
    print!("\nHeld-out RMSE per subject (deg):\n{per_subject}");
    report.push_str("\nHeld-out RMSE per subject (deg):\n\n");
    report.push_str(&per_subject);
    std::fs::write(out.join("report.md"), &report)?;
    println!("\nwritten: {}", out.join("report.md").display());
    Ok(())
}
