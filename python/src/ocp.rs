//! `Problem` (the DOC, `moirl::ocp::OcpProblem`), `Solution` (a solve's result and its
//! sensitivities, `moirl::ocp::sensitivity`), `features()` and `feature_totals()`.

use crate::convert::{self, guarded, input_error, out_matrix, out_vector, Finite};
use crate::dynamics::Robot;
use crate::MoirlError;
use moirl::cost::{registered_feature_names, Feature, FeatureSet, WeightSchedule};
use moirl::dynamics::{load_urdf, Dynamics, Integrator, Model, RigidBodyDynamics};
use moirl::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use moirl::ocp::{
    parse_axes, solver_by_name, Bounds, OcpProblem, OcpSolution, SolveStatus, TerminalConstraint,
    Trajectory,
};
use nalgebra::DVector;
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyMapping, PyString};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// A direct optimal control problem (DOC): minimise `Σ_k dt Σ_i W[window(k), i] φ_i` over T
/// running knots of the robot's discrete dynamics, from rest at q0, subject to the terminal
/// equality on the frame's world coordinates (and v_T = 0 with `rest`) and box bounds.
#[pyclass(module = "moirl", frozen)]
pub struct Problem {
    /// The problem (immutable; shared with its solutions, for their sensitivities).
    pub inner: Arc<OcpProblem>,
}

/// The problem's model as a `Model` (the dynamics hold it behind the trait).
fn model_of(p: &OcpProblem) -> &Model {
    p.dynamics.model()
}

/// A feature list from Python: dicts `{"type": name, parameters…}` or bare names.
fn feature_set(features: &Bound<'_, PyAny>) -> PyResult<FeatureSet> {
    // a str or bytes iterates over its characters and a mapping over its keys (its values,
    // the parameters, would be dropped): only a sequence of items is a feature list
    if features.is_instance_of::<PyString>()
        || features.is_instance_of::<PyBytes>()
        || features.cast::<PyMapping>().is_ok()
    {
        return Err(PyValueError::new_err(format!(
            "features: expected a list of dicts or names, got a {}",
            features.get_type().name()?
        )));
    }
    let mut list = Vec::new();
    for (i, item) in features
        .try_iter()
        .map_err(|_| PyValueError::new_err("features: expected a list of dicts or names"))?
        .enumerate()
    {
        let item = item?;
        let value = if let Ok(name) = item.cast::<PyString>() {
            serde_json::json!({ "type": name.extract::<String>()? })
        } else {
            convert::to_json(&item, &format!("features[{i}]"))?
        };
        list.push(value);
    }
    let text = serde_json::Value::Array(list).to_string();
    FeatureSet::from_json_str(&text, "features").map_err(|e| input_error(None, e))
}

/// A copy of `p` with other weights (checked as a new problem is).
fn with_weights(p: &OcpProblem, weights: WeightSchedule) -> PyResult<OcpProblem> {
    let model = model_of(p);
    let value =
        serde_json::to_value(&p.features).map_err(|e| MoirlError::new_err(e.to_string()))?;
    let mut features: FeatureSet =
        serde_json::from_value(value).map_err(|e| MoirlError::new_err(e.to_string()))?;
    features.prepare(model).map_err(|e| input_error(None, e))?;
    OcpProblem::new(
        p.dynamics.clone(),
        features,
        weights,
        p.horizon,
        p.q0.clone(),
        p.target.clone(),
        p.bounds.clone(),
    )
    .map_err(|e| input_error(None, e))
}

/// Reads a weight array `(N_w, N_Φ)` (or `(N_Φ,)`: one window) for `names`.
fn schedule(weights: &Bound<'_, PyAny>, names: Vec<String>) -> PyResult<WeightSchedule> {
    let windows = convert::matrix(weights, "weights", None, &[names.len()], true)?;
    Ok(WeightSchedule {
        features: names,
        windows,
    })
}

