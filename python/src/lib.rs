//! Python bindings of bodyschema: a thin edge over [`bodyschema::body::Body`]. numpy arrays in
//! and out, SI units (m, rad), long work done with the interpreter released.

use std::path::PathBuf;

use pyo3::buffer::PyBuffer;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyByteArray, PyDict, PyTuple};

use bodyschema::babble::{Aabb, BabbleParams, Dataset};
use bodyschema::body::{Body, BodyBuilder, PoseGoal};
use bodyschema::io::shown;
use bodyschema::kinematics::Limits;
use bodyschema::pmp::Verdict;
use bodyschema::pmp::orientation::Orientation;
use bodyschema::schema::learn::{self, ChainSettings, KindSettings, MlpSettings};
use bodyschema::schema::source::LearningData;
use bodyschema::schema::{Schema, shipped};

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

/// numpy's `ndarray` type, looked up once: numpy is imported at run time, not linked.
static NDARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// A numpy array of `shape` over `bytes` (native byte order, `dtype`), in one call.
fn array<'py>(
    py: Python<'py>,
    bytes: Vec<u8>,
    dtype: &str,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let ndarray = NDARRAY.get_or_try_init(py, || -> PyResult<Py<PyAny>> {
        Ok(py.import("numpy")?.getattr("ndarray")?.unbind())
    })?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("buffer", PyByteArray::new(py, &bytes))?;
    ndarray
        .bind(py)
        .call((PyTuple::new(py, shape)?, dtype), Some(&kwargs))
}

/// A float64 array of `values` with `shape`.
fn f64s<'py>(py: Python<'py>, values: &[f64], shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().flat_map(|v| v.to_ne_bytes()).collect(),
        "float64",
        shape,
    )
}

/// A uint64 array of `values`.
fn u64s<'py>(py: Python<'py>, values: &[u64]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().flat_map(|v| v.to_ne_bytes()).collect(),
        "uint64",
        &[values.len()],
    )
}

/// A bool array of `values`.
fn bools<'py>(py: Python<'py>, values: &[bool]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().map(|&v| u8::from(v)).collect(),
        "bool",
        &[values.len()],
    )
}

/// `obj` as float64 values and their shape: read straight from a C-contiguous float64 buffer
/// (a numpy array, a row of one), else converted by numpy (lists, integer dtypes). None, and
/// arrays of anything but real numbers (complex, objects, text), are refused: numpy would turn
/// None into NaN and drop an imaginary part.
fn f64_values(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    field: &str,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    if let Ok(buf) = PyBuffer::<f64>::get(obj)
        && buf.is_c_contiguous()
    {
        return Ok((buf.to_vec(py)?, buf.shape().to_vec()));
    }
    if obj.is_none() {
        return Err(field_error(field, "None, not an array of numbers"));
    }
    let np = py.import("numpy")?;
    let a = np
        .call_method1("asarray", (obj,))
        .map_err(|e| field_error(field, format!("not an array of numbers ({e})")))?;
    let dtype = a.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !["b", "i", "u", "f"].contains(&kind.as_str()) {
        let why = if kind == "c" {
            "complex numbers (the imaginary part would be lost): give real numbers"
        } else {
            "not an array of real numbers"
        };
        return Err(field_error(field, format!("dtype {dtype}: {why}")));
    }
    // The shape before conversion: ascontiguousarray makes a scalar one of shape (1,).
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    let a = np
        .call_method1("ascontiguousarray", (a, "float64"))
        .map_err(|e| field_error(field, format!("not an array of numbers ({e})")))?;
    let buf =
        PyBuffer::<f64>::get(&a).map_err(|_| field_error(field, "not an array of numbers"))?;
    Ok((buf.to_vec(py)?, shape))
}

/// A whole-number argument (≥ 0) whose conversion error waits until [`Whole::get`] names the
/// argument: a negative or huge int would otherwise raise OverflowError, not BodySchemaError.
/// Its defaults are not literals, so the functions taking one spell out their text signature.
struct Whole(Result<u64, String>);

impl<'a, 'py> FromPyObject<'a, 'py> for Whole {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if let Ok(v) = obj.extract::<u64>() {
            return Ok(Whole(Ok(v)));
        }
        // At most 40 characters of the value (a huge int's digits are not echoed).
        let mut shown = obj
            .repr()
            .map(|r| r.to_string())
            .unwrap_or_else(|_| format!("a {}", obj.get_type()));
        if shown.chars().count() > 40 {
            shown = shown.chars().take(37).collect::<String>() + "...";
        }
        let why = match obj.extract::<i64>() {
            Ok(v) if v < 0 => "is negative: give a whole number >= 0",
            _ if obj.is_instance_of::<pyo3::types::PyInt>() => "is over 2**64 - 1",
            _ => "is not a whole number",
        };
        Ok(Whole(Err(format!("{shown} {why}"))))
    }
}

