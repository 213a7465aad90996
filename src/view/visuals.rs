//! A robot drawn by its links' visual elements (URDF `<visual>`: meshes and primitives) instead
//! of capsules. Each distinct mesh file is embedded once, base64, and parsed in the page by
//! three.js's STL, OBJ and COLLADA loaders.

use std::collections::HashMap;
use std::path::PathBuf;

use serde::Serialize;

use super::{Pose, RobotId, View, pose_of};
use crate::error::{Error, Result};
use crate::kinematics::visual::{Geometry, MeshFile, MeshFormat, SkippedVisual, Visual, Visuals};

/// The most mesh data one page embeds (bytes of the files, before base64's third more). A mesh
/// that would pass it is not embedded: its links are drawn as capsules and the notes say so.
pub const MESH_BYTES_LIMIT: u64 = 32 << 20;

/// A mesh file embedded in the page.
#[derive(Debug, Clone, Serialize)]
pub struct MeshAsset {
    /// The file's name (for the page's messages).
    pub file: String,
    /// Its format.
    pub format: MeshFormat,
    /// Its size (bytes).
    pub bytes: u64,
    /// Its content, base64.
    pub base64: String,
}

/// The shape of a drawn visual element (m), in its own frame.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GeometryView {
    /// An embedded mesh, scaled per axis.
    Mesh {
        /// Index into [`View::meshes`].
        mesh: usize,
        /// Scale along x, y, z.
        scale: [f64; 3],
    },
    /// A box, cylinder, capsule or sphere as the visual gives it (never a [`Geometry::Mesh`]).
    #[serde(untagged)]
    Primitive(Geometry),
}

/// A visual element of a drawn robot.
#[derive(Debug, Clone, Serialize)]
pub struct VisualView {
    /// The link it belongs to.
    pub link: String,
    /// The joint carrying it (index into the robot's joints); `None`: the base.
    pub parent: Option<usize>,
    /// Its pose in that joint's moving frame.
    pub origin: Pose,
    /// Its shape.
    pub geometry: GeometryView,
    /// Red, green, blue, alpha in [0, 1] where the URDF gives a colour (else the robot's).
    pub rgba: Option<[f64; 4]>,
}

/// The most notes one robot's skipped visuals write (the rest are counted).
const MAX_SKIP_NOTES: usize = 6;

impl View {
    /// Draws `robot` by `visuals` (from [`crate::kinematics::urdf::load_file_with_visuals`] for
    /// the model the robot was added from): the links on a joint whose visuals could all be drawn
    /// are drawn by them, not as capsules. A mesh that is unreadable, no longer a regular file,
    /// not of its format or over [`MESH_BYTES_LIMIT`] is skipped and its joint's links stay capsules; the notes
    /// name each skipped mesh and why. Out-of-range joints or non-finite values are an error.
    pub fn add_robot_visuals(&mut self, robot: RobotId, visuals: &Visuals) -> Result<()> {
        let r = self.robot_mut(robot)?;
        let (name, n) = (r.name.clone(), r.joints.len());
        let mut skipped: Vec<SkippedVisual> = visuals.skipped.clone();
        let mut drawn: Vec<VisualView> = Vec::new();
        let mut meshes = Embedded {
            known: HashMap::new(),
            used: self.meshes.iter().map(|m| m.bytes).sum(),
        };
        for (i, v) in visuals.elements.iter().enumerate() {
            let what = format!("view: {name}: visual {i} (link '{}')", v.link);
            let origin = checked_origin(v, &what, n)?;
            let geometry = match geometry_view(&v.geometry, &mut meshes, &mut self.meshes) {
                Ok(g) => g,
                Err((uri, reason)) => {
                    skipped.push(SkippedVisual {
                        link: v.link.clone(),
                        parent: v.parent,
                        what: uri,
                        reason,
                    });
                    continue;
                }
            };
            drawn.push(VisualView {
                link: v.link.clone(),
                parent: v.parent,
                origin,
                geometry,
                rgba: v.rgba,
            });
        }
        if let Some(s) = skipped.iter().find(|s| s.parent.is_some_and(|p| p >= n)) {
            return Err(Error::Invalid(format!(
                "view: {name}: skipped visual of link '{}' on joint {}, but the robot has {n} joints",
                s.link,
                s.parent.unwrap_or(0)
            )));
        }
        // Joints (and the base) all of whose visuals are drawn: their links are not capsules.
        let mut by_visuals: Vec<Option<usize>> = Vec::new();
        for v in &drawn {
            if !by_visuals.contains(&v.parent) && !skipped.iter().any(|s| s.parent == v.parent) {
                by_visuals.push(v.parent);
            }
        }
        by_visuals.sort();
        for s in skipped.iter().take(MAX_SKIP_NOTES) {
            self.note(format!(
                "{name}: mesh {} of link '{}' not drawn ({}); its links are capsules",
                s.what, s.link, s.reason
            ));
        }
        if skipped.len() > MAX_SKIP_NOTES {
            self.note(format!(
                "{name}: {} more meshes not drawn",
                skipped.len() - MAX_SKIP_NOTES
            ));
        }
        let r = self.robot_mut(robot)?;
        r.visuals = drawn;
        r.drawn_by_visuals = by_visuals;
        Ok(())
    }
}

/// The meshes embedded so far, by canonical path: the mesh's index, or why it cannot be.
struct Embedded {
    known: HashMap<PathBuf, std::result::Result<usize, String>>,
    /// Bytes embedded in all.
    used: u64,
}

