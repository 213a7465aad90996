//! `bodyschema.Body`: the front door's body from keyword arguments (one `BodySpec`), and its
//! reaches' outcomes (`ReachResult`, `Imagined`) as arrays.

#[allow(unused_imports)]
use super::*;

pub(super) fn verdict_name(v: &Verdict) -> &'static str {
    match v {
        Verdict::Reached => "reached",
        Verdict::OutOfReach { .. } => "out_of_reach",
    }
}

/// The robot, as it knows itself (its description, or a learnt schema), with the exact
/// description beside it as the judge.
#[pyclass(frozen, name = "Body", module = "bodyschema")]
pub(super) struct PyBody {
    pub(super) body: Body,
    pub(super) knows: &'static str,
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
    pub(super) fn new(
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
        let mut spec = match (&robot, &urdf) {
            (Some(r), None) => BodySpec::builtin(r),
            (None, Some(u)) => {
                let base = base.ok_or_else(|| field_error("base", "a URDF body needs base="))?;
                let tip = tip.ok_or_else(|| field_error("tip", "a URDF body needs tip="))?;
                BodySpec::urdf(u, &base, &[&tip])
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
        spec.chain = chain;
        spec.points = points.unwrap_or_default();
        spec.restarts = restarts;
        spec.seed = seed;
        // A schema object is handed to the builder; everything else is the spec's.
        let mut loaded = None;
        spec.knows = match (exact, schema) {
            (Some(true), Some(_)) => {
                return Err(field_error("exact", "exact=True and schema= contradict"));
            }
            (_, Some(s)) => match s.cast::<PySchema>() {
                Ok(s) => {
                    loaded = Some(s.get().schema.clone());
                    Knows::Exact
                }
                Err(_) => Knows::SchemaFile(s.extract().map_err(|_| {
                    field_error("schema", "a schema file's path or a bodyschema.Schema")
                })?),
            },
            (Some(true), None) => Knows::Exact,
            (Some(false), None) => Knows::Shipped,
            // The shipped schema where one is learnt for this robot and chain, else exact.
            (None, None) => Knows::ShippedOrExact,
        };
        if let Some(lever) = pose_goals {
            if !(lever.is_finite() && lever > 0.0 && lever <= 10.0) {
                return Err(field_error(
                    "pose_goals",
                    format!("marker lever {} m must be in (0, 10]", shown(lever)),
                ));
            }
            spec.pose_goals_m = Some(lever);
        }
        let mut b = spec.builder();
        if let Some(s) = loaded {
            b = b.schema(s);
        }
        let body = b.build().map_err(|e| lib_error("robot", e))?;
        let knows = if body.schema().is_some() {
            "schema"
        } else {
            "exact"
        };
        Ok(PyBody { body, knows })
    }

    /// Joints driven, in order.
    #[getter]
    pub(super) fn dof(&self) -> usize {
        self.body.dof()
    }
    #[getter]
    pub(super) fn joint_names(&self) -> Vec<String> {
        self.body
            .joint_names()
            .into_iter()
            .map(String::from)
            .collect()
    }
    #[getter]
    pub(super) fn point_names(&self) -> Vec<String> {
        self.body
            .point_names()
            .into_iter()
            .map(String::from)
            .collect()
    }
    /// "exact" (the description) or "schema" (a learnt schema).
    #[getter]
    pub(super) fn knowledge(&self) -> &'static str {
        self.knows
    }
    /// (dof, 2): each joint's (min, max) in rad (m for a prismatic joint).
    #[getter]
    pub(super) fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let l = self.body.limits();
        let v: Vec<f64> = l.iter().flat_map(|&(lo, hi)| [lo, hi]).collect();
        f64s(py, &v, &[l.len(), 2])
    }
    /// (dof,): the posture reaches start from by default.
    #[getter]
    pub(super) fn start<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        f64s(py, self.body.start(), &[self.body.dof()])
    }
    /// (2, 3) min and max corners (m) of where the schema is trusted, or None.
    #[getter]
    pub(super) fn trusted_box<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.body
            .trusted_box_m()
            .map(|(lo, hi)| f64s(py, &[lo, hi].concat(), &[2, 3]))
            .transpose()
    }

    /// Postures drawn uniformly within the limits, (count, dof).
    #[pyo3(signature = (count, seed=Whole(Ok(1))), text_signature = "($self, count, seed=1)")]
    pub(super) fn random_postures<'py>(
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
    pub(super) fn fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        self.positions(py, q, false)
    }

    /// The error the body model expects of each point at posture `q` (dof,): one dict per point
    /// (`sigma_mm`, `p95_mm`, `unidentified`), or None when the schema records no posterior.
    pub(super) fn predicted_error<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let (q, _) = f64_values(py, q, "q")?;
        match self
            .body
            .predicted_error(&q)
            .map_err(|e| lib_error("q", e))?
        {
            Some(e) => Ok(Some(point_errors(py, &e)?)),
            None => Ok(None),
        }
    }

    /// What the schema's looks identify (a dict), or None without a posterior.
    pub(super) fn observability<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.body
            .observability()
            .map(|o| observability_dict(py, o))
            .transpose()
    }

    /// Every point's position by the description (the truth judging a schema).
    pub(super) fn true_fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        self.positions(py, q, true)
    }

    /// The body model's Jacobian: (N, dof) → (N, 3·points, dof), (dof,) → (3·points, dof);
    /// rows are x, y, z of each point (m), columns the joints (per rad).
    pub(super) fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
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
    pub(super) fn reach(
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
    /// Each ends polished until the hand is within `tolerance_m` of its position and
    /// `tolerance_rad` of its orientation (default 1e-5 m and 1e-5 rad).
    #[pyo3(signature = (positions, quaternions=None, *, axis=None, toward=None, tolerance_m=None,
                        tolerance_rad=None))]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn reach_pose(
        &self,
        py: Python<'_>,
        positions: &Bound<'_, PyAny>,
        quaternions: Option<&Bound<'_, PyAny>>,
        axis: Option<&str>,
        toward: Option<&Bound<'_, PyAny>>,
        tolerance_m: Option<f64>,
        tolerance_rad: Option<f64>,
    ) -> PyResult<ReachResult> {
        let tuning = pose_tuning(self.body.pose_tolerance(), tolerance_m, tolerance_rad)?;
        let goals = pose_goals_of(py, positions, quaternions, axis, toward)?;
        let out = py
            .detach(|| {
                self.body
                    .reach_pose_tuned(&goals, self.body.start(), &tuning)
            })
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

    /// Follows pose goals as a path on one branch (`Body::reach_pose_path`): positions (N, 3) m
    /// with quaternions or `axis`/`toward` as `reach_pose` takes them, from `start` (rad;
    /// default the body's start posture). Returns the result of the goals followed (the first
    /// M ≤ N), each step's largest joint motion (rad, M values; 0 for the first), and why the
    /// path broke (`None`: every goal followed).
    #[pyo3(signature = (positions, quaternions=None, *, axis=None, toward=None, start=None,
                        tolerance_m=None, tolerance_rad=None))]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn reach_pose_path(
        &self,
        py: Python<'_>,
        positions: &Bound<'_, PyAny>,
        quaternions: Option<&Bound<'_, PyAny>>,
        axis: Option<&str>,
        toward: Option<&Bound<'_, PyAny>>,
        start: Option<&Bound<'_, PyAny>>,
        tolerance_m: Option<f64>,
        tolerance_rad: Option<f64>,
    ) -> PyResult<(ReachResult, Vec<f64>, Option<String>)> {
        let tuning = pose_tuning(self.body.pose_tolerance(), tolerance_m, tolerance_rad)?;
        let goals = pose_goals_of(py, positions, quaternions, axis, toward)?;
        let start = self.start_of(py, start)?;
        let out = py
            .detach(|| self.body.reach_pose_path_tuned(&goals, &start, &tuning))
            .map_err(|e| lib_error("positions", e))?;
        let result = ReachResult::of(
            out.steps
                .iter()
                .map(|s| {
                    (
                        &s.reach.reach,
                        Some((
                            s.reach.orientation_error_rad,
                            s.reach.true_orientation_error_rad,
                        )),
                    )
                })
                .collect(),
            self.body.dof(),
        );
        let jumps = out.steps.iter().map(|s| s.jump_rad).collect();
        Ok((result, jumps, out.broken.map(|b| b.to_string())))
    }

    /// Imagines reaching `target` (3,) m without moving: the reach, its motion, and whether the
    /// target lies where the body model is trusted.
    #[pyo3(signature = (target, start=None, rate=100.0))]
    pub(super) fn imagine(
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

    pub(super) fn __repr__(&self) -> String {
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
    pub(super) fn positions<'py>(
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

    pub(super) fn start_of(
        &self,
        py: Python<'_>,
        start: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Vec<f64>> {
        match start {
            None => Ok(self.body.start().to_vec()),
            Some(s) => {
                let (v, _, single) = rows(py, s, self.body.dof(), "start")?;
                if !single {
                    return Err(field_error("start", "one posture, shape (dof,)"));
                }
                self.body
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
pub(super) struct ReachResult {
    pub(super) n: usize,
    pub(super) dof: usize,
    pub(super) q: Vec<f64>,
    pub(super) point: Vec<f64>,
    pub(super) true_point: Vec<f64>,
    pub(super) residual: Vec<f64>,
    pub(super) reached: Vec<bool>,
    pub(super) verdict: Vec<&'static str>,
    pub(super) restarts: Vec<u64>,
    pub(super) steps: Vec<u64>,
    /// Pose goals: the orientation errors by the body model and by the description (rad).
    pub(super) orientation: Option<(Vec<f64>, Vec<f64>)>,
    /// With a posterior: the expected error at each end, 1σ and 95 % (m), and whether the
    /// schema is unsure there.
    pub(super) sureness: Option<(Vec<f64>, Vec<f64>, Vec<bool>)>,
    pub(super) arrays: [PyOnceLock<Py<PyAny>>; 12],
}

impl ReachResult {
    pub(super) fn of(
        rs: Vec<(&bodyschema::body::Reach, Option<(f64, f64)>)>,
        dof: usize,
    ) -> ReachResult {
        let orientation = rs
            .iter()
            .map(|r| r.1)
            .collect::<Option<Vec<(f64, f64)>>>()
            .filter(|v| !v.is_empty())
            .map(|v| v.into_iter().unzip());
        let sureness = rs.iter().any(|r| r.0.sureness.is_some()).then(|| {
            let of = |f: fn(&bodyschema::body::Sureness) -> f64| -> Vec<f64> {
                rs.iter()
                    .map(|r| r.0.sureness.as_ref().map_or(f64::NAN, f))
                    .collect()
            };
            (
                of(|e| e.sigma_mm * 1e-3),
                of(|e| e.p95_mm * 1e-3),
                rs.iter().map(|r| r.0.unsure()).collect(),
            )
        });
        ReachResult {
            sureness,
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
    pub(super) fn cached<'py>(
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
    pub(super) fn q(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 0, || f64s(py, &self.q, &[self.n, self.dof]))
    }
    /// (N, 3) where the body model puts the reaching point (m).
    #[getter]
    pub(super) fn point(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 1, || f64s(py, &self.point, &[self.n, 3]))
    }
    /// (N, 3) where the description puts it (m).
    #[getter]
    pub(super) fn true_point(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 2, || f64s(py, &self.true_point, &[self.n, 3]))
    }
    /// (N,) the body model's distance from the goal at the end (m).
    #[getter]
    pub(super) fn residual(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 3, || f64s(py, &self.residual, &[self.n]))
    }
    /// (N,) whether the goal was reached (in the body model).
    #[getter]
    pub(super) fn reached(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 4, || bools(py, &self.reached))
    }
    /// "reached" or "out_of_reach" per target.
    #[getter]
    pub(super) fn verdict(&self) -> Vec<&'static str> {
        self.verdict.clone()
    }
    /// (N,) imagined restarts each took.
    #[getter]
    pub(super) fn restarts(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 5, || u64s(py, &self.restarts))
    }
    /// (N,) relaxation steps of the kept relaxation.
    #[getter]
    pub(super) fn steps(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.cached(py, 6, || u64s(py, &self.steps))
    }
    /// Pose goals only: (N,) orientation error by the body model (rad).
    #[getter]
    pub(super) fn orientation_error(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.orientation
            .as_ref()
            .map(|(b, _)| self.cached(py, 7, || f64s(py, b, &[self.n])))
            .transpose()
    }
    /// Pose goals only: (N,) orientation error by the description (rad).
    #[getter]
    pub(super) fn true_orientation_error(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.orientation
            .as_ref()
            .map(|(_, t)| self.cached(py, 8, || f64s(py, t, &[self.n])))
            .transpose()
    }
    /// With a posterior: (N,) the error the schema expects of the reaching point at each end,
    /// 1σ (m); `None` without one (an MLP, the exact body).
    #[getter]
    pub(super) fn expected_error(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.sureness
            .as_ref()
            .map(|(s, _, _)| self.cached(py, 9, || f64s(py, s, &[self.n])))
            .transpose()
    }
    /// With a posterior: (N,) the 95 % radius of that error (m).
    #[getter]
    pub(super) fn expected_error_95(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.sureness
            .as_ref()
            .map(|(_, p, _)| self.cached(py, 10, || f64s(py, p, &[self.n])))
            .transpose()
    }
    /// With a posterior: (N,) whether the schema is unsure at each end, its 95 % radius beyond
    /// the reach tolerance (or moving with numbers no look identified). An unsure goal that was
    /// reached is still reached in the body model.
    #[getter]
    pub(super) fn unsure(&self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        self.sureness
            .as_ref()
            .map(|(_, _, u)| self.cached(py, 11, || bools(py, u)))
            .transpose()
    }
    pub(super) fn __len__(&self) -> usize {
        self.n
    }
    pub(super) fn __repr__(&self) -> String {
        let reached = self.reached.iter().filter(|r| **r).count();
        format!("ReachResult({} targets, {reached} reached)", self.n)
    }
}

/// An imagined reach: its outcome, the motion, and whether the body model is trusted there.
#[pyclass(frozen, name = "Imagined", module = "bodyschema")]
pub(super) struct Imagined {
    /// The reach's outcome (one row).
    #[pyo3(get)]
    pub(super) result: Py<ReachResult>,
    /// (T,) sample times (s).
    #[pyo3(get)]
    pub(super) t: Py<PyAny>,
    /// (T, dof) postures.
    #[pyo3(get)]
    pub(super) q: Py<PyAny>,
    /// (T, points, 3) every point's position by the body model (m).
    #[pyo3(get)]
    pub(super) points: Py<PyAny>,
    /// The target lies where the body model is trusted.
    #[pyo3(get)]
    pub(super) trusted: bool,
    /// Reached, and trusted: a plan to act on.
    #[pyo3(get)]
    pub(super) feasible: bool,
}

#[pymethods]
impl Imagined {
    pub(super) fn __repr__(&self) -> String {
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

/// A call tuned to the pose tolerance asked (the body's where not), each keyword refused on its
/// own.
fn pose_tuning(
    body: PoseTolerance,
    position_m: Option<f64>,
    orientation_rad: Option<f64>,
) -> PyResult<Tuning> {
    let t = PoseTolerance {
        position_m: position_m.unwrap_or(body.position_m),
        orientation_rad: orientation_rad.unwrap_or(body.orientation_rad),
    };
    let position = PoseTolerance {
        orientation_rad: body.orientation_rad,
        ..t
    };
    position
        .validate()
        .map_err(|e| field_error("tolerance_m", e))?;
    let orientation = PoseTolerance {
        position_m: body.position_m,
        ..t
    };
    orientation
        .validate()
        .map_err(|e| field_error("tolerance_rad", e))?;
    Ok(Tuning {
        pose_tolerance: Some(t),
        ..Tuning::default()
    })
}

/// Pose goals from positions (N, 3) m and either quaternions (N, 4) w, x, y, z, or one hand
/// `axis` pointing `toward` (N, 3) or (3,); errors name the argument at fault.
fn pose_goals_of(
    py: Python<'_>,
    positions: &Bound<'_, PyAny>,
    quaternions: Option<&Bound<'_, PyAny>>,
    axis: Option<&str>,
    toward: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<PoseGoal>> {
    let (p, n, _) = rows(py, positions, 3, "positions")?;
    let orientations: Vec<Orientation> = match (quaternions, axis, toward) {
        (Some(q), None, None) => {
            let (q, stride) = rows_per_goal(py, q, 4, "quaternions", n)?;
            (0..n)
                .map(|i| {
                    let o = stride * i;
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
            let (d, stride) = rows_per_goal(py, toward, 3, "toward", n)?;
            (0..n)
                .map(|i| {
                    let o = stride * i;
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
    Ok(points3(&p)
        .into_iter()
        .zip(orientations)
        .map(|(position_m, orientation)| PoseGoal {
            position_m,
            orientation,
        })
        .collect())
}

/// Rows of `width` for `n` goals: one per goal, or one (`width`,) row for all; the values and
/// the stride from one goal's row to the next (0 for the one row).
fn rows_per_goal(
    py: Python<'_>,
    a: &Bound<'_, PyAny>,
    width: usize,
    name: &str,
    n: usize,
) -> PyResult<(Vec<f64>, usize)> {
    let (v, rows_given, single) = rows(py, a, width, name)?;
    if !single && rows_given != n {
        return Err(field_error(
            name,
            format!("{rows_given} rows for {n} positions"),
        ));
    }
    Ok((v, if single { 0 } else { width }))
}
