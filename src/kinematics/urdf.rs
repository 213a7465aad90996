//! Any robot from URDF (parsed with `urdf-rs`): the tree under a chosen base link, down to the
//! chosen tip link(s). Fixed joints are folded into the joints and frames below them.
//!
//! urdf-rs reports malformed numbers and unknown joint types without saying which joint they
//! belong to, so the text is first scanned with quick-xml (urdf-rs's own XML reader) to name the
//! element at fault.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use quick_xml::events::{BytesStart, Event};

use super::model::{ChainSpec, Frame, Joint, JointKind, Limits, Model};
use super::visual::{MeshRoots, Visuals};
use crate::error::{Error, Result};

/// Name of the one chain of a URDF model (base to tips).
pub const CHAIN: &str = "main";

/// Load the tree under `base` down to `tips` from a URDF file.
pub fn load_file(path: &Path, base: &str, tips: &[&str]) -> Result<Model> {
    let text = crate::io::read_text(path, crate::io::URDF_LIMIT, "URDF file")?;
    load_str(&text, &path.display().to_string(), base, tips)
}

/// Load from URDF text; `file` names it in errors.
pub fn load_str(text: &str, file: &str, base: &str, tips: &[&str]) -> Result<Model> {
    let err = |message: String| Error::Urdf {
        file: file.to_string(),
        message,
    };
    scan(text, false).map_err(&err)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| err(e.to_string()))?;
    Ok(build(&robot, file, base, tips)?.0)
}

/// [`load_file`], and the links' `<visual>` elements on the model's joints. Meshes are read only
/// from the robot's mesh roots: the package that holds the URDF and the ROS package folders of
/// this process's environment ([`MeshRoots::of_urdf`], [`MeshRoots::with_ros_env`]); see
/// [`load_file_with_mesh_roots`] for more. A mesh that is missing, outside the roots, not a
/// regular file or of a format the view does not draw is [skipped](Visuals::skipped) with the
/// reason. Malformed or out-of-range geometry (a negative size, a colour beyond 1) is an error
/// naming the link and the attribute.
pub fn load_file_with_visuals(path: &Path, base: &str, tips: &[&str]) -> Result<(Model, Visuals)> {
    let text = crate::io::read_text(path, crate::io::URDF_LIMIT, "URDF file")?;
    let roots = MeshRoots::of_urdf(path)?.with_ros_env();
    load_str_with_visuals(&text, &path.display().to_string(), &roots, base, tips)
}

/// [`load_file_with_visuals`] with the mesh roots given (from [`MeshRoots::of_urdf`] of `path`,
/// with any more roots added).
pub fn load_file_with_mesh_roots(
    path: &Path,
    base: &str,
    tips: &[&str],
    roots: &MeshRoots,
) -> Result<(Model, Visuals)> {
    let text = crate::io::read_text(path, crate::io::URDF_LIMIT, "URDF file")?;
    load_str_with_visuals(&text, &path.display().to_string(), roots, base, tips)
}

/// [`load_str`] and the visuals; mesh filenames are resolved by `roots`
/// ([`MeshRoots::resolve`]).
pub fn load_str_with_visuals(
    text: &str,
    file: &str,
    roots: &MeshRoots,
    base: &str,
    tips: &[&str],
) -> Result<(Model, Visuals)> {
    let err = |message: String| Error::Urdf {
        file: file.to_string(),
        message,
    };
    scan(text, true).map_err(&err)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| err(e.to_string()))?;
    let (model, anchor) = build(&robot, file, base, tips)?;
    let visuals = visuals(&robot, anchor, roots);
    Ok((model, visuals))
}

/// Where each link is: the moving joint that carries it (`None`: the base) and its pose in that
/// joint's moving frame.
type Anchors<'a> = HashMap<&'a str, (Option<usize>, Isometry3<f64>)>;

