//! Following the body online (SPEC §10): an extended Kalman filter on a kinematic-chain schema's
//! numbers, one observation (a posture and a seen point) at a time.
//!
//! - Forgetting (the covariance grown by 1/λ each step, its trace capped) lets it track a slow
//!   drift.
//! - An observation whose innovation lies beyond `gate_sigmas` of what the filter expects is
//!   rejected, so one wild detection cannot throw it off.
//! - When `change_after` observations in a row are rejected, or the accepted ones stay surprising
//!   (their running mean squared innovation beyond `drift_sigmas`², or its CUSUM beyond
//!   `cusum_alarm`), the body has changed. It is weighed from the last quiet moment (the CUSUM
//!   at zero): the filter goes back to where it stood then and the observations since are
//!   replayed, so what was seen while the evidence grew is not lost. A
//!   grasped tool, a bent link and a slipped encoder all move the part of the body beyond one
//!   joint rigidly, so the filter weighs one hypothesis per joint (that part moved by an unknown
//!   rigid motion: six numbers) and one for the tool (the effector points shifted: three), each
//!   a small filter of its own. The likeliest is kept once it leads the next by
//!   `select_margin` (or after `select_after` observations); its filter learns alone until
//!   `settle_after`, then the full filter goes on from it. What lies before that joint is not
//!   touched, so nothing is lost elsewhere in the workspace.
//! - With `small_changes` (opt-in) each joint also has two narrower hypotheses: the part
//!   beyond it turned about the joint (a link bent at its root: three numbers) and its encoder
//!   slipped (one), learnt from fewer looks than a rigid motion's six. Those and the tool are
//!   also tested for as they build up: the generalised likelihood ratio of the accepted
//!   innovations in each change's own numbers, from the onset that explains most. It weighs
//!   the looks' information in those numbers, so how widely they spread counts, not only how
//!   many there are; past `glr_alarm` the change is weighed from that onset.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::chain::{ChainSchema, ChainSchemaWorkspace, UnitKind};
use crate::error::{Error, Result};

/// Settings of the online adaptation.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct AdaptParams {
    /// Noise per axis of the seen positions (mm).
    pub noise_mm: f64,
    /// Prior spread of every learnt number when no fit information is given (mm for points).
    pub prior_mm: f64,
    /// Forgetting factor λ in (0.5, 1]: the covariance is divided by it at every step.
    pub forgetting: f64,
    /// Innovations beyond this many standard deviations (per axis) are rejected.
    pub gate_sigmas: f64,
    /// Rejections in a row that mean the body changed.
    pub change_after: usize,
    /// A running mean squared innovation (in standard deviations, over about 10 observations)
    /// beyond this squared also means a change.
    pub drift_sigmas: f64,
    /// Small changes: a CUSUM of the squared innovations (in σ², per axis) less 1 +
    /// `cusum_allowance`, alarmed beyond `cusum_alarm`.
    pub cusum_allowance: f64,
    /// CUSUM level (σ², per axis) beyond which a small change is alarmed (default 12).
    pub cusum_alarm: f64,
    /// Prior spread of a change's shift (mm) and turn (deg).
    pub change_mm: f64,
    /// Prior spread of a change's turn (deg; default 10).
    pub change_deg: f64,
    /// Observations weighed at most before the likeliest change is kept.
    pub select_after: usize,
    /// The likeliest change is kept sooner, once its score (−2 ln likelihood) leads the next by
    /// this much (after at least 10 observations).
    pub select_margin: f64,
    /// Observations after a change (from its detection) that the kept change's own small
    /// filter learns alone, before the full filter takes over.
    pub settle_after: usize,
    /// Observations kept since the last quiet moment, replayed when a change is detected (the
    /// oldest are dropped beyond this).
    pub recall: usize,
    /// Also weigh a link turned at its root and a slipped encoder (fewer numbers than a rigid
    /// motion, so learnt from fewer looks), and test for them as they build up (`glr_alarm`).
    /// Off (the default, until a bend's turn about a point the schema cannot place is weighed
    /// right): rigid motions and the tool only, found by the CUSUM and the gate.
    pub small_changes: bool,
    /// A small change (a turn, a slip, a tool) is alarmed once its generalised likelihood ratio
    /// over the recalled observations, less its numbers, passes this (σ², from the onset that
    /// explains most).
    pub glr_alarm: f64,
}

impl Default for AdaptParams {
    fn default() -> Self {
        AdaptParams {
            noise_mm: 2.0,
            prior_mm: 1.0,
            forgetting: 0.998,
            gate_sigmas: 6.0,
            change_after: 3,
            drift_sigmas: 1.6,
            cusum_allowance: 0.25,
            cusum_alarm: 12.0,
            change_mm: 200.0,
            change_deg: 10.0,
            select_after: 100,
            select_margin: 40.0,
            settle_after: 100,
            recall: 64,
            small_changes: false,
            glr_alarm: 30.0,
        }
    }
}

impl AdaptParams {
    /// Check every setting lies in its range and the observation counts agree: `change_after` ≤
    /// `recall` < `settle_after` and `select_after` ≤ `settle_after`.
    pub fn validate(&self) -> Result<()> {
        let check = |name: &str, v: f64, ok: bool| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Error::Invalid(format!(
                    "adaptation {name} = {v} is out of range"
                )))
            }
        };
        check("noise_mm", self.noise_mm, self.noise_mm > 0.0)?;
        check("prior_mm", self.prior_mm, self.prior_mm > 0.0)?;
        check(
            "forgetting",
            self.forgetting,
            self.forgetting > 0.5 && self.forgetting <= 1.0,
        )?;
        check("gate_sigmas", self.gate_sigmas, self.gate_sigmas > 0.0)?;
        check("drift_sigmas", self.drift_sigmas, self.drift_sigmas > 1.0)?;
        check(
            "cusum_allowance",
            self.cusum_allowance,
            self.cusum_allowance > 0.0,
        )?;
        check("cusum_alarm", self.cusum_alarm, self.cusum_alarm > 0.0)?;
        check("change_mm", self.change_mm, self.change_mm > 0.0)?;
        check("change_deg", self.change_deg, self.change_deg > 0.0)?;
        check("glr_alarm", self.glr_alarm, self.glr_alarm > 0.0)?;
        check(
            "select_margin",
            self.select_margin,
            self.select_margin >= 0.0,
        )?;
        if self.recall < self.change_after || self.recall >= self.settle_after {
            return Err(Error::Invalid(format!(
                "adaptation recall = {} must lie in [change_after = {}, settle_after = {})",
                self.recall, self.change_after, self.settle_after
            )));
        }
        if self.settle_after < self.select_after {
            return Err(Error::Invalid(format!(
                "adaptation settle_after = {} is before select_after = {}",
                self.settle_after, self.select_after
            )));
        }
        for (name, v) in [
            ("change_after", self.change_after),
            ("select_after", self.select_after),
        ] {
            if v == 0 {
                return Err(Error::Invalid(format!(
                    "adaptation {name} = 0: give at least 1"
                )));
            }
        }
        Ok(())
    }
}

