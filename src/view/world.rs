//! The view of a world run (`bodyschema world`): every reach replayed on one timeline, the true
//! body as the world measured it (its referee's joints and markers), and the description and
//! the learnt chain schema each at the encoders' readings, with the goals.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::reach::TRUE_COLOUR;
use super::{SkeletonView, View};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Frame, Joint, Model};
use crate::schema::{ChainSchema, UnitKind};
use crate::tasks::world_run::{Driver, RECORD_S, WorldRun};

/// Colour of the true body (the world's).
pub const TRUE_BODY_COLOUR: &str = TRUE_COLOUR;
/// Colour of the description at the encoders' readings.
pub const DESCRIPTION_COLOUR: &str = "#ffb347";
/// Colour of the learnt schema at the encoders' readings.
pub const LEARNT_COLOUR: &str = "#5ab4ff";

/// The legend's name of the true body.
pub const TRUE_LABEL: &str = "true body (the world's referee)";
/// The legend's name of the description.
pub const DESCRIPTION_LABEL: &str = "description at the encoders";
/// The legend's name of the learnt schema.
pub const LEARNT_LABEL: &str = "learnt schema at the encoders";

/// The learnt chain schema as a description that draws it: one joint per unit, each frame
/// on the unit's axis, the effector points as frames named as `nominal`'s, the joints' kinds
/// and limits as `nominal`'s. Any point of an axis moves the body the same, so the frames are
/// placed as the description places its joints: at the foot of the one before on the axis,
/// then along it as far as the description's joint lies along its own (the offsets along the
/// axes that the description is built with); the schema's own numbers decide the rest.
pub fn learnt_model(schema: &ChainSchema, nominal: &Chain) -> Result<Model> {
    let model = nominal.model();
    if schema.dof() != nominal.dof() || schema.effectors.len() != nominal.n_points() {
        return Err(Error::Invalid(format!(
            "the learnt schema has {} joints and {} points, the chain '{}' {} and {}",
            schema.dof(),
            schema.effectors.len(),
            nominal.name(),
            nominal.dof(),
            nominal.n_points()
        )));
    }
    let mut ws = nominal.workspace();
    let mut x = vec![0.0; nominal.n_outputs()];
    nominal.positions(&mut ws, &vec![0.0; nominal.dof()], &mut x)?;
    let poses = ws.joint_poses();
    let mut centres: Vec<Vector3<f64>> = Vec::with_capacity(schema.dof());
    let mut joints = Vec::with_capacity(schema.dof());
    let mut described_before = Vector3::zeros();
    for (i, (u, &j)) in schema
        .joints
        .iter()
        .zip(nominal.joint_indices())
        .enumerate()
    {
        let d = &model.joints[j];
        let described = poses[j].translation.vector;
        let described_axis = poses[j].rotation * d.axis.into_inner();
        let step = described - described_before;
        described_before = described;
        let before = centres.last().copied().unwrap_or_else(Vector3::zeros);
        let axis = u.axis.normalize();
        let c = match u.kind {
            UnitKind::Revolute => {
                let along = step.dot(&described_axis) * axis.dot(&described_axis).signum();
                u.point + axis * ((before - u.point).dot(&axis) + along)
            }
            // A translation moves every point alike, wherever its frame is.
            UnitKind::Prismatic => before + step,
        };
        joints.push(Joint {
            name: d.name.clone(),
            parent: i.checked_sub(1),
            origin: Isometry3::from_parts(
                Translation3::from(c - before),
                UnitQuaternion::identity(),
            ),
            kind: d.kind,
            axis: Unit::new_normalize(axis),
            limits: d.limits,
            velocity_limit: None,
            home: 0.0,
            start: None,
        });
        centres.push(c);
    }
    let frames = schema
        .effectors
        .iter()
        .zip(nominal.point_names())
        .map(|(e, name)| {
            let at = e
                .moved_by
                .checked_sub(1)
                .map_or(Vector3::zeros(), |k| centres[k]);
            Frame {
                name: name.to_string(),
                parent: e.moved_by.checked_sub(1),
                offset: Isometry3::from_parts(
                    Translation3::from(e.point - at),
                    UnitQuaternion::identity(),
                ),
            }
        })
        .collect();
    let m = Model {
        name: format!("learnt schema of {}", nominal.name()),
        description: "the chain schema learnt in a world, drawn".into(),
        root_frame: model.root_frame.clone(),
        joints,
        frames,
        chains: Vec::new(),
        arms: None,
    };
    m.validate()?;
    Ok(m)
}