impl Whole {
    /// The number, or a [`BodySchemaError`] naming `field`.
    fn get(self, field: &str) -> PyResult<u64> {
        self.0.map_err(|m| field_error(field, m))
    }

    /// [`Whole::get`] as a count.
    fn count(self, field: &str) -> PyResult<usize> {
        let v = self.get(field)?;
        usize::try_from(v).map_err(|_| field_error(field, format!("{v} is too large")))
    }
}

/// Rows of `width` values from a 1-D (one row) or 2-D array; the bool says it was 1-D.
fn rows(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    width: usize,
    field: &str,
) -> PyResult<(Vec<f64>, usize, bool)> {
    let (v, shape) = f64_values(py, obj, field)?;
    let (n, single) = match shape.as_slice() {
        [w] if *w == width => (1, true),
        [n, w] if *w == width => (*n, false),
        _ => {
            return Err(field_error(
                field,
                format!("shape {shape:?}: expected ({width},) or (N, {width})"),
            ));
        }
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(field_error(
            field,
            format!("value {} (row {}) is not finite", v[i], i / width.max(1)),
        ));
    }
    Ok((v, n, single))
}

/// Points of a flat `[x, y, z, ...]` buffer.
fn points3(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
}

fn verdict_name(v: &Verdict) -> &'static str {
    match v {
        Verdict::Reached => "reached",
        Verdict::OutOfReach { .. } => "out_of_reach",
    }
}

/// The robot, as it knows itself (its description, or a learnt schema), with the exact
/// description beside it as the judge.
#[pyclass(frozen, name = "Body", module = "bodyschema")]
struct PyBody {
    body: Body,
    knows: &'static str,
}

