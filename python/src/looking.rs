//! Learning by looking from Python: `Looker` asks where to look, takes back what the encoders
//! read and the camera saw, and keeps the schema and how sure it is.

#[allow(unused_imports)]
use super::*;
use bodyschema::observe::active::LookParams;
use bodyschema::observe::feasible::{LookCheck, Pinhole, View};
use bodyschema::observe::looking::{Choice, Looker, LookingParams};
use bodyschema::schema::prior::Tolerance;
use bodyschema::schema::uncertainty::{Observability, PointError};
use bodyschema::world::mjcf::{CameraPlacement, camera_pose};
use std::sync::Mutex;

/// The predicted error of each point as dicts: `sigma_mm`, `p95_mm`, `unidentified`.
pub(super) fn point_errors<'py>(
    py: Python<'py>,
    errors: &[PointError],
) -> PyResult<Bound<'py, PyAny>> {
    let list = pyo3::types::PyList::empty(py);
    for e in errors {
        let d = PyDict::new(py);
        d.set_item("sigma_mm", e.sigma_mm)?;
        d.set_item("p95_mm", e.p95_mm)?;
        d.set_item("unidentified", e.unidentified)?;
        list.append(d)?;
    }
    Ok(list.into_any())
}

/// What the looks identify, as a dict: `numbers`, `rank`, `condition`, `unidentified` (each a
/// sentence naming the parts no look told apart).
pub(super) fn observability_dict<'py>(
    py: Python<'py>,
    o: &Observability,
) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    d.set_item("numbers", o.numbers)?;
    d.set_item("rank", o.rank)?;
    d.set_item("condition", o.condition)?;
    let names: Vec<String> = o.unidentified.iter().map(|u| u.to_string()).collect();
    d.set_item("unidentified", names)?;
    Ok(d.into_any())
}

/// Learning the body by looking, driven from outside: `next()` the postures to move to, then
/// `add(q, seen)` what the encoders read and where the camera saw the points (None when it did
/// not). The first looks are babbled, the rest chosen where the schema is least sure.
#[pyclass(name = "Looker", module = "bodyschema")]
pub(super) struct PyLooker {
    looker: Mutex<Looker>,
    points: usize,
}

impl PyLooker {
    fn with<T>(
        &self,
        f: impl FnOnce(&mut Looker) -> bodyschema::Result<T>,
        field: &str,
    ) -> PyResult<T> {
        let mut l = self
            .looker
            .lock()
            .map_err(|_| field_error(field, "the looker was poisoned by an earlier panic"))?;
        f(&mut l).map_err(|e| lib_error(field, e))
    }
}

/// The camera's view as the robot is told it, from a dict of `position` and `look_at` (m, the
/// base frame), `fovy_deg`, `width` and `height` (pixels), and optionally `marker_radius` (m,
/// default 0) and `margin_px` (default a twentieth of the smaller side).
fn view_of(d: &Bound<'_, PyDict>) -> PyResult<View> {
    let get = |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> { d.get_item(key) };
    for (k, _) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| field_error("camera", "its keys are field names"))?;
        if ![
            "position",
            "look_at",
            "fovy_deg",
            "width",
            "height",
            "marker_radius",
            "margin_px",
        ]
        .contains(&key.as_str())
        {
            return Err(field_error(
                &format!("camera.{key}"),
                "not a camera field; give position, look_at, fovy_deg, width, height, \
                 marker_radius or margin_px",
            ));
        }
    }
    fn need<'py, T: for<'a> FromPyObject<'a, 'py>>(
        v: Option<Bound<'py, PyAny>>,
        key: &str,
    ) -> PyResult<T> {
        let v = v.ok_or_else(|| field_error(&format!("camera.{key}"), "missing"))?;
        v.extract()
            .map_err(|_| field_error(&format!("camera.{key}"), "not the right kind of value"))
    }
    let placement = CameraPlacement {
        position: need(get("position")?, "position")?,
        look_at: need(get("look_at")?, "look_at")?,
        fovy_deg: need(get("fovy_deg")?, "fovy_deg")?,
        width: need(get("width")?, "width")?,
        height: need(get("height")?, "height")?,
    };
    let camera = camera_pose(&placement).map_err(|e| lib_error("camera", e))?;
    let marker_radius = match get("marker_radius")? {
        Some(v) => need(Some(v), "marker_radius")?,
        None => 0.0,
    };
    let pinhole = Pinhole {
        width: placement.width,
        height: placement.height,
        fovy: placement.fovy_deg.to_radians(),
    };
    let mut view = View::of_camera(camera, pinhole, marker_radius);
    if let Some(v) = get("margin_px")? {
        view.margin_px = need(Some(v), "margin_px")?;
    }
    Ok(view)
}

