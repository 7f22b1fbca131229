//! A dataset on disk: a folder with `manifest.toml` and trial files.
//!
//! ```toml
//! [markers]                 # optional: marker labels and laboratory axes (MarkerConfig)
//! shoulder = "RSHO"
//! elbow = "RELB"
//! wrist = "RWRI"
//! finger = "RFIN"
//! forward = "y"             # laboratory axis pointing forward (world +x)
//! up = "z"
//!
//! [pipeline]                # optional: PipelineConfig (defaults shown)
//! dt = 0.01
//! filter_order = 4
//! cutoff_hz = 6.0
//! onset_threshold = 0.05
//! onset_speed = "hand"      # or "joint"
//! interpolation = "cubic"   # or "linear"
//!
//! [[subjects]]              # Anthropometrics::Optional (a URDF study): only `id` needed
//! id = "S01"                # for joint trials; fields given are still validated
//! sex = "male"              # or "female"
//! body_mass = 72.0          # kg
//! upper_arm = 0.31          # m, shoulder→elbow; optional with marker trials
//! forearm = 0.27            # m, elbow→wrist; optional with marker trials
//! hand = 0.19               # m, wrist→3rd fingertip; optional
//! target = 0.65             # m, horizontal shoulder→bar; default 0.85·(upper_arm+forearm+hand)
//!
//! [[trials]]
//! subject = "S01"
//! posture = "P1"
//! trial = 1
//! file = "S01/P1_01.csv"    # relative to the dataset folder
//! kind = "markers"          # joints | markers | c3d | trc
//! ```
//!
//! [`Dataset::load`] validates the whole dataset before anything is computed: the manifest
//! (syntax, types, unknown keys, plausible values, unknown or duplicate subjects, duplicate
//! trials, missing files) and every trial file, parsed and checked completely. All errors found
//! are returned together ([`DataError::Many`]), each naming its file, line and field.
//!
//! Segment lengths missing from the manifest are estimated from the subject's marker trials
//! (medians of the marker distances over all their samples, [`estimate_segment_lengths`]); a
//! hand length with no finger marker to measure it comes from the forearm by the Dumas et al.
//! (2007) reference proportion of the subject's sex (`hand = forearm · L_hand,ref / L_forearm,ref`:
//! 0.189/0.253 male, 0.167/0.247 female).

use super::csv_io::{read_joint_csv, read_marker_csv_with, write_joint_csv, write_marker_csv_with};
use super::error::{DataError, Location};
use super::kinematics::{estimate_segment_lengths, SegmentLengths};
use super::mocap::{read_c3d, read_trc, write_c3d, write_trc, LengthUnit, MarkerConfig};
use super::pipeline::{process_recording, Demonstration, PipelineConfig};
use super::samples::{MarkerSamples, Recording};
use crate::dynamics::human_arm::{
    human_arm_model, human_arm_urdf, ArmAnthropometrics, HumanArmError, Sex,
};
use crate::dynamics::Model;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// File name of a dataset's manifest.
pub const MANIFEST_FILE: &str = "manifest.toml";

/// The default bar distance as a fraction of the arm length (upper arm + forearm + hand).
pub const DEFAULT_TARGET_FRACTION: f64 = 0.85;

/// Largest plausible bar distance (m); a larger value reads as millimetres.
pub const MAX_TARGET: f64 = 3.0;

/// What a trial file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialKind {
    /// Joint CSV (`time,q1,q2[,v1,v2]`).
    Joints,
    /// Marker CSV (`time,shoulder_x,…`, or `time,RSHO_x,…` with the `[markers]` labels).
    Markers,
    /// C3D motion-capture file.
    C3d,
    /// TRC motion-capture file.
    Trc,
}

/// One `[[subjects]]` entry of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubjectEntry {
    /// Unique subject id.
    pub id: String,
    /// Sex (`male` / `female`), selecting the Dumas et al. (2007) rows. Required unless the
    /// dataset is loaded for a URDF model ([`Anthropometrics::Optional`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sex: Option<Sex>,
    /// Body mass (kg). Required unless the dataset is loaded for a URDF model
    /// ([`Anthropometrics::Optional`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_mass: Option<f64>,
    /// Shoulder→elbow length (m); estimated from markers when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper_arm: Option<f64>,
    /// Elbow→wrist length (m); estimated from markers when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forearm: Option<f64>,
    /// Wrist→3rd fingertip length (m); estimated from finger markers, else from the forearm
    /// (see the module documentation), when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand: Option<f64>,
    /// Horizontal shoulder→bar distance (m); default `0.85 · (upper_arm + forearm + hand)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<f64>,
}

