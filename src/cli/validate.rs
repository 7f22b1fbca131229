//! `moirl validate DIR`: loads and checks a dataset without fitting anything — the manifest,
//! every trial file and every trial through the pipeline — and prints one row per trial:
//! samples, sampling rate, movement onset and offset (s, the recording's clock), duration,
//! knots `T_d`, peak speed, the final fingertip x against the subject's target (m), and what is
//! wrong with it. Exits non-zero when a trial cannot be used. With `--study FILE`, a URDF
//! study's subjects need no anthropometrics, and the demonstrations are then checked against
//! the study's model (joints) and task (targets on its axes), as `learn` checks them.

use super::learn::END_POINT_TOLERANCE;
use super::CliResult;
use clap::Args;
use moirl::data::{process_recording, Anthropometrics, Dataset, SpeedSignal};
use moirl::study::{StudyConfig, StudyModel};
use std::path::PathBuf;

/// Arguments of `moirl validate`.
#[derive(Args, Debug)]
pub struct ValidateArgs {
    /// The dataset folder (with manifest.toml).
    dataset: PathBuf,
    /// A study file: its model decides whether subjects need anthropometrics (the human arm)
    /// or not (a URDF), and the trials are checked against its model and task.
    #[arg(long)]
    study: Option<PathBuf>,
}

/// Runs `moirl validate`: the per-trial table on stdout, the subjects' lengths and their
/// sources above it, and (human arm) each subject's end-posture length factor below it — the
/// factor `moirl learn` calibrates the arm by, here from every usable trial.
pub fn run(args: ValidateArgs) -> CliResult {
    let config = StudyConfig::load(args.study.as_deref())?;
    let needs = match config.task.model {
        StudyModel::HumanArm => Anthropometrics::Required,
        _ => Anthropometrics::Optional,
    };
    let dataset = Dataset::load_for(&args.dataset, needs)?;
    let manifest = args.dataset.join(moirl::data::dataset::MANIFEST_FILE);
    if dataset.trials.is_empty() {
        return Err(format!("{}: the dataset has no trials", manifest.display()).into());
    }
    let pipeline = &dataset.manifest.pipeline;
    let unit = match pipeline.onset_speed {
        SpeedSignal::Hand => "m/s",
        SpeedSignal::Joint => "rad/s",
    };
    let mut out = format!("# {}\n\n", args.dataset.display());
    out.push_str("| subject | upper arm (m) | forearm (m) | hand (m) | target (m) | from |\n|---|---|---|---|---|---|\n");
    for s in &dataset.subjects {
        let l = s.lengths();
        let len = |f: fn(&moirl::data::kinematics::SegmentLengths) -> f64| {
            l.as_ref()
                .map_or("–".to_string(), |l| format!("{:.3}", f(l)))
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} | {} |\n",
            s.id,
            len(|l| l.upper_arm),
            len(|l| l.forearm),
            len(|l| l.hand),
            s.target,
            s.sources
                .iter()
                .map(|src| format!("{src:?}").to_lowercase())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    out.push_str(&format!(
        "\n| trial | file | samples | rate (Hz) | onset (s) | offset (s) | duration (s) | T_d | peak ({unit}) | end x (m) | target (m) | check |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    ));
    let mut failed = 0;
    let mut warned = 0;
    let mut processed: Vec<moirl::data::Demonstration> = Vec::new();
    // a one-value per-trial target is the end's x only when the task constrains x alone
    let along_x = config.task.axes == [0];
    for t in &dataset.trials {
        let subject = &dataset.subjects[t.subject];
        let file = t.path.display().to_string();
        let id = format!("{}/{}/{}", t.entry.subject, t.entry.posture, t.entry.trial);
        let n = t.recording.time().len();
        let rate = 1.0 / t.recording.sample_interval();
        match process_recording(&t.recording, subject, &t.entry, &file, pipeline) {
            Ok(d) => {
                let end = d.final_hand_x();
                // the trial's own target when it has one along x (the default task axis),
                // else the subject's bar distance
                let target = match &d.trial_target {
                    Some(v) if v.len() == 1 && along_x => v[0],
                    Some(_) => f64::NAN,
                    None => d.target,
                };
                let check = if !end.is_finite() {
                    "ok (no arm: end point not checked)".to_string()
                } else if !target.is_finite() {
                    "ok (a per-trial target off the x axis: end point not checked)".to_string()
                } else if (end - target).abs() > END_POINT_TOLERANCE {
                    warned += 1;
                    format!("end point {:.3} m from the target", (end - target).abs())
                } else {
                    "ok".to_string()
                };
                out.push_str(&format!(
                    "| {id} | {} | {n} | {rate:.1} | {:.3} | {:.3} | {:.3} | {} | {:.3} | {end:.3} | {:.3} | {check} |\n",
                    t.entry.file,
                    d.movement.onset,
                    d.movement.offset,
                    d.duration(),
                    d.t_d(),
                    d.movement.peak_speed,
                    target
                ));
                processed.push(d);
            }
            Err(e) => {
                failed += 1;
                let reason = e.to_string().replace('|', "/");
                out.push_str(&format!(
                    "| {id} | {} | {n} | {rate:.1} | – | – | – | – | – | – | {:.3} | {reason} |\n",
                    t.entry.file, subject.target
                ));
            }
        }
    }
    out.push_str(&format!(
        "\n{} trials: {} usable, {failed} refused, {warned} with an end point more than {END_POINT_TOLERANCE} m from the target.\n",
        dataset.trials.len(),
        dataset.trials.len() - failed
    ));
    // the length factor `learn` would calibrate each arm by, from every usable trial
    if matches!(config.task.model, StudyModel::HumanArm) {
        out.push_str("\n| subject | usable trials | end-posture length factor k (study::calibration) |\n|---|---|---|\n");
        for s in &dataset.subjects {
            let own: Vec<&moirl::data::Demonstration> =
                processed.iter().filter(|d| d.subject == s.id).collect();
            let k = match s.model() {
                Ok(model) if !own.is_empty() => {
                    moirl::study::end_posture_scale(&model, &own, &config.task)
                        .map_or_else(|e| e.replace('|', "/"), |k| format!("{k:.4}"))
                }
                Ok(_) => "– (no usable trial)".to_string(),
                Err(e) => e.to_string().replace('|', "/"),
            };
            out.push_str(&format!("| {} | {} | {k} |\n", s.id, own.len()));
        }
    }
    // the study's own checks: joints against its model, targets against its task's axes
    let study_check = match args.study.as_ref() {
        Some(file) => match super::learn::load_for(&args.dataset, &config) {
            Ok(_) => {
                out.push_str(&format!(
                    "Study {}: the trials fit its model and task.\n",
                    file.display()
                ));
                Ok(())
            }
            Err(e) => Err(format!("study {}: {e}", file.display())),
        },
        None => Ok(()),
    };
    print!("{out}");
    study_check?;
    if failed > 0 {
        return Err(format!(
            "{}: {failed} of {} trials cannot be used (see the table)",
            args.dataset.display(),
            dataset.trials.len()
        )
        .into());
    }
    Ok(())
}
