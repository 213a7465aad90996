//! How close a body comes to itself: segment-to-segment distances (the links as capsules) and
//! whether a chain's links, at a posture, keep clear of one another.

use super::{Chain, ChainWorkspace};
use crate::error::Result;

/// A point or vector (in a scene: mm).
pub type P3 = [f64; 3];

pub(crate) fn sub(a: P3, b: P3) -> P3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: P3, b: P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Euclidean length of `a`.
pub fn norm(a: P3) -> f64 {
    dot(a, a).sqrt()
}
/// Euclidean distance between `a` and `b`.
pub fn dist(a: P3, b: P3) -> f64 {
    norm(sub(a, b))
}
/// The point a fraction `s` of the way from `a` to `b`.
pub fn lerp(a: P3, b: P3, s: f64) -> P3 {
    [
        a[0] + s * (b[0] - a[0]),
        a[1] + s * (b[1] - a[1]),
        a[2] + s * (b[2] - a[2]),
    ]
}

/// Distance between the segments p0–p1 and q0–q1 (exact; the closest points by clamped
/// parameters, after Lumelsky / Ericson's formulation).
pub fn segment_segment_distance(p0: P3, p1: P3, q0: P3, q1: P3) -> f64 {
    segment_segment_closest(p0, p1, q0, q1).0
}

/// [`segment_segment_distance`] and the closest points on p0–p1 and on q0–q1.
pub fn segment_segment_closest(p0: P3, p1: P3, q0: P3, q1: P3) -> (f64, P3, P3) {
    let d1 = sub(p1, p0);
    let d2 = sub(q1, q0);
    let r = sub(p0, q0);
    let a = dot(d1, d1);
    let e = dot(d2, d2);
    let f = dot(d2, r);
    let eps = 1e-12;
    let (s, t);
    if a <= eps && e <= eps {
        return (norm(r), p0, q0);
    }
    if a <= eps {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = dot(d1, r);
        if e <= eps {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = dot(d1, d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > eps {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    let (a, b) = (lerp(p0, p1, s), lerp(q0, q1, t));
    (dist(a, b), a, b)
}

/// A link of a chain's body: a segment between two joint origins, or from the joint that
/// carries a point to the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Where it starts (m, root frame).
    pub from: P3,
    /// Where it ends.
    pub to: P3,
    /// The spine point it starts at (links starting at the same one, or at neighbouring ones,
    /// meet at a joint).
    pub at: usize,
}

/// `chain`'s links at the posture of the last forward pass on `ws`, `points` its points' positions
/// there: from joint origin to joint origin along the chain (origins closer than `r` are one),
/// and from the joint that carries each point to the point.
pub fn links(chain: &Chain, ws: &ChainWorkspace, points: &[f64], r: f64) -> Vec<Link> {
    let (model, poses) = (chain.model(), ws.joint_poses());
    let joints = chain.joint_indices();
    // The spine: the joints' origins, those within `r` of the last merged; `at[c]` is the
    // spine point chain joint `c` merged into.
    let mut spine: Vec<P3> = Vec::with_capacity(joints.len());
    let mut at = Vec::with_capacity(joints.len());
    for &j in joints {
        let t = poses[j].translation.vector;
        let p = [t.x, t.y, t.z];
        if spine.last().is_none_or(|&l| dist(p, l) > r) {
            spine.push(p);
        }
        at.push(spine.len() - 1);
    }
    let mut links: Vec<Link> = spine
        .windows(2)
        .enumerate()
        .map(|(s, w)| Link {
            from: w[0],
            to: w[1],
            at: s,
        })
        .collect();
    for (p, &f) in points.chunks_exact(3).zip(chain.point_indices()) {
        let mut carrier = model.frames[f].parent;
        while let Some(j) = carrier
            && !joints.contains(&j)
        {
            carrier = model.joints[j].parent;
        }
        let Some(c) = carrier.and_then(|j| joints.iter().position(|&k| k == j)) else {
            continue;
        };
        let (from, to) = (spine[at[c]], [p[0], p[1], p[2]]);
        if dist(from, to) > r {
            links.push(Link {
                from,
                to,
                at: at[c],
            });
        }
    }
    links
}

/// Whether `links`, capsules of radius `r` (m), are clear of one another: no two that do not
/// meet at a joint are closer than `2r`.
pub fn links_clear(links: &[Link], r: f64) -> bool {
    links.iter().enumerate().all(|(a, la)| {
        links[a + 1..].iter().all(|lb| {
            la.at.abs_diff(lb.at) <= 1
                || segment_segment_distance(la.from, la.to, lb.from, lb.to) >= 2.0 * r
        })
    })
}

/// Whether `chain`'s links ([`links`]), capsules of radius `r` (m), are clear of one another at
/// `q` ([`links_clear`]).
pub fn self_clear(chain: &Chain, ws: &mut ChainWorkspace, q: &[f64], r: f64) -> Result<bool> {
    let mut points = vec![0.0; chain.n_outputs()];
    chain.positions(ws, q, &mut points)?;
    Ok(links_clear(&links(chain, ws, &points, r), r))
}