/// A warm start: a `Solution` of a problem of the same size, or `(xs, us)` with xs of shape
/// (T+1, 2·nv) or (T+1, 3·nv) and us (T, nv).
fn warm_start(p: &OcpProblem, warm: &Bound<'_, PyAny>) -> PyResult<Trajectory> {
    let n = p.nv();
    let t = p.horizon;
    if let Ok(s) = warm.cast::<Solution>() {
        let traj = &s.get().solution.trajectory;
        if traj.us.len() != t || traj.xs.first().is_none_or(|x| x.len() != 3 * n) {
            return Err(PyValueError::new_err(format!(
                "warm_start: a solution of {} knots for a problem of {t} knots and {n} joints",
                traj.us.len()
            )));
        }
        return Ok(traj.clone());
    }
    let pair: (Bound<'_, PyAny>, Bound<'_, PyAny>) = warm.extract().map_err(|_| {
        PyValueError::new_err("warm_start: expected a Solution or a tuple (xs, us)")
    })?;
    let xs = convert::matrix(
        &pair.0,
        "warm_start xs",
        Some(t + 1),
        &[2 * n, 3 * n],
        false,
    )?;
    let us = convert::matrix(&pair.1, "warm_start us", Some(t), &[n], false)?;
    // the augmented state's previous torque: p_0 = g(q0), p_{k+1} = u_k
    let xs = xs
        .into_iter()
        .enumerate()
        .map(|(k, mut x)| {
            if x.len() == 2 * n {
                x.extend_from_slice(if k == 0 { &p.u_init } else { &us[k - 1] });
            }
            DVector::from_vec(x)
        })
        .collect();
    Ok(Trajectory {
        xs,
        us: us.into_iter().map(DVector::from_vec).collect(),
    })
}

