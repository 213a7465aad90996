//! Scenes users write (TOML, `bodyschema-scene/1`): the table, a fuse, a fuse box with its hole,
//! obstacles, the robot, the perception settings and the ranges random layouts are drawn from.
//! Two cells: the iCub alone (`robot = "icub"`: the right hand inserts, the left pushes; lengths
//! in mm in the iCub's root frame), and two industrial arms (`robot = "staubli-tx90l"` with a
//! `[pusher]`: one arm inserts, the other pushes; lengths in mm in the inserting arm's base
//! frame).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::geometry::{MAX_MM, P3, Shape, in_scene};
use super::perception::PerceptionParams;
use crate::error::{Error, Result};

/// The format tag a scene file must carry.
pub const FORMAT: &str = "bodyschema-scene/1";

/// The built-in scenes.
pub const BUILTIN: [&str; 2] = ["icub-fuse-box", "staubli-fuse-box"];

/// The fuse: a cylinder standing on the table, to be picked and inserted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fuse {
    /// Where the fuse stands on the table (x, y; mm).
    pub position_mm: [f64; 2],
    /// Diameter (mm).
    pub diameter_mm: f64,
    /// Height (mm).
    pub height_mm: f64,
}

/// The fuse box: a box on the table with a hole in its top, for the fuse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuseBox {
    /// Centre of the box's footprint on the table (x, y; mm); the hole is in the middle of
    /// its top.
    pub position_mm: [f64; 2],
    /// Edge lengths x, y, z (mm).
    pub size_mm: P3,
    /// Diameter of the hole (mm).
    pub hole_diameter_mm: f64,
}

/// Ranges random layouts are drawn from (each [min, max], mm), for Monte-Carlo trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layouts {
    /// Range of the fuse's x (mm).
    pub fuse_x_mm: [f64; 2],
    /// Range of the fuse's y (mm).
    pub fuse_y_mm: [f64; 2],
    /// Range of the box centre's x (mm).
    pub box_x_mm: [f64; 2],
    /// Range of the box centre's y (mm).
    pub box_y_mm: [f64; 2],
    /// Smallest distance between the fuse and the box centre (mm).
    #[serde(default = "default_separation")]
    pub min_separation_mm: f64,
}

impl Layouts {
    /// Each range is `[min, max]` within the scene, the separation at least zero.
    fn validate(&self) -> Result<()> {
        let l = self;
        for (name, r) in [
            ("fuse_x_mm", l.fuse_x_mm),
            ("fuse_y_mm", l.fuse_y_mm),
            ("box_x_mm", l.box_x_mm),
            ("box_y_mm", l.box_y_mm),
        ] {
            if !(in_scene(r[0]) && in_scene(r[1]) && r[0] <= r[1]) {
                return Err(Error::Invalid(format!(
                    "layouts.{name} = {r:?}: must be [min, max] with min ≤ max, within \
                     ±{MAX_MM} mm"
                )));
            }
        }
        let d = l.min_separation_mm;
        if !(in_scene(d) && d >= 0.0) {
            return Err(Error::Invalid(format!(
                "layouts.min_separation_mm = {d:?}: must be ≥ 0 and at most {MAX_MM} mm"
            )));
        }
        Ok(())
    }
}

fn default_separation() -> f64 {
    100.0
}

/// The second arm of an industrial cell, the one that pushes: where its base stands in the
/// inserting arm's base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pusher {
    /// Its base's origin (mm).
    pub base_mm: P3,
    /// Its base's turn about the vertical (deg).
    pub yaw_deg: f64,
}

/// The robots a cell can be built from.
pub const CELL_ROBOTS: [&str; 2] = ["icub", "staubli-tx90l"];

/// A scene: the cell, its objects and obstacles, how it is seen, and how random layouts vary it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The format tag, [`FORMAT`].
    pub format: String,
    /// The scene's name, which also names its output folder: letters, digits, `-`, `_` and `.`.
    pub name: String,
    /// The robot (built in): "icub" (both arms and the torso) or "staubli-tx90l" (two arms,
    /// with `[pusher]`).
    pub robot: String,
    /// The pushing arm of a two-arm industrial cell; absent for the iCub.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pusher: Option<Pusher>,
    /// Height of the table top (mm).
    pub table_z_mm: f64,
    /// The fuse.
    pub fuse: Fuse,
    /// The fuse box.
    pub fuse_box: FuseBox,
    /// Obstacles the paths must clear.
    #[serde(default)]
    pub obstacle: Vec<Shape>,
    /// How the simulated vision errs: its shared bias and independent noise.
    #[serde(default)]
    pub perception: PerceptionParams,
    /// Ranges for random layouts (Monte-Carlo trials); `None`: the scene as written only.
    #[serde(default)]
    pub layouts: Option<Layouts>,
}