#[pymethods]
impl PyBody {
    #[new]
    #[pyo3(signature = (robot=None, chain=None, *, urdf=None, base=None, tip=None, exact=None,
                        schema=None, points=None, restarts=Whole(Ok(10)), seed=Whole(Ok(1)),
                        pose_goals=None),
           text_signature = "(robot=None, chain=None, *, urdf=None, base=None, tip=None, \
                             exact=None, schema=None, points=None, restarts=10, seed=1, \
                             pose_goals=None)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: Option<String>,
        chain: Option<String>,
        urdf: Option<PathBuf>,
        base: Option<String>,
        tip: Option<String>,
        exact: Option<bool>,
        schema: Option<Bound<'_, PyAny>>,
        points: Option<Vec<String>>,
        restarts: Whole,
        seed: Whole,
        pose_goals: Option<f64>,
    ) -> PyResult<Self> {
        let (restarts, seed) = (restarts.count("restarts")?, seed.get("seed")?);
        if robot.is_some() && (base.is_some() || tip.is_some()) {
            return Err(field_error("base", "base= and tip= go with urdf="));
        }
        let mut b: BodyBuilder = match (&robot, &urdf) {
            (Some(r), None) => Body::builtin(r),
            (None, Some(u)) => {
                let base = base.ok_or_else(|| field_error("base", "a URDF body needs base="))?;
                let tip = tip.ok_or_else(|| field_error("tip", "a URDF body needs tip="))?;
                Body::urdf(u, &base, &tip)
            }
            (Some(_), Some(_)) => {
                return Err(field_error(
                    "urdf",
                    "give a built-in robot or urdf=, not both",
                ));
            }
            (None, None) => {
                return Err(field_error(
                    "robot",
                    "give a built-in robot (e.g. \"icub\") or urdf=PATH with base= and tip=",
                ));
            }
        };
        if let Some(c) = &chain {
            b = b.chain(c);
        }
        if let Some(p) = &points {
            let p: Vec<&str> = p.iter().map(String::as_str).collect();
            b = b.points(&p);
        }
        let knows = match (exact, schema) {
            (Some(true), Some(_)) => {
                return Err(field_error("exact", "exact=True and schema= contradict"));
            }
            (_, Some(s)) => {
                if let Ok(s) = s.cast::<PySchema>() {
                    b = b.schema(s.get().schema.clone());
                } else {
                    let path: PathBuf = s.extract().map_err(|_| {
                        field_error("schema", "a schema file's path or a bodyschema.Schema")
                    })?;
                    b = b.schema_file(path);
                }
                "schema"
            }
            (Some(true), None) => "exact",
            (Some(false), None) => {
                b = b.shipped();
                "schema"
            }
            // The shipped schema where one is learnt for this robot and chain, else exact.
            (None, None) => match robot.as_deref().and_then(shipped::default_for) {
                Some(name) => {
                    let s = shipped::load(name).map_err(|e| lib_error("robot", e))?;
                    if chain.as_ref().is_none_or(|c| *c == s.meta.chain) {
                        b = b.schema(s);
                        if chain.is_none() {
                            b = b.chain(
                                &shipped::load(name)
                                    .map_err(|e| lib_error("robot", e))?
                                    .meta
                                    .chain,
                            );
                        }
                        "schema"
                    } else {
                        "exact"
                    }
                }
                None => "exact",
            },
        };
        if let Some(lever) = pose_goals {
            if !(lever.is_finite() && lever > 0.0 && lever <= 10.0) {
                return Err(field_error(
                    "pose_goals",
                    format!("marker lever {} m must be in (0, 10]", shown(lever)),
                ));
            }
            b = b.pose_goals(lever);
        }
        let body = b
            .restarts(restarts)
            .seed(seed)
            .build()
            .map_err(|e| lib_error("robot", e))?;
        Ok(PyBody { body, knows })
    }

    /// Joints driven, in order.
    #[getter]
    fn dof(&self) -> usize {
        self.body.dof()
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.body
            .joint_names()
            .into_iter()
            .map(String::from)
            .collect()
    }
    #[getter]
    fn point_names(&self) -> Vec<String> {
        self.body
            .point_names()
            .into_iter()
            .map(String::from)
            .collect()
    }
    /// "exact" (the description) or "schema" (a learnt schema).
    #[getter]
    fn knowledge(&self) -> &'static str {
        self.knows
    }
    /// (dof, 2): each joint's (min, max) in rad (m for a prismatic joint).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let l = self.body.limits();
        let v: Vec<f64> = l.iter().flat_map(|&(lo, hi)| [lo, hi]).collect();
        f64s(py, &v, &[l.len(), 2])
    }
    /// (dof,): the posture reaches start from by default.
    #[getter]
    fn start<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        f64s(py, self.body.start(), &[self.body.dof()])
    }
    /// (2, 3) min and max corners (m) of where the schema is trusted, or None.
    #[getter]
    fn trusted_box<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.body
            .trusted_box_m()
            .map(|(lo, hi)| f64s(py, &[lo, hi].concat(), &[2, 3]))
            .transpose()
    }

    /// Postures drawn uniformly within the limits, (count, dof).
    #[pyo3(signature = (count, seed=Whole(Ok(1))), text_signature = "($self, count, seed=1)")]
    fn random_postures<'py>(
        &self,
        py: Python<'py>,
        count: Whole,
        seed: Whole,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (count, seed) = (count.count("count")?, seed.get("seed")?);
        const MAX: usize = 1_000_000;
        if count > MAX {
            return Err(field_error("count", format!("{count}: at most {MAX}")));
        }
        let q = py.detach(|| self.body.random_postures(count, seed));
        let n = self.body.dof();
        f64s(py, &q.concat(), &[count, n])
    }

    /// Every point's position by the body model: (N, dof) → (N, points, 3) m, (dof,) → (points, 3).
    fn fk<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.positions(py, q, false)
    }

    /// Every point's position by the description (the truth judging a schema).
    fn true_fk<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.positions(py, q, true)
    }

    /// The body model's Jacobian: (N, dof) → (N, 3·points, dof), (dof,) → (3·points, dof);
    /// rows are x, y, z of each point (m), columns the joints (per rad).
    fn jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.body.dof();
        let (v, count, single) = rows(py, q, n, "q")?;
        let m = 3 * self.body.point_names().len();
        let out = py.detach(|| -> bodyschema::Result<Vec<f64>> {
            let mut out = Vec::with_capacity(count * m * n);
            for row in v.chunks_exact(n) {
                let j = self.body.jacobian(row)?;
                for r in 0..m {
                    for c in 0..n {
                        out.push(j[(r, c)]);
                    }
                }
            }
            Ok(out)
        });
        let out = out.map_err(|e| lib_error("q", e))?;
        if single {
            f64s(py, &out, &[m, n])
        } else {
            f64s(py, &out, &[count, m, n])
        }
    }

    /// Reaches each target, (N, 3) or (3,) m in the root frame, from `start` (default the body's
    /// start posture), in parallel on all cores with the interpreter released.
    #[pyo3(signature = (targets, start=None))]
    fn reach(
        &self,
        py: Python<'_>,
        targets: &Bound<'_, PyAny>,
        start: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<ReachResult> {
        let (v, _, _) = rows(py, targets, 3, "targets")?;
        let start = self.start_of(py, start)?;
        let t = points3(&v);
        let out = py
            .detach(|| self.body.reach_many_from(&t, &start))
            .map_err(|e| lib_error("targets", e))?;
        Ok(ReachResult::of(
            out.iter().map(|r| (r, None)).collect(),
            self.body.dof(),
        ))
    }

    /// Reaches pose goals: positions (N, 3) m and either quaternions (N, 4) w, x, y, z, or one
    /// hand `axis` ("x", "y" or "z") pointing `toward` (N, 3) or (3,). Needs `pose_goals=`.
    #[pyo3(signature = (positions, quaternions=None, *, axis=None, toward=None))]
    fn reach_pose(
        &self,
        py: Python<'_>,
        positions: &Bound<'_, PyAny>,
        quaternions: Option<&Bound<'_, PyAny>>,
        axis: Option<&str>,
        toward: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<ReachResult> {
        let (p, n, _) = rows(py, positions, 3, "positions")?;
        let orientations: Vec<Orientation> = match (quaternions, axis, toward) {
            (Some(q), None, None) => {
                let (q, nq, single) = rows(py, q, 4, "quaternions")?;
                if !single && nq != n {
                    return Err(field_error(
                        "quaternions",
                        format!("{nq} rows for {n} positions"),
                    ));
                }
                (0..n)
                    .map(|i| {
                        let o = if single { 0 } else { 4 * i };
                        Orientation::quaternion([q[o], q[o + 1], q[o + 2], q[o + 3]])
                            .map_err(|e| lib_error("quaternions", e))
                    })
                    .collect::<PyResult<_>>()?
            }
            (None, Some(axis), Some(toward)) => {
                if !["x", "y", "z", "-x", "-y", "-z"].contains(&axis) {
                    return Err(field_error(
                        "axis",
                        format!("'{axis}': one of x, y, z, -x, -y, -z (the hand's own axes)"),
                    ));
                }
                let (d, nd, single) = rows(py, toward, 3, "toward")?;
                if !single && nd != n {
                    return Err(field_error(
                        "toward",
                        format!("{nd} rows for {n} positions"),
                    ));
                }
                (0..n)
                    .map(|i| {
                        let o = if single { 0 } else { 3 * i };
                        let spec = format!("{axis}:{},{},{}", d[o], d[o + 1], d[o + 2]);
                        Orientation::parse(&spec).map_err(|e| lib_error("axis", e))
                    })
                    .collect::<PyResult<_>>()?
            }
            _ => {
                return Err(field_error(
                    "quaternions",
                    "give quaternions (N, 4), or axis= with toward=",
                ));
            }
        };
        let goals: Vec<PoseGoal> = points3(&p)
            .into_iter()
            .zip(orientations)
            .map(|(position_m, orientation)| PoseGoal {
                position_m,
                orientation,
            })
            .collect();
        let out = py
            .detach(|| self.body.reach_pose(&goals))
            .map_err(|e| lib_error("positions", e))?;
        Ok(ReachResult::of(
            out.iter()
                .map(|r| {
                    (
                        &r.reach,
                        Some((r.orientation_error_rad, r.true_orientation_error_rad)),
                    )
                })
                .collect(),
            self.body.dof(),
        ))
    }

    /// Imagines reaching `target` (3,) m without moving: the reach, its motion, and whether the
    /// target lies where the body model is trusted.
    #[pyo3(signature = (target, start=None, rate=100.0))]
    fn imagine(
        &self,
        py: Python<'_>,
        target: &Bound<'_, PyAny>,
        start: Option<&Bound<'_, PyAny>>,
        rate: f64,
    ) -> PyResult<Imagined> {
        let (v, n, single) = rows(py, target, 3, "target")?;
        if !single || n != 1 {
            return Err(field_error("target", "one target, shape (3,)"));
        }
        let start = self.start_of(py, start)?;
        self.body
            .check_motion_rate(rate)
            .map_err(|e| lib_error("rate", e))?;
        let im = py
            .detach(|| self.body.imagine([v[0], v[1], v[2]], &start, rate))
            .map_err(|e| lib_error("target", e))?;
        let m = &im.motion;
        Ok(Imagined {
            result: Py::new(
                py,
                ReachResult::of(vec![(&im.reach, None)], self.body.dof()),
            )?,
            t: f64s(py, &m.t_s, &[m.len()])?.unbind(),
            q: f64s(py, &m.q, &[m.len(), m.dof])?.unbind(),
            points: f64s(py, &m.points_m, &[m.len(), m.n_points, 3])?.unbind(),
            trusted: im.trusted,
            feasible: im.feasible(),
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Body(chain={:?}, dof={}, points={:?}, knowledge={:?})",
            self.body.chain().name(),
            self.body.dof(),
            self.body.point_names(),
            self.knows
        )
    }
}

impl PyBody {
    fn positions<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        truth: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let n = self.body.dof();
        let (v, count, single) = rows(py, q, n, "q")?;
        let p = self.body.point_names().len();
        let out = py.detach(|| -> bodyschema::Result<Vec<f64>> {
            let mut out = Vec::with_capacity(count * 3 * p);
            for row in v.chunks_exact(n) {
                let x = if truth {
                    self.body.true_fk(row)?
                } else {
                    self.body.fk(row)?
                };
                out.extend(x.iter().flatten());
            }
            Ok(out)
        });
        let out = out.map_err(|e| lib_error("q", e))?;
        if single {
            f64s(py, &out, &[p, 3])
        } else {
            f64s(py, &out, &[count, p, 3])
        }
    }

    fn start_of(&self, py: Python<'_>, start: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<f64>> {
        match start {
            None => Ok(self.body.start().to_vec()),
            Some(s) => {
                let (v, _, single) = rows(py, s, self.body.dof(), "start")?;
                if !single {
                    return Err(field_error("start", "one posture, shape (dof,)"));
                }
                self.body
                    .twin()
                    .body
                    .check_posture(&v)
                    .map_err(|e| lib_error("start", e))?;
                Ok(v)
            }
        }
    }
}

/// Reaches' outcomes as arrays, one row per target. The arrays are made on first access (a
/// reach that reads one field pays for one array) and kept.
#[pyclass(frozen, name = "ReachResult", module = "bodyschema")]
struct ReachResult {
    n: usize,
    dof: usize,
    q: Vec<f64>,
    point: Vec<f64>,
    true_point: Vec<f64>,
    residual: Vec<f64>,
    reached: Vec<bool>,
    verdict: Vec<&'static str>,
    restarts: Vec<u64>,
    steps: Vec<u64>,
    /// Pose goals: the orientation errors by the body model and by the description (rad).
    orientation: Option<(Vec<f64>, Vec<f64>)>,
    arrays: [PyOnceLock<Py<PyAny>>; 9],
}

impl ReachResult {
    fn of(rs: Vec<(&bodyschema::body::Reach, Option<(f64, f64)>)>, dof: usize) -> ReachResult {
        let orientation = rs
            .iter()
            .map(|r| r.1)
            .collect::<Option<Vec<(f64, f64)>>>()
            .filter(|v| !v.is_empty())
            .map(|v| v.into_iter().unzip());
        ReachResult {
            n: rs.len(),
            dof,
            q: rs.iter().flat_map(|r| r.0.q.iter().copied()).collect(),
            point: rs.iter().flat_map(|r| r.0.point).collect(),
            true_point: rs.iter().flat_map(|r| r.0.true_point).collect(),
            residual: rs.iter().map(|r| r.0.residual_m).collect(),
            reached: rs.iter().map(|r| r.0.reached()).collect(),
            verdict: rs.iter().map(|r| verdict_name(&r.0.verdict)).collect(),
            restarts: rs.iter().map(|r| r.0.restarts as u64).collect(),
            steps: rs.iter().map(|r| r.0.steps as u64).collect(),
            orientation,
            arrays: std::array::from_fn(|_| PyOnceLock::new()),
        }
    }

    /// Array `k`, made by `make` on first access.
    fn cached<'py>(
        &self,
        py: Python<'py>,
        k: usize,
        make: impl FnOnce() -> PyResult<Bound<'py, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        Ok(self.arrays[k]
            .get_or_try_init(py, || make().map(Bound::unbind))?
            .clone_ref(py))
    }
}