#[pymethods]
impl Problem {
    /// A problem from keyword arguments; see the stubs for the meaning of each.
    #[new]
    #[pyo3(signature = (*, robot, dt, horizon, q0, target, features, weights, frame = "hand", axes = None, rest = false, bounds = None, integrator = "semi_implicit_euler"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: &Bound<'_, PyAny>,
        dt: f64,
        horizon: usize,
        q0: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        features: &Bound<'_, PyAny>,
        weights: &Bound<'_, PyAny>,
        frame: &str,
        axes: Option<Vec<String>>,
        rest: bool,
        bounds: Option<&Bound<'_, PyDict>>,
        integrator: &str,
    ) -> PyResult<Self> {
        let model: Arc<Model> = match robot.cast::<Robot>() {
            Ok(r) => r.get().model.clone(),
            Err(_) => {
                let path: PathBuf = robot.extract().map_err(|_| {
                    PyValueError::new_err("robot: expected a Robot or the path of a URDF file")
                })?;
                Arc::new(guarded(|| {
                    load_urdf(&path).map_err(|e| input_error(Some(&path), e))
                })?)
            }
        };
        let n = model.nv();
        let q0 = convert::vector(q0, "q0", n, Finite::Required)?;
        let values = convert::any_vector(target, "target", Finite::Required)?;
        let axis_names = match axes {
            Some(a) => a,
            None => match values.len() {
                1 => vec!["x".into()],
                3 => vec!["x".into(), "y".into(), "z".into()],
                k => {
                    return Err(PyValueError::new_err(format!(
                    "axes: name the world axes of the {k} target values (e.g. axes=[\"x\", \"z\"])"
                )))
                }
            },
        };
        let axes =
            parse_axes(&axis_names).map_err(|e| PyValueError::new_err(format!("axes: {e}")))?;
        if axes.len() != values.len() {
            return Err(PyValueError::new_err(format!(
                "target: {} values for {} axes",
                values.len(),
                axes.len()
            )));
        }
        let frame_id = model
            .frame_id(frame)
            .map_err(|e| PyValueError::new_err(format!("frame: {e}")))?;
        let integrator: Integrator =
            serde_json::from_value(serde_json::Value::String(integrator.into())).map_err(|_| {
                PyValueError::new_err(format!(
                    "integrator: '{integrator}' is not one of semi_implicit_euler, rk4"
                ))
            })?;
        let mut b = Bounds {
            q_lower: model.lower_position_limit(),
            q_upper: model.upper_position_limit(),
            v_max: model.velocity_limit(),
            tau_max: model.effort_limit(),
        };
        if let Some(d) = bounds {
            for (k, v) in d.iter() {
                let key: String = k.extract()?;
                let slot = match key.as_str() {
                    "q_lower" => &mut b.q_lower,
                    "q_upper" => &mut b.q_upper,
                    "v_max" => &mut b.v_max,
                    "tau_max" => &mut b.tau_max,
                    other => {
                        return Err(PyValueError::new_err(format!(
                        "bounds: unknown key '{other}' (known: q_lower, q_upper, v_max, tau_max)"
                    )))
                    }
                };
                *slot = convert::vector(&v, &format!("bounds['{key}']"), n, Finite::InfAllowed)?;
            }
        }
        let mut features = feature_set(features)?;
        features.prepare(&model).map_err(|e| input_error(None, e))?;
        let weights = schedule(weights, features.names())?;
        let problem = guarded(|| {
            let dynamics: Arc<dyn Dynamics> = Arc::new(
                RigidBodyDynamics::new(model.clone(), dt, integrator)
                    .map_err(|e| PyValueError::new_err(format!("dt: {e}")))?,
            );
            let target = TerminalConstraint {
                frame: frame.to_string(),
                frame_id,
                axes,
                values,
                rest,
            };
            OcpProblem::new(dynamics, features, weights, horizon, q0, target, b)
                .map_err(|e| input_error(None, e))
        })?;
        Ok(Problem {
            inner: Arc::new(problem),
        })
    }

    /// Loads a TOML problem file (the format of `moirl solve --problem`; `robot` relative to
    /// the file).
    #[staticmethod]
    fn from_toml(path: PathBuf) -> PyResult<Self> {
        guarded(|| {
            let p = OcpProblem::from_toml_file(&path).map_err(|e| input_error(Some(&path), e))?;
            Ok(Problem { inner: Arc::new(p) })
        })
    }

    /// Solves the problem (GIL released during the solve) and returns the `Solution`, whatever
    /// its status: non-convergence is a status, not an exception.
    #[pyo3(signature = (solver = "ddp", warm_start = None))]
    fn solve(
        &self,
        py: Python<'_>,
        solver: &str,
        warm_start: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Solution> {
        let s =
            solver_by_name(solver).map_err(|e| PyValueError::new_err(format!("solver: {e}")))?;
        let warm = warm_start
            .map(|w| self::warm_start(&self.inner, w))
            .transpose()?;
        let problem = self.inner.clone();
        let (solution, time_s) = py.detach(|| {
            guarded(|| {
                let start = Instant::now();
                let solution = s.solve(&problem, warm.as_ref(), &mut |_| {});
                Ok((solution, start.elapsed().as_secs_f64()))
            })
        })?;
        Ok(Solution {
            problem: self.inner.clone(),
            solution,
            solver: s.name().to_string(),
            time_s,
        })
    }

    /// The same problem with other weights, an (N_w, N_Φ) array (or (N_Φ,): one window).
    fn with_weights(&self, weights: &Bound<'_, PyAny>) -> PyResult<Problem> {
        let w = schedule(weights, self.inner.features.names())?;
        let p = guarded(|| with_weights(&self.inner, w))?;
        Ok(Problem { inner: Arc::new(p) })
    }

    /// The robot (a copy of the problem's model).
    #[getter]
    fn robot(&self) -> Robot {
        Robot {
            model: Arc::new(model_of(&self.inner).clone()),
            path: None,
        }
    }

    /// Number of joints.
    #[getter]
    fn nv(&self) -> usize {
        self.inner.nv()
    }

    /// Number of running knots T.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.horizon
    }

    /// Time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dynamics.dt()
    }

    /// Start posture (rad), shape (nv,); the arm starts at rest.
    #[getter]
    fn q0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out_vector(py, self.inner.q0.clone())
    }

    /// The terminal frame.
    #[getter]
    fn frame(&self) -> String {
        self.inner.target.frame.clone()
    }

    /// The constrained world axes of the frame's origin at knot T (`x`, `y`, `z`).
    #[getter]
    fn axes(&self) -> Vec<String> {
        self.inner
            .target
            .axes
            .iter()
            .map(|&a| moirl::ocp::axis_name(a).to_string())
            .collect()
    }

    /// The required coordinates (m), one per axis.
    #[getter]
    fn target<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out_vector(py, self.inner.target.values.clone())
    }

    /// Whether v_T = 0 is required too.
    #[getter]
    fn rest(&self) -> bool {
        self.inner.target.rest
    }

    /// The features' names (the columns of `weights`).
    #[getter]
    fn feature_names(&self) -> Vec<String> {
        self.inner.features.names()
    }

    /// The features with their parameters, as dicts (`{"type": name, …}`).
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        convert::to_python(py, &self.inner.features.features)
    }

    /// The weights W, shape (N_w, N_Φ).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        out_matrix(
            py,
            &self.inner.weights.windows,
            self.inner.weights.n_features(),
        )
    }

    /// Box bounds: dict of arrays q_lower, q_upper, v_max, tau_max (inf: unbounded).
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let b = &self.inner.bounds;
        let d = PyDict::new(py);
        d.set_item("q_lower", out_vector(py, b.q_lower.clone()))?;
        d.set_item("q_upper", out_vector(py, b.q_upper.clone()))?;
        d.set_item("v_max", out_vector(py, b.v_max.clone()))?;
        d.set_item("tau_max", out_vector(py, b.tau_max.clone()))?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        format!(
            "Problem(nv={}, horizon={}, dt={}, frame='{}', axes={:?}, target={:?}, rest={}, features={:?}, windows={})",
            p.nv(),
            p.horizon,
            p.dynamics.dt(),
            p.target.frame,
            self.axes(),
            p.target.values,
            p.target.rest,
            p.features.names(),
            p.weights.n_windows()
        )
    }
}

