//! The trajectory file `reach --trajectory` writes (JSON, `bodyschema-trajectory/1`): the joint
//! motion of one reach, the points the body's model predicted along it, and the robot and
//! targets, so that `bodyschema view` can draw it without being told more. The same motion
//! can be written as a table (`.csv`, [`TrajectoryFile::to_csv`]), which nothing reads back.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The format tag.
pub const FORMAT: &str = "bodyschema-trajectory/1";

/// The most a trajectory file may hold.
pub const LIMIT: u64 = 256 << 20;

/// Where the robot of a trajectory comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum RobotSource {
    /// A built-in robot, by name (`icub`, `staubli-tx90l`).
    Builtin {
        /// Its name.
        builtin: String,
    },
    /// A URDF file, with the chain's base link and tip links.
    Urdf {
        /// The file, as it was given.
        urdf: String,
        /// The base link.
        base: String,
        /// The tip links.
        tips: Vec<String>,
    },
}

/// One sample of a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// The posture, in [`TrajectoryFile::joints`] order (rad, or m for a prismatic joint).
    pub q_rad: Vec<f64>,
    /// Each point where the body's model (schema or exact) puts it (mm).
    pub points_mm: BTreeMap<String, [f64; 3]>,
}

/// A recorded reach.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryFile {
    /// [`FORMAT`].
    pub format: String,
    /// The robot; absent in older files (`bodyschema view` then needs `--robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotSource>,
    /// How the body knew itself: `exact`, or the schema's summary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub knowledge: Option<String>,
    /// The joints moved, by the robot's names.
    pub joints: Vec<String>,
    /// The points recorded.
    pub points: Vec<String>,
    /// The target of each driven point (mm).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub targets_mm: BTreeMap<String, [f64; 3]>,
    /// Where each point's schema was learnt (mm: x min, x max, y min, y max, z min, z max): the
    /// volume a learnt reach is trusted in.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub trusted_box_mm: BTreeMap<String, [f64; 6]>,
    /// The samples, in time order.
    pub samples: Vec<Sample>,
}

impl TrajectoryFile {
    /// Checks what a reader relies on: the format tag, sample sizes, increasing finite times and
    /// finite values. Errors name the file's field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(m));
        if self.format != FORMAT {
            return bad(format!("format: '{}' is not {FORMAT}", self.format));
        }
        if self.samples.is_empty() {
            return bad("samples: none".into());
        }
        let mut last = f64::NEG_INFINITY;
        for (i, s) in self.samples.iter().enumerate() {
            if !s.t.is_finite() || s.t < last {
                return bad(format!(
                    "samples[{i}].t: {} does not follow {last} (times must be finite and increase)",
                    s.t
                ));
            }
            last = s.t;
            if s.q_rad.len() != self.joints.len() {
                return bad(format!(
                    "samples[{i}].q_rad: {} values for {} joints",
                    s.q_rad.len(),
                    self.joints.len()
                ));
            }
            if let Some(k) = s.q_rad.iter().position(|v| !v.is_finite()) {
                return bad(format!("samples[{i}].q_rad[{k}]: not finite"));
            }
            for (name, p) in &s.points_mm {
                if !self.points.contains(name) {
                    return bad(format!("samples[{i}].points_mm.{name}: not one of points"));
                }
                if p.iter().any(|v| !v.is_finite()) {
                    return bad(format!("samples[{i}].points_mm.{name}: not finite"));
                }
            }
        }
        for (name, p) in &self.targets_mm {
            if p.iter().any(|v| !v.is_finite()) {
                return bad(format!("targets_mm.{name}: not finite"));
            }
        }
        for (name, b) in &self.trusted_box_mm {
            if b.iter().any(|v| !v.is_finite()) || (0..3).any(|k| b[2 * k] > b[2 * k + 1]) {
                return bad(format!(
                    "trusted_box_mm.{name}: {b:?} is not a box (x min, x max, y min, y max, z \
                     min, z max; finite, each min at most its max)"
                ));
            }
        }
        Ok(())
    }

    /// Reads and validates a trajectory file; errors name the file and the field.
    pub fn read(path: &Path) -> Result<TrajectoryFile> {
        let text = super::read_text(path, LIMIT, "trajectory file")?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let file: TrajectoryFile = serde_path_to_error::deserialize(de).map_err(|e| {
            Error::Invalid(format!("{}: {}: {}", path.display(), e.path(), e.inner()))
        })?;
        file.validate()
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        Ok(file)
    }

    /// Writes the file atomically (pretty JSON).
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        super::write_atomic(path, text.as_bytes())
    }

    /// The motion as a table: `t_s`, `<joint>_rad` per joint, then `<point>_x_mm`, `_y_mm`,
    /// `_z_mm` per point, one row per sample (6, 7 and 4 decimals). Prismatic joints are in m,
    /// though the column still ends in `_rad`.
    pub fn to_csv(&self) -> String {
        let mut text = String::from("t_s");
        for j in &self.joints {
            text += &format!(",{j}_rad");
        }
        for p in &self.points {
            for ax in ["x", "y", "z"] {
                text += &format!(",{p}_{ax}_mm");
            }
        }
        text.push('\n');
        for s in &self.samples {
            text += &format!("{:.6}", s.t);
            for v in &s.q_rad {
                text += &format!(",{v:.7}");
            }
            for p in &self.points {
                let x = s.points_mm.get(p).copied().unwrap_or([f64::NAN; 3]);
                for v in x {
                    text += &format!(",{v:.4}");
                }
            }
            text.push('\n');
        }
        text
    }

    /// Writes the motion by `path`'s extension: `.json` the trajectory file, `.csv` the table
    /// ([`TrajectoryFile::to_csv`]); any other extension is refused before anything is written.
    pub fn write_as(&self, path: &Path) -> Result<()> {
        match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
            "json" => self.write(path),
            "csv" => super::write_atomic(path, self.to_csv().as_bytes()),
            other => Err(Error::Invalid(format!(
                "{}: extension '{other}' is not csv or json",
                path.display()
            ))),
        }
    }
}
