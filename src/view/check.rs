//! The checks of what the page draws: every number finite, every time in order, every robot
//! and layer a motion names present.

use super::*;

pub(super) fn finite3(v: &[f64; 3], what: &str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::Invalid(format!("view: {what} {v:?} is not finite")))
    }
}

pub(super) fn check_times(t: &[f64], what: &str) -> Result<()> {
    if t.is_empty() {
        return Err(Error::Invalid(format!("view: {what} has no samples")));
    }
    if t.len() > MAX_SAMPLES {
        return Err(Error::Invalid(format!(
            "view: {what} has {} samples, more than a page takes ({MAX_SAMPLES})",
            t.len()
        )));
    }
    if let Some(i) = t.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: time {} at sample {i} is not finite",
            t[i]
        )));
    }
    for (i, w) in t.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(Error::Invalid(format!(
                "view: {what}: time {} at sample {} does not follow {} (times must increase)",
                w[1],
                i + 1,
                w[0]
            )));
        }
    }
    Ok(())
}

/// A layer's times in order and one finite point (`what`) per time.
pub(super) fn check_timed_points(
    layer: &str,
    what: &str,
    t: &[f64],
    points: &[[f64; 3]],
) -> Result<()> {
    check_times(t, layer)?;
    if points.len() != t.len() {
        return Err(Error::Invalid(format!(
            "view: {layer}: {} {what}s for {} times",
            points.len(),
            t.len()
        )));
    }
    for p in points {
        finite3(p, &format!("{layer} {what}"))?;
    }
    Ok(())
}

pub(super) fn no_robot(i: usize, n: usize) -> Error {
    Error::Invalid(format!("view: robot {i}, but the view has {n} robots"))
}

pub(super) fn check_goal(g: &GoalView) -> Result<()> {
    finite3(&g.position, &format!("goal '{}' position", g.label))?;
    if let Some(a) = &g.axis {
        finite3(a, &format!("goal '{}' axis", g.label))?;
        if a.iter().all(|v| *v == 0.0) {
            return Err(Error::Invalid(format!(
                "view: goal '{}' axis {a:?} is zero",
                g.label
            )));
        }
    }
    Ok(())
}

pub(super) fn check_volume(v: &VolumeView) -> Result<()> {
    finite3(&v.min, &format!("volume '{}' min", v.label))?;
    finite3(&v.max, &format!("volume '{}' max", v.label))?;
    if let Some(k) = (0..3).find(|&k| v.min[k] > v.max[k]) {
        return Err(Error::Invalid(format!(
            "view: volume '{}': min {:?} is above max {:?} along {}",
            v.label,
            v.min,
            v.max,
            ["x", "y", "z"][k]
        )));
    }
    Ok(())
}

pub(super) fn check_solid(label: &str, s: &Solid) -> Result<()> {
    let what = |f: &str| format!("solid '{label}' {f}");
    let positive = |v: f64, f: &str| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "view: solid '{label}': {f} {v} is not above zero (and finite)"
            )))
        }
    };
    match *s {
        Solid::Box { center, size } => {
            finite3(&center, &what("centre"))?;
            for v in size {
                positive(v, &format!("size {size:?}: edge"))?;
            }
        }
        Solid::Sphere { center, radius } => {
            finite3(&center, &what("centre"))?;
            positive(radius, "radius")?;
        }
        Solid::Cylinder {
            base,
            radius,
            height,
        } => {
            finite3(&base, &what("base"))?;
            positive(radius, "radius")?;
            positive(height, "height")?;
        }
    }
    Ok(())
}

pub(super) fn check_track(label: &str, tr: &SolidTrack) -> Result<()> {
    let what = format!("solid '{label}'");
    check_times(&tr.t, &what)?;
    if tr.offset.len() != 3 * tr.t.len() || tr.offset.iter().any(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: {} offset coordinates for {} times (all finite)",
            tr.offset.len(),
            tr.t.len()
        )));
    }
    if let Some(r) = &tr.rotation
        && (r.len() != 4 * tr.t.len()
            || r.iter().any(|v| !v.is_finite())
            || r.chunks_exact(4)
                .any(|q| q.iter().map(|v| v * v).sum::<f64>() < 0.25))
    {
        return Err(Error::Invalid(format!(
            "view: {what}: {} rotation numbers for {} times (unit quaternions, finite)",
            r.len(),
            tr.t.len()
        )));
    }
    Ok(())
}

