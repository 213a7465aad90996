//! A PMP network assembled per task (SPEC §4): motor spaces linked by Jacobians.
//!
//! - **Segments** are joint spaces (torso, right arm, ...), each joint with its limits and its
//!   admittance (zero freezes it).
//! - **Effectors** are maps from the joints of one or more segments to effector points (a hand).
//!   An effector reads its segments' joints (the *assignment node*: a shared segment's motion
//!   reaches every chain that contains it) and its forces return to them through its Jacobian's
//!   columns, where the torques of all effectors on a shared segment add up (the *sum node*:
//!   `T_torso = J_torso,Rᵀ F_R + J_torso,Lᵀ F_L`).
//! - **Tools** are maps from effector points (the hands) to a tool point; their Jacobian is
//!   chained distally, so a force on the tool tip flows `J_toolᵀ` to the hands and on to the joints.
//!
//! The network is immutable and shareable; evaluation uses a [`NetworkWorkspace`].

use nalgebra::DMatrix;

use super::forward_model::{BodyMap, MapWorkspace};
use crate::error::{Error, Result};
use crate::kinematics::{Limits, Model};

/// A joint space taking part in the task.
#[derive(Debug, Clone)]
pub struct Segment {
    /// The segment's name, which effectors list to read it.
    pub name: String,
    /// Its joints, by the model's names.
    pub joints: Vec<String>,
    /// Each joint's limits (rad).
    pub limits: Vec<Limits>,
    /// Joint admittance A (≥ 0); 0 freezes the joint.
    pub admittance: Vec<f64>,
}

impl Segment {
    /// A segment of a robot's joints, each with admittance `admittance`.
    pub fn of_model(
        model: &Model,
        name: &str,
        joints: &[&str],
        admittance: f64,
    ) -> Result<Segment> {
        let mut limits = Vec::new();
        for j in joints {
            let idx = model.joint_index(j)?;
            limits.push(model.joints[idx].range());
        }
        Ok(Segment {
            name: name.to_string(),
            joints: joints.iter().map(|s| s.to_string()).collect(),
            limits,
            admittance: vec![admittance; joints.len()],
        })
    }

    /// Sets every joint's admittance (0 freezes the segment: the torso left out of a task).
    pub fn with_admittance(mut self, a: f64) -> Segment {
        self.admittance.iter_mut().for_each(|v| *v = a);
        self
    }
}

/// A map from the joints of one or more segments to effector points (a hand): its Jacobian's
/// columns carry the forces back to those joints.
#[derive(Debug, Clone)]
pub struct Effector {
    /// The effector's name.
    pub name: String,
    /// Its map: learnt schema, exact kinematics or affine.
    pub map: BodyMap,
    /// The segments it reads, in input order.
    pub segments: Vec<String>,
    /// Global joint index of each map input.
    pub columns: Vec<usize>,
    /// Global point index of each map output point.
    pub points: Vec<usize>,
}

/// A map from effector points (the hands) to tool points, chained distally: a force on the tip
/// flows through `J_toolᵀ` to the hands.
#[derive(Debug, Clone)]
pub struct Tool {
    /// The tool's name.
    pub name: String,
    /// Its map, from the held points' positions (mm) to the tool points (mm).
    pub map: BodyMap,
    /// Global point index feeding each group of three map inputs.
    pub inputs: Vec<usize>,
    /// Global point index of each tool output point.
    pub points: Vec<usize>,
}

/// The assembled network.
#[derive(Debug, Clone)]
pub struct PmpNetwork {
    /// The joint spaces, in joint order.
    pub segments: Vec<Segment>,
    /// The effectors over the segments.
    pub effectors: Vec<Effector>,
    /// The tools over the effectors' points.
    pub tools: Vec<Tool>,
    /// All joints, segment after segment.
    pub joints: Vec<String>,
    /// Each joint's limits (rad), hard stops in the relaxation.
    pub limits: Vec<Limits>,
    /// Each joint's admittance A (≥ 0; 0 freezes the joint).
    pub admittance: Vec<f64>,
    /// All points (effector points, then tool points); point p owns rows 3p..3p+3.
    pub points: Vec<String>,
}

/// Builds a [`PmpNetwork`]: segments first, then effectors over them, then tools over effectors.
#[derive(Debug, Default)]
pub struct NetworkBuilder {
    segments: Vec<Segment>,
    effectors: Vec<(String, BodyMap, Vec<String>)>,
    tools: Vec<(String, BodyMap, Vec<String>)>,
}

impl NetworkBuilder {
    /// Adds a joint space; its joints follow those of the segments already added.
    pub fn segment(mut self, segment: Segment) -> Self {
        self.segments.push(segment);
        self
    }

