//! `moirl` for Python: the extension module `moirl._moirl` (re-exported by the package `moirl`),
//! a thin layer over the Rust library — every number comes from the same code as the `moirl`
//! command; nothing is reimplemented here.
//!
//! Conventions at the boundary:
//! - arrays in: anything `numpy.asarray(x, dtype=float64)` reads; the shape is checked and a
//!   wrong one is a `ValueError` naming the argument and the expected shape; NaN is refused
//!   (and ±∞ too, except in bounds, where it means unbounded);
//! - arrays out: fresh C-contiguous float64 numpy arrays;
//! - errors: a Rust error becomes a Python exception with the same text — `FileNotFoundError`
//!   when the file (or folder) named does not exist, `ValueError` for invalid input (files,
//!   arguments), `moirl.MoirlError` (a `RuntimeError`) for everything else; a panic (a bug) is
//!   caught at the boundary and becomes a `MoirlError` too, never an abort;
//! - the GIL is released during solves, fits and simulations; `learn` polls for Ctrl-C every
//!   50 ms and stops the run cleanly (the fits finished so far stay in the run folder).

// The #[pymethods] macros expand to `.into()` conversions of `PyErr` to itself.
#![allow(clippy::useless_conversion)]

mod convert;
mod data;
mod dynamics;
mod ocp;

use pyo3::prelude::*;

pyo3::create_exception!(
    moirl,
    MoirlError,
    pyo3::exceptions::PyRuntimeError,
    "An error of moirl that is not about the input (a solve without a solution to \
     differentiate, a failed run, an internal error); its text is the Rust error's."
);

/// The extension module: classes `Robot`, `Problem`, `Solution`, `Dataset`, `Run`; functions
/// `human_arm`, `features`, `feature_totals`, `learn`, `simulate`; exception `MoirlError`.
#[pymodule]
fn _moirl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MoirlError", m.py().get_type::<MoirlError>())?;
    m.add("SOLVERS", moirl::ocp::SOLVER_NAMES.to_vec())?;
    m.add_class::<dynamics::Robot>()?;
    m.add_function(wrap_pyfunction!(dynamics::human_arm, m)?)?;
    m.add_class::<ocp::Problem>()?;
    m.add_class::<ocp::Solution>()?;
    m.add_function(wrap_pyfunction!(ocp::features, m)?)?;
    m.add_function(wrap_pyfunction!(ocp::feature_totals, m)?)?;
    m.add_class::<data::Dataset>()?;
    m.add_class::<data::Run>()?;
    m.add_function(wrap_pyfunction!(data::learn, m)?)?;
    m.add_function(wrap_pyfunction!(data::simulate, m)?)?;
    Ok(())
}