/// The model, and where each of its links sits.
fn build<'a>(
    robot: &'a urdf_rs::Robot,
    file: &str,
    base: &'a str,
    tips: &[&str],
) -> Result<(Model, Anchors<'a>)> {
    let err = |message: String| Error::Urdf {
        file: file.to_string(),
        message,
    };
    let tree = Tree::of(robot, &err)?;
    let path_joints = tree.path_joints(robot, base, tips, &err)?;

    let mut joints: Vec<Joint> = Vec::new();
    let mut frames = vec![Frame {
        name: base.to_string(),
        parent: None,
        offset: Isometry3::identity(),
    }];
    let mut anchor: Anchors = HashMap::new();
    anchor.insert(base, (None, Isometry3::identity()));
    for &ji in &path_joints {
        let uj = &robot.joints[ji];
        let (parent, offset) = anchor[uj.parent.link.as_str()];
        let origin = offset * pose(&uj.origin.xyz, &uj.origin.rpy);
        let (carrier, at) = match moving_joint(uj, parent, origin, &err)? {
            // A fixed joint folds into the frames below it.
            None => (parent, origin),
            Some(j) => {
                joints.push(j);
                (Some(joints.len() - 1), Isometry3::identity())
            }
        };
        anchor.insert(uj.child.link.as_str(), (carrier, at));
        frames.push(Frame {
            name: uj.child.link.clone(),
            parent: carrier,
            offset: at,
        });
    }
    if joints.is_empty() {
        return Err(err(format!(
            "no moving joint between base '{base}' and tip(s) {}",
            tips.join(", ")
        )));
    }
    let name = if robot.name.is_empty() {
        Path::new(file)
            .file_stem()
            .map_or("urdf".into(), |s| s.to_string_lossy().into_owned())
    } else {
        robot.name.clone()
    };
    let model = Model {
        name,
        description: format!(
            "from URDF {file}, base '{base}', tip(s) {}",
            tips.join(", ")
        ),
        root_frame: format!("frame of link '{base}'"),
        chains: vec![ChainSpec {
            name: CHAIN.into(),
            description: format!("{base} to {}", tips.join(", ")),
            joints: joints.iter().map(|j| j.name.clone()).collect(),
            points: tips.iter().map(|t| t.to_string()).collect(),
        }],
        arms: None,
        joints,
        frames,
    };
    model.validate().map_err(|e| err(e.to_string()))?;
    Ok((model, anchor))
}

/// The links of a URDF and the joint above each, checked to be a tree.
struct Tree<'a> {
    link_names: HashSet<&'a str>,
    /// Child link -> joint index (a URDF is a tree: one parent joint per link).
    parent_joint: HashMap<&'a str, usize>,
}

impl<'a> Tree<'a> {
    /// The tree of `robot`: links defined once, joints between defined links, one parent joint
    /// per link and no loop.
    fn of(robot: &'a urdf_rs::Robot, err: &dyn Fn(String) -> Error) -> Result<Tree<'a>> {
        let mut link_names = HashSet::new();
        for l in &robot.links {
            if !link_names.insert(l.name.as_str()) {
                return Err(err(format!("link '{}' is defined twice", l.name)));
            }
        }
        let mut parent_joint: HashMap<&str, usize> = HashMap::new();
        for (i, j) in robot.joints.iter().enumerate() {
            for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !link_names.contains(link.as_str()) {
                    return Err(err(format!(
                        "joint '{}': {role} link '{link}' is not defined",
                        j.name
                    )));
                }
            }
            if let Some(&other) = parent_joint.get(j.child.link.as_str()) {
                return Err(err(format!(
                    "link '{}' is the child of two joints, '{}' and '{}' (a URDF must be a tree)",
                    j.child.link, robot.joints[other].name, j.name
                )));
            }
            parent_joint.insert(j.child.link.as_str(), i);
        }
        let tree = Tree {
            link_names,
            parent_joint,
        };
        tree.check_no_loop(robot, err)?;
        Ok(tree)
    }

    /// Walking up from any link must end at a root. Each link is walked once: a walk stops at a
    /// link already known to reach a root, and meeting its own path again is a loop (linear in
    /// the links, so a 100,000-joint chain loads in the time it takes to read).
    fn check_no_loop(&self, robot: &urdf_rs::Robot, err: &dyn Fn(String) -> Error) -> Result<()> {
        let mut reaches_root: HashSet<&str> = HashSet::with_capacity(self.link_names.len());
        let mut path: Vec<&str> = Vec::new();
        let mut on_path: HashSet<&str> = HashSet::new();
        for start in self.parent_joint.keys() {
            let mut link = *start;
            path.clear();
            on_path.clear();
            while !reaches_root.contains(link) {
                let Some(&j) = self.parent_joint.get(link) else {
                    break;
                };
                if !on_path.insert(link) {
                    return Err(err(format!(
                        "joint '{}' closes a kinematic loop through link '{start}' (a URDF must be a tree)",
                        robot.joints[j].name
                    )));
                }
                path.push(link);
                link = robot.joints[j].parent.link.as_str();
            }
            reaches_root.extend(path.iter().copied());
        }
        Ok(())
    }

