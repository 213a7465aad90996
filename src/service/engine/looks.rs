//! Learning by looking driven from outside, through the service: `next_looks` answers where to
//! look from next ([`crate::observe::active::next_looks`] on the service's posterior), and
//! `predicted_error` the error the followed schema expects at a posture. What the robot then
//! reads and sees comes back on `observations` ([`Engine::observe`]), and the posterior absorbs
//! it.

use std::collections::BTreeMap;

use super::Engine;
use crate::kinematics::Limits;
use crate::observe::active::{LookParams, next_looks};
use crate::observe::feasible::LookCheck;
use crate::schema::uncertainty::Posterior;
use crate::service::protocol::*;

type Reply<T> = std::result::Result<T, FieldError>;

/// What a query about looks needs of the follower: its posterior, joints and points, and the
/// looks it holds.
struct Held {
    posterior: Posterior,
    joints: Vec<String>,
    points: Vec<String>,
    looks: usize,
    observations: u64,
}

impl Engine {
    /// The follower's posterior and what goes with it, taken under its lock.
    fn held(&self) -> Reply<Held> {
        let Some(follow) = &self.follow else {
            return Err(FieldError::new(
                "request",
                "this service's body is not a kinematic-chain schema: it follows no posterior \
                 of the body's numbers",
            ));
        };
        let f = follow.lock().expect("follow lock");
        let posterior = f
            .posterior()
            .map_err(|e| FieldError::new("request", e.to_string()))?;
        Ok(Held {
            posterior,
            joints: f.joints().to_vec(),
            points: f.points(),
            looks: f.looks(),
            observations: f.observations(),
        })
    }

    /// The limits of `joints` (the schema's), by name among the robot's.
    fn limits_of(&self, joints: &[String]) -> Reply<Vec<Limits>> {
        joints
            .iter()
            .map(|j| {
                let i = self.joints.iter().position(|n| n == j).ok_or_else(|| {
                    FieldError::new(
                        "request",
                        format!("the schema's joint '{j}' is not one of the robot's"),
                    )
                })?;
                Ok(self.limits[i])
            })
            .collect()
    }

    /// Answers `next_looks`: the postures whose looks would most reduce the error the schema
    /// expects over the focus ranges, from the service's posterior.
    pub fn next_looks(&self, req: &NextLooksRequest) -> Reply<NextLooksReply> {
        let count = req.count.unwrap_or(1);
        if count == 0 || count > MAX_NEXT_LOOKS {
            return Err(FieldError::new(
                "count",
                format!("{count} looks asked for; ask for 1 to {MAX_NEXT_LOOKS}"),
            ));
        }
        let held = self.held()?;
        let limits = self.limits_of(&held.joints)?;
        let focus = match &req.focus_rad {
            None => None,
            Some(ranges) => Some(focus_ranges(ranges, &held.joints, &limits)?),
        };
        let focus_points = match &req.focus_points {
            None => Vec::new(),
            Some(names) if names.is_empty() => {
                return Err(FieldError::new(
                    "focus_points",
                    "no point named; leave it out for every point",
                ));
            }
            Some(names) => names
                .iter()
                .map(|n| {
                    held.points.iter().position(|p| p == n).ok_or_else(|| {
                        FieldError::new(
                            "focus_points",
                            format!(
                                "no point '{}' in the schema; it sees {}",
                                crate::logs::clip_to(n, 64),
                                held.points.join(", ")
                            ),
                        )
                    })
                })
                .collect::<Reply<Vec<usize>>>()?,
        };
        // A new draw of candidates after each observation; the same answer without one.
        let params = LookParams {
            seed: 1 ^ held.observations.wrapping_mul(0x9e37_79b9),
            focus_points,
            ..LookParams::default()
        };
        let configs = self.bodies();
        let chain = configs[self.full].body.chain();
        let check = match req.link_radius_mm {
            None => LookCheck::default(),
            Some(mm) => {
                let check = LookCheck {
                    view: None,
                    link_radius: Some(mm * 1e-3),
                };
                check
                    .validate()
                    .map_err(|e| FieldError::new("link_radius_mm", e.to_string()))?;
                if !chain
                    .joint_names()
                    .eq(held.joints.iter().map(String::as_str))
                {
                    return Err(FieldError::new(
                        "link_radius_mm",
                        "the schema's joints are not the body's chain: its links are not known",
                    ));
                }
                check
            }
        };
        let accept = |q: &[f64]| check.accepts_by(chain, None, q);
        let chosen = next_looks(
            &held.posterior,
            &limits,
            focus.as_deref(),
            count,
            &params,
            &accept,
        )
        .map_err(|e| FieldError::new("request", e.to_string()))?;
        let looks = chosen
            .into_iter()
            .map(|c| NextLook {
                position_rad: held.joints.iter().cloned().zip(c.q.clone()).collect(),
                q_rad: c.q,
                gain_mm2: c.gain_mm2,
            })
            .collect();
        Ok(NextLooksReply {
            joints: held.joints,
            looks,
            posterior_looks: held.looks,
        })
    }