/// The description's tolerances (1σ) from a dict of `zero_offset_deg`, `zero_offset_mm`,
/// `origin_mm` and `origin_deg` (each optional, 0 by default), checked.
fn tolerance_of(d: &Bound<'_, PyDict>) -> PyResult<Tolerance> {
    let mut t = Tolerance {
        zero_offset_deg: 0.0,
        zero_offset_mm: 0.0,
        origin_mm: 0.0,
        origin_deg: 0.0,
    };
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| field_error("tolerance", "its keys are field names"))?;
        let slot = match key.as_str() {
            "zero_offset_deg" => &mut t.zero_offset_deg,
            "zero_offset_mm" => &mut t.zero_offset_mm,
            "origin_mm" => &mut t.origin_mm,
            "origin_deg" => &mut t.origin_deg,
            _ => {
                return Err(field_error(
                    &format!("tolerance.{key}"),
                    "not a tolerance; give zero_offset_deg, zero_offset_mm, origin_mm or \
                     origin_deg",
                ));
            }
        };
        *slot = v
            .extract()
            .map_err(|_| field_error(&format!("tolerance.{key}"), "not a number"))?;
    }
    t.validate().map_err(|e| lib_error("tolerance", e))?;
    Ok(t)
}

#[pymethods]
impl PyLooker {
    #[new]
    #[pyo3(signature = (body, *, initial=None, batch=Whole(Ok(5)), candidates=Whole(Ok(1000)),
                        active=true, seed=Whole(Ok(1)), focus_points=None, tolerance=None,
                        link_radius=None, camera=None),
           text_signature = "(body, *, initial=None, batch=5, candidates=1000, active=True, seed=1, focus_points=None, tolerance=None, link_radius=None, camera=None)")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        body: &PyBody,
        initial: Option<Whole>,
        batch: Whole,
        candidates: Whole,
        active: bool,
        seed: Whole,
        focus_points: Option<Vec<String>>,
        tolerance: Option<Bound<'_, PyDict>>,
        link_radius: Option<f64>,
        camera: Option<Bound<'_, PyDict>>,
    ) -> PyResult<PyLooker> {
        let chain = body.body.chain();
        let prior = tolerance.map(|t| tolerance_of(&t)).transpose()?;
        let check = LookCheck {
            view: camera.map(|c| view_of(&c)).transpose()?,
            link_radius,
        };
        check.validate().map_err(|e| {
            let field = if e.to_string().contains("link radius") {
                "link_radius"
            } else {
                "camera"
            };
            lib_error(field, e)
        })?;
        let focus_points = match focus_points {
            Some(_) if !active => {
                return Err(field_error(
                    "focus_points",
                    "random looks have no focus; give active=True",
                ));
            }
            None => Vec::new(),
            Some(names) if names.is_empty() => {
                return Err(field_error(
                    "focus_points",
                    "no point named; leave it out for every point",
                ));
            }
            Some(names) => names
                .iter()
                .map(|n| {
                    chain.point_names().position(|p| p == n).ok_or_else(|| {
                        field_error(
                            "focus_points",
                            format!(
                                "no point '{n}' on the body; it has {}",
                                chain.point_names().collect::<Vec<_>>().join(", ")
                            ),
                        )
                    })
                })
                .collect::<PyResult<Vec<usize>>>()?,
        };
        let initial = match initial {
            Some(w) => w.count("initial")?,
            None => LookingParams::default_initial(chain).map_err(|e| lib_error("body", e))?,
        };
        let seed = seed.get("seed")?;
        let choice = if active {
            Choice::Active(LookParams {
                candidates: candidates.count("candidates")?,
                seed,
                focus_points,
                ..LookParams::default()
            })
        } else {
            Choice::Random
        };
        let params = LookingParams {
            batch: batch.count("batch")?,
            prior,
            check,
            ..LookingParams::new(initial, choice, seed)
        };
        let looker = Looker::new(chain, params).map_err(|e| lib_error("body", e))?;
        Ok(PyLooker {
            looker: Mutex::new(looker),
            points: chain.n_points(),
        })
    }

    /// The next `count` postures to look from: (count, dof) rad.
    #[pyo3(signature = (count=Whole(Ok(1))), text_signature = "(count=1)")]
    pub(super) fn next<'py>(&self, py: Python<'py>, count: Whole) -> PyResult<Bound<'py, PyAny>> {
        let count = count.count("count")?;
        let q = py.detach(|| self.with(|l| l.next(count), "count"))?;
        let dof = q.first().map_or(0, Vec::len);
        let flat: Vec<f64> = q.into_iter().flatten().collect();
        f64s(py, &flat, &[count, dof])
    }

    /// One look: the encoders' readings `q` (dof,) rad and where the camera saw the points,
    /// (points, 3) m, or None when it did not see them; `covariance`, each seen point's
    /// covariance as the camera's detector states it, (points, 3, 3) m². While every kept look
    /// gives one, the fits weigh each sighting by its own.
    #[pyo3(signature = (q, seen=None, covariance=None))]
    pub(super) fn add(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        seen: Option<&Bound<'_, PyAny>>,
        covariance: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let (q, _) = f64_values(py, q, "q")?;
        let seen = match seen {
            Some(s) if !s.is_none() => {
                let (x, shape) = f64_values(py, s, "seen")?;
                if shape != [self.points, 3] && shape != [3 * self.points] {
                    return Err(field_error(
                        "seen",
                        format!("shape {shape:?}: give ({}, 3) positions in m", self.points),
                    ));
                }
                Some(x)
            }
            _ => None,
        };
        let covariance = match covariance {
            Some(c) if !c.is_none() => {
                let (v, shape) = f64_values(py, c, "covariance")?;
                if shape != [self.points, 3, 3] && shape != [9 * self.points] {
                    return Err(field_error(
                        "covariance",
                        format!(
                            "shape {shape:?}: give ({}, 3, 3) covariances in m²",
                            self.points
                        ),
                    ));
                }
                Some(v)
            }
            _ => None,
        };
        self.with(
            |l| l.add_with_noise(&q, seen.as_deref(), covariance.as_deref()),
            "q",
        )
    }

    /// Looks made, those the camera missed included.
    #[getter]
    pub(super) fn looks(&self) -> PyResult<usize> {
        self.with(|l| Ok(l.looks()), "looks")
    }

    /// The schema fitted to the looks so far, its posterior recorded (save it, or give it to
    /// `Body(schema=...)`).
    pub(super) fn schema(&self, py: Python<'_>) -> PyResult<PySchema> {
        let schema = py.detach(|| self.with(|l| l.schema_file(), "schema"))?;
        Ok(PySchema { schema })
    }

    /// The looks kept, as a data set.
    pub(super) fn dataset(&self) -> PyResult<PyDataset> {
        let data = self.with(|l| Ok(l.dataset()), "dataset")?;
        Ok(PyDataset { data })
    }

    /// The error the schema so far expects at posture `q` (dof,): one dict per point.
    pub(super) fn predicted_error<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, _) = f64_values(py, q, "q")?;
        let e = py.detach(|| self.with(|l| l.posterior()?.predicted_error(&q), "q"))?;
        point_errors(py, &e)
    }

    /// What the looks so far identify (a dict).
    pub(super) fn observability<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let o = py.detach(|| self.with(|l| Ok(l.posterior()?.observability().clone()), "looks"))?;
        observability_dict(py, &o)
    }

    /// Mean wall time to choose one look so far (ms).
    #[getter]
    pub(super) fn plan_ms_per_look(&self) -> PyResult<f64> {
        self.with(|l| Ok(l.plan_ms_per_look()), "looks")
    }
}