#[pymethods]
impl ReachResult {
    /// (N, dof) final postures.
    #[getter]
    fn q(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 0, || f64s(py, &self.q, &[self.n, self.dof]))
    }
    /// (N, 3) where the body model puts the reaching point (m).
    #[getter]
    fn point(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 1, || f64s(py, &self.point, &[self.n, 3]))
    }
    /// (N, 3) where the description puts it (m).
    #[getter]
    fn true_point(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 2, || f64s(py, &self.true_point, &[self.n, 3]))
    }
    /// (N,) the body model's distance from the goal at the end (m).
    #[getter]
    fn residual(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 3, || f64s(py, &self.residual, &[self.n]))
    }
    /// (N,) whether the goal was reached (in the body model).
    #[getter]
    fn reached(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 4, || bools(py, &self.reached))
    }
    /// "reached" or "out_of_reach" per target.
    #[getter]
    fn verdict(&self) -> Vec<&'static str> {
        self.verdict.clone()
    }
    /// (N,) imagined restarts each took.
    #[getter]
    fn restarts(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 5, || u64s(py, &self.restarts))
    }
    /// (N,) relaxation steps of the kept relaxation.
    #[getter]
    fn steps(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 6, || u64s(py, &self.steps))
    }
    /// Pose goals only: (N,) orientation error by the body model (rad).
    #[getter]
    fn orientation_error(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.orientation
            .as_ref()
            .map(|(b, _)| self.cached(py, 7, || f64s(py, b, &[self.n])))
            .transpose()
    }
    /// Pose goals only: (N,) orientation error by the description (rad).
    #[getter]
    fn true_orientation_error(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.orientation
            .as_ref()
            .map(|(_, t)| self.cached(py, 8, || f64s(py, t, &[self.n])))
            .transpose()
    }
    fn __len__(&self) -> usize {
        self.n
    }
    fn __repr__(&self) -> String {
        let reached = self.reached.iter().filter(|r| **r).count();
        format!("ReachResult({} targets, {reached} reached)", self.n)
    }
}

