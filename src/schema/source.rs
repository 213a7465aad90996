//! Where a schema's data come from: a data set read from disk (checked against the robot named
//! beside it, or described by its own sidecar), or the robot's chain babbled on the fly; with the
//! robot's description when it is known, so the learnt schema can be scored against it.

use std::path::PathBuf;

use crate::babble::{Aabb, BabbleParams, Dataset, babble};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Limits, builtin};

/// Babbling a chain on the fly.
#[derive(Debug, Clone)]
pub struct Babbling {
    /// The chain to babble (its model is the robot's description).
    pub chain: Chain,
    /// The points to record; empty: the chain's main (first) point.
    pub points: Vec<String>,
    /// Postures to record; `None`: the default of the kind of schema learnt.
    pub samples: Option<usize>,
    /// Seed of the postures.
    pub seed: u64,
    /// Keep only postures whose points all lie in this box of the root frame (mm):
    /// `[xmin, xmax, ymin, ymax, zmin, zmax]`.
    pub box_mm: Option<[f64; 6]>,
    /// Sample each joint in this range instead of its full limits (rad or m).
    pub ranges: Option<Vec<Limits>>,
    /// Also record three markers this far (m) along the hand point's frame axes
    /// (`<hand>+x`, `+y`, `+z`, as [`crate::kinematics::Model::with_markers`] places them), so
    /// the schema learns the hand's orientation and takes pose goals
    /// ([`crate::body::BodyBuilder::pose_goals`] with the same lever). The hand is the one point
    /// given, or the chain's main point.
    pub pose_markers_m: Option<f64>,
}

impl Babbling {
    /// Babble `chain` at its main point: the sample count of the kind learnt, seed 1, no box,
    /// the whole joint range.
    pub fn new(chain: Chain) -> Babbling {
        Babbling {
            chain,
            points: Vec::new(),
            samples: None,
            seed: 1,
            box_mm: None,
            ranges: None,
            pose_markers_m: None,
        }
    }
}

/// The data a schema is learnt from.
#[derive(Debug, Clone)]
pub enum DataSource {
    /// Babble a chain on the fly.
    Babble(Babbling),
    /// Read a data set (`bodyschema babble`'s CSV, or any CSV of that layout).
    File {
        /// The CSV file.
        path: PathBuf,
        /// The robot named beside it: the data must be of its chain, and a CSV without its
        /// sidecar takes robot, chain and joint units from it. Without it, the description is
        /// the built-in robot the sidecar names, when there is one.
        robot: Option<Chain>,
    },
}

/// A data set ready to learn from.
#[derive(Debug, Clone)]
pub struct LearningData {
    /// The samples and their provenance.
    pub data: Dataset,
    /// What the data are, in words (recorded in the schema's training record).
    pub description: String,
    /// The robot's description with the data's points, when it is known: the schema is scored
    /// against it, and a chain schema learns which joints carry each point from it.
    pub body: Option<Chain>,
    /// The lever of the hand's markers among the points (m), when they were babbled with them.
    pub pose_markers_m: Option<f64>,
}

impl DataSource {
    /// Babble or read the data; `default_samples` is the count babbled when
    /// [`Babbling::samples`] is `None`.
    pub fn load(&self, default_samples: usize) -> Result<LearningData> {
        match self {
            DataSource::File { path, robot } => read(path, robot.as_ref()),
            DataSource::Babble(b) => babbled(b, default_samples),
        }
    }
}

fn read(path: &std::path::Path, robot: Option<&Chain>) -> Result<LearningData> {
    let d = Dataset::read(path)?;
    let description = format!("data set {} ({} samples)", path.display(), d.len());
    LearningData::of_dataset(d, description, robot)
        .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))
}

