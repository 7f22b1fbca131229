//! Conversions at the Python boundary: numpy arrays in (shape and NaN checks naming the
//! argument) and out, JSON values ↔ Python objects, Rust errors → Python exceptions, and the
//! panic guard.

use crate::MoirlError;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::Path;

/// What non-finite entries an argument may hold.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Finite {
    /// Every entry finite.
    Required,
    /// ±∞ allowed (bounds: unbounded), NaN refused.
    InfAllowed,
}

/// A float64 array read from any array-like: its shape and its entries in row-major order.
/// Errors (`ValueError`) name `name`; NaN is always refused, ±∞ unless `finite` allows it.
pub fn array(
    obj: &Bound<'_, PyAny>,
    name: &str,
    finite: Finite,
) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let py = obj.py();
    let asarray = py.import("numpy")?.getattr("asarray")?;
    let arr = asarray.call1((obj, "float64")).map_err(|e| {
        PyValueError::new_err(format!(
            "{name}: cannot be read as an array of float64 ({e})"
        ))
    })?;
    let arr: PyReadonlyArrayDyn<'_, f64> = arr.extract().map_err(|e| {
        PyValueError::new_err(format!(
            "{name}: cannot be read as an array of float64 ({e})"
        ))
    })?;
    let shape = arr.shape().to_vec();
    let data: Vec<f64> = arr.as_array().iter().copied().collect();
    if let Some(i) = data
        .iter()
        .position(|x| x.is_nan() || (finite == Finite::Required && x.is_infinite()))
    {
        let index = unravel(i, &shape);
        let what = if data[i].is_nan() {
            "NaN".to_string()
        } else {
            format!("{} (only finite values are accepted here)", data[i])
        };
        return Err(PyValueError::new_err(format!("{name}{index}: {what}")));
    }
    Ok((shape, data))
}

/// `[i, j]` of flat index `flat` in an array of `shape` (row-major), as text.
fn unravel(flat: usize, shape: &[usize]) -> String {
    let mut rest = flat;
    let mut index = vec![0; shape.len()];
    for (d, &n) in shape.iter().enumerate().rev() {
        if n > 0 {
            index[d] = rest % n;
            rest /= n;
        }
    }
    format!(
        "[{}]",
        index
            .iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// `(a, b)` of a shape, as Python prints it.
pub fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A vector of `n` entries (shape `(n,)`).
pub fn vector(obj: &Bound<'_, PyAny>, name: &str, n: usize, finite: Finite) -> PyResult<Vec<f64>> {
    let (shape, data) = array(obj, name, finite)?;
    if shape != [n] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape ({n},), got {}",
            shape_text(&shape)
        )));
    }
    Ok(data)
}

/// A vector of any length (shape `(n,)`; a scalar reads as `(1,)`).
pub fn any_vector(obj: &Bound<'_, PyAny>, name: &str, finite: Finite) -> PyResult<Vec<f64>> {
    let (shape, data) = array(obj, name, finite)?;
    match shape.len() {
        0 | 1 => Ok(data),
        _ => Err(PyValueError::new_err(format!(
            "{name}: expected a 1-D array, got shape {}",
            shape_text(&shape)
        ))),
    }
}

/// A matrix as rows; `rows`/`cols` None accept any count. A 1-D array is one row when
/// `one_row` (e.g. one weight window).
pub fn matrix(
    obj: &Bound<'_, PyAny>,
    name: &str,
    rows: Option<usize>,
    cols: &[usize],
    one_row: bool,
) -> PyResult<Vec<Vec<f64>>> {
    let (mut shape, data) = array(obj, name, Finite::Required)?;
    if one_row && shape.len() == 1 {
        shape.insert(0, 1);
    }
    let expected = || {
        let r = rows.map_or("N".to_string(), |r| r.to_string());
        let c = match cols {
            [] => "M".to_string(),
            [c] => c.to_string(),
            cs => cs
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(" or "),
        };
        format!("({r}, {c})")
    };
    let ok = shape.len() == 2
        && rows.is_none_or(|r| shape[0] == r)
        && (cols.is_empty() || cols.contains(&shape[1]));
    if !ok {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {}, got {}",
            expected(),
            shape_text(&shape)
        )));
    }
    let c = shape[1];
    Ok((0..shape[0])
        .map(|r| data[r * c..(r + 1) * c].to_vec())
        .collect())
}

/// A new 1-D numpy array.
pub fn out_vector<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    v.into_pyarray(py)
}

/// A new 2-D numpy array of `rows` (all of length `cols`; `cols` gives the shape of an empty
/// matrix).
pub fn out_matrix<'py>(
    py: Python<'py>,
    rows: impl IntoIterator<Item = impl AsRef<[f64]>>,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let mut data = Vec::new();
    let mut n = 0;
    for r in rows {
        let r = r.as_ref();
        if r.len() != cols {
            return Err(MoirlError::new_err(format!(
                "internal error: a row of {} entries in a matrix of {cols} columns",
                r.len()
            )));
        }
        data.extend_from_slice(r);
        n += 1;
    }
    let a = Array2::from_shape_vec((n, cols), data)
        .map_err(|e| MoirlError::new_err(format!("internal error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A new 2-D numpy array from a column-major nalgebra matrix.
pub fn out_dmatrix<'py>(
    py: Python<'py>,
    m: &nalgebra::DMatrix<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<Vec<f64>> = (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect();
    out_matrix(py, &rows, m.ncols())
}

/// A Python object (dict, list, tuple, str, bool, int, float, None) as JSON; `name` labels
/// errors.
pub fn to_json(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<serde_json::Value> {
    use serde_json::Value;
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        let i: i64 = obj
            .extract()
            .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        return Ok(Value::from(i));
    }
    if obj.is_instance_of::<PyFloat>() {
        let x: f64 = obj.extract()?;
        return serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| PyValueError::new_err(format!("{name}: {x} is not a finite number")));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyValueError::new_err(format!("{name}: keys must be strings")))?;
            let value = to_json(&v, &format!("{name}['{key}']"))?;
            map.insert(key, value);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            out.push(to_json(&item?, &format!("{name}[{i}]"))?);
        }
        return Ok(Value::Array(out));
    }
    // numpy scalars and arrays
    if obj.hasattr("tolist")? {
        return to_json(&obj.call_method0("tolist")?, name);
    }
    Err(PyValueError::new_err(format!(
        "{name}: a {} cannot be given here (use dicts, lists, strings and numbers)",
        obj.get_type().name()?
    )))
}

/// A JSON value as a Python object (`null` → None).
pub fn from_json<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match n.as_i64() {
            Some(i) if !n.is_f64() => i.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(from_json(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, from_json(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// Any serialisable value as a Python object (via JSON; NaN becomes None where the type says
/// so).
pub fn to_python<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let value = serde_json::to_value(v).map_err(|e| MoirlError::new_err(e.to_string()))?;
    from_json(py, &value)
}

/// An error about the input: `FileNotFoundError` when `path` (the file or folder the call
/// reads) does not exist, else `ValueError`; the text is the error's.
pub fn input_error(path: Option<&Path>, e: impl std::fmt::Display) -> PyErr {
    match path {
        Some(p) if !p.exists() => PyFileNotFoundError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// Runs `f`, turning a panic (a bug) into a `MoirlError` instead of unwinding into Python.
pub fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(MoirlError::new_err(format!(
            "internal error (a bug in moirl, please report it): {}",
            panic_text(payload.as_ref())
        ))),
    }
}

/// The message of a panic payload.
pub fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}
