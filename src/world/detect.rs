//! Finding coloured spherical markers in a camera frame: each marker's pixels are those of its
//! colour, its image position the subpixel centroid of them, and its centre the point on the
//! centroid's ray one radius behind the surface those pixels' depths show (their median). A
//! marker whose blob is smaller than a whole sphere would make at its depth, or not round
//! (partly hidden behind something; off the optical axis a whole sphere's image is an
//! ellipse, and is taken as round), or that touches the image's border (out of view), gives
//! no position. Only a blob that nothing nearer borders is let off the edge pixels' loss of
//! roundness.
//!
//! Camera frame: x right, y up, looking along −z (MuJoCo's and OpenGL's convention); pixel
//! (u, v) counts from the top-left corner, its centre at (u + ½, v + ½).

use crate::observe::feasible::Pinhole;

/// The marker colours, in order: a world gives its `k`-th marker the `k`-th. Each channel is
/// full or off, so a grey body, floor or shadow is never taken for a marker.
pub const PALETTE: [[u8; 3]; 6] = [
    [255, 0, 0],
    [0, 255, 0],
    [0, 0, 255],
    [255, 255, 0],
    [255, 0, 255],
    [0, 255, 255],
];

/// Whether a pixel has a marker colour's full channels high and its off channels low.
fn matches(pixel: &[u8], colour: [u8; 3]) -> bool {
    pixel
        .iter()
        .zip(colour)
        .all(|(&p, c)| if c > 127 { p >= 150 } else { p <= 90 })
}

/// Whether something nearer than `front` (m along the view: the sphere's nearest point) borders
/// the blob: its edge there may be an occluder's, not the sphere's outline. `blob` is sorted.
fn occluded(blob: &[usize], w: usize, depth: &[f32], front: f64) -> bool {
    let outside = |i: usize| blob.binary_search(&i).is_err();
    blob.iter().any(|&i| {
        [i - 1, i + 1, i - w, i + w]
            .into_iter()
            .any(|j| outside(j) && (depth[j] as f64) < front)
    })
}

/// How round the blob is: the smaller over the larger eigenvalue of its pixels' covariance
/// (1 for a disc; a disc with a part hidden behind an edge is longer one way than the other).
fn roundness(blob: &[usize], w: usize, uv: [f64; 2]) -> f64 {
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for &i in blob {
        let du = (i % w) as f64 + 0.5 - uv[0];
        let dv = (i / w) as f64 + 0.5 - uv[1];
        suu += du * du;
        svv += dv * dv;
        suv += du * dv;
    }
    let n = blob.len() as f64;
    let (a, b, c) = (suu / n, svv / n, suv / n);
    let mid = 0.5 * (a + b);
    let half = (0.25 * (a - b) * (a - b) + c * c).sqrt();
    if mid + half <= 0.0 {
        return 0.0;
    }
    (mid - half) / (mid + half)
}

/// Where a sphere of radius `r` centred at `c` (camera frame) images its centroid (pixels):
/// off the optical axis its image is an ellipse whose centre lies outward of the centre's
/// projection, at ½(tan(θ + α) + tan(θ − α)) focal lengths from the principal point (θ the
/// centre's angle off the axis, α the sphere's angular radius).
fn image_centre(camera: &Pinhole, c: &nalgebra::Vector3<f64>, r: f64) -> [f64; 2] {
    let (f, cu, cv) = (
        camera.focal(),
        0.5 * camera.width as f64,
        0.5 * camera.height as f64,
    );
    let across = c.x.hypot(c.y);
    let (theta, alpha) = (across.atan2(-c.z), (r / c.norm()).min(1.0).asin());
    if across < 1e-12 {
        return [cu, cv];
    }
    let m = 0.5 * f * ((theta + alpha).tan() + (theta - alpha).tan());
    [cu + m * c.x / across, cv - m * c.y / across]
}