    /// An effector whose map reads the listed segments' joints. The map's input names must equal
    /// the segments' joints in that order.
    pub fn effector(mut self, name: &str, map: BodyMap, segments: &[&str]) -> Self {
        self.effectors.push((
            name.to_string(),
            map,
            segments.iter().map(|s| s.to_string()).collect(),
        ));
        self
    }

    /// A tool whose map reads the listed points (three inputs each, in mm).
    pub fn tool(mut self, name: &str, map: BodyMap, input_points: &[&str]) -> Self {
        self.tools.push((
            name.to_string(),
            map,
            input_points.iter().map(|s| s.to_string()).collect(),
        ));
        self
    }

    /// Assembles the network, refusing a joint in two segments, a negative admittance, a point
    /// given twice, an unknown segment or held point, and a map whose inputs do not match what
    /// feeds it.
    pub fn build(self) -> Result<PmpNetwork> {
        let (joints, limits, admittance) = joint_space(&self.segments)?;
        let mut points: Vec<String> = Vec::new();
        let mut effectors = Vec::new();
        for (name, map, segs) in self.effectors {
            effectors.push(effector(
                &self.segments,
                &joints,
                &mut points,
                name,
                map,
                segs,
            )?);
        }
        let mut tools = Vec::new();
        for (name, map, ins) in self.tools {
            tools.push(tool(&mut points, name, map, ins)?);
        }
        Ok(PmpNetwork {
            segments: self.segments,
            effectors,
            tools,
            joints,
            limits,
            admittance,
            points,
        })
    }
}

/// The network's joints, limits and admittances, the segments' in order; a joint in two
/// segments or a negative admittance is refused.
#[allow(clippy::type_complexity)]
fn joint_space(segments: &[Segment]) -> Result<(Vec<String>, Vec<Limits>, Vec<f64>)> {
    let mut joints = Vec::new();
    let mut limits = Vec::new();
    let mut admittance = Vec::new();
    for s in segments {
        if s.joints.len() != s.limits.len() || s.joints.len() != s.admittance.len() {
            return Err(Error::Invalid(format!(
                "segment '{}': {} joints, {} limits, {} admittances",
                s.name,
                s.joints.len(),
                s.limits.len(),
                s.admittance.len()
            )));
        }
        for (j, a) in s.joints.iter().zip(&s.admittance) {
            if joints.contains(j) {
                return Err(Error::Invalid(format!(
                    "joint '{j}' appears in two segments (segment '{}')",
                    s.name
                )));
            }
            if !(a.is_finite() && *a >= 0.0) {
                return Err(Error::Invalid(format!(
                    "segment '{}', joint '{j}': admittance {a} must be a finite number ≥ 0",
                    s.name
                )));
            }
            joints.push(j.clone());
        }
        limits.extend(s.limits.iter().copied());
        admittance.extend(s.admittance.iter().copied());
    }
    Ok((joints, limits, admittance))
}

/// Adds an effector's or tool's points to the network's; a point given twice is refused.
fn add_points(points: &mut Vec<String>, names: Vec<String>, owner: &str) -> Result<Vec<usize>> {
    let mut idx = Vec::new();
    for p in names {
        if points.contains(&p) {
            return Err(Error::Invalid(format!(
                "point '{p}' of '{owner}' is already given by another effector or tool"
            )));
        }
        idx.push(points.len());
        points.push(p);
    }
    Ok(idx)
}

