//! A kinematic-chain schema followed online from observations: each one is fed to the filter,
//! and the bodies are rebuilt from the followed schema once per burst. The service keeps its
//! own posterior of the followed schema's numbers: the schema file's information, with each
//! accepted observation's JᵀJ added (a detected change of the body starts it afresh, since the
//! looks before it are of another body). The rebuilt bodies' schema carries it, so reach and
//! imagine answers and `next_looks` and `predicted_error` all use it.
//!
//! Trusted sensors can still be wrong, so an observation is judged before it is absorbed:
//!
//! - a change the observation did not announce (`change`) whose looks miss by more than
//!   [`Quarantine::max_unannounced_mm`] is quarantined at once: the filter stays where it was;
//! - a smaller unannounced change is absorbed by a trial filter, while the bodies keep the schema
//!   they have. The trial is taken once its last [`Quarantine::window`] looks agree at the
//!   noise level (its filter may still be weighing what changed); a trial still disagreeing after
//!   [`Quarantine::trial_looks`] (a flood of noise) is dropped, its looks quarantined.
//!
//! Reach answers carry how well the last [`AGREEMENT_WINDOW`] observations agreed.

use std::sync::Arc;

use nalgebra::DMatrix;

use super::Engine;
use crate::Result;
use crate::schema::adapt::{AdaptParams, AdaptStep, ChainAdapter, ChangedPart};
use crate::schema::uncertainty::{
    POSTERIOR_KEY, Posterior, PosteriorRecord, look_information_seen,
};
use crate::schema::{Schema, SchemaMap};
use crate::service::protocol::*;

/// How observations are judged before they are absorbed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quarantine {
    /// An unannounced change whose run of looks misses by more than this (median, mm) is not
    /// taken (a tool grasped says so in its observation's `change`).
    pub max_unannounced_mm: f64,
    /// Looks a trial filter may take to agree before it is dropped (a real change agrees within
    /// a few tens of looks).
    pub trial_looks: usize,
    /// The last looks a trial must agree on: most of them taken by its filter, their median miss
    /// within 5 noise deviations.
    pub window: usize,
}

impl Default for Quarantine {
    fn default() -> Self {
        Quarantine {
            max_unannounced_mm: 50.0,
            trial_looks: 60,
            window: 12,
        }
    }
}

/// The observations a reach answer's agreement is judged over.
pub const AGREEMENT_WINDOW: usize = 32;

/// An unannounced change judged before it is absorbed: the filter that took it and what its
/// last looks did (miss in mm, taken).
struct Trial {
    adapter: ChainAdapter,
    judged: usize,
    last: std::collections::VecDeque<(f64, bool)>,
}

/// One observation's fate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fate {
    /// Taken by the followed filter (or refused by its gate, as a stray).
    Followed { agreed: bool },
    /// Held by a trial filter.
    OnTrial,
    /// Not absorbed.
    Quarantined,
}

/// A kinematic-chain schema followed online from observations.
pub(super) struct Follow {
    schema: Schema,
    adapter: ChainAdapter,
    quarantine: Quarantine,
    trial: Option<Trial>,
    /// The fates of the last [`AGREEMENT_WINDOW`] observations.
    fates: std::collections::VecDeque<Fate>,
    /// The misses of the followed filter's current run of refused looks (mm).
    run_mm: Vec<f64>,
    quarantined: u64,
    /// Observations left to the fleet's leader.
    left: u64,
    /// Observations taken and absorbed by the versions before this process (their record's).
    base: (u64, u64),
    observations: u64,
    accepted: u64,
    rejected: u64,
    changes: u64,
    malformed: u64,
    duplicates: u64,
    last_error: Option<String>,
    /// The information JᵀWJ over the followed schema's numbers of the looks the posterior
    /// holds.
    information: DMatrix<f64>,
    /// The looks' noise per axis (m): the schema file's posterior's, else the filter's.
    noise_m: f64,
    /// Looks the posterior holds.
    looks: usize,
    /// The ids of the last [`REMEMBERED_IDS`] observations taken, oldest first: a retried or
    /// re-published observation is taken once.
    ids: std::collections::HashSet<String>,
    id_order: std::collections::VecDeque<String>,
    /// The ids taken since the last version saved.
    unsaved_ids: Vec<String>,
}