pub(super) fn check_skeleton(s: &SkeletonView) -> Result<()> {
    let points = &s.points;
    let what = format!("skeleton '{}'", s.label);
    check_times(&s.t, &what)?;
    if !(s.radius > 0.0 && s.radius < 1.0) {
        return Err(Error::Invalid(format!(
            "view: {what}: radius {} m is not in (0, 1)",
            s.radius
        )));
    }
    if s.n_points == 0 || points.len() != 3 * s.n_points * s.t.len() {
        return Err(Error::Invalid(format!(
            "view: {what}: {} coordinates for {} samples of {} points (at least one)",
            points.len(),
            s.t.len(),
            s.n_points
        )));
    }
    if let Some(i) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: coordinate {} of sample {} is not finite",
            i % (3 * s.n_points),
            i / (3 * s.n_points)
        )));
    }
    if let Some(l) = s.links.iter().find(|l| l.iter().any(|&p| p >= s.n_points)) {
        return Err(Error::Invalid(format!(
            "view: {what}: link {l:?}, but it has {} points",
            s.n_points
        )));
    }
    Ok(())
}

/// An approach's numbers, and its time within `timeline` where the page has one.
pub(super) fn check_approach(x: &ApproachView, timeline: Option<(f64, f64)>) -> Result<()> {
    let label = &x.label;
    finite3(&x.a, &format!("approach '{label}' point a"))?;
    finite3(&x.b, &format!("approach '{label}' point b"))?;
    if !x.distance.is_finite() {
        return Err(Error::Invalid(format!(
            "view: approach '{label}': distance {} m is not finite",
            x.distance
        )));
    }
    if !x.t.is_finite() {
        return Err(Error::Invalid(format!(
            "view: approach '{label}': time {} s is not finite",
            x.t
        )));
    }
    if let Some((t0, t1)) = timeline {
        // A margin for times summed in another order than the timeline's.
        let eps = 1e-9 * (1.0 + t0.abs().max(t1.abs()));
        if x.t < t0 - eps || x.t > t1 + eps {
            return Err(Error::Invalid(format!(
                "view: approach '{label}': time {} s is outside the timeline [{t0}, {t1}] s",
                x.t
            )));
        }
    }
    Ok(())
}

impl View {
    /// Checks everything the page will draw, as the `add_*` methods do and more (the fields are
    /// public, and some checks need the whole scene): robots, joints and layers named by
    /// motions and the live link exist; every number is finite; sizes are above zero; volumes'
    /// corners are in order; goals' axes are not zero; approaches happen within the timeline.
    /// [`View::to_json`] (and so every page written) calls it first.
    pub fn validate(&self) -> Result<()> {
        let n = self.robots.len();
        for r in &self.robots {
            if !r.base.iter().all(|v| v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "view: robot {}: base pose {:?} is not finite",
                    r.name, r.base
                )));
            }
            if let Some(o) = r.opacity
                && !(o > 0.0 && o <= 1.0)
            {
                return Err(Error::Invalid(format!(
                    "view: robot {}: opacity {o} is not in (0, 1]",
                    r.name
                )));
            }
        }
        for m in &self.motions {
            let r = self
                .robots
                .get(m.robot)
                .ok_or_else(|| no_robot(m.robot, n))?;
            let what = format!("motion '{}' of {}", m.layer, r.name);
            check_times(&m.t, &what)?;
            if m.joints.iter().any(|&j| j >= r.joints.len())
                || m.q.len() != m.t.len() * m.joints.len()
                || m.q.iter().any(|v| !v.is_finite())
            {
                return Err(Error::Invalid(format!(
                    "view: {what}: its joints or positions do not fit the robot's {} joints",
                    r.joints.len()
                )));
            }
        }
        for p in &self.paths {
            check_times(&p.t, &format!("path '{}'", p.label))?;
            if p.points.len() != 3 * p.t.len() || p.points.iter().any(|v| !v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "view: path '{}': {} coordinates for {} times (all finite)",
                    p.label,
                    p.points.len(),
                    p.t.len()
                )));
            }
        }
        for g in &self.goals {
            check_goal(g)?;
        }
        for v in &self.volumes {
            check_volume(v)?;
        }
        for s in &self.skeletons {
            check_skeleton(s)?;
        }
        for s in &self.solids {
            check_solid(&s.label, &s.solid)?;
            if let Some(tr) = &s.track {
                check_track(&s.label, tr)?;
            }
        }
        let timeline = self.timeline();
        for a in &self.approaches {
            check_approach(a, timeline)?;
        }
        if let Some(l) = &self.live
            && l.robot >= n
        {
            return Err(no_robot(l.robot, n));
        }
        Ok(())
    }
}
