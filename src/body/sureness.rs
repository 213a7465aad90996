//! How sure the body is of itself: the schema's posterior, the error it expects at a posture
//! and at a reach's end, and what its looks left unidentified.

use super::Body;
use crate::error::Result;
use crate::kinematics::Chain;
use crate::pmp::preset::Knowledge;
use crate::schema::uncertainty::{Observability, PointError, Posterior};

/// The posterior a body keeps: its schema's, when the file recorded one and the schema takes
/// the chain's joints in order (a two-arm body's schemas do not).
pub(super) fn posterior_of(knowledge: &Knowledge, chain: &Chain) -> Result<Option<Posterior>> {
    let Knowledge::Schema(s) = knowledge else {
        return Ok(None);
    };
    let joints: Vec<&str> = chain.joint_names().collect();
    if s.meta.joints != joints {
        return Ok(None);
    }
    s.posterior()
}

impl Body {
    /// The schema's posterior; `None` for the exact body, an MLP, or a schema file without one.
    pub fn posterior(&self) -> Option<&Posterior> {
        self.posterior.as_ref()
    }

    /// What the schema's looks identify; `None` without a posterior.
    pub fn observability(&self) -> Option<&Observability> {
        self.posterior.as_ref().map(Posterior::observability)
    }

    /// The error the body model expects of each of its points at posture `q` (in
    /// [`Body::joint_names`] order), 1σ and 95 % in mm; `None` without a posterior.
    pub fn predicted_error(&self, q: &[f64]) -> Result<Option<Vec<PointError>>> {
        self.check_posture(q)?;
        self.posterior
            .as_ref()
            .map(|p| p.predicted_error(q))
            .transpose()
    }

    /// Whether the body model is unsure at `q`: the first point's 95 % error beyond
    /// `tolerance_mm`, or its numbers not all identified there. `None` without a posterior.
    pub fn unsure_at(&self, q: &[f64], tolerance_mm: f64) -> Result<Option<bool>> {
        Ok(self
            .predicted_error(q)?
            .and_then(|e| e.first().copied())
            .map(|e| e.unidentified || e.p95_mm > tolerance_mm))
    }
}

/// How sure the body model is of where a reach ends: the error it expects of the goal's point
/// at the final posture, beside the goal's tolerance.
///
/// It qualifies the reach's [`Verdict`](super::Verdict), it does not replace it: a goal the body
/// model reached is reached in the body model, sure or not. Unsure says that the real body may
/// end farther from the goal than the tolerance, because the schema's own error there is larger.
#[derive(Debug, Clone, PartialEq)]
pub struct Sureness {
    /// The goal point the figures are of: of the goal's points, the one the schema is least sure
    /// of.
    pub point: String,
    /// Root mean square of its expected 3-D error (mm).
    pub sigma_mm: f64,
    /// The distance within which its true position lies with probability 0.95 (mm).
    pub p95_mm: f64,
    /// It moves with numbers no look has identified: its error is larger by an unknown amount.
    pub unidentified: bool,
    /// The goal's tolerance it is judged against (mm).
    pub tolerance_mm: f64,
    /// The 95 % radius exceeds the tolerance, or the point moves with unidentified numbers.
    pub unsure: bool,
}

impl Sureness {
    /// Why the body model is unsure, in words; `None` when it is sure.
    pub fn reason(&self) -> Option<String> {
        if !self.unsure {
            return None;
        }
        Some(if self.unidentified {
            format!(
                "the schema is unsure at the goal: {} moves with numbers its looks have not \
                 identified (its error is at least {:.2} mm at 95 %)",
                self.point, self.p95_mm
            )
        } else {
            format!(
                "the schema is unsure at the goal: {}'s expected error is {:.2} mm at 95 % \
                 (1σ {:.2} mm), beyond the tolerance of {} mm",
                self.point,
                self.p95_mm,
                self.sigma_mm,
                crate::io::shown(self.tolerance_mm)
            )
        })
    }
}

impl Body {
    /// How sure the body model is at posture `q` of the goal `points` (the least sure of those
    /// its schema predicts), against `tolerance_mm`. `None` without a posterior, or when no goal
    /// point is one of the schema's (a tool's tip, a grip).
    pub fn sureness_at(
        &self,
        q: &[f64],
        points: &[String],
        tolerance_mm: f64,
    ) -> Result<Option<Sureness>> {
        let (Some(posterior), Some(schema)) = (&self.posterior, self.schema()) else {
            return Ok(None);
        };
        self.check_posture(q)?;
        let errors = posterior.predicted_error(q)?;
        let names = schema.points();
        let worst = points
            .iter()
            .filter_map(|g| {
                let k = names.iter().position(|n| n == g)?;
                errors.get(k).map(|e| (g, *e))
            })
            .max_by(|a, b| {
                (a.1.unidentified, a.1.p95_mm)
                    .partial_cmp(&(b.1.unidentified, b.1.p95_mm))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
        Ok(worst.map(|(point, e)| Sureness {
            point: point.clone(),
            sigma_mm: e.sigma_mm,
            p95_mm: e.p95_mm,
            unidentified: e.unidentified,
            tolerance_mm,
            unsure: e.unidentified || e.p95_mm > tolerance_mm,
        }))
    }
}
