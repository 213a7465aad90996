//! URDF text to its description, in one pass of quick-xml's event reader: the links, their
//! `<visual>` elements, the joints and the robot-level materials. Inertia, collision, Gazebo and
//! transmission elements are passed over. Every attribute that is read is checked where it is
//! read, so an error names the joint, link or material and the attribute at fault.

use quick_xml::events::{BytesStart, Event};

use crate::kinematics::visual::Geometry;

/// A URDF robot as its file describes it.
#[derive(Debug, Default)]
pub(super) struct Robot {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<UrdfJoint>,
    /// The robot-level `<material>` elements, which visuals may name.
    pub materials: Vec<Material>,
}

#[derive(Debug, Default)]
pub(super) struct Link {
    pub name: String,
    pub visuals: Vec<Visual>,
}

/// An `<origin>`: translation (m) and fixed-axis roll-pitch-yaw (rad).
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Origin {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

#[derive(Debug, Default)]
pub(super) struct Visual {
    pub origin: Origin,
    /// `None` until its `<geometry>` is read; a visual without one is an error.
    pub geometry: Option<Shape>,
    pub material: Option<Material>,
}

#[derive(Debug, Default, Clone)]
pub(super) struct Material {
    pub name: String,
    pub rgba: Option<[f64; 4]>,
}

/// A visual's shape as the file gives it: a primitive as drawn, or a mesh not yet resolved.
#[derive(Debug)]
pub(super) enum Shape {
    Primitive(Geometry),
    Mesh {
        filename: String,
        scale: Option<[f64; 3]>,
    },
}

/// The URDF joint types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum JointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
    Spherical,
}

const JOINT_TYPES: [(&str, JointType); 7] = [
    ("revolute", JointType::Revolute),
    ("continuous", JointType::Continuous),
    ("prismatic", JointType::Prismatic),
    ("fixed", JointType::Fixed),
    ("floating", JointType::Floating),
    ("planar", JointType::Planar),
    ("spherical", JointType::Spherical),
];

impl JointType {
    pub fn name(self) -> &'static str {
        JOINT_TYPES
            .iter()
            .find(|(_, t)| *t == self)
            .expect("listed")
            .0
    }
}

#[derive(Debug)]
pub(super) struct UrdfJoint {
    pub name: String,
    pub kind: JointType,
    pub parent: String,
    pub child: String,
    pub origin: Origin,
    /// Unit or not as written; `1 0 0` where the joint has no `<axis>`.
    pub axis: [f64; 3],
    /// Lower and upper limits (0 where not written) and the velocity limit.
    pub limit: Option<(f64, f64, f64)>,
    /// The joint it mimics.
    pub mimic: Option<String>,
}

/// The deepest nesting of elements a URDF file may have.
const MAX_DEPTH: usize = 64;

/// The largest number a joint's origin, axis or limit may hold (m, rad, their rates): beyond
/// it, products overflow into infinities.
pub(super) const MAX_NUMBER: f64 = 1e6;

