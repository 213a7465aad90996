//! Which postures a look may be made from: every marker inside the camera's view, where the
//! schema so far puts it, and the body clear of itself, as its description's links lie.
//!
//! The links are the description's, as [`links`] lays them out.

use nalgebra::{Isometry3, Point3};

use crate::error::{Error, Result};
use crate::kinematics::clearance::{
    Link, P3, dist, lerp, links, links_clear, segment_segment_closest, segment_segment_distance,
};
use crate::kinematics::{Chain, ChainWorkspace};
use crate::schema::ChainSchema;

/// A pinhole camera's intrinsics. Camera frame: x right, y up, looking along −z (MuJoCo's and
/// OpenGL's convention); pixel (u, v) counts from the top-left corner, its centre at
/// (u + ½, v + ½).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Vertical field of view (rad).
    pub fovy: f64,
}

impl Pinhole {
    /// Focal length (pixels).
    pub fn focal(&self) -> f64 {
        0.5 * self.height as f64 / (0.5 * self.fovy).tan()
    }

    /// Where the camera-frame point `p` (m) projects (pixels), with its depth along the view
    /// (m); `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<([f64; 2], f64)> {
        let z = -p[2];
        if z <= 1e-9 {
            return None;
        }
        let f = self.focal();
        Some((
            [
                0.5 * self.width as f64 + f * p[0] / z,
                0.5 * self.height as f64 - f * p[1] / z,
            ],
            z,
        ))
    }

    /// The camera-frame point at depth `z` (m) seen at pixel position `uv`.
    pub fn back_project(&self, uv: [f64; 2], z: f64) -> [f64; 3] {
        let f = self.focal();
        [
            (uv[0] - 0.5 * self.width as f64) * z / f,
            -(uv[1] - 0.5 * self.height as f64) * z / f,
            -z,
        ]
    }
}

/// The camera's view as the robot is told it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The camera's pose in the base frame (x right, y up, looking along −z).
    pub camera: Isometry3<f64>,
    /// Its intrinsics.
    pub pinhole: Pinhole,
    /// How far inside the image's border a marker's centre must project (pixels): the
    /// marker's own image and the schema's error.
    pub margin_px: f64,
    /// Nearest depth a marker may be at (m).
    pub near: f64,
    /// The markers' radius (m): a marker is hidden where a link comes nearer its line of
    /// sight than the two radii.
    pub marker_radius: f64,
}

impl View {
    /// The view of a camera at `camera` (base frame) with intrinsics `pinhole`, of markers of
    /// radius `marker_radius` (m): a marker must project a twentieth of the smaller side in from
    /// the border (the detector refuses one touching it; this leaves room for its own image and
    /// the schema's error), and lie at least 5 cm in front.
    pub fn of_camera(camera: Isometry3<f64>, pinhole: Pinhole, marker_radius: f64) -> View {
        View {
            camera,
            pinhole,
            margin_px: 0.05 * pinhole.width.min(pinhole.height) as f64,
            near: 0.05,
            marker_radius,
        }
    }

    /// Whether the base-frame point `p` (m) projects at least `margin_px` inside the image, no
    /// nearer than `near`.
    pub fn sees(&self, p: &[f64]) -> bool {
        let c = self
            .camera
            .inverse_transform_point(&Point3::new(p[0], p[1], p[2]));
        match self.pinhole.project([c.x, c.y, c.z]) {
            Some(([u, v], z)) => {
                let (w, h, m) = (
                    self.pinhole.width as f64,
                    self.pinhole.height as f64,
                    self.margin_px,
                );
                z >= self.near && u >= m && u <= w - m && v >= m && v <= h - m
            }
            None => false,
        }
    }

    /// Whether the marker at `m` is hidden from the camera: a link of radius `r` (`links`), or
    /// another of the `markers`, comes nearer its line of sight than their radii together, at a
    /// point nearer the camera than the marker. A link is taken to stop short of a marker at
    /// its end, as a link's capsule does not run into a marker on it.
    pub fn hidden(&self, m: P3, markers: &[f64], links: &[Link], r: f64) -> bool {
        let t = self.camera.translation.vector;
        let eye = [t.x, t.y, t.z];
        let (depth, reach) = (dist(eye, m), r + self.marker_radius);
        // Where a link ending at a marker stops: clear of the marker and the link's cap.
        let cut = |from: P3, to: P3| -> Option<P3> {
            let len = dist(from, to);
            (len > reach).then(|| lerp(from, to, 1.0 - reach / len))
        };
        let by_link = links.iter().any(|l| {
            let (mut a, mut b) = (l.from, l.to);
            for _ in 0..2 {
                if dist(b, m) < reach {
                    match cut(a, b) {
                        Some(s) => b = s,
                        None => return false,
                    }
                }
                std::mem::swap(&mut a, &mut b);
            }
            let (d, _, on_link) = segment_segment_closest(eye, m, a, b);
            d < reach && dist(eye, on_link) < depth
        });
        // Two markers' images overlap where the sight line passes within two radii.
        let by_marker = markers.chunks_exact(3).any(|o| {
            let o = [o[0], o[1], o[2]];
            o != m
                && dist(eye, o) < depth
                && segment_segment_distance(eye, m, o, o) < 2.0 * self.marker_radius
        });
        by_link || by_marker
    }

