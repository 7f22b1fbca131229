//! A study run on disk — what makes a run resumable, shardable and mergeable.
//!
//! ```text
//! OUT/run.json           RunManifest: protocols, settings, solver, the trials, every planned case
//! OUT/recordings.json    Recordings: the recorded joint angles of every trial (for figures)
//! OUT/cases/<id>.json    CaseResult of one finished case ('/' in the case id becomes "--")
//! ```
//!
//! Every file is written atomically (temporary file + rename), so a case file is there whole or
//! not at all: an interrupted run resumes by skipping the cases whose file exists; shards of one
//! run (`--shard i/n`, same settings) write disjoint case files, into one shared folder or into
//! folders that [`merge`] combines. Tables and figures are built from these files alone.

use super::{CaseResult, FitCase, Protocol, StudySettings};
use crate::data::Demonstration as Recorded;
use crate::error::ResultsError;
use crate::output::write_atomically;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The run description file.
pub const RUN_FILE: &str = "run.json";
/// The recordings file.
pub const RECORDINGS_FILE: &str = "recordings.json";
/// The folder of case files.
pub const CASES_DIR: &str = "cases";

/// What a run is: two folders hold the same run when their manifests agree on every field but
/// `generator` (a newer moirl resumes an older run) and `dataset` (a dataset folder may move;
/// its content is `dataset_digest`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// `moirl <version>`.
    pub generator: String,
    /// The dataset folder, as given.
    pub dataset: String,
    /// [`dataset_digest`] of the demonstrations: a changed dataset is another run (empty in
    /// run files written before the digest existed, which therefore do not resume).
    #[serde(default)]
    pub dataset_digest: String,
    /// Solver name (`ddp`, `sqp`).
    pub solver: String,
    /// The solver's settings when they are not its defaults (a study file's `[solver]`
    /// table); a changed setting is another run. Absent: the defaults (and runs written before
    /// the settings were recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_settings: Option<crate::ocp::SolverChoice>,
    /// The protocols of the run, in order.
    pub protocols: Vec<Protocol>,
    /// The settings of every fit.
    pub settings: StudySettings,
    /// Trial ids `subject/posture/trial`; the case indices point into this list.
    pub trials: Vec<String>,
    /// Every planned case, over all protocols.
    pub cases: Vec<FitCase>,
    /// What the plan could not do as asked (e.g. an SDPD fit with fewer than
    /// `settings.sdpd_demonstrations` training demonstrations); not part of what makes two
    /// folders the same run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl RunManifest {
    /// Checks that `other` (read from `file`) is the same run; the error names the first field
    /// that differs and, inside it, the first differing value both ways (`settings.seed: 4 in
    /// the folder, 3 requested`).
    pub fn check_same_run(&self, other: &RunManifest, file: &str) -> Result<(), ResultsError> {
        // the settings are compared through JSON so that every nested field counts, but for
        // those no fit of these protocols reads
        let unread = self.unread_settings();
        let json = |v: &RunManifest| {
            let mut value = serde_json::to_value(v).unwrap_or_default();
            if let Some(settings) = value["settings"].as_object_mut() {
                for field in &unread {
                    settings.remove(*field);
                }
            }
            value
        };
        let (mine, theirs) = (json(self), json(other));
        let differs = |field: &str| {
            let detail = first_difference(&theirs[field], &mine[field], field)
                .map(|(path, a, b)| format!(" ({path}: {a} in {file}, {b} requested)"))
                .unwrap_or_default();
            ResultsError::Mismatch {
                file: file.to_string(),
                field: field.to_string(),
                other: "the requested run".into(),
                detail,
            }
        };
        if self.dataset_digest != other.dataset_digest {
            return Err(differs("dataset_digest"));
        }
        if self.solver != other.solver {
            return Err(differs("solver"));
        }
        if self.solver_settings != other.solver_settings {
            return Err(differs("solver_settings"));
        }
        if self.protocols != other.protocols {
            return Err(differs("protocols"));
        }
        if mine["settings"] != theirs["settings"] {
            return Err(differs("settings"));
        }
        if self.trials != other.trials {
            return Err(differs("trials"));
        }
        if self.cases != other.cases {
            return Err(differs("cases"));
        }
        Ok(())
    }

    /// The fields of [`StudySettings`] that none of the run's protocols reads: `baseline`
    /// without [`Protocol::Baseline`], `algorithm` with the baseline alone. Two runs differing
    /// only there are the same run.
    fn unread_settings(&self) -> Vec<&'static str> {
        let baseline = self.protocols.contains(&Protocol::Baseline);
        let learned = self.protocols.iter().any(|p| *p != Protocol::Baseline);
        let mut unread = Vec::new();
        if !baseline {
            unread.push("baseline");
        }
        if !learned {
            unread.push("algorithm");
        }
        unread
    }

    /// Checks the manifest read from `file` on its own: at least one trial and one case, unique
    /// case ids, case indices within `trials`, and a non-empty training set per case.
    pub fn validate(&self, file: &str) -> Result<(), ResultsError> {
        let bad = |field: String, reason: String| {
            Err(ResultsError::Format {
                file: file.to_string(),
                reason: format!("{field}: {reason}"),
            })
        };
        if self.trials.is_empty() || self.cases.is_empty() {
            let field = if self.trials.is_empty() {
                "trials"
            } else {
                "cases"
            };
            return bad(
                field.into(),
                format!(
                    "empty: a run of no {field} (its dataset {} has no trials)",
                    self.dataset
                ),
            );
        }
        let mut ids = std::collections::BTreeSet::new();
        for (k, c) in self.cases.iter().enumerate() {
            if !ids.insert(c.id.as_str()) {
                return bad(format!("cases[{k}].id"), format!("'{}' repeats", c.id));
            }
            // only the oracle, which fits nothing, has no training demonstration
            if c.training.is_empty() && c.protocol != Protocol::Oracle {
                return bad(format!("cases[{k}].training"), "empty".into());
            }
            for (field, list) in [("training", &c.training), ("covered", &c.covered)] {
                if let Some(i) = list.iter().find(|&&i| i >= self.trials.len()) {
                    return bad(
                        format!("cases[{k}].{field}"),
                        format!("index {i} but there are {} trials", self.trials.len()),
                    );
                }
            }
        }
        Ok(())
    }
}

