//! A kinematic-chain schema followed online from observations: each one is fed to the filter,
//! and the bodies are rebuilt from the followed schema once per burst. The service keeps its
//! own posterior of the followed schema's numbers: the schema file's information, with each
//! accepted observation's JᵀJ added (a detected change of the body starts it afresh, since the
//! looks before it are of another body). The rebuilt bodies' schema carries it, so reach and
//! imagine answers and `next_looks` and `predicted_error` all use it.

use std::sync::Arc;

use nalgebra::DMatrix;

use super::Engine;
use crate::Result;
use crate::schema::adapt::{AdaptParams, ChainAdapter};
use crate::schema::uncertainty::{POSTERIOR_KEY, Posterior, PosteriorRecord, look_information};
use crate::schema::{Schema, SchemaMap};
use crate::service::protocol::*;

/// A kinematic-chain schema followed online from observations.
pub(super) struct Follow {
    schema: Schema,
    adapter: ChainAdapter,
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

    /// Looks the posterior holds.
    pub(super) fn looks(&self) -> usize {
        self.looks
    }

    /// Observations received, malformed ones included.
    pub(super) fn observations(&self) -> u64 {
        self.observations
    }

    /// Takes what an observation from `q` did into the posterior: a change starts it afresh,
    /// an accepted look adds its information at the followed schema.
    fn absorb(&mut self, q: &[f64], change: bool, accepted: bool) -> Result<()> {
        let np = self.adapter.schema().n_params();
        if change || self.information.nrows() != np {
            self.information = DMatrix::zeros(np, np);
            self.looks = 0;
        }
        if accepted {
            self.information += look_information(self.adapter.schema(), q)?;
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
        let mut results = Vec::new();
        // The observation after which the schema last moved, to carry a failed rebuild.
        let mut moved = None;
        for payload in payloads {
            match Engine::observe_one(&mut f, payload) {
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
            let seen: Vec<f64> = obs.seen_m.iter().flatten().copied().collect();
            let step = f
                .adapter
                .observe(&obs.joints, &seen)
                .map_err(|e| FieldError::new("observations", e.to_string()))?;
            f.absorb(&obs.joints, step.change, step.accepted)
                .map_err(|e| FieldError::new("observations", e.to_string()))?;
            if let Some(id) = obs.id {
                if f.id_order.len() == REMEMBERED_IDS {
                    let oldest = f.id_order.pop_front().expect("a full queue");
                    f.ids.remove(&oldest);
                }
                f.ids.insert(id.clone());
                f.id_order.push_back(id);
            }
            Ok(Some(step))
        })();
        let step = match result {
            Ok(None) => {
                f.duplicates += 1;
                return Ok(false);
            }
            Ok(Some(step)) => {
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
            // Observations are dropped before the engine sees them: the service counts those.
            dropped: 0,
            last_error: f.last_error.clone(),
        }
    }
}