/// An imagined reach: its outcome, the motion, and whether the body model is trusted there.
#[pyclass(frozen, name = "Imagined", module = "bodyschema")]
struct Imagined {
    /// The reach's outcome (one row).
    #[pyo3(get)]
    result: Py<ReachResult>,
    /// (T,) sample times (s).
    #[pyo3(get)]
    t: Py<PyAny>,
    /// (T, dof) postures.
    #[pyo3(get)]
    q: Py<PyAny>,
    /// (T, points, 3) every point's position by the body model (m).
    #[pyo3(get)]
    points: Py<PyAny>,
    /// The target lies where the body model is trusted.
    #[pyo3(get)]
    trusted: bool,
    /// Reached, and trusted: a plan to act on.
    #[pyo3(get)]
    feasible: bool,
}

#[pymethods]
impl Imagined {
    fn __repr__(&self) -> String {
        Python::attach(|py| {
            format!(
                "Imagined({} samples, feasible={}, trusted={})",
                self.t.bind(py).len().unwrap_or(0),
                if self.feasible { "True" } else { "False" },
                if self.trusted { "True" } else { "False" }
            )
        })
    }
}

/// A learnt body schema (the kinematic chain or the paper's MLP), as saved in safetensors.
#[pyclass(frozen, name = "Schema", module = "bodyschema")]
struct PySchema {
    schema: Schema,
}