impl LearningData {
    /// A data set already in memory, described in words, checked against `robot` (its chain)
    /// when it is named; without it, the description is the built-in robot and chain the data
    /// name, when there are such.
    pub fn of_dataset(
        mut d: Dataset,
        description: String,
        robot: Option<&Chain>,
    ) -> Result<LearningData> {
        let body = match robot {
            Some(chain) => {
                if !d.meta.robot.is_empty() && d.meta.robot != chain.model().name {
                    return Err(Error::Invalid(format!(
                        "the data set was babbled on robot '{}', not '{}'",
                        d.meta.robot,
                        chain.model().name
                    )));
                }
                let pts: Vec<&str> = d.meta.points.iter().map(String::as_str).collect();
                let chain = chain
                    .with_points(&pts)
                    .map_err(|e| Error::Invalid(format!("the data's points: {e}")))?;
                let joints: Vec<&str> = chain.joint_names().collect();
                if d.meta.joints != joints {
                    return Err(Error::Invalid(format!(
                        "the data's joints [{}] are not chain '{}''s [{}] (name its chain)",
                        d.meta.joints.join(", "),
                        chain.name(),
                        joints.join(", ")
                    )));
                }
                if d.meta.robot.is_empty() {
                    // A CSV without its sidecar: the robot named beside it says what body it is.
                    d.meta.robot = chain.model().name.clone();
                    d.meta.chain = chain.name().to_string();
                    d.meta.joint_units = chain
                        .joint_indices()
                        .iter()
                        .map(|&j| chain.model().joints[j].kind.unit().to_string())
                        .collect();
                }
                Some(chain)
            }
            None => match builtin::load(&d.meta.robot) {
                Ok(model) if !d.meta.chain.is_empty() => {
                    let pts: Vec<&str> = d.meta.points.iter().map(String::as_str).collect();
                    Chain::named(model, &d.meta.chain)
                        .and_then(|c| c.with_points(&pts))
                        .ok()
                }
                _ => None,
            },
        };
        Ok(LearningData {
            data: d,
            description,
            body,
            pose_markers_m: None,
        })
    }
}

fn babbled(b: &Babbling, default_samples: usize) -> Result<LearningData> {
    let main = || -> Result<String> {
        Ok(b.chain
            .point_names()
            .next()
            .ok_or_else(|| Error::Invalid(format!("chain '{}' has no point", b.chain.name())))?
            .to_string())
    };
    let chain = match (b.pose_markers_m, b.points.as_slice()) {
        (Some(lever), points) => {
            let hand = match points {
                [] => main()?,
                [p] => p.clone(),
                _ => {
                    return Err(Error::Invalid(format!(
                        "pose_markers_m: the markers go on one hand point; {} points were given ({})",
                        points.len(),
                        points.join(", ")
                    )));
                }
            };
            let model = b
                .chain
                .model()
                .with_markers(&hand, lever)
                .map_err(|e| Error::Invalid(format!("pose_markers_m: {e}")))?;
            let pts: Vec<String> = std::iter::once(hand.clone())
                .chain(crate::kinematics::marker_names(&hand))
                .collect();
            let pts: Vec<&str> = pts.iter().map(String::as_str).collect();
            Chain::named(std::sync::Arc::new(model), b.chain.name())?.with_points(&pts)?
        }
        (None, []) => b.chain.with_points(&[&main()?])?,
        (None, points) => {
            let pts: Vec<&str> = points.iter().map(String::as_str).collect();
            b.chain.with_points(&pts)?
        }
    };
    let workspace = b
        .box_mm
        .map(|v| {
            let m = v.map(|v| v * 1e-3);
            Aabb::new([m[0], m[2], m[4]], [m[1], m[3], m[5]])
        })
        .transpose()?;
    let samples = b.samples.unwrap_or(default_samples);
    let data = babble(
        &chain,
        &BabbleParams {
            samples,
            seed: b.seed,
            workspace,
            ranges: b.ranges.clone(),
            ..BabbleParams::default()
        },
    )?;
    let description = format!(
        "{} samples babbled uniformly in the joint limits of {} / {}{}, seed {}",
        samples,
        chain.model().name,
        chain.name(),
        match &b.box_mm {
            None => String::new(),
            Some(v) => format!(", kept inside the box {v:?} mm"),
        },
        b.seed
    );
    Ok(LearningData {
        data,
        description,
        body: Some(chain),
        pose_markers_m: b.pose_markers_m,
    })
}
