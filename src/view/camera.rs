//! The camera the page starts with: one that frames everything drawn, unless one is set.

use super::*;

use super::links::{segments, thin_indices};

impl View {
    /// The camera the page starts with: the one set, or one that frames everything drawn.
    pub fn camera(&self) -> Camera {
        if let Some(c) = self.camera {
            return c;
        }
        let pts = self.extent_points();
        let (lo, hi) = pts.iter().fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(mut lo, mut hi), p| {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
                (lo, hi)
            },
        );
        let (target, radius) = if pts.is_empty() {
            ([0.0; 3], 1.0)
        } else {
            let c = [
                0.5 * (lo[0] + hi[0]),
                0.5 * (lo[1] + hi[1]),
                0.5 * (lo[2] + hi[2]),
            ];
            let r = pts
                .iter()
                .map(|p| {
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                })
                .fold(0.05, f64::max);
            (c, r)
        };
        let fov_deg: f64 = 45.0;
        let d = 1.1 * radius / (0.5 * fov_deg.to_radians()).sin();
        // From the side the robots work on (their bases towards the goals and paths), turned 35
        // degrees, looking down 25 degrees.
        let centroid = |ps: &[[f64; 3]]| {
            let n = ps.len().max(1) as f64;
            ps.iter().fold([0.0; 3], |a, p| {
                [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]
            })
        };
        let bases: Vec<[f64; 3]> = self
            .robots
            .iter()
            .map(|r| [r.base[0], r.base[1], r.base[2]])
            .collect();
        let mut work: Vec<[f64; 3]> = self.goals.iter().map(|g| g.position).collect();
        for p in &self.paths {
            work.extend(p.points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        let front = if bases.is_empty() || work.is_empty() {
            0.0
        } else {
            let (b, w) = (centroid(&bases), centroid(&work));
            if (w[0] - b[0]).hypot(w[1] - b[1]) > 1e-3 {
                (w[1] - b[1]).atan2(w[0] - b[0])
            } else {
                0.0
            }
        };
        let (az, el) = (front + 35f64.to_radians(), 25f64.to_radians());
        let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        Camera {
            eye: [
                target[0] + d * dir[0],
                target[1] + d * dir[1],
                target[2] + d * dir[2],
            ],
            target,
            up: self.up,
            fov_deg,
        }
    }

    /// Points the camera must see: link ends at every sample of every motion, paths, goals,
    /// volumes, solids (along their tracks) and closest approaches.
    fn extent_points(&self) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for (ri, r) in self.robots.iter().enumerate() {
            let mut posture: Vec<f64> = r.joints.iter().map(|j| j.home).collect();
            let motions: Vec<&MotionView> = self.motions.iter().filter(|m| m.robot == ri).collect();
            let mut add = |posture: &[f64]| {
                for (a, b) in segments(r, posture, false) {
                    pts.push(a);
                    pts.push(b);
                }
            };
            if motions.is_empty() {
                add(&posture);
            }
            for m in motions {
                let n = m.t.len();
                let stride = (n / 20).max(1);
                for s in (0..n).step_by(stride).chain(std::iter::once(n - 1)) {
                    for (k, &j) in m.joints.iter().enumerate() {
                        posture[j] = m.q[s * m.joints.len() + k];
                    }
                    add(&posture);
                }
            }
        }
        for p in &self.paths {
            pts.extend(p.points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        for s in &self.skeletons {
            let per = 3 * s.n_points;
            for i in thin_indices(s.t.len(), 20) {
                pts.extend(
                    s.points[i * per..(i + 1) * per]
                        .chunks_exact(3)
                        .map(|c| [c[0], c[1], c[2]]),
                );
            }
        }
        pts.extend(self.goals.iter().map(|g| g.position));
        for a in &self.approaches {
            pts.push(a.a);
            pts.push(a.b);
        }
        for v in &self.volumes {
            pts.push(v.min);
            pts.push(v.max);
        }
        for s in &self.solids {
            let (mut lo, mut hi) = s.solid.bounds();
            if s.track.as_ref().is_some_and(|tr| tr.rotation.is_some()) {
                // Turned, it stays within the sphere about its centre through its corners.
                let c = s.solid.centre();
                let r = (0..3)
                    .map(|k| (hi[k] - c[k]).max(c[k] - lo[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                lo = [c[0] - r, c[1] - r, c[2] - r];
                hi = [c[0] + r, c[1] + r, c[2] + r];
            }
            let offsets: Vec<[f64; 3]> = match &s.track {
                None => vec![[0.0; 3]],
                Some(tr) => thin_indices(tr.t.len(), 20)
                    .map(|i| [tr.offset[3 * i], tr.offset[3 * i + 1], tr.offset[3 * i + 2]])
                    .collect(),
            };
            for o in offsets {
                pts.push([lo[0] + o[0], lo[1] + o[1], lo[2] + o[2]]);
                pts.push([hi[0] + o[0], hi[1] + o[1], hi[2] + o[2]]);
            }
        }
        pts
    }
}
