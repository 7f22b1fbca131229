//! `Dataset` (`moirl::data::Dataset`), `learn` (`moirl::cli::learn`, what `moirl learn`
//! runs), `Run` (a run folder, `moirl::study::LoadedRun`) and `simulate`
//! (`moirl::data::simulate`, what `moirl simulate` runs).

use crate::convert::{self, guarded, input_error, out_matrix, out_vector, panic_text};
use crate::MoirlError;
use moirl::cli::{LearnArgs, Progress, RunControl};
use moirl::data::simulate::{default_postures, OutputFormat, Preset};
use moirl::data::{Anthropometrics, Recording, SimulateOptions};
use moirl::study::{LoadedRun, StudyConfig, StudyModel};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A dataset folder (`manifest.toml` and trial files), loaded and validated whole.
#[pyclass(module = "moirl", frozen)]
pub struct Dataset {
    inner: moirl::data::Dataset,
}

#[pymethods]
impl Dataset {
    /// Loads and validates the dataset in `dir`; with `study` (a study file naming a URDF
    /// model) its subjects need no anthropometrics.
    #[staticmethod]
    #[pyo3(signature = (dir, study = None))]
    fn load(py: Python<'_>, dir: PathBuf, study: Option<PathBuf>) -> PyResult<Self> {
        let config = match &study {
            Some(s) => StudyConfig::load(Some(s)).map_err(|e| input_error(Some(s), e))?,
            None => StudyConfig::default(),
        };
        let needs = match config.task.model {
            StudyModel::HumanArm => Anthropometrics::Required,
            _ => Anthropometrics::Optional,
        };
        let inner = py.detach(|| {
            guarded(|| {
                moirl::data::Dataset::load_for(&dir, needs).map_err(|e| input_error(Some(&dir), e))
            })
        })?;
        Ok(Dataset { inner })
    }

    /// The dataset folder.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.inner.dir.clone()
    }

    /// The subjects: dicts `id`, `arm` (sex, body_mass, upper_arm, forearm, hand; None without
    /// anthropometrics), `target` (m), `sources` of the lengths.
    #[getter]
    fn subjects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        convert::to_python(py, &self.inner.subjects)
    }

    /// The trials as recorded: dicts `subject`, `posture`, `trial`, `file`, `kind`, `target`,
    /// `time` (N,) s, and either `q` (N, n) rad with `v` (N, n) rad/s or None (joint files), or
    /// `markers` {shoulder, elbow, wrist[, finger]: (N, 3) m} (marker files).
    #[getter]
    fn trials<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for t in &self.inner.trials {
            let d = PyDict::new(py);
            d.set_item("subject", &t.entry.subject)?;
            d.set_item("posture", &t.entry.posture)?;
            d.set_item("trial", t.entry.trial)?;
            d.set_item("file", &t.path)?;
            d.set_item("kind", convert::to_python(py, &t.entry.kind)?)?;
            d.set_item("target", convert::to_python(py, &t.entry.target)?)?;
            match &t.recording {
                Recording::Joints(j) => {
                    let n = j.q.first().map_or(0, |q| q.len());
                    d.set_item("time", out_vector(py, j.time.clone()))?;
                    d.set_item("q", out_matrix(py, &j.q, n)?)?;
                    match &j.v {
                        Some(v) => d.set_item("v", out_matrix(py, v, n)?)?,
                        None => d.set_item("v", py.None())?,
                    }
                }
                Recording::Markers(m) => {
                    d.set_item("time", out_vector(py, m.time.clone()))?;
                    let markers = PyDict::new(py);
                    markers.set_item("shoulder", out_matrix(py, &m.shoulder, 3)?)?;
                    markers.set_item("elbow", out_matrix(py, &m.elbow, 3)?)?;
                    markers.set_item("wrist", out_matrix(py, &m.wrist, 3)?)?;
                    if let Some(f) = &m.finger {
                        markers.set_item("finger", out_matrix(py, f, 3)?)?;
                    }
                    d.set_item("markers", markers)?;
                }
            }
            list.append(d)?;
        }
        Ok(list)
    }

    /// Every trial through the pipeline of the manifest's `[pipeline]` (IK, filter, onset and
    /// offset, resampling at dt): dicts `id`, `subject`, `posture`, `trial`, `file`, `dt` (s),
    /// `q` (T_d+1, n) rad, `v` (T_d+1, n) rad/s, `target` (m), `trial_target`, `onset`,
    /// `offset` (s, the recording's clock), `sample_rate_hz`.
    fn demonstrations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let dir = self.inner.dir.clone();
        let demos = py.detach(|| {
            guarded(|| {
                self.inner
                    .demonstrations()
                    .map_err(|e| input_error(Some(&dir), e))
            })
        })?;
        let list = PyList::empty(py);
        for demo in &demos {
            let n = demo.n_joints();
            let d = PyDict::new(py);
            d.set_item("id", demo.id())?;
            d.set_item("subject", &demo.subject)?;
            d.set_item("posture", &demo.posture)?;
            d.set_item("trial", demo.trial)?;
            d.set_item("file", &demo.file)?;
            d.set_item("dt", demo.dt)?;
            d.set_item("q", out_matrix(py, &demo.q, n)?)?;
            d.set_item("v", out_matrix(py, &demo.v, n)?)?;
            d.set_item("target", demo.target)?;
            d.set_item("trial_target", demo.trial_target.clone())?;
            d.set_item("onset", demo.movement.onset)?;
            d.set_item("offset", demo.movement.offset)?;
            d.set_item("sample_rate_hz", demo.sample_rate_hz)?;
            list.append(d)?;
        }
        Ok(list)
    }

    fn __len__(&self) -> usize {
        self.inner.trials.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset('{}', subjects={}, trials={})",
            self.inner.dir.display(),
            self.inner.subjects.len(),
            self.inner.trials.len()
        )
    }
}