/// The filter's step on one observation, with the sensor's covariances where it states them.
fn observe(
    adapter: &mut ChainAdapter,
    q: &[f64],
    seen: &[f64],
    noise: Option<&[f64]>,
) -> Result<AdaptStep> {
    match noise {
        Some(c) => adapter.observe_with_noise(q, seen, c),
        None => adapter.observe(q, seen),
    }
}

/// What judging an observation did with it.
enum Judged {
    /// The followed filter took it.
    Followed(AdaptStep),
    /// It went to a trial or to quarantine.
    Held(Fate),
}

/// How many observation ids an instance remembers.
pub const REMEMBERED_IDS: usize = 1 << 16;

impl Follow {
    /// Following `schema`, where it is a kinematic-chain schema (`None` for an MLP).
    pub(super) fn of(schema: &Schema) -> Result<Option<Follow>> {
        let SchemaMap::Chain(c) = &schema.map else {
            return Ok(None);
        };
        let params = AdaptParams::default();
        let np = c.n_params();
        let (information, noise_m, looks) = match schema.posterior()? {
            Some(p) => {
                let r = p.record();
                let info = DMatrix::from_row_slice(np, np, &r.information);
                (info, r.noise_m, r.looks)
            }
            None => (DMatrix::zeros(np, np), params.noise_mm * 1e-3, 0),
        };
        Ok(Some(Follow {
            information,
            noise_m,
            looks,
            adapter: ChainAdapter::new(c.clone(), params)?,
            quarantine: Quarantine::default(),
            trial: None,
            fates: Default::default(),
            run_mm: Vec::new(),
            quarantined: 0,
            left: 0,
            base: (0, 0),
            schema: schema.clone(),
            observations: 0,
            accepted: 0,
            rejected: 0,
            changes: 0,
            malformed: 0,
            duplicates: 0,
            last_error: None,
            ids: Default::default(),
            id_order: Default::default(),
            unsaved_ids: Vec::new(),
        }))
    }

    /// The posterior of the followed schema's numbers.
    pub(super) fn posterior(&self) -> Result<Posterior> {
        Posterior::from_information(
            self.adapter.schema(),
            &self.information,
            self.noise_m,
            self.looks,
        )
    }

    /// The followed schema's joints, in order.
    pub(super) fn joints(&self) -> &[String] {
        &self.schema.meta.joints
    }

    /// The followed schema's points, in order.
    pub(super) fn points(&self) -> Vec<String> {
        self.schema.points()
    }

    /// Remembers observation id `id` as taken: it is not taken again.
    pub(super) fn remember(&mut self, id: &str) {
        if self.ids.contains(id) {
            return;
        }
        if self.id_order.len() == REMEMBERED_IDS {
            let oldest = self.id_order.pop_front().expect("a full queue");
            self.ids.remove(&oldest);
        }
        self.ids.insert(id.to_string());
        self.id_order.push_back(id.to_string());
    }

    /// The ids taken since the last version saved (the next version records them), emptied.
    pub(super) fn take_unsaved_ids(&mut self) -> Vec<String> {
        std::mem::take(&mut self.unsaved_ids)
    }

    /// Puts back ids a failed save took (before those taken since).
    pub(super) fn restore_unsaved_ids(&mut self, mut ids: Vec<String>) {
        ids.append(&mut self.unsaved_ids);
        let over = ids.len().saturating_sub(REMEMBERED_IDS);
        ids.drain(..over);
        self.unsaved_ids = ids;
    }

    /// Observations taken and absorbed since the first version.
    pub(super) fn counts(&self) -> (u64, u64) {
        (self.base.0 + self.observations, self.base.1 + self.accepted)
    }

    /// The followed schema as it now stands (its posterior recorded).
    pub(super) fn schema(&self) -> &Schema {
        &self.schema
    }

