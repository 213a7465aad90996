//! Building a scene: robots, motions, paths, goals, volumes, solids, approaches, each checked
//! as it is added.

use super::*;

use super::check::*;

impl View {
    /// An empty scene titled `title`.
    pub fn new(title: &str) -> View {
        View {
            format: FORMAT,
            title: title.to_string(),
            notes: Vec::new(),
            robots: Vec::new(),
            motions: Vec::new(),
            paths: Vec::new(),
            goals: Vec::new(),
            volumes: Vec::new(),
            solids: Vec::new(),
            approaches: Vec::new(),
            skeletons: Vec::new(),
            camera: None,
            up: [0.0, 0.0, 1.0],
            live: None,
            meshes: Vec::new(),
        }
    }

    /// Adds a line of text under the title.
    pub fn note(&mut self, line: impl Into<String>) {
        self.notes.push(line.into());
    }

    /// Adds a robot standing at `base` (world ← base). Its links run from joint to joint and
    /// from a joint to each frame it carries; `points` names effector frames (palm, tool centre
    /// point) that must be drawn, which are refused if the robot has no such frame.
    pub fn add_robot(
        &mut self,
        model: &Model,
        base: Isometry3<f64>,
        points: &[&str],
    ) -> Result<RobotId> {
        for p in points {
            model.frame_index(p)?;
        }
        let base_pose = pose_of(&base);
        if !base_pose.iter().all(|v| v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: robot {}: base pose {base_pose:?} is not finite",
                model.name
            )));
        }
        let joints: Vec<JointView> = model
            .joints
            .iter()
            .map(|j| JointView {
                name: j.name.clone(),
                parent: j.parent,
                origin: pose_of(&j.origin),
                kind: j.kind,
                axis: [j.axis.x, j.axis.y, j.axis.z],
                home: j.home,
            })
            .collect();
        // Frames that end a link: away from their joint and not already a joint's position.
        let frames: Vec<FrameView> = model
            .frames
            .iter()
            .filter(|f| {
                points.contains(&f.name.as_str()) || f.offset.translation.vector.norm() > 1e-3
            })
            .filter(|f| f.parent.is_some())
            .map(|f| FrameView {
                name: f.name.clone(),
                parent: f.parent,
                offset: pose_of(&f.offset),
            })
            .collect();
        // Links about an eighth of the robot's longest link thick, within 1-6 cm.
        let longest = model
            .joints
            .iter()
            .map(|j| j.origin.translation.vector.norm())
            .chain(
                model
                    .frames
                    .iter()
                    .map(|f| f.offset.translation.vector.norm()),
            )
            .fold(0.0, f64::max);
        let link_radius = (longest / 8.0).clamp(0.01, 0.06);
        self.robots.push(RobotView {
            name: model.name.clone(),
            base: base_pose,
            joints,
            frames,
            link_radius,
            visuals: Vec::new(),
            drawn_by_visuals: Vec::new(),
            colour: None,
            opacity: None,
        });
        Ok(RobotId(self.robots.len() - 1))
    }

    /// Draws a robot's solid copy in `colour` (CSS) at `opacity` (in (0, 1]), to tell it from
    /// other robots in the same place.
    pub fn set_robot_colour(&mut self, robot: RobotId, colour: &str, opacity: f64) -> Result<()> {
        if !(opacity > 0.0 && opacity <= 1.0) {
            return Err(Error::Invalid(format!(
                "view: opacity {opacity} is not in (0, 1]"
            )));
        }
        let r = self.robot_mut(robot)?;
        r.colour = Some(colour.to_string());
        r.opacity = Some(opacity);
        Ok(())
    }

    /// Sets the radius of a robot's drawn links (m).
    pub fn set_link_radius(&mut self, robot: RobotId, radius_m: f64) -> Result<()> {
        if !(radius_m > 0.0 && radius_m < 1.0) {
            return Err(Error::Invalid(format!(
                "view: link radius {radius_m} m is not in (0, 1)"
            )));
        }
        self.robot_mut(robot)?.link_radius = radius_m;
        Ok(())
    }

    fn robot(&self, robot: RobotId) -> Result<&RobotView> {
        let n = self.robots.len();
        self.robots.get(robot.0).ok_or_else(|| no_robot(robot.0, n))
    }

    pub(super) fn robot_mut(&mut self, robot: RobotId) -> Result<&mut RobotView> {
        let n = self.robots.len();
        self.robots
            .get_mut(robot.0)
            .ok_or_else(|| no_robot(robot.0, n))
    }

    /// Adds a motion of `robot`: postures `q` (`joints.len()` per sample, rad or m) at times `t`
    /// (s) for the robot's joints `joints` (model indices). `layer` names the copy of the robot
    /// that moves (`executed` is the solid one).
    pub fn add_motion(
        &mut self,
        robot: RobotId,
        layer: &str,
        joints: &[usize],
        t: &[f64],
        q: &[f64],
    ) -> Result<()> {
        let r = self.robot(robot)?;
        let what = format!("motion '{layer}' of {}", r.name);
        check_times(t, &what)?;
        if let Some(&j) = joints.iter().find(|&&j| j >= r.joints.len()) {
            return Err(Error::Invalid(format!(
                "view: {what}: joint {j}, but the robot has {} joints",
                r.joints.len()
            )));
        }
        if q.len() != t.len() * joints.len() {
            return Err(Error::Invalid(format!(
                "view: {what}: {} positions for {} samples of {} joints",
                q.len(),
                t.len(),
                joints.len()
            )));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: {what}: position {} of sample {} is not finite",
                i % joints.len().max(1),
                i / joints.len().max(1)
            )));
        }
        self.motions.push(MotionView {
            robot: robot.0,
            layer: layer.to_string(),
            joints: joints.to_vec(),
            t: t.to_vec(),
            q: q.iter().map(|v| round6(*v)).collect(),
        });
        Ok(())
    }

    /// Adds a moving point: `points` (m, one `[x, y, z]` per sample) at times `t` (s).
    pub fn add_path(
        &mut self,
        label: &str,
        colour: &str,
        dashed: bool,
        t: &[f64],
        points: &[[f64; 3]],
    ) -> Result<()> {
        check_timed_points(&format!("path '{label}'"), "point", t, points)?;
        self.paths.push(PathView {
            label: label.to_string(),
            colour: colour.to_string(),
            dashed,
            t: t.to_vec(),
            points: points.iter().flatten().map(|v| round6(*v)).collect(),
        });
        Ok(())
    }

    /// Adds a skeleton (its points are rounded as the page carries them, after the checks).
    pub fn add_skeleton(&mut self, mut s: SkeletonView) -> Result<()> {
        check_skeleton(&s)?;
        for v in &mut s.points {
            *v = round6(*v);
        }
        self.skeletons.push(s);
        Ok(())
    }

    /// Adds a goal at `position` (m), with the direction a hand axis should point where the goal
    /// asks for one (normalised here). It returns nothing, so that callers can add goals as
    /// statements; a non-finite position or a zero or non-finite axis is refused when the page
    /// is made ([`View::validate`]).
    pub fn add_goal(&mut self, label: &str, position: [f64; 3], axis: Option<[f64; 3]>) {
        let axis = axis.map(|a| {
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if n > 0.0 && n.is_finite() {
                [a[0] / n, a[1] / n, a[2] / n]
            } else {
                a
            }
        });
        self.goals.push(GoalView {
            label: label.to_string(),
            position,
            axis,
        });
    }

    /// Adds an axis-aligned volume `min..max` (m); non-finite corners, or a `min` above `max`,
    /// are refused.
    pub fn add_volume(&mut self, label: &str, min: [f64; 3], max: [f64; 3]) -> Result<()> {
        let v = VolumeView {
            label: label.to_string(),
            min,
            max,
        };
        check_volume(&v)?;
        self.volumes.push(v);
        Ok(())
    }

    /// Adds a solid object; non-finite numbers and sizes not above zero are refused.
    pub fn add_solid(&mut self, label: &str, colour: &str, solid: Solid) -> Result<()> {
        check_solid(label, &solid)?;
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid,
            track: None,
        });
        Ok(())
    }

    /// Adds a solid that moves: at time `t[i]` (s) it is displaced by `offsets[i]` (m) from
    /// where `solid` places it, in between linearly, before and after held at the ends.
    pub fn add_solid_track(
        &mut self,
        label: &str,
        colour: &str,
        solid: Solid,
        t: &[f64],
        offsets: &[[f64; 3]],
    ) -> Result<()> {
        self.add_solid_motion(label, colour, solid, t, offsets, None)
    }

    /// Adds a solid that moves and turns: at time `t[i]` (s) it is turned by `rotations[i]`
    /// about its [centre](Solid::centre) and its centre moved by `offsets[i]` (m) from where
    /// `solid` places it; in between linearly (the turn spherically, the short way), before and
    /// after held at the ends. `rotations: None` keeps its orientation.
    pub fn add_solid_motion(
        &mut self,
        label: &str,
        colour: &str,
        solid: Solid,
        t: &[f64],
        offsets: &[[f64; 3]],
        rotations: Option<&[UnitQuaternion<f64>]>,
    ) -> Result<()> {
        check_timed_points(&format!("solid '{label}'"), "offset", t, offsets)?;
        check_solid(label, &solid)?;
        let rotation = match rotations {
            None => None,
            Some(r) => {
                if r.len() != t.len() {
                    return Err(Error::Invalid(format!(
                        "view: solid '{label}': {} rotations for {} times",
                        r.len(),
                        t.len()
                    )));
                }
                let mut out: Vec<f64> = Vec::with_capacity(4 * r.len());
                let mut last: Option<Quaternion<f64>> = None;
                for (i, q) in r.iter().enumerate() {
                    let mut c = *q.quaternion();
                    if !c.coords.iter().all(|v| v.is_finite()) {
                        return Err(Error::Invalid(format!(
                            "view: solid '{label}': rotation {:?} at sample {i} is not finite",
                            c.coords.as_slice()
                        )));
                    }
                    if last.is_some_and(|l| l.dot(&c) < 0.0) {
                        c = -c;
                    }
                    last = Some(c);
                    out.extend([c.i, c.j, c.k, c.w].map(round6));
                }
                Some(out)
            }
        };
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid,
            track: Some(SolidTrack {
                t: t.to_vec(),
                offset: offsets.iter().flatten().map(|v| round6(*v)).collect(),
                rotation,
            }),
        });
        Ok(())
    }

    /// Adds one of the tasks' shapes (mm) as a solid. It returns nothing, so that callers can
    /// add shapes as statements; bad numbers are refused when the page is made
    /// ([`View::validate`]).
    pub fn add_shape(&mut self, label: &str, colour: &str, shape: &Shape) {
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid: Solid::from_shape(shape),
            track: None,
        });
    }

    /// Makes the page follow a service: `robot` takes the positions of `joints` (by name) from
    /// each message on the WebSocket at `path` of the page's host, starting at `initial`.
    pub fn follow(
        &mut self,
        robot: RobotId,
        path: &str,
        joints: &[String],
        initial: &[f64],
    ) -> Result<()> {
        let r = self.robot(robot)?;
        if let Some(j) = joints
            .iter()
            .find(|j| !r.joints.iter().any(|x| &x.name == *j))
        {
            return Err(Error::Invalid(format!(
                "view: live joint '{j}' is not a joint of {}",
                r.name
            )));
        }
        if initial.len() != joints.len() || initial.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: {} live initial positions for {} joints (all finite)",
                initial.len(),
                joints.len()
            )));
        }
        self.live = Some(Live {
            robot: robot.0,
            path: path.to_string(),
            joints: joints.to_vec(),
            initial: initial.to_vec(),
        });
        Ok(())
    }

    /// Marks a closest approach between `a` and `b` (m), `distance` apart (m; below zero: into
    /// each other), at time `t` (s). Non-finite numbers are refused here; a time outside the
    /// page's timeline (its motions, paths and moving solids) when the page is made, since the
    /// timeline may still grow ([`View::validate`]).
    pub fn add_approach(
        &mut self,
        label: &str,
        a: [f64; 3],
        b: [f64; 3],
        distance: f64,
        t: f64,
    ) -> Result<()> {
        let x = ApproachView {
            label: label.to_string(),
            a,
            b,
            distance,
            t,
        };
        check_approach(&x, None)?;
        self.approaches.push(x);
        Ok(())
    }

    /// The first and last time of the motions, paths and moving solids; `None`: the page has no
    /// timeline.
    pub fn timeline(&self) -> Option<(f64, f64)> {
        let spans = self
            .motions
            .iter()
            .map(|m| &m.t)
            .chain(self.paths.iter().map(|p| &p.t))
            .chain(self.skeletons.iter().map(|s| &s.t))
            .chain(
                self.solids
                    .iter()
                    .filter_map(|s| s.track.as_ref().map(|tr| &tr.t)),
            )
            .filter(|t| !t.is_empty());
        spans.fold(None, |acc, t| {
            let (a, b) = (t[0], t[t.len() - 1]);
            Some(acc.map_or((a, b), |(lo, hi): (f64, f64)| (lo.min(a), hi.max(b))))
        })
    }
}