    /// Joints on the paths base -> tip, root side first, without repeats.
    fn path_joints(
        &self,
        robot: &urdf_rs::Robot,
        base: &str,
        tips: &[&str],
        err: &dyn Fn(String) -> Error,
    ) -> Result<Vec<usize>> {
        let known_links = || {
            let mut v: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
            v.sort();
            v.join(", ")
        };
        if !self.link_names.contains(base) {
            return Err(err(format!(
                "base link '{base}' is not defined; links: {}",
                known_links()
            )));
        }
        if tips.is_empty() {
            return Err(err("no tip link given".into()));
        }
        let mut path_joints: Vec<usize> = Vec::new();
        let mut on_chain: HashSet<usize> = HashSet::new();
        for &tip in tips {
            if !self.link_names.contains(tip) {
                return Err(err(format!(
                    "tip link '{tip}' is not defined; links: {}",
                    known_links()
                )));
            }
            let mut up = Vec::new();
            let mut link = tip;
            while link != base {
                match self.parent_joint.get(link) {
                    Some(&j) => {
                        up.push(j);
                        link = robot.joints[j].parent.link.as_str();
                    }
                    None => {
                        return Err(err(format!(
                            "tip link '{tip}' is not below base link '{base}'"
                        )));
                    }
                }
            }
            for j in up.into_iter().rev() {
                if on_chain.insert(j) {
                    path_joints.push(j);
                }
            }
        }
        Ok(path_joints)
    }
}

/// The model's joint for a URDF joint at `origin` in the frame of joint `parent`; `None` for a
/// fixed joint. Mimic joints, other joint types, a zero axis and open limits are errors.
fn moving_joint(
    uj: &urdf_rs::Joint,
    parent: Option<usize>,
    origin: Isometry3<f64>,
    err: &dyn Fn(String) -> Error,
) -> Result<Option<Joint>> {
    if let Some(m) = &uj.mimic {
        return Err(err(format!(
            "joint '{}' mimics joint '{}': mimic joints are not supported",
            uj.name, m.joint
        )));
    }
    use urdf_rs::JointType as T;
    let kind = match uj.joint_type {
        T::Fixed => return Ok(None),
        T::Revolute => JointKind::Revolute,
        T::Continuous => JointKind::Continuous,
        T::Prismatic => JointKind::Prismatic,
        ref other => {
            return Err(err(format!(
                "joint '{}' has type '{}', which bodyschema does not support (revolute, continuous, prismatic, fixed)",
                uj.name,
                format!("{other:?}").to_lowercase()
            )));
        }
    };
    let axis = Vector3::from(*uj.axis.xyz);
    let axis = Unit::try_new(axis, 1e-12)
        .ok_or_else(|| err(format!("joint '{}': axis is zero", uj.name)))?;
    let limits = if kind == JointKind::Continuous {
        None
    } else {
        let (lo, hi) = (uj.limit.lower, uj.limit.upper);
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(err(format!(
                "joint '{}': limit lower={lo} upper={hi} is not a finite interval",
                uj.name
            )));
        }
        Some(Limits { min: lo, max: hi })
    };
    let v = uj.limit.velocity;
    let home = limits.map_or(0.0, |l| 0.0f64.clamp(l.min, l.max));
    Ok(Some(Joint {
        name: uj.name.clone(),
        parent,
        origin,
        kind,
        axis,
        limits,
        velocity_limit: (v.is_finite() && v > 0.0).then_some(v),
        home,
        start: None,
    }))
}