    /// Follows `schema` from now on: the filter starts afresh on it; the counts and the ids
    /// taken carry on. With `counts` (a version restored at start), [`Follow::counts`] goes on
    /// from that version's.
    pub(super) fn reset_to(&mut self, schema: &Schema, counts: Option<(u64, u64)>) -> Result<()> {
        let mut fresh = Follow::of(schema)?.ok_or_else(|| {
            crate::Error::Invalid("a version that is not a kinematic-chain schema".into())
        })?;
        std::mem::swap(&mut fresh.ids, &mut self.ids);
        std::mem::swap(&mut fresh.id_order, &mut self.id_order);
        fresh.base = match counts {
            Some((o, a)) => (
                o.saturating_sub(self.observations),
                a.saturating_sub(self.accepted),
            ),
            None => self.base,
        };
        (fresh.observations, fresh.accepted) = (self.observations, self.accepted);
        (fresh.rejected, fresh.changes, fresh.malformed) =
            (self.rejected, self.changes, self.malformed);
        (fresh.duplicates, fresh.quarantined) = (self.duplicates, self.quarantined);
        (fresh.left, fresh.last_error) = (self.left, self.last_error.take());
        *self = fresh;
        Ok(())
    }

    /// Looks the posterior holds.
    pub(super) fn looks(&self) -> usize {
        self.looks
    }

    /// Observations received, malformed ones included.
    pub(super) fn observations(&self) -> u64 {
        self.observations
    }

    /// Judges one observation (joints `q`, points `seen` with their covariances where the
    /// sensor states them, a change it announces) and, where it is absorbed, takes it into the
    /// posterior.
    fn judge(
        &mut self,
        q: &[f64],
        seen: &[f64],
        noise: Option<&[f64]>,
        announced: Option<&[ChangedPart]>,
    ) -> Result<Judged> {
        if let Some(parts) = announced {
            // The robot says its body changed: the followed filter weighs it at once.
            self.trial = None;
            self.run_mm.clear();
            self.adapter.expect_change(parts)?;
        }
        if self.trial.is_some() {
            return self.judge_on_trial(q, seen, noise);
        }
        // A copy to go back to, kept only when this observation could be a change.
        let before = self.adapter.may_change().then(|| self.adapter.clone());
        let mut step = observe(&mut self.adapter, q, seen, noise)?;
        // An announced change is counted as one, and the looks before it leave the posterior.
        step.change |= announced.is_some();
        if step.accepted && !step.change {
            self.run_mm.clear();
        } else {
            self.run_mm.push(step.innovation_mm);
        }
        if step.change
            && announced.is_none()
            && let Some(before) = before
        {
            let mut run = std::mem::take(&mut self.run_mm);
            run.sort_by(f64::total_cmp);
            let median = run
                .get(run.len() / 2)
                .copied()
                .unwrap_or(step.innovation_mm);
            let changed = std::mem::replace(&mut self.adapter, before);
            if median > self.quarantine.max_unannounced_mm {
                self.fate(Fate::Quarantined);
                return Ok(Judged::Held(Fate::Quarantined));
            }
            self.trial = Some(Trial {
                adapter: changed,
                judged: 1,
                last: Default::default(),
            });
            self.fate(Fate::OnTrial);
            return Ok(Judged::Held(Fate::OnTrial));
        }
        debug_assert!(
            !step.change || announced.is_some(),
            "ChainAdapter::may_change said no change could come"
        );
        self.fate(Fate::Followed {
            agreed: step.accepted && !step.change,
        });
        self.absorb(q, noise, step.change, step.accepted)?;
        Ok(Judged::Followed(step))
    }