impl Scene {
    /// The paper's iCub cell: a fuse on the right, a fuse box that may lie out of the right
    /// hand's reach (then the left hand pushes it closer).
    pub fn icub_cell() -> Scene {
        Scene {
            format: FORMAT.into(),
            name: "icub-fuse-box".into(),
            robot: "icub".into(),
            pusher: None,
            table_z_mm: -60.0,
            fuse: Fuse {
                position_mm: [-330.0, 110.0],
                diameter_mm: 15.0,
                height_mm: 30.0,
            },
            fuse_box: FuseBox {
                position_mm: [-300.0, -70.0],
                size_mm: [60.0, 60.0, 25.0],
                hole_diameter_mm: 25.0,
            },
            obstacle: Vec::new(),
            perception: PerceptionParams::default(),
            layouts: Some(Layouts {
                fuse_x_mm: [-380.0, -260.0],
                fuse_y_mm: [60.0, 140.0],
                box_x_mm: [-360.0, -240.0],
                box_y_mm: [-85.0, 80.0],
                min_separation_mm: 100.0,
            }),
        }
    }

    /// The paper's second cell: two Staubli TX90L arms on one bench, 1.6 m apart and facing
    /// each other. The fuse lies on the inserting arm's side; the fuse box may lie out of its
    /// reach toward the other arm, which then pushes it closer.
    pub fn staubli_cell() -> Scene {
        Scene {
            format: FORMAT.into(),
            name: "staubli-fuse-box".into(),
            robot: "staubli-tx90l".into(),
            pusher: Some(Pusher {
                base_mm: [1800.0, 0.0, 0.0],
                yaw_deg: 180.0,
            }),
            table_z_mm: 0.0,
            fuse: Fuse {
                position_mm: [700.0, -200.0],
                diameter_mm: 15.0,
                height_mm: 30.0,
            },
            fuse_box: FuseBox {
                position_mm: [1250.0, 150.0],
                size_mm: [60.0, 60.0, 25.0],
                hole_diameter_mm: 25.0,
            },
            obstacle: Vec::new(),
            perception: PerceptionParams::default(),
            layouts: Some(Layouts {
                fuse_x_mm: [500.0, 900.0],
                fuse_y_mm: [-300.0, 300.0],
                box_x_mm: [900.0, 1400.0],
                box_y_mm: [-300.0, 300.0],
                min_separation_mm: 150.0,
            }),
        }
    }

    /// Where the eye's bias is its nominal size: in front of the iCub, or midway between the
    /// two arms of an industrial cell, on the table (mm).
    pub fn view_center(&self) -> P3 {
        match &self.pusher {
            Some(p) => [0.5 * p.base_mm[0], 0.5 * p.base_mm[1], self.table_z_mm],
            None => [-300.0, 0.0, 0.0],
        }
    }

    /// A built-in scene by name.
    pub fn builtin(name: &str) -> Result<Scene> {
        match name {
            "icub-fuse-box" => Ok(Scene::icub_cell()),
            "staubli-fuse-box" => Ok(Scene::staubli_cell()),
            _ => Err(Error::Invalid(format!(
                "no built-in scene '{name}' (built in: {})",
                BUILTIN.join(", ")
            ))),
        }
    }