/// One `[[trials]]` entry of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialEntry {
    /// The subject's id (a `[[subjects]]` entry).
    pub subject: String,
    /// Start-posture label (`P1`…`P5` or any label).
    pub posture: String,
    /// Trial number (unique per subject and posture).
    pub trial: u32,
    /// Trial file, relative to the dataset folder (`/`-separated).
    pub file: String,
    /// Its format.
    pub kind: TrialKind,
    /// The trial's own target (m): one coordinate, or one per axis the study's task fixes
    /// (`target = [0.3, 0.1, 0.25]` for x, y, z); without it the subject's `target` applies
    /// (one-axis tasks only). Checked against the task's axes when a study runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<crate::ocp::TargetValue>,
}

/// The content of `manifest.toml`. Serialises to the format in the module documentation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Marker labels and laboratory axes, for marker CSV, C3D and TRC trials.
    #[serde(default)]
    pub markers: MarkerConfig,
    /// Pipeline settings.
    #[serde(default)]
    pub pipeline: PipelineConfig,
    /// The subjects.
    #[serde(default)]
    pub subjects: Vec<SubjectEntry>,
    /// The trials.
    #[serde(default)]
    pub trials: Vec<TrialEntry>,
}

impl Manifest {
    /// Parses manifest text (TOML); `file` names it in errors. Only syntax, types and unknown
    /// keys are checked here — [`Dataset::load`] checks the rest.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Manifest, DataError> {
        toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_at(text, s.start)).unwrap_or(1);
            DataError::invalid(
                file,
                Location::Line(line),
                path_at_line(text, line),
                e.message().trim().to_string(),
            )
        })
    }

    /// The manifest as TOML text.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a manifest always serialises")
    }

    /// Writes `dir/manifest.toml` (creating `dir`), returning its path.
    pub fn save(&self, dir: &Path) -> Result<PathBuf, DataError> {
        std::fs::create_dir_all(dir).map_err(|e| DataError::write(dir.display().to_string(), e))?;
        let path = dir.join(MANIFEST_FILE);
        std::fs::write(&path, self.to_toml_string())
            .map_err(|e| DataError::write(path.display().to_string(), e))?;
        Ok(path)
    }
}

/// Writes one trial file `dir/entry.file` (creating folders) in the format `entry.kind`:
/// joints → joint CSV (needs [`Recording::Joints`]); markers → marker CSV (metres), c3d → C3D,
/// trc → TRC (millimetres) (need [`Recording::Markers`]; all three with `markers`' labels and
/// laboratory axes).
/// For dataset generators: write every trial with this, then [`Manifest::save`].
pub fn write_trial(
    dir: &Path,
    entry: &TrialEntry,
    recording: &Recording,
    markers: &MarkerConfig,
) -> Result<PathBuf, DataError> {
    let path = dir.join(&entry.file);
    let file = path.display().to_string();
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DataError::write(&file, e))?;
    }
    let mismatch = || {
        DataError::invalid(
            &file,
            Location::File,
            "kind",
            format!("a {:?} trial cannot hold this recording", entry.kind),
        )
    };
    match (entry.kind, recording) {
        (TrialKind::Joints, Recording::Joints(j)) => write_joint_csv(&path, j)?,
        (TrialKind::Markers, Recording::Markers(m)) => write_marker_csv_with(&path, m, markers)?,
        (TrialKind::C3d, Recording::Markers(m)) => {
            write_c3d(&path, m, markers, LengthUnit::Millimetre)?
        }
        (TrialKind::Trc, Recording::Markers(m)) => {
            write_trc(&path, m, markers, LengthUnit::Millimetre)?
        }
        _ => return Err(mismatch()),
    }
    Ok(path)
}