/// The first place where two JSON values differ, depth first: `(path, a, b)` with the path
/// below `at` (`settings.algorithm.moirl.max_iterations`, `trials[3]`) and both values
/// (shortened to 60 characters).
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    at: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    let short = |v: Option<&Value>| {
        let t = v.map_or("(none)".to_string(), |v| v.to_string());
        if t.chars().count() > 60 {
            format!("{}…", t.chars().take(60).collect::<String>())
        } else {
            t
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for k in x.keys().chain(y.keys().filter(|k| !x.contains_key(*k))) {
                let path = format!("{at}.{k}");
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => {
                        if let Some(d) = first_difference(p, q, &path) {
                            return Some(d);
                        }
                    }
                    (p, q) => return Some((path, short(p), short(q))),
                }
            }
            None
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                if let Some(d) = first_difference(p, q, &format!("{at}[{i}]")) {
                    return Some(d);
                }
            }
            (x.len() != y.len()).then(|| {
                (
                    format!("{at} (length)"),
                    x.len().to_string(),
                    y.len().to_string(),
                )
            })
        }
        (p, q) => (p != q).then(|| (at.to_string(), short(Some(p)), short(Some(q)))),
    }
}

/// A digest of the demonstrations a run learns from (ids, knot spacing, targets, arm
/// anthropometrics, every q and v sample): FNV-1a over their bit patterns, as 16 hex digits.
/// Equal datasets give equal digests on every platform.
pub fn dataset_digest(demos: &[Recorded]) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            hash ^= u64::from(*b);
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for d in demos {
        eat(d.id().as_bytes());
        // a subject without anthropometrics (a URDF study's dataset) eats "none" and NaNs
        match &d.arm {
            Some(arm) => {
                let sex = format!("{:?}", arm.sex);
                eat(sex.as_bytes());
                for x in [
                    d.dt,
                    d.target,
                    arm.body_mass,
                    arm.upper_arm,
                    arm.forearm,
                    arm.hand,
                ] {
                    eat(&x.to_bits().to_le_bytes());
                }
            }
            None => {
                eat(b"none");
                for x in [d.dt, d.target] {
                    eat(&x.to_bits().to_le_bytes());
                }
            }
        }
        for s in d.q.iter().chain(&d.v) {
            for x in s {
                eat(&x.to_bits().to_le_bytes());
            }
        }
        // the trial's own target (datasets without one keep their digest)
        if let Some(target) = &d.trial_target {
            eat(b"target");
            for x in target {
                eat(&x.to_bits().to_le_bytes());
            }
        }
    }
    format!("{hash:016x}")
}