#[pymethods]
impl PySchema {
    /// Reads a schema file.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PySchema> {
        let schema = py
            .detach(|| Schema::load(&path))
            .map_err(|e| lib_error("path", e))?;
        Ok(PySchema { schema })
    }
    /// Writes it (atomically: a crash leaves the old file or the new one).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.schema.save(&path))
            .map_err(|e| lib_error("path", e))
    }
    /// "chain", "mlp" or "hybrid".
    #[getter]
    fn kind(&self) -> &'static str {
        self.schema.kind().name()
    }
    #[getter]
    fn robot(&self) -> String {
        self.schema.meta.robot.clone()
    }
    #[getter]
    fn chain(&self) -> String {
        self.schema.meta.chain.clone()
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.schema.meta.joints.clone()
    }
    #[getter]
    fn point_names(&self) -> Vec<String> {
        self.schema.points()
    }
    /// Numbers learnt.
    #[getter]
    fn n_params(&self) -> usize {
        self.schema.n_params()
    }
    /// The training record (a dict): the data, the settings, the epochs, the score
    /// (`whole_range_rmse_mm`, against the description on fresh postures) and the command.
    #[getter]
    fn training<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.schema.meta.training)
            .map_err(|e| field_error("training", e))?;
        py.import("json")?.call_method1("loads", (text,))
    }
    fn __repr__(&self) -> String {
        format!("Schema({})", self.schema.summary())
    }
}

/// Joint values and point positions recorded from a body: babbled, or observed.
#[pyclass(frozen, name = "Dataset", module = "bodyschema")]
struct PyDataset {
    data: Dataset,
}

#[pymethods]
impl PyDataset {
    /// Reads a data set (CSV, with its JSON sidecar when there is one).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyDataset> {
        let data = py
            .detach(|| Dataset::read(&path))
            .map_err(|e| lib_error("path", e))?;
        Ok(PyDataset { data })
    }
    /// Writes the CSV and its sidecar, atomically.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.data.write(&path))
            .map_err(|e| lib_error("path", e))
    }
    fn __len__(&self) -> usize {
        self.data.len()
    }
    /// (N, dof) joint values (rad, or m).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        f64s(py, &self.data.q, &[self.data.len(), self.data.n_joints()])
    }
    /// (N, points, 3) positions (m).
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let p = self.data.meta.points.len();
        f64s(py, &self.data.x, &[self.data.len(), p, 3])
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.data.meta.joints.clone()
    }
    #[getter]
    fn point_names(&self) -> Vec<String> {
        self.data.meta.points.clone()
    }
    fn __repr__(&self) -> String {
        format!(
            "Dataset({} samples, robot={:?}, chain={:?}, joints={}, points={:?})",
            self.data.len(),
            self.data.meta.robot,
            self.data.meta.chain,
            self.data.n_joints(),
            self.data.meta.points
        )
    }
}