/// The centre of the sphere of radius `r` that the blob fits best, by Gauss–Newton from
/// `start`: its centroid `uv`, with a 1σ error of `params.centroid_sigma_px`, and each seen
/// pixel's depth, `(u, s)` its ray's unit direction and how far along it the depth image puts
/// the surface, with a 1σ error of `params.depth_sigma` times the depth's square. A depth error
/// moves the surface along its ray, so the depths are fitted along the rays; rays that graze
/// the sphere (a depth error there says little about the centre) or miss it, and depths more
/// than a fifth of the radius and 4σ off (another surface at an edge pixel), are left out.
/// Also the centre's covariance the stated errors give it, (JᵀJ)⁻¹ at the last step (m²).
fn fit_sphere(
    camera: &Pinhole,
    uv: [f64; 2],
    rays: &[(nalgebra::Vector3<f64>, f64)],
    params: &DetectParams,
    start: nalgebra::Vector3<f64>,
) -> (nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>) {
    let r = params.radius;
    let mut c = start;
    let mut covariance = nalgebra::Matrix3::identity() * r * r;
    for _ in 0..10 {
        let (mut jtj, mut jtr) = (
            nalgebra::Matrix3::<f64>::zeros(),
            nalgebra::Vector3::zeros(),
        );
        let sd = (params.depth_sigma * c.norm_squared()).max(1e-5);
        for (u, s) in rays {
            let b = u.dot(&c);
            let disc = b * b - c.norm_squared() + r * r;
            if disc <= 0.0 {
                continue;
            }
            let hit = b - disc.sqrt();
            let normal = (u * hit - c) / r;
            let facing = -normal.dot(u);
            let res = s - hit;
            if facing < 0.25 || res.abs() > 0.2 * r + 4.0 * sd {
                continue;
            }
            // d(hit)/dc = n / (n·u): the surface moves with the centre along its normal.
            let g = normal / (-facing * sd);
            jtj += g * g.transpose();
            jtr += g * (res / sd);
        }
        let seen = image_centre(camera, &c, r);
        let h = 1e-6;
        let mut g = [nalgebra::Vector3::zeros(); 2];
        for a in 0..3 {
            let mut e = nalgebra::Vector3::zeros();
            e[a] = h;
            let (p, m) = (
                image_centre(camera, &(c + e), r),
                image_centre(camera, &(c - e), r),
            );
            for (gi, (pi, mi)) in g.iter_mut().zip(p.iter().zip(&m)) {
                gi[a] = (pi - mi) / (2.0 * h * params.centroid_sigma_px);
            }
        }
        for (gi, (o, m)) in g.iter().zip(uv.iter().zip(&seen)) {
            jtj += gi * gi.transpose();
            jtr += gi * ((o - m) / params.centroid_sigma_px);
        }
        let Some(inverse) = jtj.try_inverse() else {
            return (c, covariance);
        };
        covariance = inverse;
        let step = inverse * jtr;
        c += step;
        if step.norm() < 1e-9 * r {
            break;
        }
    }
    (c, covariance)
}

/// The detector's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectParams {
    /// The markers' radius (m).
    pub radius: f64,
    /// Smallest share of the whole sphere's image area a blob must cover to be trusted.
    pub min_area_share: f64,
    /// Smallest roundness (the ratio of its spreads across and along) a trusted blob has; less
    /// half a pixel over the blob's radius in pixels where nothing nearer borders the blob (a
    /// small disc's edge pixels alone make it look that much less round).
    pub min_roundness: f64,
    /// The depth image's 1σ error at 1 m (m), growing as the depth's square: what the camera's
    /// data sheet states. Below 0.01 mm it counts as 0.01 mm.
    pub depth_sigma: f64,
    /// The blob centroid's 1σ error (pixels): a disc cut to whole pixels puts its centroid off
    /// by about this much.
    pub centroid_sigma_px: f64,
}

impl Default for DetectParams {
    fn default() -> DetectParams {
        DetectParams {
            radius: 0.02,
            min_area_share: 0.85,
            min_roundness: 0.85,
            depth_sigma: 0.0,
            centroid_sigma_px: 0.15,
        }
    }
}

/// One marker found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// The blob's centroid (pixels).
    pub uv: [f64; 2],
    /// The marker's centre (m, camera frame).
    pub point: [f64; 3],
    /// Pixels of the blob.
    pub pixels: usize,
    /// The centre's covariance (m², camera frame, row-major) that the stated depth and
    /// centroid errors give it: larger along the ray than across it, and for far markers.
    pub covariance: [f64; 9],
}

