//! `Robot`: a rigid-body model (URDF or the anthropometric human arm) and its algorithms —
//! the Rust library's `moirl::dynamics::Model`, evaluated per call with fresh buffers (so a
//! `Robot` can be shared between Python threads).

use crate::convert::{self, guarded, input_error, out_dmatrix, out_vector, Finite};
use moirl::dynamics::human_arm::{human_arm_model, ArmAnthropometrics, Sex};
use moirl::dynamics::{load_urdf, Data, Model};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// A fixed-base rigid-body model: joints in Pinocchio's order (depth-first), SI units (rad, m,
/// kg, N·m), gravity in world coordinates.
#[pyclass(module = "moirl", frozen)]
pub struct Robot {
    /// The model (shared with the problems built on it).
    pub model: Arc<Model>,
    /// The URDF it was loaded from (None for a generated arm).
    pub path: Option<PathBuf>,
}

impl Robot {
    /// A vector of nv entries named `name`.
    fn v(&self, obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
        convert::vector(obj, name, self.model.nv(), Finite::Required)
    }

    fn frame(&self, frame: &str) -> PyResult<usize> {
        self.model
            .frame_id(frame)
            .map_err(|e| PyValueError::new_err(format!("frame: {e}")))
    }
}

#[pymethods]
impl Robot {
    /// Loads a URDF file (revolute, continuous, prismatic and fixed joints; fixed joints are
    /// merged; every link is a frame).
    #[staticmethod]
    fn from_urdf(path: PathBuf) -> PyResult<Self> {
        guarded(|| {
            let model = load_urdf(&path).map_err(|e| input_error(Some(&path), e))?;
            Ok(Robot {
                model: Arc::new(model),
                path: Some(path),
            })
        })
    }

    /// Number of configuration coordinates.
    #[getter]
    fn nq(&self) -> usize {
        self.model.nq()
    }

    /// Number of velocity coordinates (= nq).
    #[getter]
    fn nv(&self) -> usize {
        self.model.nv()
    }

    /// The URDF file it was loaded from (None for a generated arm or a problem's copy).
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// The model's name.
    #[getter]
    fn name(&self) -> String {
        self.model.name.clone()
    }

    /// Joint names in coordinate order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model
            .joint_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    /// Frame names (one per URDF link).
    #[getter]
    fn frame_names(&self) -> Vec<String> {
        self.model.frames.iter().map(|f| f.name.clone()).collect()
    }

