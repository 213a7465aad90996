//! Python bindings of bodyschema: a thin edge over [`bodyschema::body::Body`]. numpy arrays in
//! and out, SI units (m, rad), long work done with the interpreter released.
//!
//! - `arrays`: numpy in and out, whole numbers, rows;
//! - `body`: `Body`, `ReachResult`, `Imagined`;
//! - `learning`: `Schema`, `Dataset`, `babble`, `train`, `read_targets`;
//! - `looking`: `Looker`, learning by looking driven from outside, and how sure a schema is.

mod arrays;
mod body;
mod learning;
mod looking;

use std::path::PathBuf;

use pyo3::buffer::PyBuffer;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyByteArray, PyDict, PyTuple};

use bodyschema::babble::{Aabb, BabbleParams, Dataset};
use bodyschema::body::{
    Body, BodySpec, Knows, Orientation, PoseGoal, PoseTolerance, Tuning, Verdict,
};
use bodyschema::io::shown;
use bodyschema::kinematics::Limits;
use bodyschema::schema::Schema;
use bodyschema::schema::learn::{self, ChainSettings, KindSettings, MlpSettings};
use bodyschema::schema::source::LearningData;

use arrays::*;
use body::*;
use learning::*;
use looking::*;

pyo3::create_exception!(
    bodyschema,
    BodySchemaError,
    PyValueError,
    "A bad argument or file; `field` names the argument, key or file at fault."
);

/// A [`BodySchemaError`] whose `field` attribute names what is wrong.
fn field_error(field: &str, message: impl std::fmt::Display) -> PyErr {
    Python::attach(|py| {
        let e = BodySchemaError::new_err(format!("{field}: {message}"));
        // Setting an attribute on a fresh exception object cannot fail in practice.
        let _ = e.value(py).setattr("field", field);
        e
    })
}

/// A library error as a Python exception: file errors as `OSError`, the rest as a
/// [`BodySchemaError`] naming `field` (or the robot, chain or joint the error names).
fn lib_error(field: &str, e: bodyschema::Error) -> PyErr {
    use bodyschema::Error as E;
    let named = match &e {
        // The message already names the path.
        E::Io { .. } => return PyOSError::new_err(e.to_string()),
        E::UnknownRobot { .. } => "robot",
        E::UnknownChain { .. } => "chain",
        E::Urdf { .. } => "urdf",
        E::Dataset { .. } => "data",
        _ => field,
    };
    let err = field_error(named, &e);
    if let E::NonFinite { joint, .. } | E::OutsideLimits { joint, .. } = &e {
        Python::attach(|py| {
            let _ = err.value(py).setattr("joint", joint);
        });
    }
    err
}

/// Built-in robots.
#[pyfunction]
fn robots() -> Vec<String> {
    bodyschema::kinematics::builtin::names()
}

#[pymodule]
fn _bodyschema(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBody>()?;
    m.add_class::<ReachResult>()?;
    m.add_class::<Imagined>()?;
    m.add_class::<PySchema>()?;
    m.add_class::<PyDataset>()?;
    m.add_class::<PyLooker>()?;
    m.add_function(wrap_pyfunction!(babble, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(robots, m)?)?;
    m.add_function(wrap_pyfunction!(read_targets, m)?)?;
    m.add("BodySchemaError", m.py().get_type::<BodySchemaError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