/// Find marker `k` ([`PALETTE`]`[k]`) in a frame: `rgb` (3 bytes a pixel) and `depth` (m along
/// the view, one a pixel), both row-major from the top-left. `None` when it is not seen whole.
pub fn find(
    camera: &Pinhole,
    rgb: &[u8],
    depth: &[f32],
    k: usize,
    params: &DetectParams,
) -> Option<Detection> {
    let (w, h) = (camera.width, camera.height);
    let colour = *PALETTE.get(k)?;
    if rgb.len() != 3 * w * h || depth.len() != w * h {
        return None;
    }
    let (mut su, mut sv) = (0.0, 0.0);
    let mut blob = Vec::new();
    let mut border = false;
    for v in 0..h {
        let row = &rgb[3 * v * w..3 * (v + 1) * w];
        for u in 0..w {
            if !matches(&row[3 * u..3 * u + 3], colour) {
                continue;
            }
            su += u as f64 + 0.5;
            sv += v as f64 + 0.5;
            blob.push(v * w + u);
            border |= u == 0 || v == 0 || u + 1 == w || v + 1 == h;
        }
    }
    let n = blob.len();
    if n == 0 || border {
        return None;
    }
    let uv = [su / n as f64, sv / n as f64];
    // Each seen pixel is a point of the sphere's surface; the centre lies on the centroid's
    // ray, one radius behind it. The median over the pixels holds when part of the sphere
    // (its front even) is hidden, or an edge pixel carries another surface's depth.
    let ray = nalgebra::Vector3::from(camera.back_project(uv, 1.0)).normalize();
    let r = params.radius;
    let mut surface = Vec::with_capacity(n);
    let mut along: Vec<f64> = blob
        .iter()
        .filter_map(|&i| {
            let d = depth[i] as f64;
            if !(d.is_finite() && d > 0.0) {
                return None;
            }
            let px = [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5];
            let p = nalgebra::Vector3::from(camera.back_project(px, d));
            let b = p.dot(&ray);
            let disc = b * b - p.norm_squared() + r * r;
            surface.push((p / p.norm(), p.norm()));
            (disc >= 0.0).then(|| b + disc.sqrt())
        })
        .collect();
    if along.len() < n.div_ceil(2) {
        return None;
    }
    along.sort_by(f64::total_cmp);
    let t = along[along.len() / 2];
    let (centre, covariance) = fit_sphere(camera, uv, &surface, params, ray * t);
    let z = -centre.z;
    let r_px = camera.focal() * r / z;
    let whole = std::f64::consts::PI * r_px * r_px;
    // A small disc's edge pixels alone make it look less round, by about half a pixel over
    // its radius; a blob something nearer borders may be cut, and gets no such leeway.
    let round = if occluded(&blob, w, depth, z - r) {
        params.min_roundness
    } else {
        params.min_roundness - 0.5 / r_px.max(1.0)
    };
    // Off the optical axis a sphere images as an ellipse, its spreads' ratio
    // (cos²θ − sin²α) / cos²α at angle θ off the axis, α its angular radius,
    let (cos_theta, sin_alpha) = (-ray.z, (r / t).min(1.0));
    let perspective =
        ((cos_theta * cos_theta - sin_alpha * sin_alpha) / (1.0 - sin_alpha * sin_alpha)).max(0.0);
    // and its area grows as its spreads' ratio's square root falls.
    let whole = whole / perspective.sqrt().max(1e-3);
    if (n as f64) < params.min_area_share * whole || roundness(&blob, w, uv) < round * perspective {
        return None;
    }
    let mut cov = [0.0; 9];
    for a in 0..3 {
        for b in 0..3 {
            cov[3 * a + b] = 0.5 * (covariance[(a, b)] + covariance[(b, a)]);
        }
    }
    Some(Detection {
        uv,
        point: [centre.x, centre.y, centre.z],
        pixels: n,
        covariance: cov,
    })
}