/// The result of `Problem.solve`.
#[pyclass(module = "moirl", frozen)]
pub struct Solution {
    problem: Arc<OcpProblem>,
    solution: OcpSolution,
    solver: String,
    time_s: f64,
}

/// `dxs` (T+1, 2nv) and `dus` (T, nv) of a tangent, flattened.
fn tangent_rows(t: &Trajectory, n: usize) -> (Vec<f64>, Vec<f64>) {
    let xs =
        t.xs.iter()
            .flat_map(|x| x.as_slice()[..2 * n].to_vec())
            .collect();
    let us = t.us.iter().flat_map(|u| u.as_slice().to_vec()).collect();
    (xs, us)
}

#[pymethods]
impl Solution {
    /// How the solve ended: `converged`, `max_iterations`, `infeasible` or `numerical_failure`.
    #[getter]
    fn status(&self) -> String {
        serde_json::to_value(self.solution.status)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default()
    }

    /// Whether the status is `converged`.
    #[getter]
    fn converged(&self) -> bool {
        self.solution.status == SolveStatus::Converged
    }

    /// The solver's name.
    #[getter]
    fn solver(&self) -> String {
        self.solver.clone()
    }

    /// Cost `Σ_k dt Σ_i W φ_i` of the returned trajectory.
    #[getter]
    fn cost(&self) -> f64 {
        self.solution.cost
    }

    /// Iterations performed.
    #[getter]
    fn iterations(&self) -> usize {
        self.solution.iterations
    }