    /// An observation while an unannounced change is on trial: the trial's filter takes it, and
    /// the trial is taken, kept on or dropped.
    fn judge_on_trial(&mut self, q: &[f64], seen: &[f64], noise: Option<&[f64]>) -> Result<Judged> {
        let (window, noise_mm) = (self.quarantine.window, self.noise_m * 1e3);
        let t = self.trial.as_mut().expect("on trial");
        let step = observe(&mut t.adapter, q, seen, noise)?;
        t.judged += 1;
        if step.change {
            // Another change: judged afresh from here.
            t.last.clear();
        }
        if t.last.len() == window {
            t.last.pop_front();
        }
        t.last.push_back((step.innovation_mm, step.accepted));
        let mut misses: Vec<f64> = t.last.iter().map(|l| l.0).collect();
        misses.sort_by(f64::total_cmp);
        let agrees = t.last.len() == window
            && 4 * t.last.iter().filter(|l| l.1).count() >= 3 * window
            && misses[window / 2] <= 5.0 * noise_mm;
        if agrees {
            let t = self.trial.take().expect("on trial");
            self.adapter = t.adapter;
            self.fate(Fate::Followed { agreed: true });
            // The looks before the change are of another body.
            self.absorb(q, noise, true, step.accepted)?;
            return Ok(Judged::Followed(AdaptStep {
                change: true,
                ..step
            }));
        }
        if t.judged >= self.quarantine.trial_looks {
            let judged = t.judged as u64;
            self.trial = None;
            // Its looks but this one were counted on trial; all are quarantined now.
            self.quarantined += judged - 1;
            self.fate(Fate::Quarantined);
            return Ok(Judged::Held(Fate::Quarantined));
        }
        self.fate(Fate::OnTrial);
        Ok(Judged::Held(Fate::OnTrial))
    }

    fn fate(&mut self, fate: Fate) {
        if self.fates.len() == AGREEMENT_WINDOW {
            self.fates.pop_front();
        }
        self.fates.push_back(fate);
    }

    /// How well the last observations agreed with the followed schema; `None` before any.
    pub(super) fn agreement(&self) -> Option<ObservedAgreement> {
        if self.fates.is_empty() {
            return None;
        }
        let count = |f: &dyn Fn(&Fate) -> bool| self.fates.iter().filter(|x| f(x)).count() as u64;
        let recent = self.fates.len() as u64;
        let agreeing = count(&|f| *f == Fate::Followed { agreed: true });
        let quarantined = count(&|f| *f == Fate::Quarantined);
        let change_pending = self.trial.is_some();
        let contradicted = change_pending || (recent >= 8 && 4 * agreeing < 3 * recent);
        let reason = contradicted.then(|| {
            format!(
                "{agreeing} of the last {recent} observations agree with the schema \
                 ({quarantined} quarantined{}): where the hand truly ends up is in doubt",
                if change_pending {
                    "; a change they suggest is on trial"
                } else {
                    ""
                }
            )
        });
        Some(ObservedAgreement {
            recent,
            agreeing,
            quarantined,
            change_pending,
            contradicted,
            reason,
        })
    }

    /// Takes what an observation from `q` did into the posterior: a change starts it afresh,
    /// an accepted look adds its information at the followed schema.
    fn absorb(
        &mut self,
        q: &[f64],
        noise: Option<&[f64]>,
        change: bool,
        accepted: bool,
    ) -> Result<()> {
        let np = self.adapter.schema().n_params();
        if change || self.information.nrows() != np {
            self.information = DMatrix::zeros(np, np);
            self.looks = 0;
        }
        if accepted {
            let seen = noise.map(|c| (c, self.noise_m));
            self.information += look_information_seen(self.adapter.schema(), q, seen)?;
            self.looks += 1;
        }
        Ok(())
    }

    /// `schema` with the posterior recorded in its training record (none while no look is
    /// held).
    fn with_posterior(&self, mut schema: Schema) -> Schema {
        let details = &mut schema.meta.training.details;
        if self.looks == 0 {
            details.remove(POSTERIOR_KEY);
        } else {
            let r = PosteriorRecord {
                noise_m: self.noise_m,
                looks: self.looks,
                information: self.information.transpose().as_slice().to_vec(),
            };
            details.insert(POSTERIOR_KEY.into(), serde_json::json!(r));
        }
        schema
    }
}

impl Engine {
    /// Take one observation of the body (the schema's joints and its points as seen) and follow
    /// it; the bodies are rebuilt from the followed schema. Refused without a chain schema.
    pub fn observe(&self, payload: &[u8]) -> std::result::Result<(), FieldError> {
        self.observe_all([payload])
            .pop()
            .expect("one result per observation")
    }