/// Reads and checks one trial file of `kind` (see [`super::csv_io`] and [`super::mocap`]).
pub fn read_recording(
    path: &Path,
    kind: TrialKind,
    markers: &MarkerConfig,
) -> Result<Recording, DataError> {
    Ok(match kind {
        TrialKind::Joints => Recording::Joints(read_joint_csv(path)?),
        TrialKind::Markers => Recording::Markers(read_marker_csv_with(path, markers)?),
        TrialKind::C3d => Recording::Markers(read_c3d(path, markers)?),
        TrialKind::Trc => Recording::Markers(read_trc(path, markers)?),
    })
}

/// Where a subject's length came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LengthSource {
    /// Given in the manifest.
    Manifest,
    /// Estimated from the subject's marker trials.
    Markers,
    /// The documented default rule (hand from the forearm proportion; target at 85 % of the
    /// arm length).
    Default,
}

/// Whether a dataset's subjects must carry the planar arm's anthropometrics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anthropometrics {
    /// Every subject needs `sex`, `body_mass` and its segment lengths (given or estimated from
    /// its marker trials): the human-arm model is built from them.
    Required,
    /// The model is a URDF: a subject with only joint trials needs only its `id`; the fields
    /// given are still validated. A subject with marker trials is resolved as under `Required`.
    Optional,
}

/// A subject with every length resolved and validated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Subject {
    /// Subject id.
    pub id: String,
    /// Sex, body mass (kg) and segment lengths (m), valid for the arm generator; `None` for a
    /// subject without them (a dataset loaded with [`Anthropometrics::Optional`]).
    pub arm: Option<ArmAnthropometrics>,
    /// Horizontal shoulder→bar distance (m): the manifest's, else `0.85 · arm length`, less
    /// than the arm length; NaN when the subject has neither a `target` nor an arm (its trials
    /// then need their own `target`, checked when a study runs).
    pub target: f64,
    /// Sources of `[upper_arm, forearm, hand, target]` (all `Manifest` for a subject without
    /// an arm).
    pub sources: [LengthSource; 4],
}

impl Subject {
    /// The segment lengths (m); `None` without anthropometrics.
    pub fn lengths(&self) -> Option<SegmentLengths> {
        self.arm.map(|a| SegmentLengths {
            upper_arm: a.upper_arm,
            forearm: a.forearm,
            hand: a.hand,
        })
    }

    /// The subject's URDF from the anthropometric generator; an error without anthropometrics.
    pub fn urdf(&self) -> Result<String, HumanArmError> {
        human_arm_urdf(&self.require_arm()?)
    }

    /// The subject's rigid-body model from the anthropometric generator; an error without
    /// anthropometrics.
    pub fn model(&self) -> Result<Model, HumanArmError> {
        human_arm_model(&self.require_arm()?)
    }

    fn require_arm(&self) -> Result<ArmAnthropometrics, HumanArmError> {
        self.arm.ok_or_else(|| HumanArmError::Missing {
            subject: self.id.clone(),
        })
    }
}

/// A trial with its parsed, checked recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// The manifest entry.
    pub entry: TrialEntry,
    /// The resolved file path.
    pub path: PathBuf,
    /// Index of its subject in [`Dataset::subjects`].
    pub subject: usize,
    /// The samples.
    pub recording: Recording,
}

/// A validated dataset: every subject resolved, every trial file parsed and checked.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The dataset folder.
    pub dir: PathBuf,
    /// The manifest as read.
    pub manifest: Manifest,
    /// Subjects, in manifest order.
    pub subjects: Vec<Subject>,
    /// Trials, in manifest order.
    pub trials: Vec<Trial>,
}

impl Dataset {
    /// Loads and validates the dataset in `dir` (see the module documentation): the whole
    /// dataset, or every error found (one [`DataError`], [`DataError::Many`] for several).
    pub fn load(dir: impl AsRef<Path>) -> Result<Dataset, DataError> {
        Dataset::load_for(dir, Anthropometrics::Required)
    }

