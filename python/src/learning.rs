//! Learning from Python: `Schema` and `Dataset` files, `babble` and `train` (with progress
//! and Ctrl-C), and target files.

#[allow(unused_imports)]
use super::*;

/// A learnt body schema (the kinematic chain or the paper's MLP), as saved in safetensors.
#[pyclass(frozen, name = "Schema", module = "bodyschema")]
pub(super) struct PySchema {
    pub(super) schema: Schema,
}

#[pymethods]
impl PySchema {
    /// Reads a schema file.
    #[staticmethod]
    pub(super) fn load(py: Python<'_>, path: PathBuf) -> PyResult<PySchema> {
        let schema = py
            .detach(|| Schema::load(&path))
            .map_err(|e| lib_error("path", e))?;
        Ok(PySchema { schema })
    }
    /// Writes it (atomically: a crash leaves the old file or the new one).
    pub(super) fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.schema.save(&path))
            .map_err(|e| lib_error("path", e))
    }
    /// "chain", "mlp" or "hybrid".
    #[getter]
    pub(super) fn kind(&self) -> &'static str {
        self.schema.kind().name()
    }
    #[getter]
    pub(super) fn robot(&self) -> String {
        self.schema.meta.robot.clone()
    }
    #[getter]
    pub(super) fn chain(&self) -> String {
        self.schema.meta.chain.clone()
    }
    #[getter]
    pub(super) fn joint_names(&self) -> Vec<String> {
        self.schema.meta.joints.clone()
    }
    #[getter]
    pub(super) fn point_names(&self) -> Vec<String> {
        self.schema.points()
    }
    /// Numbers learnt.
    #[getter]
    pub(super) fn n_params(&self) -> usize {
        self.schema.n_params()
    }
    /// The training record (a dict): the data, the settings, the epochs, the score
    /// (`whole_range_rmse_mm`, against the description on fresh postures) and the command.
    #[getter]
    pub(super) fn training<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.schema.meta.training)
            .map_err(|e| field_error("training", e))?;
        py.import("json")?.call_method1("loads", (text,))
    }
    pub(super) fn __repr__(&self) -> String {
        format!("Schema({})", self.schema.summary())
    }
}

/// Joint values and point positions recorded from a body: babbled, or observed.
#[pyclass(frozen, name = "Dataset", module = "bodyschema")]
pub(super) struct PyDataset {
    pub(super) data: Dataset,
}

#[pymethods]
impl PyDataset {
    /// Reads a data set (CSV, with its JSON sidecar when there is one).
    #[staticmethod]
    pub(super) fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyDataset> {
        let data = py
            .detach(|| Dataset::read(&path))
            .map_err(|e| lib_error("path", e))?;
        Ok(PyDataset { data })
    }
    /// Writes the CSV and its sidecar, atomically.
    pub(super) fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.data.write(&path))
            .map_err(|e| lib_error("path", e))
    }
    pub(super) fn __len__(&self) -> usize {
        self.data.len()
    }
    /// (N, dof) joint values (rad, or m).
    #[getter]
    pub(super) fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        f64s(py, &self.data.q, &[self.data.len(), self.data.n_joints()])
    }
    /// (N, points, 3) positions (m).
    #[getter]
    pub(super) fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let p = self.data.meta.points.len();
        f64s(py, &self.data.x, &[self.data.len(), p, 3])
    }
    #[getter]
    pub(super) fn joint_names(&self) -> Vec<String> {
        self.data.meta.joints.clone()
    }
    #[getter]
    pub(super) fn point_names(&self) -> Vec<String> {
        self.data.meta.points.clone()
    }
    pub(super) fn __repr__(&self) -> String {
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
pub(super) fn babble(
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
pub(super) struct Progress {
    pub(super) callback: Option<Py<PyAny>>,
    pub(super) failure: Option<PyErr>,
}

impl Progress {
    pub(super) fn call(&mut self, info: &[(&str, f64)]) -> bool {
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
pub(super) fn train(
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
pub(super) fn read_targets<'py>(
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