/// Which part of the body a change moved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangedPart {
    /// Everything beyond chain joint `k` (0-based): its units and the points they carry.
    Beyond(usize),
    /// The effector points only (a tool or grasp).
    Tool,
    /// Everything beyond chain joint `k` turned about a point of that joint's axis (a link bent
    /// at its root): three numbers of turn and two of shift across the axis, for the schema's
    /// point on the axis need not be the one it turns about (a position-only schema cannot tell
    /// where along its axis a joint sits).
    Turned(usize),
    /// Chain joint `k`'s encoder slipped: everything beyond it turned about its own axis; one
    /// number.
    Slipped(usize),
}

impl ChangedPart {
    /// The numbers of its motion: a rigid motion six, a turn five, a tool's shift three, a slip
    /// one.
    fn width(self) -> usize {
        match self {
            ChangedPart::Beyond(_) => 6,
            ChangedPart::Turned(_) => 5,
            ChangedPart::Tool => 3,
            ChangedPart::Slipped(_) => 1,
        }
    }

    /// The first joint unit it moves (the tool: none, only the points).
    fn first_moved(self, dof: usize) -> usize {
        match self {
            ChangedPart::Beyond(k) | ChangedPart::Turned(k) | ChangedPart::Slipped(k) => k + 1,
            ChangedPart::Tool => dof,
        }
    }

    /// The joint whose far side it moves; `None` for the tool. Hypotheses at one joint nest
    /// (a slip is a turn is a rigid motion) and are told apart only by their numbers.
    fn joint(self) -> Option<usize> {
        match self {
            ChangedPart::Beyond(k) | ChangedPart::Turned(k) | ChangedPart::Slipped(k) => Some(k),
            ChangedPart::Tool => None,
        }
    }
}

impl std::fmt::Display for ChangedPart {
    /// `beyond_joint_K`, `tool`, `turned_at_joint_K` or `slip_of_joint_K`, as the
    /// `adapt --errors` CSV writes it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ChangedPart::Beyond(k) => write!(f, "beyond_joint_{k}"),
            ChangedPart::Tool => f.write_str("tool"),
            ChangedPart::Turned(k) => write!(f, "turned_at_joint_{k}"),
            ChangedPart::Slipped(k) => write!(f, "slip_of_joint_{k}"),
        }
    }
}

/// What one observation did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptStep {
    /// The prediction's distance from the seen point before the update (mm).
    pub innovation_mm: f64,
    /// The innovation in standard deviations (per axis) of what the filter expected.
    pub sigmas: f64,
    /// Whether the observation passed the gate and updated the filter (while a change is weighed:
    /// whether some hypothesis took it).
    pub accepted: bool,
    /// A change was detected at this observation.
    pub change: bool,
    /// The change kept after weighing (at the observation that decided it).
    pub kept: Option<ChangedPart>,
}

/// One hypothesis of what changed: its schema and a small filter on the rigid motion.
#[derive(Debug, Clone)]
struct Hypothesis {
    part: ChangedPart,
    schema: ChainSchema,
    cov: DMatrix<f64>,
    /// Sum of squared Mahalanobis innovations and log-determinants (lower is likelier).
    score: f64,
}

/// An extended Kalman filter on a chain schema.
#[derive(Debug, Clone)]
pub struct ChainAdapter {
    schema: ChainSchema,
    params: AdaptParams,
    cov: DMatrix<f64>,
    /// The covariance a kept change restarts from.
    settled: DMatrix<f64>,
    trace_cap: f64,
    rejected_in_a_row: usize,
    /// Running mean of the accepted observations' squared innovations (in σ², per axis) over
    /// about 10 observations, and their CUSUM.
    surprise: f64,
    cusum: f64,
    ws: ChainSchemaWorkspace,
    x: Vec<f64>,
    rows: Vec<f64>,
    /// The filter at the last quiet moment, and the observations since (flat joints and points).
    anchor_params: Vec<f64>,
    anchor_cov: DMatrix<f64>,
    since_q: Vec<f64>,
    since_x: Vec<f64>,
    /// Each remembered observation's noise: a 3 × 3 covariance per point (m², row-major).
    since_noise: Vec<f64>,
    weighing: Vec<Hypothesis>,
    weighed: usize,
    /// The small changes tested for as they build up, and the accepted observations since the
    /// last change with what each tells of them.
    small: Vec<ChangedPart>,
    evidence: std::collections::VecDeque<Evidence>,
}

/// One accepted observation kept for the generalised likelihood ratio: the readings and what
/// was seen, and per small change the information (HGᵀS⁻¹HG) and score (HGᵀS⁻¹ν) of its
/// innovation in that change's numbers.
#[derive(Debug, Clone)]
struct Evidence {
    q: Vec<f64>,
    seen: Vec<f64>,
    noise: Vec<f64>,
    information: Vec<DMatrix<f64>>,
    score: Vec<DVector<f64>>,
}

impl ChainAdapter {
    /// A filter on `schema` with an isotropic prior of `params.prior_mm`.
    pub fn new(schema: ChainSchema, params: AdaptParams) -> Result<ChainAdapter> {
        let np = schema.n_params();
        let prior = (params.prior_mm * 1e-3).powi(2);
        ChainAdapter::with_covariance(schema, params, DMatrix::identity(np, np) * prior)
    }

    /// A filter on a schema fitted to observations: its prior is the fit's posterior,
    /// σ²(JᵀJ + (σ/prior)² I)⁻¹ with J the fit's Jacobian over `q`, `x`.
    pub fn after_fit(
        schema: ChainSchema,
        params: AdaptParams,
        q: &[f64],
        x: &[f64],
    ) -> Result<ChainAdapter> {
        ChainAdapter::after_fit_seen(schema, params, super::chain_fit::Observations::new(q, x))
    }

    /// [`ChainAdapter::after_fit`] for a fit whose sightings were weighed (`obs.weights`): its
    /// information JᵀWJ, with `params.noise_mm` the noise of a sighting of their mean variance.
    pub fn after_fit_seen(
        schema: ChainSchema,
        params: AdaptParams,
        obs: super::chain_fit::Observations,
    ) -> Result<ChainAdapter> {
        params.validate()?;
        let info = super::chain_fit::information(&schema, obs)?;
        let sigma = params.noise_mm * 1e-3;
        let ridge = (params.noise_mm / params.prior_mm).powi(2);
        let mut a = info;
        for i in 0..a.nrows() {
            a[(i, i)] += ridge;
        }
        let cov = a.try_inverse().ok_or_else(|| {
            Error::Invalid("adaptation: the fit's information is singular".into())
        })? * (sigma * sigma);
        ChainAdapter::with_covariance(schema, params, cov)
    }