/// The visual elements of the model's links, and of the links fixed to them off the base-tip
/// paths (covers, sensors), meshes resolved by `roots`.
fn visuals<'a>(robot: &'a urdf_rs::Robot, mut anchors: Anchors<'a>, roots: &MeshRoots) -> Visuals {
    use super::visual::{Geometry, SkippedVisual, Visual};
    let mut fixed_below: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    for j in robot
        .joints
        .iter()
        .filter(|j| j.joint_type == urdf_rs::JointType::Fixed)
    {
        fixed_below
            .entry(j.parent.link.as_str())
            .or_default()
            .push(j);
    }
    let mut todo: Vec<&str> = anchors.keys().copied().collect();
    while let Some(link) = todo.pop() {
        for uj in fixed_below.get(link).into_iter().flatten() {
            let child = uj.child.link.as_str();
            if !anchors.contains_key(child) {
                let (parent, offset) = anchors[link];
                anchors.insert(
                    child,
                    (parent, offset * pose(&uj.origin.xyz, &uj.origin.rpy)),
                );
                todo.push(child);
            }
        }
    }
    let mut out = Visuals::default();
    for link in &robot.links {
        let Some(&(parent, offset)) = anchors.get(link.name.as_str()) else {
            continue;
        };
        for v in &link.visual {
            let origin = offset * pose(&v.origin.xyz, &v.origin.rpy);
            let skip = |what: &str, reason: String| SkippedVisual {
                link: link.name.clone(),
                parent,
                what: what.to_string(),
                reason,
            };
            use urdf_rs::Geometry as G;
            let geometry = match &v.geometry {
                G::Box { size } => Geometry::Box { size: size.0 },
                G::Cylinder { radius, length } => Geometry::Cylinder {
                    radius: *radius,
                    length: *length,
                },
                G::Capsule { radius, length } => Geometry::Capsule {
                    radius: *radius,
                    length: *length,
                },
                G::Sphere { radius } => Geometry::Sphere { radius: *radius },
                G::Mesh { filename, scale } => match roots.resolve(filename) {
                    Ok((file, format)) => Geometry::Mesh {
                        file,
                        uri: filename.clone(),
                        format,
                        scale: scale.map_or([1.0; 3], |s| s.0),
                    },
                    Err(reason) => {
                        out.skipped.push(skip(filename, reason));
                        continue;
                    }
                },
            };
            // The visual's own colour, else the robot-level material it names.
            let rgba = v.material.as_ref().and_then(|m| {
                m.color.as_ref().map(|c| c.rgba.0).or_else(|| {
                    robot
                        .materials
                        .iter()
                        .find(|g| g.name == m.name && !m.name.is_empty())
                        .and_then(|g| g.color.as_ref().map(|c| c.rgba.0))
                })
            });
            out.elements.push(Visual {
                link: link.name.clone(),
                parent,
                origin,
                geometry,
                rgba,
            });
        }
    }
    out
}