    /// [`Dataset::load`] for a model that does (`Required`, the human arm) or does not
    /// (`Optional`, a URDF) need the subjects' anthropometrics.
    pub fn load_for(dir: impl AsRef<Path>, needs: Anthropometrics) -> Result<Dataset, DataError> {
        let dir = dir.as_ref();
        let manifest_path = dir.join(MANIFEST_FILE);
        let mfile = manifest_path.display().to_string();
        let text =
            std::fs::read_to_string(&manifest_path).map_err(|e| DataError::read(&mfile, e))?;
        let manifest = Manifest::from_toml_str(&text, &mfile)?;
        let spans = Spans::new(&text);
        let mut errors = Vec::new();
        let at = |path: &[Seg]| Location::Line(spans.line(path));
        let key = |path: &[Seg]| path_string(path);

        if let Err((field, reason)) = manifest.markers.validate() {
            let p = [Seg::Key("markers"), Seg::Key(&field)];
            errors.push(DataError::invalid(&mfile, at(&p), key(&p), reason));
        }
        if let Err((field, reason)) = manifest.pipeline.validate() {
            let p = [Seg::Key("pipeline"), Seg::Key(&field)];
            errors.push(DataError::invalid(&mfile, at(&p), key(&p), reason));
        }

        // Subjects: unique ids, plausible given values.
        let mut subject_index: HashMap<&str, usize> = HashMap::new();
        let mut subject_ok = vec![true; manifest.subjects.len()];
        for (i, s) in manifest.subjects.iter().enumerate() {
            let before = errors.len();
            let p = |f: &'static str| [Seg::Key("subjects"), Seg::Index(i), Seg::Key(f)];
            if let Some(reason) = id_part_problem(&s.id) {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("id")),
                    key(&p("id")),
                    reason,
                ));
            }
            if let Some(first) = subject_index.insert(&s.id, i) {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("id")),
                    key(&p("id")),
                    format!("duplicate subject id '{}' (also subjects[{first}])", s.id),
                ));
            }
            // Checks the given fields; absent ones get a placeholder that passes.
            let probe = ArmAnthropometrics {
                sex: s.sex.unwrap_or(Sex::Male),
                body_mass: s.body_mass.unwrap_or(70.0),
                upper_arm: s.upper_arm.unwrap_or(0.3),
                forearm: s.forearm.unwrap_or(0.3),
                hand: s.hand.unwrap_or(0.2),
            };
            if let Err(HumanArmError::Invalid { field, reason, .. }) = probe.validate() {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p(field)),
                    key(&p(field)),
                    reason,
                ));
            }
            if let Some(t) = s.target {
                if let Err(reason) = check_target(t) {
                    errors.push(DataError::invalid(
                        &mfile,
                        at(&p("target")),
                        key(&p("target")),
                        reason,
                    ));
                }
            }
            subject_ok[i] = errors.len() == before;
        }

        // Trials: known subject, unique (subject, posture, trial), existing file; then parse.
        let mut seen: HashMap<(&str, &str, u32), usize> = HashMap::new();
        let mut parsed: Vec<Option<(usize, PathBuf, Recording)>> = Vec::new();
        // subjects with a marker trial that could not be read (their lengths may be missing
        // only because of it: that error is the one to report)
        let mut unread_markers = vec![false; manifest.subjects.len()];
        // every existing trial file is read first, in parallel (the files are independent);
        // the checks below then report in the manifest's order as before
        let reads: Vec<Option<Result<Recording, DataError>>> = {
            use rayon::prelude::*;
            manifest
                .trials
                .par_iter()
                .map(|t| {
                    let path = dir.join(&t.file);
                    (!t.file.trim().is_empty() && path.is_file())
                        .then(|| read_recording(&path, t.kind, &manifest.markers))
                })
                .collect()
        };
        for ((i, t), read) in manifest.trials.iter().enumerate().zip(reads) {
            let p = |f: &'static str| [Seg::Key("trials"), Seg::Index(i), Seg::Key(f)];
            let subject = subject_index.get(t.subject.as_str()).copied();
            if subject.is_none() {
                let mut known: Vec<&str> =
                    manifest.subjects.iter().map(|s| s.id.as_str()).collect();
                known.sort_unstable();
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("subject")),
                    key(&p("subject")),
                    format!(
                        "unknown subject '{}' (subjects: {})",
                        t.subject,
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                ));
            }
            if let Some(reason) = id_part_problem(&t.posture) {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("posture")),
                    key(&p("posture")),
                    format!("posture label {reason}"),
                ));
            }
            if let Some(first) = seen.insert((&t.subject, &t.posture, t.trial), i) {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("trial")),
                    key(&p("trial")),
                    format!(
                        "duplicate trial: subject '{}', posture '{}', trial {} is also trials[{first}]",
                        t.subject, t.posture, t.trial
                    ),
                ));
            }
            if let Some(target) = &t.target {
                let values = target.to_vec();
                if values.is_empty() || values.len() > 3 {
                    errors.push(DataError::invalid(
                        &mfile,
                        at(&p("target")),
                        key(&p("target")),
                        format!(
                            "{} values: a target is one coordinate or one per constrained axis (1 to 3, m)",
                            values.len()
                        ),
                    ));
                } else if let Some(j) = values.iter().position(|v| !v.is_finite()) {
                    errors.push(DataError::invalid(
                        &mfile,
                        at(&p("target")),
                        key(&p("target")),
                        format!("entry {j} = {} is not finite", values[j]),
                    ));
                } else if let Some(j) = values.iter().position(|v| v.abs() > MAX_TARGET) {
                    // a world coordinate (m) of the frame at the end: as implausible beyond
                    // the subject-level bar distance's bound
                    let v = values[j];
                    errors.push(DataError::invalid(
                        &mfile,
                        at(&p("target")),
                        key(&p("target")),
                        format!(
                            "entry {j} = {v} m is beyond ±{MAX_TARGET} m: coordinates are in metres{}",
                            millimetre_hint(v)
                        ),
                    ));
                }
            }
            let path = dir.join(&t.file);
            let Some(read) = read else {
                errors.push(DataError::invalid(
                    &mfile,
                    at(&p("file")),
                    key(&p("file")),
                    format!(
                        "trial file '{}' does not exist ({})",
                        t.file,
                        path.display()
                    ),
                ));
                parsed.push(None);
                continue;
            };
            match read {
                Ok(rec) => parsed.push(subject.map(|s| (s, path, rec))),
                Err(e) => {
                    errors.push(e);
                    parsed.push(None);
                    if t.kind != TrialKind::Joints {
                        if let Some(s) = subject {
                            unread_markers[s] = true;
                        }
                    }
                }
            }
        }

        // Resolve the subjects' lengths (estimates need every marker trial parsed).
        let mut subjects = Vec::new();
        for (i, s) in manifest.subjects.iter().enumerate() {
            if !subject_ok[i] {
                continue; // already reported
            }
            let p = |f: &'static str| [Seg::Key("subjects"), Seg::Index(i), Seg::Key(f)];
            let markers: Vec<&MarkerSamples> = parsed
                .iter()
                .flatten()
                .filter(|(si, _, _)| *si == i)
                .filter_map(|(_, _, r)| match r {
                    Recording::Markers(m) => Some(m),
                    Recording::Joints(_) => None,
                })
                .collect();
            let has_markers = manifest
                .trials
                .iter()
                .any(|t| t.subject == s.id && t.kind != TrialKind::Joints);
            let complete = s.sex.is_some()
                && s.body_mass.is_some()
                && s.upper_arm.is_some()
                && s.forearm.is_some();
            if needs == Anthropometrics::Optional && !has_markers && !complete {
                subjects.push(Subject {
                    id: s.id.clone(),
                    arm: None,
                    target: s.target.unwrap_or(f64::NAN),
                    sources: [LengthSource::Manifest; 4],
                });
                continue;
            }
            match resolve_subject(s, &markers) {
                Ok(subject) => subjects.push(subject),
                Err(_) if unread_markers[i] => {} // its unreadable marker trial is reported
                Err((field, reason)) => {
                    let path = p(field);
                    // A missing key has no line of its own: point at the subject's table.
                    let line = spans.line(&path);
                    errors.push(DataError::invalid(
                        &mfile,
                        Location::Line(line),
                        key(&path),
                        reason,
                    ));
                }
            }
        }

        if !errors.is_empty() {
            return Err(DataError::collect(dir.display().to_string(), errors));
        }
        let trials = manifest
            .trials
            .iter()
            .zip(parsed)
            .map(|(entry, p)| {
                let (subject, path, recording) = p.expect("no errors, so every trial parsed");
                Trial {
                    entry: entry.clone(),
                    path,
                    subject,
                    recording,
                }
            })
            .collect();
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
            subjects,
            trials,
        })
    }

    /// The subject with id `id`.
    pub fn subject(&self, id: &str) -> Option<&Subject> {
        self.subjects.iter().find(|s| s.id == id)
    }

    /// Runs the pipeline with the manifest's `[pipeline]` settings on every trial.
    pub fn demonstrations(&self) -> Result<Vec<Demonstration>, DataError> {
        self.demonstrations_with(&self.manifest.pipeline)
    }

    /// Runs the pipeline with `config` on every trial, in manifest order; all trials are
    /// processed and all their errors returned together.
    pub fn demonstrations_with(
        &self,
        config: &PipelineConfig,
    ) -> Result<Vec<Demonstration>, DataError> {
        config.validate().map_err(|(field, reason)| {
            DataError::invalid(
                "<pipeline>",
                Location::File,
                format!("pipeline.{field}"),
                reason,
            )
        })?;
        // the trials are independent: processed in parallel, collected in order
        let processed: Vec<Result<Demonstration, DataError>> = {
            use rayon::prelude::*;
            self.trials
                .par_iter()
                .map(|t| {
                    let file = t.path.display().to_string();
                    process_recording(
                        &t.recording,
                        &self.subjects[t.subject],
                        &t.entry,
                        &file,
                        config,
                    )
                })
                .collect()
        };
        let mut out = Vec::with_capacity(self.trials.len());
        let mut errors = Vec::new();
        for p in processed {
            match p {
                Ok(d) => out.push(d),
                Err(e) => errors.push(e),
            }
        }
        if errors.is_empty() {
            Ok(out)
        } else {
            Err(DataError::collect(self.dir.display().to_string(), errors))
        }
    }
}