impl Embedded {
    /// The index in `meshes` of `file`, embedded on first use within what
    /// [`MESH_BYTES_LIMIT`] leaves; or why it cannot be drawn.
    fn index(
        &mut self,
        meshes: &mut Vec<MeshAsset>,
        file: &MeshFile,
        format: MeshFormat,
    ) -> std::result::Result<usize, String> {
        let key = file.path().to_path_buf();
        if let Some(g) = self.known.get(&key) {
            return g.clone();
        }
        let g = embed(file, format, MESH_BYTES_LIMIT.saturating_sub(self.used)).map(|m| {
            self.used += m.bytes;
            meshes.push(m);
            meshes.len() - 1
        });
        self.known.insert(key, g.clone());
        g
    }
}

/// A visual's origin as the page draws it, after checking its joint is one of the robot's `n`,
/// its origin finite, its colour in [0, 1] and its geometry drawable.
fn checked_origin(v: &Visual, what: &str, n: usize) -> Result<Pose> {
    if let Some(p) = v.parent.filter(|&p| p >= n) {
        return Err(Error::Invalid(format!(
            "{what}: joint {p}, but the robot has {n} joints"
        )));
    }
    let origin = pose_of(&v.origin);
    let finite = |x: &[f64]| x.iter().all(|x| x.is_finite());
    if !finite(&origin) {
        return Err(Error::Invalid(format!("{what}: its origin is not finite")));
    }
    if let Some(c) = v
        .rgba
        .filter(|c| !c.iter().all(|x| (0.0..=1.0).contains(x)))
    {
        return Err(Error::Invalid(format!(
            "{what}: colour {c:?} is not in [0, 1]"
        )));
    }
    check_geometry(&v.geometry).map_err(|m| Error::Invalid(format!("{what}: {m}")))?;
    Ok(origin)
}

/// The page's shape of a geometry, a mesh embedded on first use; a mesh that cannot be is
/// `Err((its filename, why))`.
fn geometry_view(
    g: &Geometry,
    embedded: &mut Embedded,
    meshes: &mut Vec<MeshAsset>,
) -> std::result::Result<GeometryView, (String, String)> {
    Ok(match g {
        Geometry::Mesh {
            file,
            uri,
            format,
            scale,
        } => GeometryView::Mesh {
            mesh: embedded
                .index(meshes, file, *format)
                .map_err(|reason| (uri.clone(), reason))?,
            scale: *scale,
        },
        primitive => GeometryView::Primitive(primitive.clone()),
    })
}

/// Sizes and radii finite and above zero, scales finite and not zero (the URDF loader checks the
/// same; a `Visuals` may also be built by hand).
fn check_geometry(g: &Geometry) -> std::result::Result<(), String> {
    let positive = |what: &str, v: &[f64]| {
        if v.iter().all(|x| x.is_finite() && *x > 0.0) {
            Ok(())
        } else {
            Err(format!("{what} {v:?} is not finite and above zero"))
        }
    };
    match g {
        Geometry::Box { size } => positive("box size", size),
        Geometry::Cylinder { radius, length } | Geometry::Capsule { radius, length } => {
            positive("radius and length", &[*radius, *length])
        }
        Geometry::Sphere { radius } => positive("sphere radius", &[*radius]),
        Geometry::Mesh { scale, .. } => {
            if scale.iter().all(|x| x.is_finite() && *x != 0.0) {
                Ok(())
            } else {
                Err(format!("mesh scale {scale:?} is not finite and nonzero"))
            }
        }
    }
}

/// Reads a mesh of at most `budget` bytes (its size checked before reading) and checks that it
/// is of its format, as far as telling a wrong file from a right one takes.
fn embed(
    file: &MeshFile,
    format: MeshFormat,
    budget: u64,
) -> std::result::Result<MeshAsset, String> {
    let path = file.path();
    let at = path.display();
    let open = file.open()?;
    if open.len > budget {
        return Err(format!(
            "{at}: {} bytes, over what the page has left of its {} MiB for meshes ({budget} \
             bytes)",
            open.len,
            MESH_BYTES_LIMIT >> 20
        ));
    }
    let bytes = open.read(budget)?;
    sniff(&bytes, format).map_err(|m| format!("{at}: {m}"))?;
    Ok(MeshAsset {
        file: path
            .file_name()
            .map_or_else(|| at.to_string(), |n| n.to_string_lossy().into_owned()),
        format,
        bytes: bytes.len() as u64,
        base64: base64(&bytes),
    })
}

/// Whether `bytes` look like a file of `format`: a binary STL's size matches its triangle count
/// (or an ASCII one starts `solid`), OBJ is UTF-8 text, DAE is a COLLADA document.
fn sniff(bytes: &[u8], format: MeshFormat) -> std::result::Result<(), String> {
    let text = || std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"));
    match format {
        MeshFormat::Stl => {
            if bytes.len() >= 84 {
                let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
                if 84 + 50 * n == bytes.len() as u64 {
                    return Ok(());
                }
            }
            let start = bytes.iter().position(|b| !b.is_ascii_whitespace());
            if start.is_some_and(|s| bytes[s..].starts_with(b"solid")) && text().is_ok() {
                return Ok(());
            }
            Err(format!(
                "not an STL file: {} bytes, neither binary (84 + 50 per triangle) nor ASCII \
                 (starting 'solid')",
                bytes.len()
            ))
        }
        MeshFormat::Obj => text().map(|_| ()),
        MeshFormat::Dae => {
            if text()?.contains("<COLLADA") {
                Ok(())
            } else {
                Err("not a COLLADA document (no <COLLADA> element)".into())
            }
        }
    }
}

/// Standard base64 with padding (RFC 4648).
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