/// An effector reading `segs`, its map's inputs checked against the segments' joints.
fn effector(
    segments: &[Segment],
    joints: &[String],
    points: &mut Vec<String>,
    name: String,
    map: BodyMap,
    segs: Vec<String>,
) -> Result<Effector> {
    let mut expected = Vec::new();
    for s in &segs {
        let seg = segments.iter().find(|x| &x.name == s).ok_or_else(|| {
            Error::Invalid(format!(
                "effector '{name}' reads segment '{s}', which the network does not \
                     have; segments: {}",
                segments
                    .iter()
                    .map(|x| x.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        expected.extend(seg.joints.iter().cloned());
    }
    let inputs = map.input_names();
    if inputs != expected {
        return Err(Error::Invalid(format!(
            "effector '{name}': its map takes joints [{}] but segments [{}] give [{}]",
            inputs.join(", "),
            segs.join(", "),
            expected.join(", ")
        )));
    }
    let columns = expected
        .iter()
        .map(|j| joints.iter().position(|x| x == j).expect("joint listed"))
        .collect();
    let pts = add_points(points, map.point_names(), &name)?;
    Ok(Effector {
        name,
        map,
        segments: segs,
        columns,
        points: pts,
    })
}

/// A tool held at the points `ins`, which effectors must give.
fn tool(points: &mut Vec<String>, name: String, map: BodyMap, ins: Vec<String>) -> Result<Tool> {
    if map.n_inputs() != 3 * ins.len() {
        return Err(Error::Invalid(format!(
            "tool '{name}': its map takes {} inputs but {} points ({}) give {}",
            map.n_inputs(),
            ins.len(),
            ins.join(", "),
            3 * ins.len()
        )));
    }
    let mut inputs = Vec::new();
    for p in &ins {
        let i = points.iter().position(|x| x == p).ok_or_else(|| {
            Error::Invalid(format!(
                "tool '{name}' is held at point '{p}', which no effector gives; points: {}",
                points.join(", ")
            ))
        })?;
        inputs.push(i);
    }
    let pts = add_points(points, map.point_names(), &name)?;
    Ok(Tool {
        name,
        map,
        inputs,
        points: pts,
    })
}

/// Scratch state of a network evaluation: every point's position and the stacked Jacobian.
#[derive(Debug, Clone)]
pub struct NetworkWorkspace {
    /// All points' positions (mm), three per point.
    pub x: Vec<f64>,
    /// d x / d q over all joints (3·points × joints).
    pub jac: DMatrix<f64>,
    maps: Vec<MapWorkspace>,
    tool_maps: Vec<MapWorkspace>,
    q_local: Vec<Vec<f64>>,
    x_local: Vec<Vec<f64>>,
    tool_in: Vec<Vec<f64>>,
    tool_x: Vec<Vec<f64>>,
}

impl PmpNetwork {
    /// An empty [`NetworkBuilder`].
    pub fn builder() -> NetworkBuilder {
        NetworkBuilder::default()
    }

    /// A builder holding this network's segments, effectors (their maps replaced by `map_for`)
    /// and tools: to derive a twin, or to add a tool.
    pub fn rebuild(
        &self,
        map_for: impl Fn(&Effector) -> Result<BodyMap>,
    ) -> Result<NetworkBuilder> {
        let mut b = NetworkBuilder::default();
        for s in &self.segments {
            b = b.segment(s.clone());
        }
        for e in &self.effectors {
            let segs: Vec<&str> = e.segments.iter().map(String::as_str).collect();
            b = b.effector(&e.name, map_for(e)?, &segs);
        }
        for t in &self.tools {
            let held: Vec<&str> = t.inputs.iter().map(|&p| self.points[p].as_str()).collect();
            b = b.tool(&t.name, t.map.clone(), &held);
        }
        Ok(b)
    }

    /// Number of joints (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Number of points (effector points, then tool points).
    pub fn n_points(&self) -> usize {
        self.points.len()
    }

    /// The index of the point `name`, or an error listing the network's points.
    pub fn point_index(&self, name: &str) -> Result<usize> {
        self.points.iter().position(|p| p == name).ok_or_else(|| {
            Error::Invalid(format!(
                "the network has no point '{name}'; its points: {}",
                self.points.join(", ")
            ))
        })
    }

    /// The index of the joint `name`, or an error listing the network's joints.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.joints.iter().position(|p| p == name).ok_or_else(|| {
            Error::Invalid(format!(
                "the network has no joint '{name}'; its joints: {}",
                self.joints.join(", ")
            ))
        })
    }

    /// Whether every map is the exact kinematics.
    pub fn is_exact(&self) -> bool {
        self.effectors.iter().all(|e| e.map.is_exact())
    }

    /// A workspace sized for this network, for [`PmpNetwork::eval`] and [`PmpNetwork::positions`].
    pub fn workspace(&self) -> NetworkWorkspace {
        let np = self.n_points();
        NetworkWorkspace {
            x: vec![0.0; 3 * np],
            jac: DMatrix::zeros(3 * np, self.dof()),
            maps: self.effectors.iter().map(|e| e.map.workspace()).collect(),
            tool_maps: self.tools.iter().map(|t| t.map.workspace()).collect(),
            q_local: self
                .effectors
                .iter()
                .map(|e| vec![0.0; e.columns.len()])
                .collect(),
            x_local: self
                .effectors
                .iter()
                .map(|e| vec![0.0; e.map.n_outputs()])
                .collect(),
            tool_in: self
                .tools
                .iter()
                .map(|t| vec![0.0; t.map.n_inputs()])
                .collect(),
            tool_x: self
                .tools
                .iter()
                .map(|t| vec![0.0; t.map.n_outputs()])
                .collect(),
        }
    }

    /// Narrows every joint's limits to `ranges` (one per joint, inside the limits): a learnt
    /// schema is valid where its data was babbled.
    pub fn restrict_limits(&mut self, ranges: &[Limits]) -> Result<()> {
        if ranges.len() != self.dof() {
            return Err(Error::Invalid(format!(
                "{} ranges for the network's {} joints",
                ranges.len(),
                self.dof()
            )));
        }
        for ((l, r), name) in self.limits.iter_mut().zip(ranges).zip(&self.joints) {
            if !(r.min >= l.min && r.max <= l.max && r.min <= r.max) {
                return Err(Error::Invalid(format!(
                    "range [{}, {}] of joint '{name}' is not inside its limits [{}, {}]",
                    r.min, r.max, l.min, l.max
                )));
            }
            *l = *r;
        }
        let mut k = 0;
        for s in &mut self.segments {
            for l in &mut s.limits {
                *l = ranges[k];
                k += 1;
            }
        }
        Ok(())
    }

    /// `count` postures drawn uniformly inside the limits (seeded): start points for imagined
    /// restarts.
    pub fn random_postures(&self, count: usize, seed: u64) -> Vec<Vec<f64>> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                self.limits
                    .iter()
                    .map(|l| l.min + l.span() * rng.random::<f64>())
                    .collect()
            })
            .collect()
    }

    /// Checks a joint vector: its length, finite values inside the limits.
    pub fn check_posture(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::Invalid(format!(
                "posture has {} values; the network's joints are {} ({})",
                q.len(),
                self.dof(),
                self.joints.join(", ")
            )));
        }
        for ((v, l), name) in q.iter().zip(&self.limits).zip(&self.joints) {
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    joint: name.clone(),
                    value: *v,
                });
            }
            if !l.contains(*v) {
                return Err(Error::OutsideLimits {
                    joint: name.clone(),
                    value: *v,
                    min: l.min,
                    max: l.max,
                    unit: "rad",
                });
            }
        }
        Ok(())
    }

    /// Every point's position and the stacked Jacobian at `q`, into `ws.x` and `ws.jac`.
    pub fn eval(&self, ws: &mut NetworkWorkspace, q: &[f64]) -> Result<()> {
        ws.jac.fill(0.0);
        for (i, e) in self.effectors.iter().enumerate() {
            let ql = &mut ws.q_local[i];
            for (v, &c) in ql.iter_mut().zip(&e.columns) {
                *v = q[c];
            }
            let xl = &mut ws.x_local[i];
            let j = e.map.eval(&mut ws.maps[i], ql, xl)?;
            for (k, &p) in e.points.iter().enumerate() {
                for r in 0..3 {
                    ws.x[3 * p + r] = xl[3 * k + r];
                    for (lc, &c) in e.columns.iter().enumerate() {
                        ws.jac[(3 * p + r, c)] = j[(3 * k + r, lc)];
                    }
                }
            }
        }
        for (i, t) in self.tools.iter().enumerate() {
            let tin = &mut ws.tool_in[i];
            for (k, &p) in t.inputs.iter().enumerate() {
                tin[3 * k..3 * k + 3].copy_from_slice(&ws.x[3 * p..3 * p + 3]);
            }
            let tx = &mut ws.tool_x[i];
            let jt = t.map.eval(&mut ws.tool_maps[i], tin, tx)?;
            // Chain rule: d tip / d q = J_tool · d hands / d q.
            for (k, &p) in t.points.iter().enumerate() {
                for r in 0..3 {
                    ws.x[3 * p + r] = tx[3 * k + r];
                    for c in 0..self.dof() {
                        let mut s = 0.0;
                        for (m, &ip) in t.inputs.iter().enumerate() {
                            for a in 0..3 {
                                s += jt[(3 * k + r, 3 * m + a)] * ws.jac[(3 * ip + a, c)];
                            }
                        }
                        ws.jac[(3 * p + r, c)] = s;
                    }
                }
            }
        }
        Ok(())
    }

    /// Positions only.
    pub fn positions(&self, ws: &mut NetworkWorkspace, q: &[f64]) -> Result<()> {
        for (i, e) in self.effectors.iter().enumerate() {
            let ql = &mut ws.q_local[i];
            for (v, &c) in ql.iter_mut().zip(&e.columns) {
                *v = q[c];
            }
            let xl = &mut ws.x_local[i];
            e.map.positions(&mut ws.maps[i], ql, xl)?;
            for (k, &p) in e.points.iter().enumerate() {
                ws.x[3 * p..3 * p + 3].copy_from_slice(&xl[3 * k..3 * k + 3]);
            }
        }
        for (i, t) in self.tools.iter().enumerate() {
            let tin = &mut ws.tool_in[i];
            for (k, &p) in t.inputs.iter().enumerate() {
                tin[3 * k..3 * k + 3].copy_from_slice(&ws.x[3 * p..3 * p + 3]);
            }
            let tx = &mut ws.tool_x[i];
            t.map.positions(&mut ws.tool_maps[i], tin, tx)?;
            for (k, &p) in t.points.iter().enumerate() {
                ws.x[3 * p..3 * p + 3].copy_from_slice(&tx[3 * k..3 * k + 3]);
            }
        }
        Ok(())
    }
}