/// Checks a bar distance (m): positive, finite, at most [`MAX_TARGET`] (millimetre hint).
fn check_target(t: f64) -> Result<(), String> {
    if !(t.is_finite() && t > 0.0) {
        return Err(format!("{t} m must be a positive distance"));
    }
    if t > MAX_TARGET {
        return Err(format!(
            "{t} m exceeds {MAX_TARGET} m: distances are in metres{}",
            millimetre_hint(t)
        ));
    }
    Ok(())
}

/// For a length `v` (m) beyond [`MAX_TARGET`]: the hint that it reads as millimetres when
/// `v / 1000` is within the bound, else nothing.
fn millimetre_hint(v: f64) -> String {
    if (v / 1000.0).abs() <= MAX_TARGET {
        format!(
            " (it looks like millimetres: did you mean {} m?)",
            v / 1000.0
        )
    } else {
        String::new()
    }
}

/// Resolves a subject's lengths and target (see the module documentation); `(field, reason)`
/// on failure.
fn resolve_subject(
    s: &SubjectEntry,
    markers: &[&MarkerSamples],
) -> Result<Subject, (&'static str, String)> {
    let required = |field: &'static str| {
        (
            field,
            "missing: the human-arm model is built from the subject's sex, body mass and segment lengths (a study with [model] urdf needs none of them for joint trials)".to_string(),
        )
    };
    let sex = s.sex.ok_or_else(|| required("sex"))?;
    let body_mass = s.body_mass.ok_or_else(|| required("body_mass"))?;
    let estimate = estimate_segment_lengths(markers);
    let pick = |given: Option<f64>, est: Option<f64>, field: &'static str| match (given, est) {
        (Some(v), _) => Ok((v, LengthSource::Manifest)),
        (None, Some(v)) => Ok((v, LengthSource::Markers)),
        (None, None) => Err((
            field,
            "missing, and the subject has no marker trial to estimate it from".to_string(),
        )),
    };
    let (upper_arm, su) = pick(s.upper_arm, estimate.map(|e| e.upper_arm), "upper_arm")?;
    let (forearm, sf) = pick(s.forearm, estimate.map(|e| e.forearm), "forearm")?;
    let (hand, sh) = match (s.hand, estimate.and_then(|e| e.hand)) {
        (Some(v), _) => (v, LengthSource::Manifest),
        (None, Some(v)) => (v, LengthSource::Markers),
        (None, None) => {
            let table = sex.dumas_2007();
            let ratio = table.hand.reference_length / table.forearm.reference_length;
            (forearm * ratio, LengthSource::Default)
        }
    };
    let arm = ArmAnthropometrics {
        sex,
        body_mass,
        upper_arm,
        forearm,
        hand,
    };
    let sources = [su, sf, sh];
    if let Err(HumanArmError::Invalid { field, reason, .. }) = arm.validate() {
        let src = match field {
            "upper_arm" => sources[0],
            "forearm" => sources[1],
            "hand" => sources[2],
            _ => LengthSource::Manifest,
        };
        let note = match src {
            LengthSource::Markers => " (estimated from the subject's marker trials)",
            LengthSource::Default => " (derived from the forearm length)",
            LengthSource::Manifest => "",
        };
        return Err((field, format!("{reason}{note}")));
    }
    let total = upper_arm + forearm + hand;
    let (target, st) = match s.target {
        Some(t) => (t, LengthSource::Manifest),
        None => (DEFAULT_TARGET_FRACTION * total, LengthSource::Default),
    };
    if target >= total {
        return Err((
            "target",
            format!(
                "the bar at {target} m is out of reach: the arm is {total} m long \
                 (upper_arm {upper_arm} + forearm {forearm} + hand {hand})"
            ),
        ));
    }
    Ok(Subject {
        id: s.id.clone(),
        arm: Some(arm),
        target,
        sources: [su, sf, sh, st],
    })
}

