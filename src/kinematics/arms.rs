//! Two arms over a shared torso, as a robot file declares them (`[arms]`): which joints are the
//! torso, which are each arm's, each arm's hand, and the mirror rule by which one arm's schema
//! serves the other. The iCub's anatomy is data in `robots/icub.toml`, not code.

use crate::error::{Error, Result};

/// One side of the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The robot's right.
    Right,
    /// The robot's left.
    Left,
}

impl Side {
    /// The other side.
    pub fn other(self) -> Side {
        match self {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        }
    }
    /// `right` or `left`.
    pub fn name(self) -> &'static str {
        match self {
            Side::Right => "right",
            Side::Left => "left",
        }
    }
}

/// One arm: its own chain's joints (without the torso's) and points, the first its hand.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// The robot file's chain of the arm's own joints (`right_arm`).
    pub chain: String,
    /// The arm's joints, shoulder to wrist.
    pub joints: Vec<String>,
    /// The arm's points; the first is the hand a goal pulls.
    pub points: Vec<String>,
}

impl Arm {
    /// The hand: the arm's first point.
    pub fn hand(&self) -> &str {
        &self.points[0]
    }
}

/// Two arms over a shared torso, with the mirror rule when the robot file gives one.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoArms {
    /// The torso's joints, which both arms hang from.
    pub torso: Vec<String>,
    /// The right arm.
    pub right: Arm,
    /// The left arm.
    pub left: Arm,
    /// The mirror rule, when the file declares one: the left arm's points at posture q are the
    /// right arm's at q with these joints negated, mirrored in the root frame's y (and the other
    /// way round). Each arm joint corresponds to the other arm's joint at the same place, and so
    /// does each point.
    pub mirror_negates: Option<Vec<String>>,
}

impl TwoArms {
    /// The arm on `side`.
    pub fn arm(&self, side: Side) -> &Arm {
        match side {
            Side::Right => &self.right,
            Side::Left => &self.left,
        }
    }

    /// The side whose arm has this joint or point (`None`: the torso's, or neither arm's).
    pub fn side_of(&self, name: &str) -> Option<Side> {
        [Side::Right, Side::Left].into_iter().find(|&s| {
            let a = self.arm(s);
            a.joints.iter().any(|j| j == name) || a.points.iter().any(|p| p == name)
        })
    }

    /// The name on the other side: an arm's joint or point becomes the other arm's at the same
    /// place; the torso's and anything else stay as they are.
    pub fn mirrored_name(&self, name: &str) -> String {
        for side in [Side::Right, Side::Left] {
            let (own, other) = (self.arm(side), self.arm(side.other()));
            if let Some(i) = own.joints.iter().position(|j| j == name) {
                return other.joints[i].clone();
            }
            if let Some(i) = own.points.iter().position(|p| p == name) {
                return other.points[i].clone();
            }
        }
        name.to_string()
    }

    /// The torso's joints and the arm's, in that order: the arm's chain over the torso.
    pub fn arm_with_torso(&self, side: Side) -> Vec<String> {
        self.torso
            .iter()
            .chain(&self.arm(side).joints)
            .cloned()
            .collect()
    }

    /// Checks the pairing the mirror rule and the presets rely on: both arms have as many
    /// joints and points, no joint is in two places, and the negated joints are the robot's.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("[arms]: {m}")));
        for a in [&self.right, &self.left] {
            if a.points.is_empty() {
                return bad(format!("chain '{}' has no point to be the hand", a.chain));
            }
            if a.joints.is_empty() {
                return bad(format!("chain '{}' has no joint", a.chain));
            }
        }
        if self.right.joints.len() != self.left.joints.len()
            || self.right.points.len() != self.left.points.len()
        {
            return bad(format!(
                "the arms differ: '{}' has {} joints and {} points, '{}' {} and {}",
                self.right.chain,
                self.right.joints.len(),
                self.right.points.len(),
                self.left.chain,
                self.left.joints.len(),
                self.left.points.len()
            ));
        }
        let mut seen = std::collections::HashSet::new();
        for j in self
            .torso
            .iter()
            .chain(&self.right.joints)
            .chain(&self.left.joints)
        {
            if !seen.insert(j.as_str()) {
                return bad(format!(
                    "joint '{j}' is in more than one of the torso and the arms"
                ));
            }
        }
        if let Some(n) = &self.mirror_negates
            && let Some(j) = n.iter().find(|j| !seen.contains(j.as_str()))
        {
            return bad(format!(
                "mirror_negates names '{j}', which is not a joint of the torso or the arms"
            ));
        }
        Ok(())
    }
}