    fn with_covariance(
        schema: ChainSchema,
        params: AdaptParams,
        cov: DMatrix<f64>,
    ) -> Result<ChainAdapter> {
        params.validate()?;
        schema.validate()?;
        let np = schema.n_params();
        let m = schema.n_outputs();
        let n = schema.dof();
        Ok(ChainAdapter {
            anchor_params: schema.params(),
            anchor_cov: cov.clone(),
            since_q: Vec::with_capacity(params.recall * n),
            since_x: Vec::with_capacity(params.recall * m),
            since_noise: Vec::with_capacity(params.recall * 3 * m),
            ws: schema.workspace(),
            x: vec![0.0; m],
            rows: vec![0.0; m * np],
            settled: cov.clone(),
            trace_cap: 4.0 * cov.trace(),
            rejected_in_a_row: 0,
            surprise: 1.0,
            cusum: 0.0,
            weighing: Vec::new(),
            weighed: 0,
            small: if params.small_changes {
                small_parts(&schema)
            } else {
                Vec::new()
            },
            evidence: std::collections::VecDeque::with_capacity(params.recall),
            cov,
            schema,
            params,
        })
    }

    /// Whether the next observation could be taken as a change of the body: false only when
    /// no branch of [`ChainAdapter::observe`] can declare one (nothing is being weighed, no small
    /// change is tested for, the run of rejections is short, and one more capped surprise
    /// cannot lift the running mean or the CUSUM past its alarm). A caller that must be able to
    /// undo a change keeps a copy only then.
    pub fn may_change(&self) -> bool {
        let p = &self.params;
        let s2_max = 9.0;
        !self.weighing.is_empty()
            || p.small_changes
            || self.rejected_in_a_row + 1 >= p.change_after
            || 0.9 * self.surprise + 0.1 * s2_max > p.drift_sigmas.powi(2)
            || self.cusum + s2_max - 1.0 - p.cusum_allowance > p.cusum_alarm
    }

    /// The schema as it now stands (while a change is weighed, the likeliest so far).
    pub fn schema(&self) -> &ChainSchema {
        self.weighing
            .iter()
            .min_by(|a, b| a.score.total_cmp(&b.score))
            .map_or(&self.schema, |h| &h.schema)
    }

    /// How much a look from each posture of `candidates` would tell the follower now (larger
    /// tells more). While a change is weighed: how much the look would take off the expected
    /// squared error (m²) of the `focus_points` (every point when empty) over the postures of
    /// `range`, through each likely hypothesis's numbers and by telling apart those that
    /// predict the range differently. Otherwise (nats): how much it would narrow the schema's
    /// numbers and those of a small change anywhere, so that a change shows soonest.
    pub fn look_values(
        &self,
        candidates: &[Vec<f64>],
        range: &[Vec<f64>],
        focus_points: &[usize],
    ) -> Result<Vec<f64>> {
        self.check_postures(candidates)?;
        let focus_rows = self.focus_rows(range, focus_points)?;
        let r = (self.params.noise_mm * 1e-3).powi(2);
        Ok(if self.weighing.is_empty() {
            self.quiet_values(candidates, r)
        } else {
            self.weighing_values(candidates, range, &focus_rows, r)
        })
    }

    /// Check each posture has the schema's joints, all finite.
    fn check_postures(&self, postures: &[Vec<f64>]) -> Result<()> {
        let n = self.schema.dof();
        match postures
            .iter()
            .find(|q| q.len() != n || q.iter().any(|v| !v.is_finite()))
        {
            Some(q) => Err(Error::Invalid(format!(
                "a posture takes {n} finite joint values, got {q:?}"
            ))),
            None => Ok(()),
        }
    }

    /// The rows of `focus_points` (none: every row) once `range` and the points are checked.
    fn focus_rows(&self, range: &[Vec<f64>], focus_points: &[usize]) -> Result<Vec<usize>> {
        self.check_postures(range)?;
        if range.is_empty() {
            return Err(Error::Invalid(
                "looks: give at least one posture of the range to judge the error over".into(),
            ));
        }
        let points = self.schema.n_outputs() / 3;
        if let Some(k) = focus_points.iter().find(|&&k| k >= points) {
            return Err(Error::Invalid(format!(
                "looks: focus point {k} of a schema of {points} points"
            )));
        }
        Ok(focus_points
            .iter()
            .flat_map(|&k| 3 * k..3 * k + 3)
            .collect())
    }

    /// [`ChainAdapter::look_values`] while no change is weighed.
    fn quiet_values(&self, candidates: &[Vec<f64>], r: f64) -> Vec<f64> {
        let np = self.schema.n_params();
        // A small change of each kind anywhere: its spread in the schema's numbers, averaged.
        let (turn, shift) = (2f64.to_radians().powi(2), (2e-3f64).powi(2));
        let mut change = DMatrix::zeros(np, np);
        let mut count = 0.0;
        for (k, u) in self.schema.joints.iter().enumerate() {
            if u.kind != UnitKind::Revolute {
                continue;
            }
            let part = ChangedPart::Turned(k);
            let g = motion_basis(&self.schema, part, &centre_of(&self.schema, part));
            let p = DMatrix::from_diagonal(&DVector::from_vec(prior_spread(part, turn, shift)));
            change += &g * p * g.transpose();
            count += 1.0;
        }
        let g = motion_basis(&self.schema, ChangedPart::Tool, &Vector3::zeros());
        change += &g * g.transpose() * shift;
        let spread = &self.cov + change / (count + 1.0);
        candidates
            .par_iter()
            .map(|q| {
                let h = self.jacobian_at(q);
                log_det_over(&h * &spread * h.transpose(), r)
            })
            .collect()
    }

    /// The likely hypotheses while a change is weighed (within e⁻¹⁰ of the likeliest, at most
    /// eight), their weights (their likelihoods, summing to 1) and each one's map from its
    /// numbers to the schema's.
    fn live(&self) -> (Vec<&Hypothesis>, Vec<f64>, Vec<DMatrix<f64>>) {
        let mut live: Vec<&Hypothesis> = self.weighing.iter().collect();
        live.sort_by(|a, b| a.score.total_cmp(&b.score));
        let best = live.first().map_or(0.0, |h| h.score);
        live.retain(|h| h.score - best < 20.0);
        live.truncate(8);
        let mut w: Vec<f64> = live
            .iter()
            .map(|h| (-(h.score - best) / 2.0).exp())
            .collect();
        let total: f64 = w.iter().sum();
        w.iter_mut().for_each(|v| *v /= total);
        let bases = live
            .iter()
            .map(|h| motion_basis(&h.schema, h.part, &centre_of(&h.schema, h.part)))
            .collect();
        (live, w, bases)
    }