    /// Gravity (m/s²) in world coordinates, shape (3,).
    #[getter]
    fn gravity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out_vector(py, self.model.gravity.as_slice().to_vec())
    }

    /// Non-fatal remarks made while loading (e.g. 0/0 limits read as unbounded).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.model.warnings.clone()
    }

    /// Joint limits: dict of arrays `lower`, `upper` (rad or m), `velocity`, `effort` (±inf:
    /// unbounded).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let d = pyo3::types::PyDict::new(py);
        d.set_item("lower", out_vector(py, self.model.lower_position_limit()))?;
        d.set_item("upper", out_vector(py, self.model.upper_position_limit()))?;
        d.set_item("velocity", out_vector(py, self.model.velocity_limit()))?;
        d.set_item("effort", out_vector(py, self.model.effort_limit()))?;
        Ok(d)
    }

    /// The joint-space mass matrix M(q) (CRBA), shape (nv, nv).
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.v(q, "q")?;
        let m = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            Ok(self.model.crba(&mut data, &q).clone())
        })?;
        out_dmatrix(py, &m)
    }

    /// Inverse dynamics τ = RNEA(q, v, a) = M(q) a + C(q, v) v + g(q) (N·m), shape (nv,).
    fn rnea<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, v, a) = (self.v(q, "q")?, self.v(v, "v")?, self.v(a, "a")?);
        let tau = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            Ok(self.model.rnea(&mut data, &q, &v, &a).as_slice().to_vec())
        })?;
        Ok(out_vector(py, tau))
    }

    /// Nonlinear effects C(q, v) v + g(q) (N·m), shape (nv,).
    fn nonlinear_effects<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, v) = (self.v(q, "q")?, self.v(v, "v")?);
        let out = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            Ok(self
                .model
                .nonlinear_effects(&mut data, &q, &v)
                .as_slice()
                .to_vec())
        })?;
        Ok(out_vector(py, out))
    }

    /// Gravity torque g(q) (N·m), shape (nv,).
    fn gravity_torque<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.v(q, "q")?;
        let out = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            Ok(self.model.gravity_torque(&mut data, &q).as_slice().to_vec())
        })?;
        Ok(out_vector(py, out))
    }

    /// Forward dynamics a = ABA(q, v, τ) = M(q)⁻¹ (τ − C(q, v) v − g(q)) (rad/s²), shape (nv,).
    /// A singular mass matrix is a `ValueError`.
    fn aba<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, v, tau) = (self.v(q, "q")?, self.v(v, "v")?, self.v(tau, "tau")?);
        let a = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            if !self.model.forward_dynamics(&mut data, &q, &v, &tau) {
                return Err(PyValueError::new_err("q: the mass matrix is singular at q"));
            }
            Ok(data.ddq.as_slice().to_vec())
        })?;
        Ok(out_vector(py, a))
    }

    /// The exact derivatives of forward dynamics at (q, v, τ): (∂a/∂q, ∂a/∂v, ∂a/∂τ = M⁻¹),
    /// each of shape (nv, nv).
    #[allow(clippy::type_complexity)]
    fn aba_derivatives<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let (q, v, tau) = (self.v(q, "q")?, self.v(v, "v")?, self.v(tau, "tau")?);
        let (dq, dv, dtau) = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            if !self
                .model
                .forward_dynamics_derivatives(&mut data, &q, &v, &tau)
            {
                return Err(PyValueError::new_err("q: the mass matrix is singular at q"));
            }
            Ok((
                data.da_dq.clone(),
                data.da_dv.clone(),
                data.mass_inverse.clone(),
            ))
        })?;
        Ok((
            out_dmatrix(py, &dq)?,
            out_dmatrix(py, &dv)?,
            out_dmatrix(py, &dtau)?,
        ))
    }

    /// World position (m) of the origin of frame `frame` at q, shape (3,). An unknown frame is
    /// a `ValueError` listing the known ones.
    fn frame_position<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        frame: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.v(q, "q")?;
        let id = self.frame(frame)?;
        let p = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            self.model.forward_kinematics(&mut data, &q);
            Ok(self.model.frame_position(&data, id).as_slice().to_vec())
        })?;
        Ok(out_vector(py, p))
    }

    /// World-aligned linear velocity (m/s) of the origin of frame `frame` at (q, v)
    /// (Pinocchio's LOCAL_WORLD_ALIGNED linear part), shape (3,).
    fn frame_velocity<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        frame: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, v) = (self.v(q, "q")?, self.v(v, "v")?);
        let id = self.frame(frame)?;
        let p = guarded(|| {
            let mut data = Data::<f64>::new(&self.model);
            let zero = vec![0.0; self.model.nv()];
            // any RNEA pass fills the body velocities the frame velocity is read from
            self.model.rnea(&mut data, &q, &v, &zero);
            Ok(self
                .model
                .frame_linear_velocity(&data, id)
                .as_slice()
                .to_vec())
        })?;
        Ok(out_vector(py, p))
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot('{}', nq={}, joints={:?})",
            self.model.name,
            self.model.nq(),
            self.model.joint_names()
        )
    }
}

/// The planar shoulder–elbow arm of a subject (Dumas et al. 2007 segment parameters): joints
/// [shoulder, elbow] (rad), frames shoulder_base, upper_arm, forearm, wrist, hand.
#[pyfunction]
#[pyo3(signature = (*, sex, mass, upper_arm, forearm, hand))]
pub fn human_arm(sex: &str, mass: f64, upper_arm: f64, forearm: f64, hand: f64) -> PyResult<Robot> {
    let sex = match sex {
        "male" => Sex::Male,
        "female" => Sex::Female,
        other => {
            return Err(PyValueError::new_err(format!(
                "sex: '{other}' is not one of male, female"
            )))
        }
    };
    // the arguments' own names in the errors (the model's check names its fields)
    for (argument, value, unit) in [
        ("mass", mass, "kg"),
        ("upper_arm", upper_arm, "m"),
        ("forearm", forearm, "m"),
        ("hand", hand, "m"),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(PyValueError::new_err(format!(
                "{argument}: {value} {unit}: must be finite and positive"
            )));
        }
    }
    let a = ArmAnthropometrics {
        sex,
        body_mass: mass,
        upper_arm,
        forearm,
        hand,
    };
    guarded(|| {
        let model = human_arm_model(&a).map_err(|e| input_error(None, e))?;
        Ok(Robot {
            model: Arc::new(model),
            path: None,
        })
    })
}
