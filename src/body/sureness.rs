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