    /// Each live hypothesis's prediction at `q` and its Jacobian in the hypothesis's numbers.
    fn predict_live(
        &self,
        live: &[&Hypothesis],
        bases: &[DMatrix<f64>],
        q: &[f64],
    ) -> Vec<(DVector<f64>, DMatrix<f64>)> {
        let (m, np) = (self.schema.n_outputs(), self.schema.n_params());
        let mut ws = self.schema.workspace();
        let (mut x, mut rows) = (vec![0.0; m], vec![0.0; m * np]);
        live.iter()
            .zip(bases)
            .map(|(h, g)| {
                h.schema.param_jacobian(&mut ws, q, &mut x, &mut rows);
                (
                    DVector::from_column_slice(&x),
                    DMatrix::from_row_slice(m, np, &rows) * g,
                )
            })
            .collect()
    }

    /// Over `range`: each live hypothesis's weight on its numbers (the mean over the range of
    /// the focus rows' JᵀJ), and each pair's mean squared disagreement at the focus points.
    fn over_range(
        &self,
        live: &[&Hypothesis],
        bases: &[DMatrix<f64>],
        range: &[Vec<f64>],
        focus_rows: &[usize],
    ) -> (Vec<DMatrix<f64>>, DMatrix<f64>) {
        let k = live.len();
        let rows = |v: &DMatrix<f64>| {
            if focus_rows.is_empty() {
                v.clone()
            } else {
                v.select_rows(focus_rows)
            }
        };
        let at: Vec<Vec<(DVector<f64>, DMatrix<f64>)>> = range
            .par_iter()
            .map(|q| self.predict_live(live, bases, q))
            .collect();
        let mut weight: Vec<DMatrix<f64>> = live
            .iter()
            .map(|h| DMatrix::zeros(h.cov.nrows(), h.cov.nrows()))
            .collect();
        let mut apart = DMatrix::<f64>::zeros(k, k);
        for here in &at {
            for (a, (mu_a, hg_a)) in here.iter().enumerate() {
                let jf = rows(hg_a);
                weight[a] += jf.transpose() * jf;
                for (b, (mu_b, _)) in here.iter().enumerate().skip(a + 1) {
                    let d = DMatrix::from_column_slice(mu_a.len(), 1, (mu_a - mu_b).as_slice());
                    apart[(a, b)] += rows(&d).norm_squared();
                }
            }
        }
        let count = range.len().max(1) as f64;
        weight.iter_mut().for_each(|v| *v /= count);
        (weight, apart / count)
    }

    /// The error the follower expects of the `focus_points` (every point when empty) over the
    /// postures of `range` (mm, RMS over the postures and points): from the spread of the
    /// schema's numbers, and while a change is weighed, of each likely hypothesis's numbers and
    /// of their disagreement, each weighed by its likelihood. It does not count what the
    /// schema got wrong before the follower started (the fit's own error is in its prior).
    pub fn expected_error_mm(&self, range: &[Vec<f64>], focus_points: &[usize]) -> Result<f64> {
        let focus_rows = self.focus_rows(range, focus_points)?;
        let points = if focus_points.is_empty() {
            self.schema.n_outputs() / 3
        } else {
            focus_points.len()
        };
        let mean_square = if self.weighing.is_empty() {
            let weight = self.quiet_weight(range, &focus_rows);
            (weight * &self.cov).trace()
        } else {
            let (live, w, bases) = self.live();
            let (weight, apart) = self.over_range(&live, &bases, range, &focus_rows);
            let mut e = 0.0;
            for (a, h) in live.iter().enumerate() {
                e += w[a] * (&weight[a] * &h.cov).trace();
                for b in a + 1..live.len() {
                    e += w[a] * w[b] * apart[(a, b)];
                }
            }
            e
        };
        Ok((mean_square.max(0.0) / points as f64).sqrt() * 1e3)
    }

    /// The schema's Jacobian in its numbers at `q` (outputs × numbers).
    fn jacobian_at(&self, q: &[f64]) -> DMatrix<f64> {
        let (m, np) = (self.schema.n_outputs(), self.schema.n_params());
        let mut ws = self.schema.workspace();
        let (mut x, mut rows) = (vec![0.0; m], vec![0.0; m * np]);
        self.schema.param_jacobian(&mut ws, q, &mut x, &mut rows);
        DMatrix::from_row_slice(m, np, &rows)
    }

    /// The mean over `range` of the focus rows' JᵀJ in the schema's numbers.
    fn quiet_weight(&self, range: &[Vec<f64>], focus_rows: &[usize]) -> DMatrix<f64> {
        let np = self.schema.n_params();
        range
            .par_iter()
            .map(|q| {
                let h = self.jacobian_at(q);
                let jf = if focus_rows.is_empty() {
                    h
                } else {
                    h.select_rows(focus_rows)
                };
                jf.transpose() * jf
            })
            .reduce(|| DMatrix::zeros(np, np), |a, b| a + b)
            / range.len().max(1) as f64
    }

    /// [`ChainAdapter::look_values`] while a change is weighed: what a look takes off
    /// [`ChainAdapter::expected_error_mm`]'s mean square (m², summed over the focus points).
    /// Each likely hypothesis's share is exact for its linearised filter (I-optimal in its
    /// numbers); a pair's disagreement counts in so far as the look tells the two apart (the
    /// Bhattacharyya bound e^(−D/8) of their separation D at the look), so hypotheses that
    /// predict the range alike (nested ones at one joint) are not worth telling apart.
    fn weighing_values(
        &self,
        candidates: &[Vec<f64>],
        range: &[Vec<f64>],
        focus_rows: &[usize],
        r: f64,
    ) -> Vec<f64> {
        let (live, w, bases) = self.live();
        let (weight, apart) = self.over_range(&live, &bases, range, focus_rows);
        let m = self.schema.n_outputs();
        candidates
            .par_iter()
            .map(|q| {
                let at = self.predict_live(&live, &bases, q);
                let mut value = 0.0;
                for (a, ((mu_a, hg_a), h)) in at.iter().zip(&live).enumerate() {
                    let hc = hg_a * &h.cov;
                    let mut s = &hc * hg_a.transpose();
                    for i in 0..m {
                        s[(i, i)] += r;
                    }
                    let Some(chol) = s.clone().cholesky() else {
                        continue;
                    };
                    // trace(W C Hᵀ S⁻¹ H C): what the look takes off trace(W C).
                    let taken = hc.transpose() * chol.solve(&hc);
                    value += w[a] * (&weight[a] * taken).trace();
                    for (b, ((mu_b, hg_b), hb)) in at.iter().zip(&live).enumerate().skip(a + 1) {
                        let mut sab = &s + hg_b * &hb.cov * hg_b.transpose();
                        for i in 0..m {
                            sab[(i, i)] += r;
                        }
                        let d = mu_a - mu_b;
                        if let Some(chol) = sab.cholesky() {
                            let sep = d.dot(&chol.solve(&d));
                            value += w[a] * w[b] * apart[(a, b)] * (1.0 - (-sep / 8.0).exp());
                        }
                    }
                }
                value
            })
            .collect()
    }

