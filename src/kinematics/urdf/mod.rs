//! Any robot from URDF: the tree under a chosen base link, down to the chosen tip link(s). Fixed
//! joints are folded into the joints and frames below them.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

mod read;

use read::{JointType, Robot, UrdfJoint};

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
    let robot = read::read(text, false).map_err(&err)?;
    Ok(build(&robot, file, base, tips)?.0)
}

/// The root link of URDF text (the one link no joint is the child of) and its leaf links
/// (those no joint hangs from), in the URDF's order; `file` names it in errors.
pub fn root_and_leaves(text: &str, file: &str) -> Result<(String, Vec<String>)> {
    let err = |message: String| Error::Urdf {
        file: file.to_string(),
        message,
    };
    let robot = read::read(text, false).map_err(&err)?;
    let tree = Tree::of(&robot, &err)?;
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !tree.parent_joint.contains_key(l))
        .collect();
    let root = match roots[..] {
        [r] => r.to_string(),
        [] => return Err(err("no link: a URDF needs at least one".into())),
        _ => {
            return Err(err(format!(
                "{} root links ({}): a URDF is one tree",
                roots.len(),
                roots.join(", ")
            )));
        }
    };
    let parents: HashSet<&str> = robot.joints.iter().map(|j| j.parent.as_str()).collect();
    let leaves = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !parents.contains(l) && *l != root)
        .map(String::from)
        .collect();
    Ok((root, leaves))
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
    let robot = read::read(text, true).map_err(&err)?;
    let (model, anchor) = build(&robot, file, base, tips)?;
    let visuals = visuals(&robot, anchor, roots);
    Ok((model, visuals))
}

/// Where each link is: the moving joint that carries it (`None`: the base) and its pose in that
/// joint's moving frame.
type Anchors<'a> = HashMap<&'a str, (Option<usize>, Isometry3<f64>)>;