/// A run folder of `learn` (`run.json`, `cases/`, the tables and figures) and its results.
#[pyclass(module = "moirl", frozen)]
pub struct Run {
    dir: PathBuf,
    run: LoadedRun,
}

#[pymethods]
impl Run {
    /// Reads the run folder `dir` (as `moirl plot` and resuming do).
    #[staticmethod]
    fn load(dir: PathBuf) -> PyResult<Self> {
        let run = guarded(|| moirl::study::load_run(&dir).map_err(|e| input_error(Some(&dir), e)))?;
        Ok(Run { dir, run })
    }

    /// The run folder.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.dir.clone()
    }

    /// The protocols of the run, in order (`oracle` when the dataset has a ground truth).
    #[getter]
    fn protocols(&self) -> Vec<String> {
        self.run
            .manifest
            .protocols
            .iter()
            .map(|p| p.name().to_string())
            .collect()
    }

    /// The solver of every DOC.
    #[getter]
    fn solver(&self) -> String {
        self.run.manifest.solver.clone()
    }

    /// The features (the columns of every schedule).
    #[getter]
    fn features(&self) -> Vec<String> {
        self.run.manifest.settings.task.feature_names()
    }

    /// The learned schedules by fit id (`sdpd/S01/P1`, `sdpi/S01`, `sipi`, `baseline/S01`,
    /// `oracle`): arrays (N_w, N_Φ) multiplying the raw dt-summed features; failed fits are
    /// left out.
    #[getter]
    fn schedules<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for c in &self.run.cases {
            if let Some(s) = &c.outcome.schedule {
                d.set_item(
                    &c.outcome.case.id,
                    out_matrix(py, &s.windows, s.n_features())?,
                )?;
            }
        }
        Ok(d)
    }

    /// One dict per predicted trial (the rows of `rmse.csv`; pandas: `pd.DataFrame(run.rmse)`):
    /// protocol, fit, subject, posture, trial, held_out, rmse_q1_deg, rmse_q2_deg (None for a
    /// failed prediction), rmse_joints_deg (models of other than 2 joints), mean_deg.
    #[getter]
    fn rmse<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for c in &self.run.cases {
            for e in &c.errors {
                let row = convert::to_python(py, e)?;
                let mean = e.mean_deg();
                row.set_item("mean_deg", mean.is_finite().then_some(mean))?;
                list.append(row)?;
            }
        }
        Ok(list)
    }

    /// One dict per fit: id, protocol, error (None unless it failed), ocp_solves, time_s,
    /// training and covered (trial ids `subject/posture/trial`), history (one dict per IRL
    /// iteration: merit, step, accepted, ocp_solves, time_s, n_windows, kind, selection, and
    /// sensitivity_failures when not 0).
    #[getter]
    fn fits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let trials = &self.run.manifest.trials;
        let ids = |ix: &[usize]| -> Vec<String> {
            ix.iter()
                .map(|&i| trials.get(i).cloned().unwrap_or_default())
                .collect()
        };
        let list = PyList::empty(py);
        for c in &self.run.cases {
            let o = &c.outcome;
            let d = PyDict::new(py);
            d.set_item("id", &o.case.id)?;
            d.set_item("protocol", o.case.protocol.name())?;
            d.set_item("error", o.error.clone())?;
            d.set_item("ocp_solves", o.ocp_solves)?;
            d.set_item("time_s", o.time_s)?;
            d.set_item("training", ids(&o.case.training))?;
            d.set_item("covered", ids(&o.case.covered))?;
            d.set_item("history", convert::to_python(py, &o.history)?)?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// The converged predictions: dicts fit, subject, posture, trial, q (T_d+1, n) rad.
    #[getter]
    fn predictions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for c in &self.run.cases {
            for p in &c.predictions {
                let d = PyDict::new(py);
                d.set_item("fit", &c.outcome.case.id)?;
                d.set_item("subject", &p.subject)?;
                d.set_item("posture", &p.posture)?;
                d.set_item("trial", p.trial)?;
                let n = p.q.first().map_or(0, |q| q.len());
                d.set_item("q", out_matrix(py, &p.q, n)?)?;
                list.append(d)?;
            }
        }
        Ok(list)
    }

    /// The failed fits, one line each (`id: error`); empty when every fit succeeded.
    #[getter]
    fn failed(&self) -> Vec<String> {
        failures(&self.run)
    }

    /// The summary `moirl learn` prints (mean held-out RMSE per protocol, fits, solves, time).
    #[getter]
    fn summary(&self) -> String {
        moirl::study::run_summary(&self.run)
    }

    fn __repr__(&self) -> String {
        format!(
            "Run('{}', protocols={:?}, fits={})",
            self.dir.display(),
            self.protocols(),
            self.run.cases.len()
        )
    }
}