/// Babbles `body`'s description: random postures within the limits (or `ranges`, (dof, 2)),
/// kept where every point lies in `box` ((2, 3) m), recorded with Gaussian `noise` (m).
#[pyfunction]
#[pyo3(signature = (body, samples=Whole(Ok(2000)), *, seed=Whole(Ok(1)), noise=0.0, ranges=None,
                    r#box=None),
       text_signature = "(body, samples=2000, *, seed=1, noise=0.0, ranges=None, box=None)")]
fn babble(
    py: Python<'_>,
    body: &PyBody,
    samples: Whole,
    seed: Whole,
    noise: f64,
    ranges: Option<&Bound<'_, PyAny>>,
    r#box: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyDataset> {
    let (samples, seed) = (samples.count("samples")?, seed.get("seed")?);
    if !(noise.is_finite() && (0.0..=1.0).contains(&noise)) {
        return Err(field_error(
            "noise",
            format!("{} m must be in [0, 1]", shown(noise)),
        ));
    }
    let ranges = match ranges {
        None => None,
        Some(r) => {
            let (v, n, _) = rows(py, r, 2, "ranges")?;
            if n != body.body.dof() {
                return Err(field_error(
                    "ranges",
                    format!("{n} rows for {} joints", body.body.dof()),
                ));
            }
            Some(
                v.chunks_exact(2)
                    .map(|p| Limits {
                        min: p[0],
                        max: p[1],
                    })
                    .collect(),
            )
        }
    };
    let workspace = match r#box {
        None => None,
        Some(b) => {
            let (v, n, _) = rows(py, b, 3, "box")?;
            if n != 2 {
                return Err(field_error(
                    "box",
                    "shape (2, 3): the min and max corners (m)",
                ));
            }
            Some(
                Aabb::new([v[0], v[1], v[2]], [v[3], v[4], v[5]])
                    .map_err(|e| lib_error("box", e))?,
            )
        }
    };
    let params = BabbleParams {
        samples,
        seed,
        noise_mm: noise * 1e3,
        workspace,
        ranges,
        ..BabbleParams::default()
    };
    let data = py
        .detach(|| bodyschema::babble::babble(body.body.chain(), &params))
        .map_err(|e| lib_error("samples", e))?;
    Ok(PyDataset { data })
}

/// Calls `progress(info)` with a dict; False stops the run (keeping the best so far), and a
/// pending Ctrl-C raises KeyboardInterrupt after the run stops.
struct Progress {
    callback: Option<Py<PyAny>>,
    failure: Option<PyErr>,
}

impl Progress {
    fn call(&mut self, info: &[(&str, f64)]) -> bool {
        Python::attach(|py| {
            if let Err(e) = py.check_signals() {
                self.failure = Some(e);
                return false;
            }
            let Some(cb) = &self.callback else {
                return true;
            };
            let d = PyDict::new(py);
            for (k, v) in info {
                if d.set_item(k, v).is_err() {
                    return true;
                }
            }
            match cb.call1(py, (d,)) {
                Ok(r) => !matches!(r.extract::<bool>(py), Ok(false)),
                Err(e) => {
                    self.failure = Some(e);
                    false
                }
            }
        })
    }
}