/// The model, and where each of its links sits.
fn build<'a>(
    robot: &'a Robot,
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
        let (parent, offset) = anchor[uj.parent.as_str()];
        let origin = offset * pose(&uj.origin);
        let (carrier, at) = match moving_joint(uj, parent, origin, &err)? {
            // A fixed joint folds into the frames below it.
            None => (parent, origin),
            Some(j) => {
                joints.push(j);
                (Some(joints.len() - 1), Isometry3::identity())
            }
        };
        anchor.insert(uj.child.as_str(), (carrier, at));
        frames.push(Frame {
            name: uj.child.clone(),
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
    fn of(robot: &'a Robot, err: &dyn Fn(String) -> Error) -> Result<Tree<'a>> {
        let mut link_names = HashSet::new();
        for l in &robot.links {
            if !link_names.insert(l.name.as_str()) {
                return Err(err(format!("link '{}' is defined twice", l.name)));
            }
        }
        let mut parent_joint: HashMap<&str, usize> = HashMap::new();
        for (i, j) in robot.joints.iter().enumerate() {
            for (role, link) in [("parent", &j.parent), ("child", &j.child)] {
                if !link_names.contains(link.as_str()) {
                    return Err(err(format!(
                        "joint '{}': {role} link '{link}' is not defined",
                        j.name
                    )));
                }
            }
            if let Some(&other) = parent_joint.get(j.child.as_str()) {
                return Err(err(format!(
                    "link '{}' is the child of two joints, '{}' and '{}' (a URDF must be a tree)",
                    j.child, robot.joints[other].name, j.name
                )));
            }
            parent_joint.insert(j.child.as_str(), i);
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
    fn check_no_loop(&self, robot: &Robot, err: &dyn Fn(String) -> Error) -> Result<()> {
        let mut reaches_root: HashSet<&str> = HashSet::with_capacity(self.link_names.len());
        let mut path: Vec<&str> = Vec::new();
        let mut on_path: HashSet<&str> = HashSet::new();
        // In the file's order, so that the loop named is the same on every run.
        for start in robot.joints.iter().map(|j| j.child.as_str()) {
            let mut link = start;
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
                link = robot.joints[j].parent.as_str();
            }
            reaches_root.extend(path.iter().copied());
        }
        Ok(())
    }

    /// Joints on the paths base -> tip, root side first, without repeats.
    fn path_joints(
        &self,
        robot: &Robot,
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
                        link = robot.joints[j].parent.as_str();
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
    uj: &UrdfJoint,
    parent: Option<usize>,
    origin: Isometry3<f64>,
    err: &dyn Fn(String) -> Error,
) -> Result<Option<Joint>> {
    if let Some(m) = &uj.mimic {
        return Err(err(format!(
            "joint '{}' mimics joint '{m}': mimic joints are not supported",
            uj.name
        )));
    }
    let kind = match uj.kind {
        JointType::Fixed => return Ok(None),
        JointType::Revolute => JointKind::Revolute,
        JointType::Continuous => JointKind::Continuous,
        JointType::Prismatic => JointKind::Prismatic,
        other => {
            return Err(err(format!(
                "joint '{}' has type '{}', which bodyschema does not support (revolute, continuous, prismatic, fixed)",
                uj.name,
                other.name()
            )));
        }
    };
    let axis = Vector3::from(uj.axis);
    let axis = Unit::try_new(axis, 1e-12)
        .ok_or_else(|| err(format!("joint '{}': axis is zero", uj.name)))?;
    let (lo, hi, v) = uj.limit.unwrap_or((0.0, 0.0, 0.0));
    let huge = lo.abs() > read::MAX_NUMBER || hi.abs() > read::MAX_NUMBER;
    // Gazebo-made URDFs write a revolute joint without limits as ±1e16: it turns freely.
    let kind = if huge && kind == JointKind::Revolute {
        JointKind::Continuous
    } else {
        kind
    };
    if huge && kind == JointKind::Prismatic {
        return Err(err(format!(
            "joint '{}': limit lower={lo} upper={hi} is beyond ±{:e} m: a prismatic joint needs \
             a travel bodyschema can compute with",
            uj.name,
            read::MAX_NUMBER
        )));
    }
    let limits = if kind == JointKind::Continuous {
        None
    } else {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(err(format!(
                "joint '{}': limit lower={lo} upper={hi} is not a finite interval",
                uj.name
            )));
        }
        Some(Limits { min: lo, max: hi })
    };
    let home = limits.map_or(0.0, |l| 0.0f64.clamp(l.min, l.max));
    Ok(Some(Joint {
        name: uj.name.clone(),
        parent,
        origin,
        kind,
        axis,
        limits,
        velocity_limit: (v.is_finite() && v > 0.0 && v <= read::MAX_NUMBER).then_some(v),
        home,
        start: None,
    }))
}

/// The visual elements of the model's links, and of the links fixed to them off the base-tip
/// paths (covers, sensors), meshes resolved by `roots`.
fn visuals<'a>(robot: &'a Robot, mut anchors: Anchors<'a>, roots: &MeshRoots) -> Visuals {
    use super::visual::{Geometry, SkippedVisual, Visual};
    let mut fixed_below: HashMap<&str, Vec<&UrdfJoint>> = HashMap::new();
    for j in robot.joints.iter().filter(|j| j.kind == JointType::Fixed) {
        fixed_below.entry(j.parent.as_str()).or_default().push(j);
    }
    let mut todo: Vec<&str> = anchors.keys().copied().collect();
    while let Some(link) = todo.pop() {
        for uj in fixed_below.get(link).into_iter().flatten() {
            let child = uj.child.as_str();
            if !anchors.contains_key(child) {
                let (parent, offset) = anchors[link];
                anchors.insert(child, (parent, offset * pose(&uj.origin)));
                todo.push(child);
            }
        }
    }
    let mut out = Visuals::default();
    for link in &robot.links {
        let Some(&(parent, offset)) = anchors.get(link.name.as_str()) else {
            continue;
        };
        for v in &link.visuals {
            let origin = offset * pose(&v.origin);
            let skip = |what: &str, reason: String| SkippedVisual {
                link: link.name.clone(),
                parent,
                what: what.to_string(),
                reason,
            };
            let geometry = match v
                .geometry
                .as_ref()
                .expect("read checks every visual's shape")
            {
                read::Shape::Primitive(g) => g.clone(),
                read::Shape::Mesh { filename, scale } => match roots.resolve(filename) {
                    Ok((file, format)) => Geometry::Mesh {
                        file,
                        uri: filename.clone(),
                        format,
                        scale: scale.unwrap_or([1.0; 3]),
                    },
                    Err(reason) => {
                        out.skipped.push(skip(filename, reason));
                        continue;
                    }
                },
            };
            // The visual's own colour, else the robot-level material it names.
            let rgba = v.material.as_ref().and_then(|m| {
                m.rgba.or_else(|| {
                    robot
                        .materials
                        .iter()
                        .find(|g| g.name == m.name && !m.name.is_empty())
                        .and_then(|g| g.rgba)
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
fn pose(o: &read::Origin) -> Isometry3<f64> {
    let (t, r) = (o.xyz, o.rpy);
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
    )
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