/// A segment of a TOML key path.
#[derive(Clone, Copy, Debug)]
enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

/// `trials[3].subject` from its segments.
fn path_string(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// 1-based line of byte offset `at` in `text`.
fn line_at(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The key path at `line` of a TOML document, from the table headers before it and the key on
/// the line (`trials[2].kind`); for syntax errors, where no parsed tree exists.
fn path_at_line(text: &str, line: usize) -> String {
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut table = String::new();
    let mut key = String::new();
    for (n, l) in text.lines().enumerate().take(line) {
        let l = l.trim();
        key.clear();
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let name = name.trim().to_string();
            let c = counts.entry(name.clone()).or_insert(0);
            table = format!("{name}[{c}]");
            *c += 1;
        } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            table = name.trim().to_string();
        } else if n + 1 == line {
            if let Some((k, _)) = l.split_once('=') {
                key = k.trim().to_string();
            }
        }
    }
    match (table.is_empty(), key.is_empty()) {
        (true, true) => "manifest".into(),
        (true, false) => key,
        (false, true) => table,
        (false, false) => format!("{table}.{key}"),
    }
}

/// Line numbers of manifest keys, from toml's span-preserving parse.
struct Spans<'i> {
    text: &'i str,
    root: Option<toml::de::DeValue<'i>>,
}