    /// Reads and checks a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = crate::io::read_text(path, crate::io::SETTINGS_LIMIT, "scene")?;
        Scene::parse(&text).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))
    }

    /// Parses and checks a scene's TOML text.
    pub fn parse(text: &str) -> Result<Scene> {
        let s: Scene = toml::from_str(text).map_err(|e| Error::Invalid(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// The scene as TOML, in the format [`Scene::parse`] reads.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scene serialises")
    }

    /// Refuses a wrong format tag, an unsafe name, an unknown robot, a pusher where none belongs
    /// (or none where one must be), and lengths, positions or ranges out of bounds.
    pub fn validate(&self) -> Result<()> {
        if self.format != FORMAT {
            return Err(Error::Invalid(format!(
                "format '{}': expected '{FORMAT}'",
                self.format
            )));
        }
        // The name becomes a folder's (reports/task-NAME): one plain path component.
        let plain = |c: char| c.is_ascii_alphanumeric() || "-_.".contains(c);
        if self.name.is_empty()
            || self.name.len() > 100
            || self.name.starts_with('.')
            || !self.name.chars().all(plain)
        {
            return Err(Error::Invalid(format!(
                "name {:?}: give 1 to 100 letters, digits, '-', '_' or '.', not starting with '.' \
                 (it names the output folder)",
                self.name
            )));
        }
        self.validate_robot()?;
        self.validate_parts()?;
        for (i, o) in self.obstacle.iter().enumerate() {
            o.validate(&format!("obstacle[{i}]"))?;
        }
        self.perception.validate()?;
        if let Some(l) = &self.layouts {
            l.validate()?;
        }
        Ok(())
    }

    /// The robot is a cell robot, and only a two-arm cell has a pusher, standing clear of the
    /// first arm.
    fn validate_robot(&self) -> Result<()> {
        match (self.robot.as_str(), &self.pusher) {
            ("icub", None) => {}
            ("icub", Some(_)) => {
                return Err(Error::Invalid(
                    "pusher: the iCub pushes with its own left arm; [pusher] is for two-arm cells"
                        .into(),
                ));
            }
            ("staubli-tx90l", Some(p)) => {
                if !(p.base_mm.iter().all(|v| in_scene(*v))
                    && p.yaw_deg.is_finite()
                    && p.yaw_deg.abs() <= 360.0)
                {
                    return Err(Error::Invalid(format!(
                        "pusher.base_mm = {:?} and pusher.yaw_deg = {:?} must be within ±{MAX_MM} mm \
                         and ±360°",
                        p.base_mm, p.yaw_deg
                    )));
                }
                let d = (p.base_mm[0].powi(2) + p.base_mm[1].powi(2)).sqrt();
                if d < 500.0 {
                    return Err(Error::Invalid(format!(
                        "pusher.base_mm = {:?}: the two bases stand {d:.0} mm apart; their columns \
                         need at least 500 mm",
                        p.base_mm
                    )));
                }
            }
            ("staubli-tx90l", None) => {
                return Err(Error::Invalid(
                    "robot 'staubli-tx90l': a two-arm cell needs [pusher] (base_mm, yaw_deg)"
                        .into(),
                ));
            }
            (r, _) => {
                return Err(Error::Invalid(format!(
                    "robot '{r}': cells are built from {}",
                    CELL_ROBOTS.join(" or ")
                )));
            }
        }
        Ok(())
    }

    /// The table, the fuse and the box: finite, positive sizes within the scene, the hole wider
    /// than the fuse and inside the box's top.
    fn validate_parts(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if in_scene(v) && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Invalid(format!(
                    "{name} = {v:?}: must be a positive length up to {MAX_MM} mm"
                )))
            }
        };
        if !in_scene(self.table_z_mm) {
            return Err(Error::Invalid(format!(
                "table_z_mm = {:?}: must be within ±{MAX_MM} mm",
                self.table_z_mm
            )));
        }
        pos("fuse.diameter_mm", self.fuse.diameter_mm)?;
        pos("fuse.height_mm", self.fuse.height_mm)?;
        for (k, v) in self.fuse_box.size_mm.iter().enumerate() {
            pos(&format!("fuse_box.size_mm[{k}]"), *v)?;
        }
        pos("fuse_box.hole_diameter_mm", self.fuse_box.hole_diameter_mm)?;
        if self.fuse_box.hole_diameter_mm <= self.fuse.diameter_mm {
            return Err(Error::Invalid(format!(
                "fuse_box.hole_diameter_mm = {}: the hole must be wider than the fuse ({} mm)",
                self.fuse_box.hole_diameter_mm, self.fuse.diameter_mm
            )));
        }
        if self.fuse_box.hole_diameter_mm >= self.fuse_box.size_mm[0].min(self.fuse_box.size_mm[1])
        {
            return Err(Error::Invalid(
                "fuse_box.hole_diameter_mm: the hole must fit in the box's top".into(),
            ));
        }
        for (name, p) in [
            ("fuse.position_mm", self.fuse.position_mm),
            ("fuse_box.position_mm", self.fuse_box.position_mm),
        ] {
            if !p.iter().all(|v| in_scene(*v)) {
                return Err(Error::Invalid(format!(
                    "{name} = {p:?}: must be within ±{MAX_MM} mm"
                )));
            }
        }
        Ok(())
    }

    /// The hole's centre, on top of the box (mm).
    pub fn hole(&self) -> P3 {
        let b = &self.fuse_box;
        [
            b.position_mm[0],
            b.position_mm[1],
            self.table_z_mm + b.size_mm[2],
        ]
    }

    /// The fuse's centre (mm).
    pub fn fuse_center(&self) -> P3 {
        [
            self.fuse.position_mm[0],
            self.fuse.position_mm[1],
            self.table_z_mm + 0.5 * self.fuse.height_mm,
        ]
    }

    /// The fuse box as a solid.
    pub fn box_shape(&self) -> Shape {
        let b = &self.fuse_box;
        Shape::Box {
            center_mm: [
                b.position_mm[0],
                b.position_mm[1],
                self.table_z_mm + 0.5 * b.size_mm[2],
            ],
            size_mm: b.size_mm,
        }
    }
}