    fn validate(&self) -> Result<()> {
        let p = &self.pinhole;
        let size_ok = p.width > 0 && p.height > 0 && p.width <= 100_000 && p.height <= 100_000;
        let fovy_ok = p.fovy.is_finite() && p.fovy > 0.0 && p.fovy < std::f64::consts::PI;
        let margin_ok = self.margin_px.is_finite()
            && self.margin_px >= 0.0
            && 2.0 * self.margin_px < p.width.min(p.height) as f64;
        let pose_ok = self.camera.to_homogeneous().iter().all(|v| v.is_finite());
        let radius_ok = self.marker_radius.is_finite() && (0.0..1.0).contains(&self.marker_radius);
        if !(size_ok && fovy_ok && margin_ok && pose_ok && radius_ok && self.near.is_finite()) {
            return Err(Error::Invalid(format!(
                "look check: camera view {}×{} px, fovy {} rad, margin {} px, near {} m, marker \
                 radius {} m: give a size of 1 to 100000 px, a field of view in (0, π), a margin \
                 under half the image, a radius in [0, 1) and a finite pose",
                p.width, p.height, p.fovy, self.margin_px, self.near, self.marker_radius
            )));
        }
        Ok(())
    }
}

/// What a posture must pass to be looked from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LookCheck {
    /// Every marker in this view, where the schema (or, before a fit, the description) puts it.
    pub view: Option<View>,
    /// The links' radius (m): non-adjacent links at least twice it apart.
    pub link_radius: Option<f64>,
}

impl LookCheck {
    /// Check the settings: a view [`View`] can use, a radius positive and under 1 m.
    pub fn validate(&self) -> Result<()> {
        if let Some(v) = &self.view {
            v.validate()?;
        }
        if let Some(r) = self.link_radius
            && !(r.is_finite() && r > 0.0 && r < 1.0)
        {
            return Err(Error::Invalid(format!(
                "look check: link radius {r} m is not in (0, 1)"
            )));
        }
        Ok(())
    }

    /// Whether a look may be made from `q`: `chain` is the description (its links), `markers`
    /// where the schema puts the markers at `q` (m, `3·points`). With a link radius, the links
    /// must be clear of one another and must not hide a marker from the camera.
    pub fn accepts(
        &self,
        chain: &Chain,
        ws: &mut ChainWorkspace,
        q: &[f64],
        markers: &[f64],
    ) -> bool {
        if let Some(v) = &self.view
            && !markers.chunks_exact(3).all(|p| v.sees(p))
        {
            return false;
        }
        let Some(r) = self.link_radius else {
            return true;
        };
        let mut points = vec![0.0; chain.n_outputs()];
        if chain.positions(ws, q, &mut points).is_err() {
            return false;
        }
        let links = links(chain, ws, &points, r);
        links_clear(&links, r)
            && self.view.as_ref().is_none_or(|v| {
                markers
                    .chunks_exact(3)
                    .all(|m| !v.hidden([m[0], m[1], m[2]], markers, &links, r))
            })
    }

    /// [`LookCheck::accepts`] with the markers where `schema` puts them, or the description
    /// where there is no schema yet.
    pub fn accepts_by(&self, chain: &Chain, schema: Option<&ChainSchema>, q: &[f64]) -> bool {
        let mut ws = chain.workspace();
        let mut x = vec![0.0; chain.n_outputs()];
        if self.view.is_some() {
            match schema {
                Some(s) => s.forward(&mut s.workspace(), q, &mut x),
                None => {
                    if chain.positions(&mut ws, q, &mut x).is_err() {
                        return false;
                    }
                }
            }
        }
        self.accepts(chain, &mut ws, q, &x)
    }
}