    /// Take one observation: joint readings `q` and where the points were seen (m), each with
    /// the noise of [`AdaptParams::noise_mm`] along every axis.
    pub fn observe(&mut self, q: &[f64], seen: &[f64]) -> Result<AdaptStep> {
        let r = (self.params.noise_mm * 1e-3).powi(2);
        let points = self.schema.n_outputs() / 3;
        let mut noise = vec![0.0; 9 * points];
        for c in noise.chunks_exact_mut(9) {
            (c[0], c[4], c[8]) = (r, r, r);
        }
        self.observe_with_noise(q, seen, &noise)
    }

    /// [`ChainAdapter::observe`] with each point's own noise: `noise` holds a 3 × 3 covariance
    /// per point (m², row-major, in the points' frame), as a depth camera's detector gives it
    /// (larger along its rays, and for far points). Each must be symmetric and positive
    /// definite.
    pub fn observe_with_noise(
        &mut self,
        q: &[f64],
        seen: &[f64],
        noise: &[f64],
    ) -> Result<AdaptStep> {
        let (n, m) = (self.schema.dof(), self.schema.n_outputs());
        if q.len() != n || seen.len() != m {
            return Err(Error::Invalid(format!(
                "an observation takes {n} joint values and {m} coordinates, got {} and {}",
                q.len(),
                seen.len()
            )));
        }
        if let Some(v) = q.iter().chain(seen).find(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "an observation holds a value that is not finite ({v})"
            )));
        }
        check_noise(noise, m / 3)?;
        if !self.weighing.is_empty() {
            let step = self.weigh(q, seen, noise);
            if step.accepted {
                self.rejected_in_a_row = 0;
                self.forget_since();
                return Ok(step);
            }
            if self.weighing.is_empty() {
                // It settled at this observation: the full filter counts the run from here.
                self.rejected_in_a_row = 1;
                self.remember(q, seen, noise);
                return Ok(step);
            }
            // Every hypothesis rejects it: a run of these is another change, weighed afresh from
            // the likeliest so far.
            self.rejected_in_a_row += 1;
            self.remember(q, seen, noise);
            if self.rejected_in_a_row < self.params.change_after {
                return Ok(step);
            }
            let h = self
                .weighing
                .drain(..)
                .min_by(|a, b| a.score.total_cmp(&b.score))
                .expect("hypotheses");
            self.schema = h.schema;
            let kept = self.weigh_recent(self.rejected_in_a_row);
            return Ok(AdaptStep {
                change: true,
                kept,
                ..step
            });
        }
        let step = self.update(q, seen, noise);
        if step.accepted
            && let Some(onset) = self.small_change_onset()
        {
            // A small change has built up since `onset`: weighed from there.
            let recalled: Vec<Evidence> = self.evidence.drain(onset..).collect();
            self.since_q = recalled.iter().flat_map(|e| e.q.iter().copied()).collect();
            self.since_x = recalled
                .iter()
                .flat_map(|e| e.seen.iter().copied())
                .collect();
            self.since_noise = recalled
                .iter()
                .flat_map(|e| e.noise.iter().copied())
                .collect();
            let kept = self.weigh_recent(usize::MAX);
            return Ok(AdaptStep {
                change: true,
                kept,
                ..step
            });
        }
        if step.accepted {
            self.rejected_in_a_row = 0;
            // Capped, so that one accepted stray does not read as a change.
            let s2 = step.sigmas.powi(2).min(9.0);
            self.surprise = 0.9 * self.surprise + 0.1 * s2;
            self.cusum = (self.cusum + s2 - 1.0 - self.params.cusum_allowance).max(0.0);
            if self.cusum == 0.0 {
                self.anchor();
                return Ok(step);
            }
        } else {
            self.rejected_in_a_row += 1;
        }
        self.remember(q, seen, noise);
        let drifted = self.surprise > self.params.drift_sigmas.powi(2)
            || self.cusum > self.params.cusum_alarm;
        if !drifted && self.rejected_in_a_row < self.params.change_after {
            return Ok(step);
        }
        // A run of rejections, or surprise that lasts, is a changed body, not wild detections.
        // The run began where it struck; lasting surprise, at the last quiet moment.
        let kept = if self.rejected_in_a_row >= self.params.change_after {
            self.weigh_recent(self.rejected_in_a_row)
        } else {
            self.schema.set_params(&self.anchor_params);
            self.cov.copy_from(&self.anchor_cov);
            self.weigh_recent(usize::MAX)
        };
        Ok(AdaptStep {
            change: true,
            kept,
            ..step
        })
    }

    /// A quiet moment: the filter as it stands is where a later change is weighed from.
    fn anchor(&mut self) {
        self.schema.write_params(&mut self.anchor_params);
        self.anchor_cov.copy_from(&self.cov);
        self.forget_since();
    }

    fn forget_since(&mut self) {
        self.since_q.clear();
        self.since_x.clear();
        self.since_noise.clear();
    }

    fn remember(&mut self, q: &[f64], seen: &[f64], noise: &[f64]) {
        if self.since_q.len() >= self.params.recall * q.len() {
            self.since_q.drain(..q.len());
            self.since_x.drain(..seen.len());
            self.since_noise.drain(..noise.len());
        }
        self.since_q.extend_from_slice(q);
        self.since_x.extend_from_slice(seen);
        self.since_noise.extend_from_slice(noise);
    }

    /// Weigh the changes from the filter as it stands over the last `count` remembered
    /// observations; returns the change kept if the replay already decided one.
    fn weigh_recent(&mut self, count: usize) -> Option<ChangedPart> {
        let (since_q, since_x, since_noise) = (
            std::mem::take(&mut self.since_q),
            std::mem::take(&mut self.since_x),
            std::mem::take(&mut self.since_noise),
        );
        let (n, m) = (self.schema.dof(), self.schema.n_outputs());
        let skip = (since_q.len() / n).saturating_sub(count);
        let replay = || {
            since_q
                .chunks_exact(n)
                .zip(since_x.chunks_exact(m))
                .zip(since_noise.chunks_exact(3 * m))
                .skip(skip)
        };
        // A change moves every observation alike; a wild detection among them would be taken
        // by the hypotheses' wide priors, so those far beyond the others are left out.
        let mut misses: Vec<f64> = replay()
            .map(|((q, seen), _)| {
                self.schema.forward(&mut self.ws, q, &mut self.x);
                seen.iter()
                    .zip(&self.x)
                    .map(|(s, p)| (s - p).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let mut sorted = misses.clone();
        sorted.sort_by(f64::total_cmp);
        let wild = 4.0 * sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        self.start_weighing();
        let mut kept = None;
        for (((q, seen), noise), miss) in replay().zip(misses.drain(..)) {
            if miss > wild {
                continue;
            }
            // `recall` < `settle_after`, so the weighing outlasts the replay.
            kept = self.weigh(q, seen, noise).kept.or(kept);
        }
        self.since_q = since_q;
        self.since_x = since_x;
        self.since_noise = since_noise;
        self.forget_since();
        kept
    }

    /// One hypothesis per joint and kind (the part beyond it moved rigidly, turned about the
    /// joint, or the joint's encoder slipped) and one for the tool.
    fn start_weighing(&mut self) {
        let mut parts = Vec::with_capacity(3 * self.schema.dof() + 1);
        for (k, u) in self.schema.joints.iter().enumerate() {
            parts.push(ChangedPart::Beyond(k));
            if u.kind == UnitKind::Revolute && self.params.small_changes {
                parts.push(ChangedPart::Turned(k));
                parts.push(ChangedPart::Slipped(k));
            }
        }
        parts.push(ChangedPart::Tool);
        self.weigh_parts(&parts);
    }

    /// Start weighing `parts`, each a small filter from the schema as it stands.
    fn weigh_parts(&mut self, parts: &[ChangedPart]) {
        let turn = self.params.change_deg.to_radians().powi(2);
        let shift = (self.params.change_mm * 1e-3).powi(2);
        self.weighing = parts
            .iter()
            .map(|&part| {
                let spread = prior_spread(part, turn, shift);
                Hypothesis {
                    part,
                    schema: self.schema.clone(),
                    cov: DMatrix::from_diagonal(&DVector::from_vec(spread)),
                    score: 0.0,
                }
            })
            .collect();
        self.weighed = 0;
        self.rejected_in_a_row = 0;
        self.surprise = 1.0;
        self.cusum = 0.0;
        self.evidence.clear();
    }

    /// The body is known to have changed now (a tool was just grasped, say): weigh `parts`
    /// from the next observation on (every part when empty), as a detected change would be.
    pub fn expect_change(&mut self, parts: &[ChangedPart]) -> Result<()> {
        let n = self.schema.dof();
        for &p in parts {
            if let Some(k) = p.joint() {
                let turns = self
                    .schema
                    .joints
                    .get(k)
                    .map(|u| u.kind == UnitKind::Revolute);
                let ok = match p {
                    ChangedPart::Beyond(_) => k < n,
                    _ => turns == Some(true),
                };
                if !ok {
                    return Err(Error::Invalid(format!(
                        "expected change {p}: the schema has {n} joints, and a turn or slip \
                         needs a turning joint"
                    )));
                }
            }
        }
        if let Some(h) = self
            .weighing
            .drain(..)
            .min_by(|a, b| a.score.total_cmp(&b.score))
        {
            self.schema = h.schema;
        }
        self.forget_since();
        if parts.is_empty() {
            self.start_weighing();
        } else {
            self.weigh_parts(parts);
        }
        Ok(())
    }

    fn weigh(&mut self, q: &[f64], seen: &[f64], noise: &[f64]) -> AdaptStep {
        let r = noise_matrix(noise);
        let gate = self.params.gate_sigmas;
        let mut best: Option<(f64, f64, f64)> = None;
        let mut least_sigmas = f64::INFINITY;
        for h in &mut self.weighing {
            let (innovation_mm, sigmas) = hypothesis_update(
                h,
                q,
                seen,
                &r,
                gate,
                &mut self.ws,
                &mut self.x,
                &mut self.rows,
            );
            least_sigmas = least_sigmas.min(sigmas);
            if best.is_none_or(|b| h.score < b.0) {
                best = Some((h.score, innovation_mm, sigmas));
            }
        }
        self.weighed += 1;
        let (_, innovation_mm, sigmas) = best.unwrap_or((0.0, 0.0, 0.0));
        let kept = self.select();
        if self.weighed >= self.params.settle_after {
            let h = self
                .weighing
                .drain(..)
                .min_by(|a, b| a.score.total_cmp(&b.score))
                .expect("the kept change");
            // The full filter goes on with what the kept change still leaves open.
            let centre = centre_of(&h.schema, h.part);
            let g = motion_basis(&h.schema, h.part, &centre);
            self.cov = &self.settled + &g * &h.cov * g.transpose();
            self.schema = h.schema;
            self.weighing.clear();
            self.anchor();
        }
        AdaptStep {
            innovation_mm,
            sigmas,
            // Taken by some hypothesis.
            accepted: least_sigmas <= gate,
            change: false,
            kept,
        }
    }

    /// Keep what an accepted observation (Jacobian `h`, innovation `nu`) tells of each small
    /// change, before the filter takes it.
    fn keep_evidence(
        &mut self,
        (q, seen, noise): (&[f64], &[f64], &[f64]),
        h: &DMatrix<f64>,
        nu: &DVector<f64>,
        r: &DMatrix<f64>,
    ) {
        let s = h * &self.cov * h.transpose() + r;
        let Some(chol) = s.cholesky() else { return };
        let (mut information, mut score) = (Vec::new(), Vec::new());
        for &part in &self.small {
            let hg = h * motion_basis(&self.schema, part, &centre_of(&self.schema, part));
            let w = chol.solve(&hg);
            information.push(hg.transpose() * &w);
            score.push(w.transpose() * nu);
        }
        if self.evidence.len() >= self.params.recall {
            self.evidence.pop_front();
        }
        self.evidence.push_back(Evidence {
            q: q.to_vec(),
            seen: seen.to_vec(),
            noise: noise.to_vec(),
            information,
            score,
        });
    }

    /// Where a small change began, once one has built up: over the onsets within the kept
    /// evidence, the generalised likelihood ratio bᵀ(A + Π⁻¹)⁻¹b of each small change (A, b
    /// the information and score since the onset, Π its prior), less its numbers, passes
    /// `glr_alarm`. It weighs how widely the looks since the onset spread in the change's
    /// numbers (A), not only how many there are.
    fn small_change_onset(&self) -> Option<usize> {
        let turn = self.params.change_deg.to_radians().powi(2);
        let shift = (self.params.change_mm * 1e-3).powi(2);
        let mut best: Option<(f64, usize)> = None;
        for (p, part) in self.small.iter().enumerate() {
            let d = part.width();
            let spread = prior_spread(*part, turn, shift);
            let mut a =
                DMatrix::from_diagonal(&DVector::from_iterator(d, spread.iter().map(|v| 1.0 / v)));
            let mut b = DVector::zeros(d);
            for (j, e) in self.evidence.iter().enumerate().rev() {
                a += &e.information[p];
                b += &e.score[p];
                let Some(chol) = a.clone().cholesky() else {
                    continue;
                };
                let stat = b.dot(&chol.solve(&b)) - d as f64;
                if stat > self.params.glr_alarm && best.is_none_or(|(s, _)| stat > s) {
                    best = Some((stat, j));
                }
            }
        }
        best.map(|(_, j)| j)
    }

    /// Keep the likeliest change once it leads every hypothesis at another joint by
    /// `select_margin` (after 10 observations), or after `select_after`. Those nested at its
    /// joint stay, weighed afresh from here, until the change settles.
    fn select(&mut self) -> Option<ChangedPart> {
        let best = self
            .weighing
            .iter()
            .min_by(|a, b| a.score.total_cmp(&b.score))?;
        let (part, score) = (best.part, best.score);
        let rival = self
            .weighing
            .iter()
            .filter(|h| h.part.joint() != part.joint())
            .map(|h| h.score)
            .min_by(f64::total_cmp)?;
        let decided = self.weighed >= 10 && rival - score >= self.params.select_margin;
        if !(decided || self.weighed >= self.params.select_after) {
            return None;
        }
        self.weighing.retain(|h| h.part.joint() == part.joint());
        // Those left have learnt their numbers: from here they are judged by how well they
        // predict, no longer by the prior spread a wider one paid for at the start.
        for h in &mut self.weighing {
            h.score = 0.0;
        }
        Some(part)
    }

    fn update(&mut self, q: &[f64], seen: &[f64], noise: &[f64]) -> AdaptStep {
        let m = self.schema.n_outputs();
        let np = self.schema.n_params();
        self.cov /= self.params.forgetting;
        let trace = self.cov.trace();
        if trace > self.trace_cap {
            self.cov *= self.trace_cap / trace;
        }
        self.schema
            .param_jacobian(&mut self.ws, q, &mut self.x, &mut self.rows);
        let h = DMatrix::from_row_slice(m, np, &self.rows);
        let nu = DVector::from_iterator(m, seen.iter().zip(&self.x).map(|(s, p)| s - p));
        let r = noise_matrix(noise);
        let innovation_mm = nu.norm() * 1e3;
        let reject = |sigmas| AdaptStep {
            innovation_mm,
            sigmas,
            accepted: false,
            change: false,
            kept: None,
        };
        let Some((k, sigmas, _)) = kalman_gain(&self.cov, &h, &nu, &r) else {
            return reject(f64::INFINITY);
        };
        if sigmas > self.params.gate_sigmas {
            return reject(sigmas);
        }
        if !self.small.is_empty() {
            self.keep_evidence((q, seen, noise), &h, &nu, &r);
        }
        let mut p = DVector::from_vec(self.schema.params());
        p += &k * &nu;
        self.schema.set_params(p.as_slice());
        self.cov = joseph(&self.cov, &k, &h, &r);
        AdaptStep {
            innovation_mm,
            sigmas,
            accepted: true,
            change: false,
            kept: None,
        }
    }
}

/// The Kalman gain P Hᵀ S⁻¹, the innovation in σ per axis and ln det S, with
/// S = H P Hᵀ + R.
fn kalman_gain(
    cov: &DMatrix<f64>,
    h: &DMatrix<f64>,
    nu: &DVector<f64>,
    r: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, f64, f64)> {
    let ph = cov * h.transpose();
    let s = h * &ph + r;
    let chol = s.cholesky()?;
    let d2 = nu.dot(&chol.solve(nu));
    let log_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    let k = chol.solve(&ph.transpose()).transpose();
    Some((k, (d2 / nu.len() as f64).sqrt(), log_det))
}

/// How far along its axis from the schema's point a turn's centre is expected (m): about a
/// link's length.
const TURN_REACH: f64 = 0.1;

/// The prior variance of each of `part`'s numbers, a turn's `turn` (rad²) and a shift's
/// `shift` (m²); a turn's shift across its axis is the turn's about a centre within
/// [`TURN_REACH`].
fn prior_spread(part: ChangedPart, turn: f64, shift: f64) -> Vec<f64> {
    match part {
        ChangedPart::Beyond(_) => vec![turn, turn, turn, shift, shift, shift],
        ChangedPart::Tool => vec![shift; 3],
        ChangedPart::Turned(_) => {
            let across = turn * TURN_REACH * TURN_REACH;
            vec![turn, turn, turn, across, across]
        }
        ChangedPart::Slipped(_) => vec![turn],
    }
}

/// The small changes a schema is tested for as they build up: a turn at each turning joint, a
/// slip of each, and the tool.
fn small_parts(s: &ChainSchema) -> Vec<ChangedPart> {
    let mut v: Vec<ChangedPart> = s
        .joints
        .iter()
        .enumerate()
        .filter(|(_, u)| u.kind == UnitKind::Revolute)
        .flat_map(|(k, _)| [ChangedPart::Turned(k), ChangedPart::Slipped(k)])
        .collect();
    v.push(ChangedPart::Tool);
    v
}

/// ln det(I + c / r): what a look whose prediction spreads by `c` tells, seen with noise `r`.
fn log_det_over(mut c: DMatrix<f64>, r: f64) -> f64 {
    for i in 0..c.nrows() {
        for j in 0..c.ncols() {
            c[(i, j)] = c[(i, j)] / r + if i == j { 1.0 } else { 0.0 };
        }
    }
    c.cholesky().map_or(0.0, |l| {
        2.0 * l.l().diagonal().iter().map(|v| v.ln()).sum::<f64>()
    })
}

/// The covariance after an update, in Joseph form (stays symmetric and positive).
fn joseph(
    cov: &DMatrix<f64>,
    k: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> DMatrix<f64> {
    let ikh = DMatrix::identity(cov.nrows(), cov.nrows()) - k * h;
    &ikh * cov * ikh.transpose() + k * r * k.transpose()
}

/// The observation noise R (m²): block-diagonal, one point's 3 × 3 covariance a block.
fn noise_matrix(noise: &[f64]) -> DMatrix<f64> {
    let m = noise.len() / 3;
    let mut r = DMatrix::zeros(m, m);
    for (k, c) in noise.chunks_exact(9).enumerate() {
        for a in 0..3 {
            for b in 0..3 {
                r[(3 * k + a, 3 * k + b)] = c[3 * a + b];
            }
        }
    }
    r
}

/// Refuse point noise that is not `points` symmetric, positive definite 3 × 3 covariances.
fn check_noise(noise: &[f64], points: usize) -> Result<()> {
    if noise.len() != 9 * points {
        return Err(Error::Invalid(format!(
            "an observation's noise takes a 3 × 3 covariance per point ({} values for {points} \
             points), got {}",
            9 * points,
            noise.len()
        )));
    }
    for (k, c) in noise.chunks_exact(9).enumerate() {
        if super::chain_fit::inverse_cholesky(c, k).is_err() {
            return Err(Error::Invalid(format!(
                "an observation's noise for point {k} is not a symmetric, positive definite \
                 covariance: {c:?}"
            )));
        }
    }
    Ok(())
}

/// The map from a hypothesis's numbers to a turn ω and a shift t (6 × width).
fn motion_map(s: &ChainSchema, part: ChangedPart) -> DMatrix<f64> {
    let mut e = DMatrix::zeros(6, part.width());
    match part {
        ChangedPart::Beyond(_) => e.fill_with_identity(),
        ChangedPart::Tool => (0..3).for_each(|a| e[(3 + a, a)] = 1.0),
        ChangedPart::Turned(k) => {
            (0..3).for_each(|a| e[(a, a)] = 1.0);
            // A turn ω about the point c + t·a of the axis is one about c and a shift t·(ω × a),
            // across the axis.
            let axis = s.joints[k].axis;
            let u = axis
                .cross(&Vector3::x())
                .try_normalize(1e-6)
                .unwrap_or_else(|| axis.cross(&Vector3::y()).normalize());
            let v = axis.cross(&u);
            for a in 0..3 {
                e[(3 + a, 3)] = u[a];
                e[(3 + a, 4)] = v[a];
            }
        }
        ChangedPart::Slipped(k) => (0..3).for_each(|a| e[(a, 0)] = s.joints[k].axis[a]),
    }
    e
}

/// The derivative of the schema's numbers with respect to `part`'s numbers: a small rigid
/// motion (turn ω, shift t) of the part about `centre`, through [`motion_map`].
fn motion_basis(s: &ChainSchema, part: ChangedPart, centre: &Vector3<f64>) -> DMatrix<f64> {
    let np = s.n_params();
    let mut g = DMatrix::zeros(np, 6);
    let first = part.first_moved(s.dof());
    let turn_col = |g: &mut DMatrix<f64>, row: usize, v: &Vector3<f64>| {
        let c = -v.cross_matrix();
        for a in 0..3 {
            for b in 0..3 {
                g[(row + a, b)] = c[(a, b)];
            }
        }
    };
    let mut row = 0;
    for (i, u) in s.joints.iter().enumerate() {
        if i >= first {
            turn_col(&mut g, row, &u.axis);
            if u.kind == UnitKind::Revolute {
                turn_col(&mut g, row + 3, &(u.point - centre));
                for a in 0..3 {
                    g[(row + 3 + a, 3 + a)] = 1.0;
                }
            }
        }
        row += u.kind.n_params();
    }
    for e in &s.effectors {
        if e.moved_by >= first || part == ChangedPart::Tool {
            turn_col(&mut g, row, &(e.point - centre));
            for a in 0..3 {
                g[(row + a, 3 + a)] = 1.0;
            }
        }
        row += 3;
    }
    g * motion_map(s, part)
}

/// Apply `part`'s motion `d` (its numbers, through [`motion_map`]: turn ω about `centre`, then
/// shift t) to the schema.
fn move_part(s: &mut ChainSchema, part: ChangedPart, centre: &Vector3<f64>, d: &DVector<f64>) {
    let v = motion_map(s, part) * d;
    let (omega, t) = (
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    );
    let angle = omega.norm();
    let r = if angle > 0.0 {
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(omega), angle)
            .into_inner()
    } else {
        Matrix3::identity()
    };
    let first = part.first_moved(s.dof());
    for u in s.joints.iter_mut().skip(first) {
        u.axis = (r * u.axis).normalize();
        if u.kind == UnitKind::Revolute {
            u.point = r * (u.point - centre) + centre + t;
        }
    }
    for e in &mut s.effectors {
        if e.moved_by >= first || part == ChangedPart::Tool {
            e.point = r * (e.point - centre) + centre + t;
        }
    }
}

/// Where a part's turn is taken about: the point of the joint it hangs from.
fn centre_of(s: &ChainSchema, part: ChangedPart) -> Vector3<f64> {
    match part.joint() {
        Some(k) if s.joints[k].kind == UnitKind::Revolute => s.joints[k].point,
        _ => Vector3::zeros(),
    }
}

/// One observation through one hypothesis's filter; returns the innovation (mm) and its σ.
#[allow(clippy::too_many_arguments)]
fn hypothesis_update(
    h: &mut Hypothesis,
    q: &[f64],
    seen: &[f64],
    r: &DMatrix<f64>,
    gate: f64,
    ws: &mut ChainSchemaWorkspace,
    x: &mut [f64],
    rows: &mut [f64],
) -> (f64, f64) {
    let m = h.schema.n_outputs();
    let np = h.schema.n_params();
    h.schema.param_jacobian(ws, q, x, rows);
    let centre = centre_of(&h.schema, h.part);
    let g = motion_basis(&h.schema, h.part, &centre);
    let hx = DMatrix::from_row_slice(m, np, rows) * g;
    let nu = DVector::from_iterator(m, seen.iter().zip(x.iter()).map(|(s, p)| s - p));
    let innovation_mm = nu.norm() * 1e3;
    let Some((k, sigmas, log_det)) = kalman_gain(&h.cov, &hx, &nu, r) else {
        h.score = f64::INFINITY;
        return (innovation_mm, f64::INFINITY);
    };
    // The predictive likelihood (−2 ln p up to a constant); a wild detection counts as the
    // gate, for every hypothesis alike.
    h.score += sigmas.min(gate).powi(2) * m as f64 + log_det;
    if sigmas > gate {
        return (innovation_mm, sigmas);
    }
    let d = &k * &nu;
    move_part(&mut h.schema, h.part, &centre, &d);
    h.cov = joseph(&h.cov, &k, &hx, r);
    (innovation_mm, sigmas)
}