impl CaseResult {
    /// Checks a case file's shapes: one schedule row per window and one weight per feature,
    /// `window_shares` empty or N_w × N_Φ, `feature_totals` empty or N_Φ.
    pub fn validate(&self, file: &str) -> Result<(), ResultsError> {
        let bad = |field: &str, reason: String| {
            Err(ResultsError::Format {
                file: file.to_string(),
                reason: format!("{field}: {reason}"),
            })
        };
        let Some(schedule) = &self.outcome.schedule else {
            return Ok(());
        };
        let (n_w, n_f) = (schedule.windows.len(), schedule.features.len());
        if let Some(s) = schedule.windows.iter().position(|r| r.len() != n_f) {
            return bad(
                &format!("outcome.schedule.windows[{s}]"),
                format!("needs {n_f} weights"),
            );
        }
        if !self.window_shares.is_empty()
            && (self.window_shares.len() != n_w
                || self.window_shares.iter().any(|r| r.len() != n_f))
        {
            return bad("window_shares", format!("needs {n_w} rows of {n_f}"));
        }
        if !self.feature_totals.is_empty() && self.feature_totals.len() != n_f {
            return bad("feature_totals", format!("needs {n_f} entries"));
        }
        Ok(())
    }
}

/// The file name of a case's result: its id with `/` replaced by `--`, plus `.json`.
pub fn case_file_name(id: &str) -> String {
    format!("{}.json", id.replace('/', "--"))
}

/// The recorded joint angles of one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedTrial {
    /// `subject/posture/trial`.
    pub id: String,
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Knot spacing (s).
    pub dt: f64,
    /// Joint angles per knot (rad; n joints each).
    pub q: Vec<Vec<f64>>,
}

/// The recorded joint angles of every trial of a run, in dataset order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recordings {
    /// One entry per trial.
    pub trials: Vec<RecordedTrial>,
}

impl Recordings {
    /// The recordings of `demos`.
    pub fn of(demos: &[Recorded]) -> Self {
        Recordings {
            trials: demos
                .iter()
                .map(|d| RecordedTrial {
                    id: d.id(),
                    subject: d.subject.clone(),
                    posture: d.posture.clone(),
                    trial: d.trial,
                    dt: d.dt,
                    q: d.q.clone(),
                })
                .collect(),
        }
    }
}

/// One part of a run for a batch scheduler: shard `index` of `count` (1-based, `i/n`) takes
/// the planned cases `index − 1, index − 1 + count, …` (round robin, so each shard gets every
/// kind of case).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    index: usize,
    count: usize,
}