/// Learns a schema from `data` as `bodyschema train` does ([`learn`]): kind "chain" (the
/// kinematic-chain schema, the default) or "mlp" (the paper's network; layers, split and epochs
/// from the command's recipe unless given). `body` gives the description: which joints carry
/// which point, and the body the schema is scored against (without it, the built-in robot the
/// data name). `progress(info)` is called per start (chain) or per epoch (mlp); returning False
/// stops early. The schema's training record holds the data, the settings and the score.
#[pyfunction]
#[pyo3(signature = (data, kind="chain", *, body=None, hidden=None, epochs=None,
                    seed=Whole(Ok(1)), time_limit_s=None, progress=None),
       text_signature = "(data, kind=\"chain\", *, body=None, hidden=None, epochs=None, seed=1, \
                         time_limit_s=None, progress=None)")]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    data: &PyDataset,
    kind: &str,
    body: Option<&PyBody>,
    hidden: Option<Vec<Whole>>,
    epochs: Option<Whole>,
    seed: Whole,
    time_limit_s: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<PySchema> {
    let hidden: Option<Vec<usize>> = hidden
        .map(|h| h.into_iter().map(|w| w.count("hidden")).collect())
        .transpose()?;
    let epochs = epochs.map(|e| e.count("epochs")).transpose()?;
    let seed = seed.get("seed")?;
    if let Some(t) = time_limit_s
        && !(t.is_finite() && t > 0.0)
    {
        return Err(field_error(
            "time_limit_s",
            format!("{} must be > 0", shown(t)),
        ));
    }
    let time_limit_min = time_limit_s.map(|t| t / 60.0);
    let settings = match kind {
        "chain" => {
            if hidden.is_some() || epochs.is_some() {
                return Err(field_error(
                    if hidden.is_some() { "hidden" } else { "epochs" },
                    "a chain schema has no layers or epochs (those are the mlp's)",
                ));
            }
            KindSettings::Chain(ChainSettings {
                seed,
                time_limit_min,
                ..ChainSettings::default()
            })
        }
        "mlp" => {
            if let Some(e) = epochs
                && (e == 0 || e > 100_000)
            {
                return Err(field_error(
                    "epochs",
                    format!("{e}: must be in 1 ..= 100000"),
                ));
            }
            if let Some(h) = &hidden
                && (h.is_empty() || h.iter().any(|&w| w == 0 || w > 4096))
            {
                return Err(field_error(
                    "hidden",
                    format!("{h:?}: one to several layers of 1 ..= 4096 units"),
                ));
            }
            KindSettings::Mlp(MlpSettings {
                hidden,
                lm_epochs: epochs,
                seed,
                time_limit_min,
                ..MlpSettings::default()
            })
        }
        other => {
            return Err(field_error(
                "kind",
                format!("'{other}': \"chain\" or \"mlp\""),
            ));
        }
    };
    settings.validate().map_err(|e| lib_error(kind, e))?;
    let learning = LearningData::of_dataset(
        data.data.clone(),
        format!("a data set from Python ({} samples)", data.data.len()),
        body.map(|b| b.body.chain()),
    )
    .map_err(|e| lib_error("data", e))?;
    let mut p = Progress {
        callback: progress,
        failure: None,
    };
    let result = py.detach(|| {
        let mut events = |e: learn::Event| match e {
            learn::Event::ChainStart { report, done } => p.call(&[
                ("start", done as f64),
                ("train_rmse_mm", report.train_rmse_mm.unwrap_or(f64::NAN)),
                ("screen_rmse_mm", report.screen_rmse_mm.unwrap_or(f64::NAN)),
            ]),
            learn::Event::Epoch { record, done } => p.call(&[
                ("epoch", done as f64),
                ("train_rmse_mm", record.train_rmse_mm),
                ("val_rmse_mm", record.val_rmse_mm),
            ]),
            _ => true,
        };
        let mut schema = match &settings {
            KindSettings::Mlp(m) => learn::learn_mlp(&learning, m, None, &mut events)?.schema,
            KindSettings::Chain(c) => learn::learn_chain(&learning, c, &mut events)?.0,
            KindSettings::Hybrid(h) => learn::learn_hybrid(&learning, h, &mut events)?,
        };
        learn::score_and_record(
            &mut schema,
            &learning,
            Some("bodyschema.train (Python)".into()),
        )?;
        Ok::<_, bodyschema::Error>(schema)
    });
    // A Ctrl-C or an exception in the callback wins over the run's own outcome.
    if let Some(e) = p.failure.take() {
        return Err(e);
    }
    let schema = result.map_err(|e| lib_error("data", e))?;
    Ok(PySchema { schema })
}

/// Reads a targets CSV (`bodyschema reach --targets`' format: columns `<point>_x`, `_y`, `_z`
/// in mm, or `x`, `y`, `z` for one point): an (n, len(points), 3) array in metres.
#[pyfunction]
fn read_targets<'py>(
    py: Python<'py>,
    path: PathBuf,
    points: Vec<String>,
) -> PyResult<Bound<'py, PyAny>> {
    if points.is_empty() {
        return Err(field_error("points", "name at least one point"));
    }
    let goals = py
        .detach(|| bodyschema::body::targets::read_point_targets_mm(&path, &points))
        .map_err(|e| lib_error("path", e))?;
    let m: Vec<f64> = goals.iter().flatten().flatten().map(|v| v * 1e-3).collect();
    f64s(py, &m, &[goals.len(), points.len(), 3])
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
    m.add_function(wrap_pyfunction!(babble, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(robots, m)?)?;
    m.add_function(wrap_pyfunction!(read_targets, m)?)?;
    m.add("BodySchemaError", m.py().get_type::<BodySchemaError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