/// The links of the true body's skeleton over its points (the chain's joints, then its points):
/// each joint to the nearest chain joint it hangs from, each point to the nearest that carries
/// it, as in the description.
fn skeleton_links(nominal: &Chain) -> Result<Vec<[usize; 2]>> {
    let model = nominal.model();
    let chain = nominal.joint_indices();
    let up = |mut j: Option<usize>| {
        while let Some(k) = j {
            if let Some(c) = chain.iter().position(|&x| x == k) {
                return Some(c);
            }
            j = model.joints[k].parent;
        }
        None
    };
    let mut links = Vec::new();
    for (c, &j) in chain.iter().enumerate() {
        if let Some(p) = up(model.joints[j].parent) {
            links.push([p, c]);
        }
    }
    for (k, name) in nominal.point_names().enumerate() {
        let f = model.frame_index(name)?;
        if let Some(p) = up(model.frames[f].parent) {
            links.push([p, chain.len() + k]);
        }
    }
    Ok(links)
}

/// The page of `run` in the world whose referee `truth` names (what its true body is), for the
/// description `nominal` and the learnt `schema`: the reaches one after another (those the
/// description drove, then the learnt schema's), as recorded ([`WorldRun::records`]).
pub fn view(
    title: &str,
    nominal: &Chain,
    schema: &ChainSchema,
    run: &WorldRun,
    truth: &str,
) -> Result<View> {
    let n = nominal.dof();
    let tl = Timeline::of(run, n, nominal.n_points())?;
    let (t, q, pts, per) = (&tl.t, &tl.q, &tl.pts, tl.per);
    let points: Vec<&str> = nominal.point_names().collect();
    let mut v = View::new(title);
    let described = v.add_robot(nominal.model(), Isometry3::identity(), &points)?;
    let radius = v.robots[described.0].link_radius;
    v.robots[described.0].name = format!("{DESCRIPTION_LABEL} ({})", nominal.model().name);
    v.set_robot_colour(described, DESCRIPTION_COLOUR, 0.4)?;
    v.set_link_radius(described, 0.5 * radius)?;
    v.add_motion(described, "executed", nominal.joint_indices(), t, q)?;
    let learnt_model = learnt_model(schema, nominal)?;
    let learnt = v.add_robot(&learnt_model, Isometry3::identity(), &points)?;
    v.robots[learnt.0].name = LEARNT_LABEL.to_string();
    v.set_robot_colour(learnt, LEARNT_COLOUR, 1.0)?;
    v.set_link_radius(learnt, 0.3 * radius)?;
    let all: Vec<usize> = (0..n).collect();
    v.add_motion(learnt, "executed", &all, t, q)?;
    let links = if tl.with_joints {
        skeleton_links(nominal)?
    } else {
        Vec::new()
    };
    v.add_skeleton(SkeletonView {
        label: format!("{TRUE_LABEL}: {truth}"),
        colour: TRUE_BODY_COLOUR.into(),
        radius: 0.12 * radius,
        t: t.clone(),
        n_points: per,
        points: pts.clone(),
        links,
    })?;
    // The hand's true path, so that each reach's approach shows.
    let hand = if tl.with_joints { n } else { 0 };
    let trail: Vec<[f64; 3]> = pts
        .chunks_exact(3 * per)
        .map(|s| [s[3 * hand], s[3 * hand + 1], s[3 * hand + 2]])
        .collect();
    v.add_path(
        &format!("{}, true path", points[0]),
        TRUE_BODY_COLOUR,
        false,
        t,
        &trail,
    )?;
    add_goals(&mut v, run, &tl.spans);
    add_notes(&mut v, run, &tl, truth);
    Ok(v)
}

/// The run's reaches on one timeline: each starts a recording interval after the one before
/// ended.
struct Timeline {
    t: Vec<f64>,
    q: Vec<f64>,
    /// Per sample: the true joint positions (when the world gives them), then the markers.
    pts: Vec<f64>,
    /// Each reach's start and end on the timeline (s).
    spans: Vec<(f64, f64)>,
    with_joints: bool,
    /// Points per sample in `pts`.
    per: usize,
}