impl Shard {
    /// The whole run.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Shard `index` of `count`; needs 1 ≤ index ≤ count.
    pub fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 || index == 0 || index > count {
            return Err(format!(
                "'{index}/{count}' is not a shard 'i/n' with 1 ≤ i ≤ n (e.g. 2/8)"
            ));
        }
        Ok(Shard { index, count })
    }

    /// 1…count.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Number of shards.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether planned case number `k` (0-based) belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}' is not a shard 'i/n' with 1 ≤ i ≤ n (e.g. 2/8)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(index, count).map_err(|_| bad())
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ResultsError {
    ResultsError::Io {
        file: path.display().to_string(),
        reason: e.to_string(),
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ResultsError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    serde_json::from_str(&text).map_err(|e| ResultsError::Format {
        file: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Reads and validates a `run.json`.
fn read_manifest(path: &Path) -> Result<RunManifest, ResultsError> {
    let manifest: RunManifest = read_json(path)?;
    manifest.validate(&path.display().to_string())?;
    Ok(manifest)
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ResultsError> {
    let text = serde_json::to_string(value).map_err(|e| io_error(path, e))?;
    write_atomically(path, text.as_bytes()).map_err(|reason| ResultsError::Io {
        file: path.display().to_string(),
        reason,
    })
}

/// A run folder.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// The folder.
    pub path: PathBuf,
}

impl RunDir {
    /// Opens `path` for `manifest`: a new folder gets `run.json` and `recordings.json`; a folder
    /// that already holds a run must hold this run ([`RunManifest::check_same_run`]) and is
    /// resumed. `discard` removes an earlier run's files first (run.json, recordings.json,
    /// cases/, the tables and figures/).
    pub fn open(
        path: &Path,
        manifest: &RunManifest,
        recordings: &Recordings,
        discard: bool,
    ) -> Result<RunDir, ResultsError> {
        let run_file = path.join(RUN_FILE);
        if discard {
            discard_run(path)?;
        }
        if run_file.exists() {
            let existing = read_manifest(&run_file)?;
            manifest.check_same_run(&existing, &run_file.display().to_string())?;
        } else {
            write_json(&run_file, manifest)?;
        }
        let rec = path.join(RECORDINGS_FILE);
        if !rec.exists() {
            write_json(&rec, recordings)?;
        }
        let cases = path.join(CASES_DIR);
        std::fs::create_dir_all(&cases).map_err(|e| io_error(&cases, e))?;
        Ok(RunDir {
            path: path.to_path_buf(),
        })
    }

    /// Writes one case's result atomically.
    pub fn write_case(&self, result: &CaseResult) -> Result<(), ResultsError> {
        let file = self
            .path
            .join(CASES_DIR)
            .join(case_file_name(&result.outcome.case.id));
        write_json(&file, result)
    }

    /// The finished cases of `manifest` found in this folder, by case id. A case file whose
    /// case differs from the plan is an error naming it.
    pub fn finished(
        &self,
        manifest: &RunManifest,
    ) -> Result<BTreeMap<String, CaseResult>, ResultsError> {
        read_cases(&self.path, manifest)
    }
}

/// The tables a finished run writes beside its run files.
pub const TABLE_FILES: [&str; 6] = [
    "rmse.csv",
    "weights.json",
    "history.json",
    "summary.md",
    "compare.md",
    "curves.csv",
];

/// The figures folder of a run folder.
pub const FIGURES_DIR: &str = "figures";

/// Removes the run held in `path`, if it holds one (a `run.json`, or the `cases/` folder an
/// interrupted discard leaves): recordings.json, cases/, the tables, the CSV exports,
/// report.html, our figures in figures/ (the folder itself when that empties it) and, last,
/// run.json.
/// Nothing else goes: a dataset or other files in the folder stay, and a folder without a
/// run.json or cases/ is left untouched.
pub fn discard_run(path: &Path) -> Result<(), ResultsError> {
    // a cases/ folder without run.json is what an interrupted discard leaves: its case files
    // would be taken up by the next run (they name their case, not its settings)
    if !path.join(RUN_FILE).is_file() && !path.join(CASES_DIR).is_dir() {
        return Ok(());
    }
    // run.json goes last: until it has gone, the folder is still recognisably a run
    for f in TABLE_FILES
        .iter()
        .chain(&super::export::EXPORT_FILES)
        .chain(&[RECORDINGS_FILE, crate::report::REPORT_FILE])
    {
        let p = path.join(f);
        if p.exists() {
            std::fs::remove_file(&p).map_err(|e| io_error(&p, e))?;
        }
    }
    let cases = path.join(CASES_DIR);
    if cases.exists() {
        std::fs::remove_dir_all(&cases).map_err(|e| io_error(&cases, e))?;
    }
    let figures = path.join(FIGURES_DIR);
    super::figures::remove_old_figures(&figures).map_err(|e| ResultsError::Io {
        file: e.file,
        reason: e.reason,
    })?;
    // only if empty: other files stay
    std::fs::remove_dir(&figures).ok();
    let run_file = path.join(RUN_FILE);
    if run_file.exists() {
        std::fs::remove_file(&run_file).map_err(|e| io_error(&run_file, e))?;
    }
    Ok(())
}

/// Reads every planned case of `manifest` that has a file in `dir/cases`.
fn read_cases(
    dir: &Path,
    manifest: &RunManifest,
) -> Result<BTreeMap<String, CaseResult>, ResultsError> {
    let mut found = BTreeMap::new();
    for case in &manifest.cases {
        let file = dir.join(CASES_DIR).join(case_file_name(&case.id));
        if !file.exists() {
            continue;
        }
        let result: CaseResult = read_json(&file)?;
        result.validate(&file.display().to_string())?;
        if &result.outcome.case != case {
            return Err(ResultsError::Mismatch {
                file: file.display().to_string(),
                field: "outcome.case".into(),
                other: format!("the planned case '{}' of run.json", case.id),
                detail: String::new(),
            });
        }
        found.insert(case.id.clone(), result);
    }
    Ok(found)
}

/// A run read back: its manifest, recordings and the results of its finished cases (in plan
/// order).
#[derive(Clone, Debug)]
pub struct LoadedRun {
    /// The manifest.
    pub manifest: RunManifest,
    /// The recordings.
    pub recordings: Recordings,
    /// Finished cases, in plan order.
    pub cases: Vec<CaseResult>,
}

impl LoadedRun {
    /// Ids of planned cases without a result.
    pub fn missing(&self) -> Vec<String> {
        let done: std::collections::BTreeSet<&str> = self
            .cases
            .iter()
            .map(|c| c.outcome.case.id.as_str())
            .collect();
        self.manifest
            .cases
            .iter()
            .filter(|c| !done.contains(c.id.as_str()))
            .map(|c| c.id.clone())
            .collect()
    }

    /// The run as one [`super::StudyResult`].
    pub fn study_result(&self) -> super::StudyResult {
        super::StudyResult::from_cases(&self.cases)
    }
}

/// Reads the run in `dir`.
pub fn load_run(dir: &Path) -> Result<LoadedRun, ResultsError> {
    merge(&[dir.to_path_buf()])
}

/// Combines run folders of one run (shards, or a resumed run and its copies): their manifests
/// must agree; a case found in several folders is taken from the first that holds a
/// successful fit of it (else from the first).
pub fn merge(dirs: &[PathBuf]) -> Result<LoadedRun, ResultsError> {
    let first = dirs.first().ok_or_else(|| ResultsError::Io {
        file: "<no folder>".into(),
        reason: "no run folder given".into(),
    })?;
    let manifest = read_manifest(&first.join(RUN_FILE))?;
    let recordings_file = first.join(RECORDINGS_FILE);
    let recordings: Recordings = read_json(&recordings_file)?;
    let ids: Vec<&String> = recordings.trials.iter().map(|t| &t.id).collect();
    if ids.len() != manifest.trials.len() || ids.iter().zip(&manifest.trials).any(|(a, b)| *a != b)
    {
        return Err(ResultsError::Format {
            file: recordings_file.display().to_string(),
            reason: "trials: not the trials of run.json".into(),
        });
    }
    let mut found: BTreeMap<String, CaseResult> = BTreeMap::new();
    for dir in dirs {
        let file = dir.join(RUN_FILE);
        let other = read_manifest(&file)?;
        manifest
            .check_same_run(&other, &file.display().to_string())
            .map_err(|e| match e {
                ResultsError::Mismatch {
                    file,
                    field,
                    detail,
                    ..
                } => ResultsError::NotOneRun {
                    file,
                    field,
                    other: first.join(RUN_FILE).display().to_string(),
                    detail: detail.replace(
                        " requested)",
                        &format!(" in {})", first.join(RUN_FILE).display()),
                    ),
                },
                e => e,
            })?;
        for (id, case) in read_cases(dir, &manifest)? {
            match found.entry(id) {
                std::collections::btree_map::Entry::Vacant(slot) => {
                    slot.insert(case);
                }
                std::collections::btree_map::Entry::Occupied(mut slot) => {
                    if slot.get().outcome.error.is_some() && case.outcome.error.is_none() {
                        slot.insert(case);
                    }
                }
            }
        }
    }
    let cases = manifest
        .cases
        .iter()
        .filter_map(|c| found.remove(&c.id))
        .collect();
    Ok(LoadedRun {
        manifest,
        recordings,
        cases,
    })
}

/// Whether the folder `out` holds the run of `manifest` (its run.json is that run's): false
/// without a run.json, an error naming the field when it holds another run.
pub fn holds_run(out: &Path, manifest: &RunManifest) -> Result<bool, ResultsError> {
    let run_file = out.join(RUN_FILE);
    if !run_file.exists() {
        return Ok(false);
    }
    let existing = read_manifest(&run_file)?;
    manifest.check_same_run(&existing, &run_file.display().to_string())?;
    Ok(true)
}

/// Writes a merged run into `out` (run.json, recordings.json and every case file), so that
/// `out` is a run folder of its own. A folder that holds another run is refused, unless
/// `discard` (which removes that run's files first).
pub fn write_run(out: &Path, run: &LoadedRun, discard: bool) -> Result<(), ResultsError> {
    if discard {
        discard_run(out)?;
    } else {
        holds_run(out, &run.manifest)?;
    }
    write_json(&out.join(RUN_FILE), &run.manifest)?;
    write_json(&out.join(RECORDINGS_FILE), &run.recordings)?;
    let dir = RunDir {
        path: out.to_path_buf(),
    };
    for c in &run.cases {
        dir.write_case(c)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::bilevel::BilevelSettings;
    use crate::irl::moirl::MoIrlSettings;
    use crate::study::Algorithm;

    fn manifest(protocols: Vec<Protocol>) -> RunManifest {
        RunManifest {
            generator: "moirl test".into(),
            dataset: "data".into(),
            dataset_digest: "0".into(),
            solver: "ddp".into(),
            solver_settings: None,
            protocols,
            settings: StudySettings::default(),
            trials: vec!["S01/P1/1".into()],
            cases: Vec::new(),
            warnings: Vec::new(),
        }
    }

    #[test]
    fn settings_that_no_protocol_reads_do_not_make_another_run() {
        // an older run file's baseline settings (before they were recorded) in a run without
        // the baseline: the same run
        let requested = manifest(vec![Protocol::Sdpd, Protocol::Sipi]);
        let mut folder = requested.clone();
        folder.settings.baseline = BilevelSettings::solver_as_given();
        assert!(requested.check_same_run(&folder, "run.json").is_ok());
        // with the baseline among the protocols they are read, so it is another run
        let requested = manifest(vec![Protocol::Sdpd, Protocol::Baseline]);
        let mut folder = requested.clone();
        folder.settings.baseline = BilevelSettings::solver_as_given();
        let err = requested.check_same_run(&folder, "run.json").unwrap_err();
        assert!(err.to_string().contains("settings"), "{err}");
        // the learning algorithm is not read by the baseline alone, and is by a protocol
        let requested = manifest(vec![Protocol::Baseline]);
        let mut folder = requested.clone();
        folder.settings.algorithm = Algorithm::Moirl(MoIrlSettings::robust());
        assert!(requested.check_same_run(&folder, "run.json").is_ok());
        let requested = manifest(vec![Protocol::Sdpi]);
        let mut folder = requested.clone();
        folder.settings.algorithm = Algorithm::Moirl(MoIrlSettings::robust());
        assert!(requested.check_same_run(&folder, "run.json").is_err());
        // any other setting still counts
        let mut folder = requested.clone();
        folder.settings.seed += 1;
        let err = requested.check_same_run(&folder, "run.json").unwrap_err();
        assert!(err.to_string().contains("seed"), "{err}");
    }
}