/// URDF origin: translation, then fixed-axis roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll).
fn pose(xyz: &[f64; 3], rpy: &[f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

const JOINT_TYPES: &[&str] = &[
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
    "spherical",
];

/// Scan the XML and name the joint or link whose attributes are malformed; with `visuals`, the
/// links' `<visual>` geometry and the colours too.
fn scan(text: &str, visuals: bool) -> Result<(), String> {
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0usize;
    let mut joint: Option<(String, String, bool)> = None; // name, type, has <limit>
    let mut open: Vec<String> = Vec::new(); // the elements around the one read
    let mut link = String::new();
    let mut material = String::new(); // the robot-level <material> read
    let mut visual_k = 0usize;
    loop {
        let ev = reader
            .read_event()
            .map_err(|e| format!("XML error at byte {}: {e}", reader.error_position()))?;
        let (start, empty) = match &ev {
            Event::Start(e) => (Some(e), false),
            Event::Empty(e) => (Some(e), true),
            Event::End(_) => {
                depth = depth.saturating_sub(1);
                open.pop();
                if depth == 1
                    && let Some((name, ty, has_limit)) = joint.take()
                    && (ty == "revolute" || ty == "prismatic")
                    && !has_limit
                {
                    return Err(format!("joint '{name}' ({ty}) has no <limit> element"));
                }
                continue;
            }
            Event::Eof => return Ok(()),
            _ => continue,
        };
        let e = start.expect("start or empty");
        let tag = String::from_utf8_lossy(e.name().as_ref()).into_owned();
        if depth == 1 && tag == "joint" {
            let name = attr(e, "name")?.ok_or("a <joint> has no name attribute")?;
            let ty =
                attr(e, "type")?.ok_or_else(|| format!("joint '{name}' has no type attribute"))?;
            if !JOINT_TYPES.contains(&ty.as_str()) {
                return Err(format!(
                    "joint '{name}' has unknown type '{ty}' (URDF types: {})",
                    JOINT_TYPES.join(", ")
                ));
            }
            joint = Some((name, ty, false));
            if empty {
                let (name, ty, _) = joint.take().expect("just set");
                if ty == "revolute" || ty == "prismatic" {
                    return Err(format!("joint '{name}' ({ty}) has no <limit> element"));
                }
            }
        } else if depth == 1 && tag == "link" {
            link = attr(e, "name")?.ok_or("a <link> has no name attribute")?;
            visual_k = 0;
        } else if depth == 1 && tag == "material" {
            material = attr(e, "name")?.unwrap_or_default();
        } else if visuals && depth >= 2 && (open[1] == "link" || open[1] == "material") {
            if depth == 2 && tag == "visual" && open[1] == "link" {
                visual_k += 1;
            }
            let inner: Vec<&str> = open.iter().skip(1).map(String::as_str).collect();
            let whose = if open[1] == "material" {
                format!("material '{material}'")
            } else {
                format!("link '{link}': <visual> {visual_k}")
            };
            check_visual(e, &tag, &inner, &whose)?;
        } else if depth == 2
            && let Some((jname, _, has_limit)) = joint.as_mut()
        {
            let fields: &[(&str, usize)] = match tag.as_str() {
                "origin" => &[("xyz", 3), ("rpy", 3)],
                "axis" => &[("xyz", 3)],
                "limit" => {
                    *has_limit = true;
                    &[("lower", 1), ("upper", 1), ("velocity", 1), ("effort", 1)]
                }
                _ => &[],
            };
            if tag == "limit" && attr(e, "velocity")?.is_none() {
                return Err(format!(
                    "joint '{jname}': <limit> has no velocity attribute (URDF requires one)"
                ));
            }
            for &(key, n) in fields {
                if let Some(v) = attr(e, key)? {
                    check_numbers(&v, n)
                        .map_err(|m| format!("joint '{jname}': <{tag} {key}=\"{v}\">: {m}"))?;
                }
            }
        }
        if !empty {
            depth += 1;
            open.push(tag.clone());
            // URDF nests a few levels (robot, link, visual, geometry, mesh); far deeper is not a
            // robot, and would overflow the stack of the parser that reads it next.
            if depth > MAX_DEPTH {
                return Err(format!(
                    "XML nested more than {MAX_DEPTH} elements deep (at <{tag}>, byte {})",
                    reader.buffer_position()
                ));
            }
        }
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
}

/// Checks a visual's origin, geometry or colour (`inside`: the elements around `tag` below
/// `<robot>`); errors start with `whose` (the link and visual, or the robot-level material).
fn check_visual(e: &BytesStart, tag: &str, inside: &[&str], whose: &str) -> Result<(), String> {
    use Values::*;
    let fields: &[(&str, usize, Values, bool)] = match (inside, tag) {
        (["link", "visual"], "origin") => &[("xyz", 3, Any, false), ("rpy", 3, Any, false)],
        (["link", "visual", "geometry"], "box") => &[("size", 3, Positive, true)],
        (["link", "visual", "geometry"], "cylinder" | "capsule") => {
            &[("radius", 1, Positive, true), ("length", 1, Positive, true)]
        }
        (["link", "visual", "geometry"], "sphere") => &[("radius", 1, Positive, true)],
        (["link", "visual", "geometry"], "mesh") => &[("scale", 3, NonZero, false)],
        (["link", "visual", "material"] | ["material"], "color") => &[("rgba", 4, Unit, true)],
        _ => &[],
    };
    if (inside, tag) == (&["link", "visual", "geometry"][..], "mesh") {
        match attr(e, "filename")? {
            Some(f) if !f.trim().is_empty() => {}
            _ => return Err(format!("{whose}: <mesh> has no filename")),
        }
    }
    for &(key, n, rule, required) in fields {
        let Some(v) = attr(e, key)? else {
            if required {
                return Err(format!("{whose}: <{tag}> has no {key} attribute"));
            }
            continue;
        };
        let bad = |m: String| format!("{whose}: <{tag} {key}=\"{v}\">: {m}");
        check_numbers(&v, n).map_err(bad)?;
        for p in v.split_whitespace() {
            let Ok(x) = p.parse::<f64>() else { continue };
            let fault = match rule {
                Any => None,
                Positive if x <= 0.0 => Some("is not above zero"),
                NonZero if x == 0.0 => Some("is zero"),
                Unit if !(0.0..=1.0).contains(&x) => Some("is not in [0, 1]"),
                _ => None,
            };
            if let Some(f) = fault {
                return Err(bad(format!("'{p}' {f}")));
            }
        }
    }
    Ok(())
}

/// The deepest nesting of elements a URDF file may have.
const MAX_DEPTH: usize = 64;

/// The largest number a joint's origin, axis or limit may hold (m, rad, their rates): beyond
/// it, products overflow into infinities.
const MAX_NUMBER: f64 = 1e6;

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

fn check_numbers(v: &str, n: usize) -> Result<(), String> {
    let parts: Vec<&str> = v.split_whitespace().collect();
    if parts.len() != n {
        return Err(format!("expected {n} number(s), found {}", parts.len()));
    }
    for p in parts {
        match p.parse::<f64>() {
            Ok(x) if x.is_finite() && x.abs() <= MAX_NUMBER => {}
            Ok(x) if x.is_finite() => {
                return Err(format!("'{p}' is beyond ±{MAX_NUMBER:e}"));
            }
            Ok(_) => return Err(format!("'{p}' is not a finite number")),
            Err(_) => return Err(format!("'{p}' is not a number")),
        }
    }
    Ok(())
}

/// Write a model as URDF: one link per joint (`<joint>_link`), one fixed joint per frame.
pub fn to_urdf(model: &Model) -> String {
    use std::fmt::Write;
    let link_of = |j: Option<usize>| match j {
        Some(j) => format!("{}_link", model.joints[j].name),
        None => "root".to_string(),
    };
    let origin = |iso: &Isometry3<f64>| {
        let t = iso.translation.vector;
        let (r, p, y) = iso.rotation.euler_angles();
        format!(
            "<origin xyz=\"{} {} {}\" rpy=\"{r} {p} {y}\"/>",
            t.x, t.y, t.z
        )
    };
    let mut s = format!("<?xml version=\"1.0\"?>\n<robot name=\"{}\">\n", model.name);
    let _ = writeln!(s, "  <link name=\"root\"/>");
    for j in &model.joints {
        let _ = writeln!(s, "  <link name=\"{}_link\"/>", j.name);
    }
    for f in &model.frames {
        let _ = writeln!(s, "  <link name=\"{}\"/>", f.name);
    }
    for (i, j) in model.joints.iter().enumerate() {
        let ty = match j.kind {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        };
        let a = j.axis;
        let _ = writeln!(s, "  <joint name=\"{}\" type=\"{ty}\">", j.name);
        let _ = writeln!(s, "    <parent link=\"{}\"/>", link_of(j.parent));
        let _ = writeln!(s, "    <child link=\"{}\"/>", link_of(Some(i)));
        let _ = writeln!(s, "    {}", origin(&j.origin));
        let _ = writeln!(s, "    <axis xyz=\"{} {} {}\"/>", a.x, a.y, a.z);
        if let Some(l) = j.limits {
            let v = j.velocity_limit.unwrap_or(0.0);
            let _ = writeln!(
                s,
                "    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"{v}\"/>",
                l.min, l.max
            );
        }
        let _ = writeln!(s, "  </joint>");
    }
    for f in &model.frames {
        let _ = writeln!(s, "  <joint name=\"{}_fixed\" type=\"fixed\">", f.name);
        let _ = writeln!(s, "    <parent link=\"{}\"/>", link_of(f.parent));
        let _ = writeln!(s, "    <child link=\"{}\"/>", f.name);
        let _ = writeln!(s, "    {}", origin(&f.offset));
        let _ = writeln!(s, "  </joint>");
    }
    s.push_str("</robot>\n");
    s
}