impl<'i> Spans<'i> {
    fn new(text: &'i str) -> Self {
        let root = toml::de::DeTable::parse(text)
            .ok()
            .map(|t| toml::de::DeValue::Table(t.into_inner()));
        Spans { text, root }
    }

    /// The line of the deepest existing prefix of `path` (the value of a key, the header of a
    /// table); 1 when nothing matches.
    fn line(&self, path: &[Seg]) -> usize {
        let Some(root) = &self.root else { return 1 };
        let mut node = root;
        let mut line = 1;
        for seg in path {
            let next = match seg {
                Seg::Key(k) => node.get(*k),
                Seg::Index(i) => node.get(*i),
            };
            match next {
                Some(v) => {
                    line = line_at(self.text, v.span().start);
                    node = v.get_ref();
                }
                None => break,
            }
        }
        line
    }
}

/// Why `id` cannot be a part of trial and fit ids (a subject id, a posture label), if it
/// cannot: empty; `/` (it separates the parts, `S01/P1/3`); `--` (it stands for `/` in the
/// case file names, `cases/sdpd--S01--P1.json`, so `A--P1` / `P1` and `A` / `P1--P1` would
/// share one file); `,`, `"` or a control character (the CSV tables, `rmse.csv`,
/// `predictions.csv`, write ids unquoted).
fn id_part_problem(id: &str) -> Option<String> {
    if id.trim().is_empty() {
        return Some("empty id".into());
    }
    if id.contains('/') {
        return Some(format!(
            "'{id}' contains '/', which separates the parts of trial and fit ids"
        ));
    }
    if id.contains("--") {
        return Some(format!(
            "'{id}' contains '--', which stands for '/' in the case file names (cases/sdpd--S01--P1.json): two fits could share one file"
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| matches!(c, ',' | '"') || c.is_control())
    {
        return Some(format!(
            "'{}' contains {c:?}, which the CSV tables (rmse.csv, predictions.csv) do not quote",
            id.escape_debug()
        ));
    }
    None
}