/// Reads `text`; with `visuals`, the links' `<visual>` elements and the materials too (else
/// they are passed over unread).
pub(super) fn read(text: &str, visuals: bool) -> Result<Robot, String> {
    let mut reader = quick_xml::Reader::from_str(text);
    let mut r = Reader {
        visuals,
        ..Reader::default()
    };
    loop {
        let ev = reader
            .read_event()
            .map_err(|e| format!("XML error at byte {}: {e}", reader.error_position()))?;
        let (e, empty) = match &ev {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(_) => {
                r.end()?;
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let tag = String::from_utf8_lossy(e.name().as_ref()).into_owned();
        r.start(e, &tag)?;
        if empty {
            r.end()?;
        } else if r.open.len() > MAX_DEPTH {
            // URDF nests a few levels (robot, link, visual, geometry, mesh); far deeper is not a
            // robot.
            return Err(format!(
                "XML nested more than {MAX_DEPTH} elements deep (at <{tag}>, byte {})",
                reader.buffer_position()
            ));
        }
    }
    match r.root {
        Some(root) if root == "robot" => Ok(r.robot),
        Some(root) => Err(format!("the root element is <{root}>, not <robot>")),
        None => Err("no <robot> element".into()),
    }
}

/// The reader's state: the elements open around the one read and the records being filled.
#[derive(Default)]
struct Reader {
    visuals: bool,
    root: Option<String>,
    open: Vec<String>,
    robot: Robot,
    joint: Option<JointBuilder>,
    /// The robot-level material being read.
    material: Option<Material>,
}

struct JointBuilder {
    joint: UrdfJoint,
    has_parent: bool,
    has_child: bool,
}

impl Reader {
    /// An element opens, `tag` inside `self.open`.
    fn start(&mut self, e: &BytesStart, tag: &str) -> Result<(), String> {
        let depth = self.open.len();
        self.open.push(tag.to_string());
        if depth == 0 {
            if let Some(root) = &self.root {
                return Err(format!("a second root element <{tag}> after <{root}>"));
            }
            self.root = Some(tag.to_string());
            if tag == "robot" {
                self.robot.name = attr(e, "name")?.unwrap_or_default();
            }
            return Ok(());
        }
        if self.root.as_deref() != Some("robot") {
            return Ok(());
        }
        match (depth, tag) {
            (1, "joint") => self.joint = Some(joint_start(e)?),
            (1, "link") => self.robot.links.push(Link {
                name: attr(e, "name")?.ok_or("a <link> has no name attribute")?,
                visuals: Vec::new(),
            }),
            (1, "material") if self.visuals => {
                self.material = Some(Material {
                    name: attr(e, "name")?.unwrap_or_default(),
                    rgba: None,
                });
            }
            (1, _) => {}
            _ => match self.open[1].as_str() {
                "joint" => self.joint_part(e, tag)?,
                "link" | "material" if self.visuals => self.visual_part(e, tag)?,
                _ => {}
            },
        }
        Ok(())
    }

    /// The element last opened closes.
    fn end(&mut self) -> Result<(), String> {
        let depth = self.open.len();
        let closed = self.open.pop();
        if depth != 2 || self.root.as_deref() != Some("robot") {
            return Ok(());
        }
        match closed.as_deref() {
            Some("joint") => {
                let Some(b) = self.joint.take() else {
                    return Ok(());
                };
                let j = b.joint;
                if matches!(j.kind, JointType::Revolute | JointType::Prismatic) && j.limit.is_none()
                {
                    return Err(format!(
                        "joint '{}' ({}) has no <limit> element",
                        j.name,
                        j.kind.name()
                    ));
                }
                for (role, has) in [("parent", b.has_parent), ("child", b.has_child)] {
                    if !has {
                        return Err(format!("joint '{}' has no <{role} link=\"...\">", j.name));
                    }
                }
                self.robot.joints.push(j);
            }
            Some("material") => {
                if let Some(m) = self.material.take() {
                    self.robot.materials.push(m);
                }
            }
            Some("link") if self.visuals => {
                let link = self.robot.links.last().expect("opened");
                if let Some(k) = link.visuals.iter().position(|v| v.geometry.is_none()) {
                    return Err(format!(
                        "link '{}': <visual> {} has no geometry (box, cylinder, capsule, sphere \
                         or mesh)",
                        link.name,
                        k + 1
                    ));
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// An element inside the `<joint>` being read: its origin, axis, limit, ends and mimic.
    fn joint_part(&mut self, e: &BytesStart, tag: &str) -> Result<(), String> {
        let Some(b) = self.joint.as_mut() else {
            return Ok(());
        };
        if self.open.len() != 3 {
            return Ok(());
        }
        let j = &mut b.joint;
        let name = j.name.clone();
        let rule = if tag == "limit" {
            Values::Finite
        } else {
            Values::Any
        };
        let numbers = |key: &str, n: usize| -> Result<Option<Vec<f64>>, String> {
            let Some(v) = attr(e, key)? else {
                return Ok(None);
            };
            numbers(&v, n, rule)
                .map(Some)
                .map_err(|m| format!("joint '{name}': <{tag} {key}=\"{v}\">: {m}"))
        };
        match tag {
            "origin" => j.origin = origin(&numbers("xyz", 3)?, &numbers("rpy", 3)?),
            "axis" => {
                if let Some(a) = numbers("xyz", 3)? {
                    j.axis = [a[0], a[1], a[2]];
                }
            }
            "limit" => {
                let one = |key| Ok::<_, String>(numbers(key, 1)?.map_or(0.0, |v| v[0]));
                let (lower, upper) = (one("lower")?, one("upper")?);
                one("effort")?;
                let velocity = numbers("velocity", 1)?.ok_or_else(|| {
                    format!("joint '{name}': <limit> has no velocity attribute (URDF requires one)")
                })?[0];
                j.limit = Some((lower, upper, velocity));
            }
            "parent" | "child" => {
                let link = attr(e, "link")?
                    .ok_or_else(|| format!("joint '{name}': <{tag}> has no link attribute"))?;
                if tag == "parent" {
                    (j.parent, b.has_parent) = (link, true);
                } else {
                    (j.child, b.has_child) = (link, true);
                }
            }
            "mimic" => {
                j.mimic =
                    Some(attr(e, "joint")?.ok_or_else(|| {
                        format!("joint '{name}': <mimic> has no joint attribute")
                    })?);
            }
            _ => {}
        }
        Ok(())
    }

    /// An element inside a `<link>` or a robot-level `<material>`: a visual's origin, geometry
    /// and colour.
    fn visual_part(&mut self, e: &BytesStart, tag: &str) -> Result<(), String> {
        use Values::*;
        let inside: Vec<&str> = self.open[1..self.open.len() - 1]
            .iter()
            .map(String::as_str)
            .collect();
        let whose = match (&self.material, self.robot.links.last()) {
            (Some(m), _) if inside[0] == "material" => format!("material '{}'", m.name),
            (_, Some(l)) => format!("link '{}': <visual> {}", l.name, l.visuals.len()),
            _ => return Ok(()),
        };
        let value = |key: &str, n: usize, rule: Values, required: bool| {
            let Some(v) = attr(e, key)? else {
                return if required {
                    Err(format!("{whose}: <{tag}> has no {key} attribute"))
                } else {
                    Ok(None)
                };
            };
            numbers(&v, n, rule)
                .map(Some)
                .map_err(|m| format!("{whose}: <{tag} {key}=\"{v}\">: {m}"))
        };
        let one = |key: &str| Ok::<_, String>(value(key, 1, Positive, true)?.expect("required")[0]);
        if inside[0] == "material" {
            if inside.len() == 1
                && tag == "color"
                && let Some(m) = self.material.as_mut()
            {
                let c = value("rgba", 4, Unit, true)?.expect("required");
                m.rgba = Some([c[0], c[1], c[2], c[3]]);
            }
            return Ok(());
        }
        let link = self.robot.links.last_mut().expect("whose");
        match (inside.as_slice(), tag) {
            (["link"], "visual") => {
                link.visuals.push(Visual::default());
                return Ok(());
            }
            (["link", "visual"], "origin") => {
                let (xyz, rpy) = (value("xyz", 3, Any, false)?, value("rpy", 3, Any, false)?);
                link.visuals.last_mut().expect("open").origin = origin(&xyz, &rpy);
                return Ok(());
            }
            (["link", "visual"], "material") => {
                link.visuals.last_mut().expect("open").material = Some(Material {
                    name: attr(e, "name")?.unwrap_or_default(),
                    rgba: None,
                });
                return Ok(());
            }
            (["link", "visual", "material"], "color") => {
                let c = value("rgba", 4, Unit, true)?.expect("required");
                if let Some(m) = &mut link.visuals.last_mut().expect("open").material {
                    m.rgba = Some([c[0], c[1], c[2], c[3]]);
                }
                return Ok(());
            }
            _ => {}
        }
        let geometry = match (inside.as_slice(), tag) {
            (["link", "visual", "geometry"], "box") => {
                let s = value("size", 3, Positive, true)?.expect("required");
                Shape::Primitive(Geometry::Box {
                    size: [s[0], s[1], s[2]],
                })
            }
            (["link", "visual", "geometry"], "cylinder") => Shape::Primitive(Geometry::Cylinder {
                radius: one("radius")?,
                length: one("length")?,
            }),
            (["link", "visual", "geometry"], "capsule") => Shape::Primitive(Geometry::Capsule {
                radius: one("radius")?,
                length: one("length")?,
            }),
            (["link", "visual", "geometry"], "sphere") => Shape::Primitive(Geometry::Sphere {
                radius: one("radius")?,
            }),
            (["link", "visual", "geometry"], "mesh") => {
                let filename = match attr(e, "filename")? {
                    Some(f) if !f.trim().is_empty() => f,
                    _ => return Err(format!("{whose}: <mesh> has no filename")),
                };
                let scale = value("scale", 3, NonZero, false)?.map(|s| [s[0], s[1], s[2]]);
                Shape::Mesh { filename, scale }
            }
            _ => return Ok(()),
        };
        let link = self.robot.links.last_mut().expect("whose");
        let visual = link.visuals.last_mut().expect("open");
        if visual.geometry.is_some() {
            return Err(format!("{whose}: <geometry> holds more than one shape"));
        }
        visual.geometry = Some(geometry);
        Ok(())
    }
}

/// A `<joint>` opens: its name and type.
fn joint_start(e: &BytesStart) -> Result<JointBuilder, String> {
    let name = attr(e, "name")?.ok_or("a <joint> has no name attribute")?;
    let ty = attr(e, "type")?.ok_or_else(|| format!("joint '{name}' has no type attribute"))?;
    let kind = JOINT_TYPES
        .iter()
        .find(|(n, _)| *n == ty)
        .map(|(_, t)| *t)
        .ok_or_else(|| {
            let names: Vec<&str> = JOINT_TYPES.iter().map(|(n, _)| *n).collect();
            format!(
                "joint '{name}' has unknown type '{ty}' (URDF types: {})",
                names.join(", ")
            )
        })?;
    Ok(JointBuilder {
        joint: UrdfJoint {
            name,
            kind,
            parent: String::new(),
            child: String::new(),
            origin: Origin::default(),
            axis: [1.0, 0.0, 0.0],
            limit: None,
            mimic: None,
        },
        has_parent: false,
        has_child: false,
    })
}

fn origin(xyz: &Option<Vec<f64>>, rpy: &Option<Vec<f64>>) -> Origin {
    let three = |v: &Option<Vec<f64>>| v.as_ref().map_or([0.0; 3], |v| [v[0], v[1], v[2]]);
    Origin {
        xyz: three(xyz),
        rpy: three(rpy),
    }
}

/// What the values of an attribute may be.
#[derive(Clone, Copy)]
enum Values {
    /// Any finite number within ±[`MAX_NUMBER`].
    Any,
    /// Above zero (sizes, radii).
    Positive,
    /// Not zero (a scale: negative mirrors).
    NonZero,
    /// In [0, 1] (colour channels).
    Unit,
    /// Any finite number: a joint's limits, where Gazebo's URDFs write ±1e16 for none.
    Finite,
}

fn attr(e: &BytesStart, key: &str) -> Result<Option<String>, String> {
    for a in e.attributes() {
        let a = a.map_err(|e| format!("malformed attribute: {e}"))?;
        if a.key.as_ref() == key.as_bytes() {
            let v = a
                .unescape_value()
                .map_err(|e| format!("attribute '{key}': {e}"))?;
            return Ok(Some(v.into_owned()));
        }
    }
    Ok(None)
}

/// `n` whitespace-separated numbers, finite, within ±[`MAX_NUMBER`] and as `rule` asks.
fn numbers(v: &str, n: usize, rule: Values) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = v.split_whitespace().collect();
    if parts.len() != n {
        return Err(format!("expected {n} number(s), found {}", parts.len()));
    }
    parts
        .into_iter()
        .map(|p| {
            let x = match p.parse::<f64>() {
                Ok(x)
                    if x.is_finite()
                        && (x.abs() <= MAX_NUMBER || matches!(rule, Values::Finite)) =>
                {
                    x
                }
                Ok(x) if x.is_finite() => return Err(format!("'{p}' is beyond ±{MAX_NUMBER:e}")),
                Ok(_) => return Err(format!("'{p}' is not a finite number")),
                Err(_) => return Err(format!("'{p}' is not a number")),
            };
            let fault = match rule {
                Values::Any => None,
                Values::Positive if x <= 0.0 => Some("is not above zero"),
                Values::NonZero if x == 0.0 => Some("is zero"),
                Values::Unit if !(0.0..=1.0).contains(&x) => Some("is not in [0, 1]"),
                _ => None,
            };
            match fault {
                Some(f) => Err(format!("'{p}' {f}")),
                None => Ok(x),
            }
        })
        .collect()
}
