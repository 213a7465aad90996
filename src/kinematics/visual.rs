//! What a robot looks like, kept apart from how it moves: the visual elements of its links
//! (URDF `<visual>`), each placed on the moving joint that carries it. Like Pinocchio's
//! `GeometryModel` beside its `Model`, a [`Visuals`] refers to a [`super::Model`]'s joints by
//! index and never changes the kinematics; a model loads and moves the same with or without it.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

/// A mesh file format the 3D view draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshFormat {
    /// STL, binary or ASCII.
    Stl,
    /// Wavefront OBJ (text; materials from `.mtl` files are not read).
    Obj,
    /// COLLADA (`.dae`, XML).
    Dae,
}

impl MeshFormat {
    /// The format a file's extension names (case-insensitive), if it is one the view draws.
    pub fn of_path(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "stl" => Some(MeshFormat::Stl),
            "obj" => Some(MeshFormat::Obj),
            "dae" => Some(MeshFormat::Dae),
            _ => None,
        }
    }
}

/// The shape of one visual element, in its own frame (m).
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// A mesh file, scaled per axis.
    Mesh {
        /// The file, resolved (`package://` and relative paths made into a path).
        file: PathBuf,
        /// The filename as the URDF writes it.
        uri: String,
        /// Its format, from the extension.
        format: MeshFormat,
        /// Scale along x, y, z (nonzero; negative mirrors).
        scale: [f64; 3],
    },
    /// A box centred on the origin.
    Box {
        /// Edge lengths along x, y, z.
        size: [f64; 3],
    },
    /// A cylinder along z, centred on the origin.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length along z.
        length: f64,
    },
    /// A capsule along z (the cylinder part `length` long), centred on the origin.
    Capsule {
        /// Radius.
        radius: f64,
        /// Length of the cylinder part along z.
        length: f64,
    },
    /// A sphere centred on the origin.
    Sphere {
        /// Radius.
        radius: f64,
    },
}

/// One visual element of a link, on the moving joint (or the base) that carries the link.
#[derive(Debug, Clone, PartialEq)]
pub struct Visual {
    /// The URDF link it belongs to.
    pub link: String,
    /// The moving joint carrying it (index into [`super::Model::joints`]); `None`: the base.
    pub parent: Option<usize>,
    /// Its pose in that joint's moving frame: the fixed joints folded away between the joint and
    /// the link, then the visual's own `<origin>`.
    pub origin: Isometry3<f64>,
    /// Its shape.
    pub geometry: Geometry,
    /// Colour, red, green, blue and alpha in [0, 1], where the URDF gives one.
    pub rgba: Option<[f64; 4]>,
}

/// A visual element that cannot be drawn, and why. The links on its joint are drawn as capsules.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedVisual {
    /// The URDF link it belongs to.
    pub link: String,
    /// The moving joint carrying it; `None`: the base.
    pub parent: Option<usize>,
    /// What it is (the mesh's filename as the URDF writes it).
    pub what: String,
    /// Why it is not drawn, naming the path looked at.
    pub reason: String,
}

/// The visual model of a robot: its links' visual elements on the [`super::Model`]'s joints.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Visuals {
    /// The elements that can be drawn, in the URDF's order.
    pub elements: Vec<Visual>,
    /// The elements that cannot, with the reason.
    pub skipped: Vec<SkippedVisual>,
}

impl Visuals {
    /// Whether there is nothing to draw and nothing skipped (a URDF without `<visual>`).
    pub fn is_empty(&self) -> bool {
        self.elements.is_empty() && self.skipped.is_empty()
    }
}

/// Where a URDF mesh filename points, for a URDF in folder `dir`: `package://NAME/rest` in the
/// nearest folder named NAME at or above `dir` (or beside one of those folders), else `dir`
/// itself as the package; `file://` and plain paths relative to `dir`. The error says why not.
pub fn resolve_mesh(uri: &str, dir: &Path) -> Result<PathBuf, String> {
    if let Some(rest) = uri.strip_prefix("package://") {
        let (name, rest) = rest.split_once('/').unwrap_or((rest, ""));
        if name.is_empty() || rest.is_empty() {
            return Err(format!(
                "'{uri}' is not package://NAME/PATH (no package name or no path)"
            ));
        }
        for a in dir.ancestors() {
            if a.file_name().is_some_and(|n| n == name) {
                return Ok(a.join(rest));
            }
            let beside = a.join(name);
            if beside.is_dir() {
                return Ok(beside.join(rest));
            }
        }
        let here = dir.join(rest);
        if here.is_file() {
            return Ok(here);
        }
        return Err(format!(
            "package '{name}' not found: no folder named '{name}' at or above {}, and no {}",
            dir.display(),
            here.display()
        ));
    }
    let path = uri.strip_prefix("file://").unwrap_or(uri);
    if let Some((scheme, _)) = path.split_once("://") {
        return Err(format!(
            "'{scheme}://' is not a file (package:// and file:// paths are)"
        ));
    }
    if path.is_empty() {
        return Err("the filename is empty".into());
    }
    Ok(dir.join(path))
}