    /// [`Engine::observe`] for observations in the order given, with the bodies rebuilt once,
    /// after the last one that moved the schema: a burst costs one rebuild. One result each.
    pub fn observe_all<'p>(
        &self,
        payloads: impl IntoIterator<Item = &'p [u8]>,
    ) -> Vec<std::result::Result<(), FieldError>> {
        let Some(follow) = &self.follow else {
            let no = || {
                Err(FieldError::new(
                    "observations",
                    "this service's body is not a kinematic-chain schema; it cannot follow the body",
                ))
            };
            return payloads.into_iter().map(|_| no()).collect();
        };
        let mut f = follow.lock().expect("follow lock");
        let results = self.observe_locked(&mut f, payloads);
        *self.agreement.write().expect("agreement lock") = f.agreement();
        results
    }

    /// [`Engine::observe_all`] with the follower's lock held.
    fn observe_locked<'p>(
        &self,
        f: &mut Follow,
        payloads: impl IntoIterator<Item = &'p [u8]>,
    ) -> Vec<std::result::Result<(), FieldError>> {
        let mut results = Vec::new();
        // The observation after which the schema last moved, to carry a failed rebuild.
        let mut moved = None;
        for payload in payloads {
            match Engine::observe_one(f, payload) {
                Ok(true) => {
                    moved = Some(results.len());
                    results.push(Ok(()));
                }
                Ok(false) => results.push(Ok(())),
                Err(e) => results.push(Err(e)),
            }
        }
        let Some(last) = moved else {
            return results;
        };
        let mut schema = f.with_posterior(f.schema.clone());
        schema.map = SchemaMap::Chain(f.adapter.schema().clone());
        let rebuilt = Engine::configs(&self.builder.clone().schema(schema.clone()));
        match rebuilt {
            Ok(configs) => {
                *self.configs.write().expect("configs lock") = Arc::new(configs);
                f.schema = schema;
                if let Err(e) = self.save_version(f, "observations") {
                    f.last_error = Some(e.to_string());
                    results[last] = Err(FieldError::new("observations", e.to_string()));
                }
            }
            Err(e) => {
                f.last_error = Some(e.to_string());
                results[last] = Err(FieldError::new("observations", e.to_string()));
            }
        }
        results
    }

    /// Feeds one observation to the filter and counts it; whether the schema moved.
    fn observe_one(f: &mut Follow, payload: &[u8]) -> std::result::Result<bool, FieldError> {
        let result = (|| {
            let obs: Observation = parse(payload)?;
            if let Some(id) = &obs.id {
                if id.is_empty() || id.len() > MAX_OBSERVATION_ID {
                    return Err(FieldError::new(
                        "id",
                        format!("{} bytes: give 1 to {MAX_OBSERVATION_ID}", id.len()),
                    ));
                }
                if f.ids.contains(id) {
                    return Ok(None);
                }
            }
            let (n, p) = (f.schema.meta.joints.len(), f.schema.points().len());
            if obs.joints.len() != n {
                return Err(FieldError::new(
                    "joints",
                    format!(
                        "{} values given; the schema's joints are {n} ({})",
                        obs.joints.len(),
                        f.schema.meta.joints.join(", ")
                    ),
                ));
            }
            if obs.seen_m.len() != p {
                return Err(FieldError::new(
                    "seen_m",
                    format!(
                        "{} points given; the schema's points are {p} ({})",
                        obs.seen_m.len(),
                        f.schema.points().join(", ")
                    ),
                ));
            }
            let announced = match obs.change.as_deref() {
                None => None,
                Some("tool") => Some(vec![ChangedPart::Tool]),
                Some("any") => Some(Vec::new()),
                Some(other) => {
                    return Err(FieldError::new(
                        "change",
                        format!(
                            "'{}': give tool (a tool was grasped or let go) or any (the body \
                             changed some other way)",
                            crate::logs::clip_to(other, 64)
                        ),
                    ));
                }
            };
            let seen: Vec<f64> = obs.seen_m.iter().flatten().copied().collect();
            let noise: Option<Vec<f64>> = match &obs.covariance_m2 {
                None => None,
                Some(c) if c.len() != p => {
                    return Err(FieldError::new(
                        "covariance_m2",
                        format!("{} matrices given; the schema's points are {p}", c.len()),
                    ));
                }
                Some(c) => {
                    let flat: Vec<f64> = c.iter().flatten().flatten().copied().collect();
                    crate::schema::chain_fit::check_covariances(&flat)
                        .map_err(|e| FieldError::new("covariance_m2", e.to_string()))?;
                    Some(flat)
                }
            };
            let step = f
                .judge(&obs.joints, &seen, noise.as_deref(), announced.as_deref())
                .map_err(|e| FieldError::new("observations", e.to_string()))?;
            if let Some(id) = obs.id {
                f.remember(&id);
                f.unsaved_ids.push(id);
            }
            Ok(Some(step))
        })();
        let step = match result {
            Ok(None) => {
                f.duplicates += 1;
                return Ok(false);
            }
            Ok(Some(Judged::Held(fate))) => {
                f.observations += 1;
                f.quarantined += u64::from(fate == Fate::Quarantined);
                return Ok(false);
            }
            Ok(Some(Judged::Followed(step))) => {
                f.observations += 1;
                step
            }
            Err(e) => {
                f.observations += 1;
                f.malformed += 1;
                // The peer's text in it is clipped where it is quoted; this bounds the rest.
                let why = format!("{}: {}", e.field, e.message);
                f.last_error = Some(crate::logs::clip_to(&why, 1024).into_owned());
                return Err(e);
            }
        };
        f.changes += u64::from(step.change);
        if step.accepted {
            f.accepted += 1;
        } else {
            f.rejected += 1;
        }
        Ok(step.accepted || step.change)
    }

    /// Counts `n` observations left to the fleet's leader.
    pub fn left_to_leader(&self, n: usize) {
        if let Some(f) = &self.follow {
            f.lock().expect("follow lock").left += n as u64;
        }
    }

    /// Reports `error` as the last on `schema` (a version another instance sent that could not
    /// be taken).
    pub fn note_error(&self, error: &str) {
        if let Some(f) = &self.follow {
            f.lock().expect("follow lock").last_error =
                Some(crate::logs::clip_to(error, 1024).into_owned());
        }
    }

    /// How well the last observations agreed with the followed schema (`None` without one, or
    /// before any observation). Read from the copy the follower leaves after each batch: a
    /// reach never waits for the follower.
    pub fn agreement(&self) -> Option<ObservedAgreement> {
        self.agreement.read().expect("agreement lock").clone()
    }

    /// The schema as it now stands, and what following the body has done.
    pub fn schema_reply(&self) -> SchemaReply {
        let Some(follow) = &self.follow else {
            return SchemaReply {
                kind: if self.schema.is_some() {
                    "learnt".into()
                } else {
                    "exact".into()
                },
                summary: self
                    .schema
                    .as_ref()
                    .and_then(|s| s["learnt"].as_str())
                    .unwrap_or("the exact kinematics")
                    .to_string(),
                follows: false,
                ..SchemaReply::default()
            };
        };
        let f = follow.lock().expect("follow lock");
        let c = f.adapter.schema();
        SchemaReply {
            kind: "chain".into(),
            summary: f.schema.summary(),
            follows: true,
            robot: f.schema.meta.robot.clone(),
            joints: f.schema.meta.joints.clone(),
            points: f.schema.points(),
            axes: c.joints.iter().map(|j| j.axis.into()).collect(),
            axis_points_m: c.joints.iter().map(|j| j.point.into()).collect(),
            effectors_m: c.effectors.iter().map(|e| e.point.into()).collect(),
            observations: f.observations,
            accepted: f.accepted,
            rejected: f.rejected,
            changes: f.changes,
            malformed: f.malformed,
            duplicates: f.duplicates,
            quarantined: f.quarantined,
            change_pending: f.trial.is_some(),
            version: self.version(),
            leader: None,
            left_to_leader: f.left,
            // Observations are dropped before the engine sees them: the service counts those.
            dropped: 0,
            last_error: f.last_error.clone(),
        }
    }
}