    /// ∞-norms of the KKT residual: dict stationarity, dynamics, constraints.
    #[getter]
    fn kkt<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let k = &self.solution.kkt;
        let d = PyDict::new(py);
        d.set_item("stationarity", k.stationarity)?;
        d.set_item("dynamics", k.dynamics)?;
        d.set_item("constraints", k.constraints)?;
        Ok(d)
    }

    /// States (q, v) at knots 0…T, shape (T+1, 2·nv).
    #[getter]
    fn xs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.problem.nv();
        out_matrix(
            py,
            self.solution
                .trajectory
                .xs
                .iter()
                .map(|x| &x.as_slice()[..2 * n]),
            2 * n,
        )
    }

    /// Controls (joint torques, N·m) at knots 0…T−1, shape (T, nv).
    #[getter]
    fn us<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        out_matrix(
            py,
            self.solution.trajectory.us.iter().map(|u| u.as_slice()),
            self.problem.nv(),
        )
    }

    /// Multipliers of the terminal equalities (position rows, then v_T with `rest`).
    #[getter]
    fn terminal_multipliers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out_vector(py, self.solution.terminal_multipliers.clone())
    }

    /// Wall time of the solve (s), measured in Rust around the solver call.
    #[getter]
    fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The derivatives of the converged solution with respect to the weights, the target and
    /// the start posture (implicit function theorem on the KKT system); see the stubs for the
    /// layout. A `MoirlError` when the solve did not converge or the system is degenerate.
    fn sensitivities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        if self.solution.status != SolveStatus::Converged {
            return Err(MoirlError::new_err(format!(
                "the solve ended with status {}: only a converged solution has sensitivities",
                self.status()
            )));
        }
        let (problem, solution) = (self.problem.clone(), &self.solution);
        let n = problem.nv();
        let computed = py.detach(|| {
            guarded(|| {
                let start = Instant::now();
                let sens =
                    SolutionSensitivity::new(&problem, solution, &SensitivitySettings::default())
                        .map_err(|e| MoirlError::new_err(e.to_string()))?;
                let tangent = |p: Parameter| {
                    sens.tangent(p)
                        .map(|t| tangent_rows(&t, n))
                        .map_err(|e| MoirlError::new_err(e.to_string()))
                };
                let (nw, nf) = (problem.weights.n_windows(), problem.weights.n_features());
                let mut weights = (Vec::new(), Vec::new());
                for window in 0..nw {
                    for feature in 0..nf {
                        let (x, u) = tangent(Parameter::Weight { window, feature })?;
                        weights.0.extend(x);
                        weights.1.extend(u);
                    }
                }
                let mut target = (Vec::new(), Vec::new());
                for coordinate in 0..sens.n_target() {
                    let (x, u) = tangent(Parameter::Target { coordinate })?;
                    target.0.extend(x);
                    target.1.extend(u);
                }
                let mut q0 = (Vec::new(), Vec::new());
                for joint in 0..n {
                    let (x, u) = tangent(Parameter::StartPosture { joint })?;
                    q0.0.extend(x);
                    q0.1.extend(u);
                }
                let weakly = serde_json::to_value(sens.weakly_active())
                    .map_err(|e| MoirlError::new_err(e.to_string()))?;
                let strongly = serde_json::to_value(sens.strongly_active())
                    .map_err(|e| MoirlError::new_err(e.to_string()))?;
                Ok((
                    weights,
                    target,
                    q0,
                    sens.n_target(),
                    weakly,
                    strongly,
                    sens.stationarity(),
                    start.elapsed().as_secs_f64(),
                ))
            })
        })?;
        let (weights, target, q0, n_target, weakly, strongly, stationarity, time_s) = computed;
        let t = problem.horizon;
        let (nw, nf) = (problem.weights.n_windows(), problem.weights.n_features());
        let array = |lead: &[usize],
                     tail: [usize; 2],
                     data: Vec<f64>|
         -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
            let mut shape = lead.to_vec();
            shape.extend(tail);
            ArrayD::from_shape_vec(IxDyn(&shape), data)
                .map(|a| a.into_pyarray(py))
                .map_err(|e| MoirlError::new_err(format!("internal error: {e}")))
        };
        let part =
            |lead: &[usize], (xs, us): (Vec<f64>, Vec<f64>)| -> PyResult<Bound<'py, PyDict>> {
                let d = PyDict::new(py);
                d.set_item("dxs", array(lead, [t + 1, 2 * n], xs)?)?;
                d.set_item("dus", array(lead, [t, n], us)?)?;
                Ok(d)
            };
        let d = PyDict::new(py);
        d.set_item("features", problem.features.names())?;
        d.set_item("weights", part(&[nw, nf], weights)?)?;
        d.set_item("target", part(&[n_target], target)?)?;
        d.set_item("q0", part(&[n], q0)?)?;
        d.set_item("weakly_active", convert::from_json(py, &weakly)?)?;
        d.set_item("strongly_active", convert::from_json(py, &strongly)?)?;
        d.set_item("stationarity", stationarity)?;
        d.set_item("time_s", time_s)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Solution(status='{}', solver='{}', cost={:.6e}, iterations={}, time_s={:.3e})",
            self.status(),
            self.solver,
            self.solution.cost,
            self.solution.iterations,
            self.time_s
        )
    }
}