impl Timeline {
    /// The records of `run` for `n` joints and `m` markers, checked to be whole.
    fn of(run: &WorldRun, n: usize, m: usize) -> Result<Timeline> {
        if run.records.is_empty() || run.records.len() != run.reaches.len() {
            return Err(Error::Invalid(format!(
                "view: the run recorded {} of its {} reaches; a page needs them all (WorldRunParams::record)",
                run.records.len(),
                run.reaches.len()
            )));
        }
        let with_joints = run
            .records
            .iter()
            .all(|r| r.joints.len() == 3 * n * r.t.len());
        let per = if with_joints { n + m } else { m };
        let (mut t, mut q, mut pts) = (Vec::new(), Vec::new(), Vec::new());
        let mut spans = Vec::with_capacity(run.records.len());
        let mut offset = 0.0;
        for r in &run.records {
            if r.t.is_empty() || r.q.len() != n * r.t.len() || r.markers.len() != 3 * m * r.t.len()
            {
                return Err(Error::Invalid(format!(
                    "view: a reach's record has {} times, {} joint values and {} marker coordinates \
                     for {n} joints and {m} markers",
                    r.t.len(),
                    r.q.len(),
                    r.markers.len()
                )));
            }
            t.extend(r.t.iter().map(|v| offset + v));
            q.extend_from_slice(&r.q);
            for i in 0..r.t.len() {
                if with_joints {
                    pts.extend_from_slice(&r.joints[3 * n * i..3 * n * (i + 1)]);
                }
                pts.extend_from_slice(&r.markers[3 * m * i..3 * m * (i + 1)]);
            }
            let end = offset + r.t[r.t.len() - 1];
            spans.push((offset, end));
            offset = end + RECORD_S;
        }
        Ok(Timeline {
            t,
            q,
            pts,
            spans,
            with_joints,
            per,
        })
    }
}

/// The goals: the same for both drivers; each says when and how well each one reached it.
fn add_goals(v: &mut View, run: &WorldRun, spans: &[(f64, f64)]) {
    let mut goals: Vec<([f64; 3], Vec<String>)> = Vec::new();
    for (x, &(a, b)) in run.reaches.iter().zip(spans) {
        let line = format!(
            "{} {:.1}-{:.1} s: {:.2} mm open loop, {:.2} mm after {} corrections",
            x.driver.name(),
            a,
            b,
            x.open_miss_m * 1e3,
            x.closed_miss_m * 1e3,
            x.corrections
        );
        match goals.iter_mut().find(|(g, _)| *g == x.goal) {
            Some((_, lines)) => lines.push(line),
            None => goals.push((x.goal, vec![line])),
        }
    }
    for (k, (g, lines)) in goals.iter().enumerate() {
        v.add_goal(&format!("goal {}: {}", k + 1, lines.join("; ")), *g, None);
    }
}

/// What the colours are and when each driver drives.
fn add_notes(v: &mut View, run: &WorldRun, tl: &Timeline, truth: &str) {
    v.note(format!(
        "green: the {TRUE_LABEL}, {truth}: its joints and markers as it measured them, judging \
         only; nothing of it reached the learner or the controller"
    ));
    v.note(format!(
        "amber, translucent: the {DESCRIPTION_LABEL}; blue: the {LEARNT_LABEL} (both drawn at \
         the joint readings, which is where each believes the body is; the learnt joints are put \
         on their learnt axes as the description spaces them, since where along its axis a \
         joint is moves nothing)"
    ));
    for d in [Driver::Description, Driver::Learnt] {
        let mine: Vec<(f64, f64)> = run
            .reaches
            .iter()
            .zip(&tl.spans)
            .filter(|(x, _)| x.driver == d)
            .map(|(_, s)| *s)
            .collect();
        if let (Some(first), Some(last)) = (mine.first(), mine.last()) {
            v.note(format!(
                "{:.1}-{:.1} s: the {} drives {} reaches (open loop, then corrections through \
                 the camera)",
                first.0,
                last.1,
                if d == Driver::Learnt {
                    "learnt schema"
                } else {
                    "description"
                },
                mine.len()
            ));
        }
    }
    if !tl.with_joints {
        v.note("this world gives no true joint positions: its markers alone are drawn");
    }
}
