//! The robot's current posture: where requests start unless they say, set by joint states.

use super::Engine;
use crate::service::protocol::*;

/// The current posture and where it came from.
pub(super) struct Posture {
    pub(super) q: Vec<f64>,
    pub(super) source: StartSource,
}

/// What the joint states did.
#[derive(Default)]
pub(super) struct JointStateStats {
    pub(super) received: u64,
    pub(super) rejected: u64,
    pub(super) last_error: Option<String>,
}

impl Engine {
    /// The current posture (rad, `info.joints` order).
    pub fn current(&self) -> Vec<f64> {
        self.posture.read().expect("posture lock").q.clone()
    }

    /// Checks a full posture against the limits; `field` names it in errors.
    pub(super) fn check_full(&self, field: &str, q: &[f64]) -> std::result::Result<(), FieldError> {
        if q.len() != self.joints.len() {
            return Err(FieldError::new(
                field,
                format!(
                    "{} values given; the robot's joints are {} ({})",
                    q.len(),
                    self.joints.len(),
                    self.joints.join(", ")
                ),
            ));
        }
        for (i, ((v, l), name)) in q.iter().zip(&self.limits).zip(&self.joints).enumerate() {
            if !v.is_finite() || !l.contains(*v) {
                return Err(FieldError::new(
                    format!("{field}[{i}]"),
                    format!(
                        "{v} rad for {name} is outside its limits [{:.4}, {:.4}] rad",
                        l.min, l.max
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Where a request starts: the posture it gives (checked), else the current one.
    pub(super) fn start(
        &self,
        given: &Option<Vec<f64>>,
    ) -> std::result::Result<(Vec<f64>, StartSource), FieldError> {
        match given {
            Some(q) => {
                self.check_full("start_rad", q)?;
                Ok((q.clone(), StartSource::Request))
            }
            None => {
                let p = self.posture.read().expect("posture lock");
                Ok((p.q.clone(), p.source))
            }
        }
    }

    /// Applies a joint state message and returns it as read; a bad one changes nothing and is
    /// counted.
    pub fn joint_states(&self, payload: &[u8]) -> std::result::Result<JointStates, FieldError> {
        let r = self.apply_joint_states(payload);
        let mut st = self.stats.lock().expect("stats lock");
        match &r {
            Ok(_) => st.received += 1,
            Err(e) => {
                st.rejected += 1;
                // The peer's text in it is clipped where it is quoted; this bounds the rest.
                st.last_error = Some(crate::logs::clip_to(&e.to_string(), 1024).into_owned());
            }
        }
        r
    }

    fn apply_joint_states(&self, payload: &[u8]) -> std::result::Result<JointStates, FieldError> {
        let js: JointStates = parse(payload)?;
        let mut q = self.current();
        match &js.name {
            None => {
                self.check_full("position_rad", &js.position_rad)?;
                q.clone_from(&js.position_rad);
            }
            Some(names) => {
                let mut seen = std::collections::HashSet::with_capacity(names.len());
                for (i, n) in names.iter().enumerate() {
                    if !seen.insert(n.as_str()) {
                        return Err(FieldError::new(
                            format!("name[{i}]"),
                            format!("joint '{}' is named twice", crate::logs::clip(n)),
                        ));
                    }
                }
                if names.len() != js.position_rad.len() {
                    return Err(FieldError::new(
                        "position_rad",
                        format!(
                            "{} positions for {} names",
                            js.position_rad.len(),
                            names.len()
                        ),
                    ));
                }
                for (k, (n, v)) in names.iter().zip(&js.position_rad).enumerate() {
                    let i = self.joints.iter().position(|j| j == n).ok_or_else(|| {
                        FieldError::new(
                            format!("name[{k}]"),
                            format!(
                                "'{}' is not a joint of {}",
                                crate::logs::clip(n),
                                self.robot
                            ),
                        )
                    })?;
                    let l = self.limits[i];
                    if !v.is_finite() || !l.contains(*v) {
                        return Err(FieldError::new(
                            format!("position_rad[{k}]"),
                            format!(
                                "{v} rad for {n} is outside its limits [{:.4}, {:.4}] rad",
                                l.min, l.max
                            ),
                        ));
                    }
                    q[i] = *v;
                }
            }
        }
        let mut p = self.posture.write().expect("posture lock");
        p.q = q;
        p.source = StartSource::JointStates;
        drop(p);
        Ok(js)
    }
}