fn failures(run: &LoadedRun) -> Vec<String> {
    run.cases
        .iter()
        .filter_map(|c| {
            let o = &c.outcome;
            o.error.as_ref().map(|e| format!("{}: {e}", o.case.id))
        })
        .collect()
}

/// A rayon pool of `jobs` threads (None: rayon's global pool, one thread per CPU).
fn pool(jobs: Option<usize>) -> PyResult<Option<rayon::ThreadPool>> {
    match jobs {
        None => Ok(None),
        Some(0) => Err(PyValueError::new_err(
            "jobs: at least one worker thread is needed",
        )),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(Some)
            .map_err(|e| MoirlError::new_err(format!("jobs: {e}"))),
    }
}

/// Protocol names from `"sdpd,sdpi"` or `["sdpd", "sdpi"]`.
fn protocol_names(protocol: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    if let Ok(s) = protocol.cast::<PyString>() {
        return Ok(s
            .extract::<String>()?
            .split(',')
            .map(|p| p.trim().to_string())
            .collect());
    }
    protocol.extract::<Vec<String>>().map_err(|_| {
        PyValueError::new_err(
            "protocol: expected a name (\"sipi\", \"sdpd,sdpi\") or a list of names",
        )
    })
}

/// Learns cost weights on a dataset under protocols: `moirl learn` as a call (see the
/// stubs). The GIL is released; Ctrl-C stops the run cleanly (KeyboardInterrupt; the fits
/// finished so far stay in `out`, and the same call resumes).
#[pyfunction]
#[pyo3(signature = (dataset, protocol = None, *, out, rest = false, algorithm = None, solver = None, jobs = None, study = None, windows = None, seed = 1, baseline = false, variant = None, smoothness = None, calibration = None, force = false, quiet = false, verbose = false))]
#[allow(clippy::too_many_arguments)]
pub fn learn(
    py: Python<'_>,
    dataset: &Bound<'_, PyAny>,
    protocol: Option<&Bound<'_, PyAny>>,
    out: PathBuf,
    rest: bool,
    algorithm: Option<String>,
    solver: Option<String>,
    jobs: Option<usize>,
    study: Option<PathBuf>,
    windows: Option<usize>,
    seed: u64,
    baseline: bool,
    variant: Option<String>,
    smoothness: Option<f64>,
    calibration: Option<String>,
    force: bool,
    quiet: bool,
    verbose: bool,
) -> PyResult<Run> {
    let dataset: PathBuf = match dataset.cast::<Dataset>() {
        Ok(d) => d.get().inner.dir.clone(),
        Err(_) => dataset.extract().map_err(|_| {
            PyValueError::new_err("dataset: expected a Dataset or the path of a dataset folder")
        })?,
    };
    let protocols = match protocol {
        Some(p) => protocol_names(p)?,
        None => vec!["sipi".to_string()],
    };
    for (argument, path) in [("dataset", Some(&dataset)), ("study", study.as_ref())] {
        if let Some(path) = path.filter(|p| !p.exists()) {
            return Err(PyFileNotFoundError::new_err(format!(
                "{argument}: {}: no such file or folder",
                path.display()
            )));
        }
    }
    let args = LearnArgs {
        dataset: dataset.clone(),
        protocol: protocols,
        study,
        algorithm,
        solver,
        out: out.clone(),
        baseline,
        windows,
        rest,
        all_samples: false,
        variant,
        smoothness,
        calibration,
        seed,
        shard: None,
        force,
        control: RunControl {
            quiet,
            verbose,
            jobs,
        },
    };
    let pool = pool(jobs)?;
    let cancel = Arc::new(AtomicBool::new(false));
    let (outcome, interrupt) = py.detach(|| {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    let run = || {
                        moirl::cli::learn(&args, Some(cancel.clone())).map_err(|e| e.to_string())
                    };
                    match &pool {
                        Some(p) => p.install(run),
                        None => run(),
                    }
                }))
            });
            let mut interrupt = None;
            while !worker.is_finished() {
                std::thread::sleep(Duration::from_millis(50));
                if interrupt.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        cancel.store(true, Ordering::Relaxed);
                        interrupt = Some(e);
                    }
                }
            }
            (worker.join(), interrupt)
        })
    });
    let outcome = match outcome {
        Ok(Ok(r)) => r,
        Ok(Err(payload)) | Err(payload) => {
            return Err(MoirlError::new_err(format!(
                "internal error (a bug in moirl, please report it): {}",
                panic_text(payload.as_ref())
            )))
        }
    };
    if let Some(e) = interrupt {
        if let (Err(text), false) = (&outcome, quiet) {
            eprintln!("{text}");
        }
        return Err(e);
    }
    let run = match outcome {
        Ok(Some(run)) => run,
        Ok(None) => {
            return Err(MoirlError::new_err(format!(
                "{}: cases of other shards are missing",
                out.display()
            )))
        }
        Err(text) => return Err(input_error(Some(&dataset), text)),
    };
    let failed = failures(&run);
    if !failed.is_empty() {
        let text = format!(
            "{} of {} fits failed (their trials are NaN in rmse.csv; a new run in the same folder retries them):\n  {}",
            failed.len(),
            run.cases.len(),
            failed.join("\n  ")
        );
        let text = std::ffi::CString::new(text.replace('\0', " "))
            .map_err(|e| MoirlError::new_err(e.to_string()))?;
        PyErr::warn(py, &py.get_type::<PyRuntimeWarning>(), &text, 1)?;
    }
    Ok(Run { dir: out, run })
}