    /// Answers `predicted_error`: the error the followed schema expects of each of its points
    /// at a posture (the current one by default), from the service's posterior.
    pub fn predicted_error(&self, req: &PredictedErrorRequest) -> Reply<PredictedErrorReply> {
        let held = self.held()?;
        let limits = self.limits_of(&held.joints)?;
        let q = match &req.q_rad {
            Some(named) => posture_by_name(named, &held.joints, &limits)?,
            None => {
                let current = self.current();
                held.joints
                    .iter()
                    .map(|j| {
                        let i = self.joints.iter().position(|n| n == j).expect("checked");
                        current[i]
                    })
                    .collect()
            }
        };
        let errors = held
            .posterior
            .predicted_error(&q)
            .map_err(|e| FieldError::new("q_rad", e.to_string()))?;
        let obs = held.posterior.observability();
        Ok(PredictedErrorReply {
            points: held
                .points
                .iter()
                .cloned()
                .zip(errors.iter().map(|e| PointErrorReply {
                    sigma_mm: e.sigma_mm,
                    p95_mm: e.p95_mm,
                    unidentified: e.unidentified,
                }))
                .collect(),
            joints: held.joints,
            q_rad: q,
            posterior_looks: held.looks,
            numbers: obs.numbers,
            rank: obs.rank,
            unidentified: obs.unidentified.iter().map(|u| u.to_string()).collect(),
        })
    }
}

/// The focus ranges of a request: each joint's limits unless named; a name that is not one of
/// `joints`, or a range that is not finite, reversed or beyond the joint's limits, is refused.
fn focus_ranges(
    ranges: &BTreeMap<String, [f64; 2]>,
    joints: &[String],
    limits: &[Limits],
) -> Reply<Vec<Limits>> {
    let mut focus = limits.to_vec();
    for (name, [lo, hi]) in ranges {
        let field = format!("focus_rad.{name}");
        let Some(j) = joints.iter().position(|n| n == name) else {
            return Err(FieldError::new(
                field,
                format!(
                    "'{name}' is not one of the schema's joints ({})",
                    joints.join(", ")
                ),
            ));
        };
        let l = limits[j];
        if !(lo.is_finite() && hi.is_finite() && lo <= hi && *lo >= l.min && *hi <= l.max) {
            return Err(FieldError::new(
                field,
                format!(
                    "[{lo}, {hi}] is not a range [min, max] within the joint's limits [{}, {}]",
                    l.min, l.max
                ),
            ));
        }
        focus[j] = Limits { min: *lo, max: *hi };
    }
    Ok(focus)
}

/// A posture given by joint name: every one of `joints`, each finite and within its limits; a
/// name that is not one of them is refused.
fn posture_by_name(
    named: &BTreeMap<String, f64>,
    joints: &[String],
    limits: &[Limits],
) -> Reply<Vec<f64>> {
    if let Some(other) = named.keys().find(|k| !joints.contains(k)) {
        return Err(FieldError::new(
            format!("q_rad.{other}"),
            format!(
                "'{other}' is not one of the schema's joints ({})",
                joints.join(", ")
            ),
        ));
    }
    joints
        .iter()
        .zip(limits)
        .map(|(j, l)| {
            let field = format!("q_rad.{j}");
            let v = *named
                .get(j)
                .ok_or_else(|| FieldError::new(&field, "missing: give every schema joint"))?;
            if !(v.is_finite() && v >= l.min && v <= l.max) {
                return Err(FieldError::new(
                    field,
                    format!(
                        "{v} is not finite or outside the joint's limits [{}, {}]",
                        l.min, l.max
                    ),
                ));
            }
            Ok(v)
        })
        .collect()
}