/// Every registered cost feature: `{name: {"unit": str, "parameters": {…defaults}}}`.
#[pyfunction]
pub fn features<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for name in registered_feature_names() {
        let entry = PyDict::new(py);
        match serde_json::from_value::<Box<dyn Feature>>(serde_json::json!({ "type": name })) {
            Ok(f) => {
                entry.set_item("unit", f.unit())?;
                let mut value =
                    serde_json::to_value(&f).map_err(|e| MoirlError::new_err(e.to_string()))?;
                if let Some(map) = value.as_object_mut() {
                    map.remove("type");
                }
                entry.set_item("parameters", convert::from_json(py, &value)?)?;
            }
            // a plugin whose parameters have no defaults
            Err(e) => {
                entry.set_item("unit", py.None())?;
                entry.set_item("parameters", py.None())?;
                entry.set_item("note", format!("needs parameters: {e}"))?;
            }
        }
        d.set_item(name, entry)?;
    }
    Ok(d)
}

/// The per-window feature totals `Φ_si = Σ_{k ∈ window s} dt·φ_i(k)` of a trajectory under
/// `problem`'s features, dt, u_{−1} = g(q0) and windows: shape (N_w, N_Φ); with
/// `per_knot=True`, φ_i(k) per running knot instead, shape (T, N_Φ), without dt.
#[pyfunction]
#[pyo3(signature = (problem, xs, us, per_knot = false))]
pub fn feature_totals<'py>(
    py: Python<'py>,
    problem: &Problem,
    xs: &Bound<'py, PyAny>,
    us: &Bound<'py, PyAny>,
    per_knot: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = &problem.inner;
    let n = p.nv();
    let us = convert::matrix(us, "us", None, &[n], false)?;
    let t = us.len();
    let xs = convert::matrix(xs, "xs", None, &[2 * n, 3 * n], false)?;
    if xs.len() != t && xs.len() != t + 1 {
        return Err(PyValueError::new_err(format!(
            "xs: {} states for {t} controls (expected T or T + 1 = {})",
            xs.len(),
            t + 1
        )));
    }
    let totals = guarded(|| {
        p.features
            .totals(
                model_of(p),
                p.dynamics.dt(),
                &xs,
                &us,
                &p.u_init,
                p.weights.n_windows(),
            )
            .map_err(|e| input_error(None, e))
    })?;
    convert::out_dmatrix(
        py,
        if per_knot {
            &totals.per_knot
        } else {
            &totals.per_window
        },
    )
}