/// Writes a Berret-protocol synthetic dataset with its ground truth (`moirl simulate`); returns
/// the summary the command prints (as a dict).
#[pyfunction]
#[pyo3(signature = (out, *, preset = "default", subjects = None, postures = None, trials = None, seed = None, solver = None, format = None, windows = None, energy_epsilon = None, force = false, quiet = false, jobs = None))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    out: PathBuf,
    preset: &str,
    subjects: Option<usize>,
    postures: Option<usize>,
    trials: Option<usize>,
    seed: Option<u64>,
    solver: Option<String>,
    format: Option<String>,
    windows: Option<usize>,
    energy_epsilon: Option<f64>,
    force: bool,
    quiet: bool,
    jobs: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut config = match preset {
        "default" => Preset::Default,
        "realistic" => Preset::Realistic,
        other => {
            return Err(PyValueError::new_err(format!(
                "preset: '{other}' is not one of default, realistic"
            )))
        }
    }
    .config();
    if let Some(n) = subjects {
        config.subjects = n;
    }
    if let Some(n) = postures {
        let all = default_postures();
        if !(1..=all.len()).contains(&n) {
            return Err(PyValueError::new_err(format!(
                "postures: {n} must lie in 1…{}",
                all.len()
            )));
        }
        config.postures = all[..n].to_vec();
    }
    if let Some(n) = trials {
        config.trials = n;
    }
    if let Some(s) = seed {
        config.seed = s;
    }
    if let Some(s) = solver {
        config.solver = s;
    }
    if let Some(f) = format {
        config.format = match f.as_str() {
            "markers" => OutputFormat::Markers,
            "joints" => OutputFormat::Joints,
            "both" => OutputFormat::Both,
            other => {
                return Err(PyValueError::new_err(format!(
                    "format: '{other}' is not one of markers, joints, both"
                )))
            }
        };
    }
    if let Some(n) = windows {
        config.n_windows = n;
    }
    if let Some(e) = energy_epsilon {
        config.energy_epsilon = e;
    }
    config
        .validate()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    if jobs == Some(0) {
        return Err(PyValueError::new_err(
            "jobs: at least one worker thread is needed",
        ));
    }
    let options = SimulateOptions {
        jobs: jobs.unwrap_or(0),
        overwrite: force,
    };
    let control = RunControl {
        quiet,
        verbose: false,
        jobs,
    };
    let summary = py.detach(|| {
        guarded(|| {
            let total = config.subjects * config.postures.len() * config.trials;
            let bar = Progress::new("simulate", total, &control);
            let mut seen = 0;
            let mut progress = |done: usize, _total: usize| {
                while seen < done {
                    seen += 1;
                    bar.inc("");
                }
            };
            let summary = moirl::data::simulate(&config, &out, &options, &mut progress)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            bar.finish();
            for f in &summary.failed {
                eprintln!(
                    "warning: {}/{}/{} left out after {} solves: {}",
                    f.subject, f.posture, f.trial, f.solves, f.reason
                );
            }
            Ok(summary)
        })
    })?;
    convert::to_python(py, &summary)
}
