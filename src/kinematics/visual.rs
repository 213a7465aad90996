//! What a robot looks like, kept apart from how it moves: the visual elements of its links
//! (URDF `<visual>`), each placed on the moving joint that carries it. Like Pinocchio's
//! `GeometryModel` beside its `Model`, a [`Visuals`] refers to a [`super::Model`]'s joints by
//! index and never changes the kinematics; a model loads and moves the same with or without it.

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::error::{Error, Result};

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

/// The shape of one visual element, in its own frame (m). A primitive serializes as the 3D
/// view draws it (`kind` and its sizes); a mesh does not serialize, the view embeds its file.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Geometry {
    /// A mesh file, scaled per axis.
    #[serde(skip)]
    Mesh {
        /// The file, resolved and checked by [`MeshRoots::resolve`].
        file: MeshFile,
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

/// The folders a robot's meshes may be read from, and the folder relative mesh paths start
/// from. [`MeshRoots::resolve`] is the one way from a URDF mesh filename to a file to read: a
/// mesh is read only when it is a regular file whose canonical path (symbolic links followed)
/// lies under one of the roots, so a URDF cannot reach the rest of the file system with `..`,
/// an absolute path, `file://`, `package://NAME/../..` or a symbolic link.
///
/// The roots:
/// - the package that holds the URDF: the nearest folder at or above the URDF's folder with a
///   `package.xml`; without one, the URDF's folder, or its parent when the folder is named
///   `urdf` (the common `urdf/` beside `meshes/` layout). A URDF reached through a symbolic link
///   gets the package of the file it names as well;
/// - [`MeshRoots::with_ros_env`]: each `ROS_PACKAGE_PATH` entry and each `AMENT_PREFIX_PATH`
///   entry's `share` folder;
/// - [`MeshRoots::with_root`]: any folder the caller names (`--mesh-root`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MeshRoots {
    /// Where relative mesh paths start (the URDF's folder), canonical.
    dir: PathBuf,
    /// The package that holds the URDF, canonical: `package://` names it when nothing else does.
    package: PathBuf,
    /// Every root, canonical, the URDF's package first.
    roots: Vec<PathBuf>,
}

impl MeshRoots {
    /// The roots of a URDF file: the package that holds it (see [`MeshRoots`]). Relative mesh
    /// paths start from its folder. The error names the file when its folder cannot be found.
    pub fn of_urdf(urdf: &Path) -> Result<MeshRoots> {
        let parent = urdf.parent().filter(|p| !p.as_os_str().is_empty());
        let mut r = MeshRoots::of_folder(parent.unwrap_or(Path::new(".")))?;
        // A linked URDF (a symlink install) keeps its meshes beside the file it names.
        if let Some(real) = std::fs::canonicalize(urdf)
            .ok()
            .and_then(|f| f.parent().map(Path::to_path_buf))
        {
            r.add(package_of(&real));
        }
        Ok(r)
    }

    /// The roots of a URDF whose relative mesh paths start from folder `dir`: the package that
    /// holds `dir`.
    pub fn of_folder(dir: &Path) -> Result<MeshRoots> {
        let dir = std::fs::canonicalize(dir).map_err(|e| Error::io(dir, e))?;
        let package = package_of(&dir);
        Ok(MeshRoots {
            roots: vec![package.clone()],
            package,
            dir,
        })
    }

    /// Adds `root`, a folder meshes may be read from (and whose subfolders `package://` names).
    /// The error names it when it is not a folder.
    pub fn with_root(mut self, root: &Path) -> Result<MeshRoots> {
        let c = std::fs::canonicalize(root).map_err(|e| Error::io(root, e))?;
        if !c.is_dir() {
            return Err(Error::Invalid(format!(
                "mesh root {}: not a folder",
                root.display()
            )));
        }
        self.add(c);
        Ok(self)
    }

    /// [`MeshRoots::with_root`] for each of `roots`.
    pub fn with_roots(self, roots: &[PathBuf]) -> Result<MeshRoots> {
        roots.iter().try_fold(self, |r, root| r.with_root(root))
    }

    /// Adds the ROS package folders this process's environment names:
    /// [`MeshRoots::with_ros_paths`] of `ROS_PACKAGE_PATH` and `AMENT_PREFIX_PATH`.
    pub fn with_ros_env(self) -> MeshRoots {
        let ros = std::env::var_os("ROS_PACKAGE_PATH");
        let ament = std::env::var_os("AMENT_PREFIX_PATH");
        self.with_ros_paths(ros.as_deref(), ament.as_deref())
    }

    /// Adds each entry of `ros_package_path` (`:`-separated folders holding packages) and the
    /// `share` folder of each entry of `ament_prefix_path` (install prefixes, packages in
    /// `share/NAME`). Entries that are not folders are left out, as ROS leaves them.
    pub fn with_ros_paths(
        mut self,
        ros_package_path: Option<&OsStr>,
        ament_prefix_path: Option<&OsStr>,
    ) -> MeshRoots {
        let split = |v: Option<&OsStr>| -> Vec<PathBuf> {
            v.map(|v| std::env::split_paths(v).collect())
                .unwrap_or_default()
        };
        let folders = split(ros_package_path).into_iter().chain(
            split(ament_prefix_path)
                .into_iter()
                .map(|p| p.join("share")),
        );
        for f in folders.filter(|f| !f.as_os_str().is_empty()) {
            if let Ok(c) = std::fs::canonicalize(&f)
                && c.is_dir()
            {
                self.add(c);
            }
        }
        self
    }

    /// The roots, canonical, the URDF's package first.
    pub fn roots(&self) -> &[PathBuf] {
        &self.roots
    }

    /// The folder relative mesh paths start from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn add(&mut self, root: PathBuf) {
        if !self.roots.contains(&root) {
            self.roots.push(root);
        }
    }

    /// The file a URDF mesh filename names, checked, and its format; the error says why not,
    /// naming the path looked at. `package://NAME/PATH` is PATH in package NAME: the nearest
    /// folder named NAME at or above the URDF's folder, else a root named NAME or a folder NAME
    /// directly in a root, else the URDF's own package. `file://PATH` and plain paths are
    /// relative to the URDF's folder unless absolute. The file must be a regular file (not a
    /// folder, device or FIFO, which are never opened) whose canonical path lies under a root.
    pub fn resolve(&self, uri: &str) -> std::result::Result<(MeshFile, MeshFormat), String> {
        let path = self.locate(uri)?;
        let at = path.display();
        let format = MeshFormat::of_path(&path)
            .ok_or_else(|| format!("{at}: not a format the view draws (STL, OBJ, DAE)"))?;
        let real = std::fs::canonicalize(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => format!("{at}: no such file"),
            _ => format!("{at}: {e}"),
        })?;
        if !self.roots.iter().any(|r| real.starts_with(r)) {
            let named = if real == path {
                String::new()
            } else {
                format!(" (which is {})", real.display())
            };
            return Err(format!(
                "{at}{named} lies outside the robot's mesh roots ({}): not read",
                self.shown_roots()
            ));
        }
        let meta = std::fs::symlink_metadata(&real).map_err(|e| format!("{at}: {e}"))?;
        if let Some(kind) = crate::io::not_a_file(meta.file_type()) {
            return Err(format!("{at} is {kind}, not a mesh file: not read"));
        }
        use std::os::unix::fs::MetadataExt;
        Ok((
            MeshFile {
                path: real,
                id: (meta.dev(), meta.ino()),
            },
            format,
        ))
    }

    /// Where `uri` points, before any check.
    fn locate(&self, uri: &str) -> std::result::Result<PathBuf, String> {
        if let Some(rest) = uri.strip_prefix("package://") {
            // xacro output sometimes writes `package:///NAME/PATH`: the same package.
            let rest = rest.trim_start_matches('/');
            let (name, rest) = rest.split_once('/').unwrap_or((rest, ""));
            if name.is_empty() || rest.is_empty() {
                return Err(format!(
                    "'{uri}' is not package://NAME/PATH (no package name or no path)"
                ));
            }
            let above = self
                .dir
                .ancestors()
                .find(|a| a.file_name() == Some(OsStr::new(name)));
            let in_root = || {
                self.roots.iter().find_map(|r| {
                    if r.file_name() == Some(OsStr::new(name)) {
                        Some(r.clone())
                    } else {
                        Some(r.join(name)).filter(|p| p.is_dir())
                    }
                })
            };
            if let Some(p) = above.map(Path::to_path_buf).or_else(in_root) {
                return Ok(p.join(rest));
            }
            let here = self.package.join(rest);
            if here.exists() {
                return Ok(here);
            }
            return Err(format!(
                "package '{name}' not found: no folder named '{name}' at or above {} or in the \
                 mesh roots ({}), and no {} (ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and \
                 --mesh-root name where packages are)",
                self.dir.display(),
                self.shown_roots(),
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
        Ok(self.dir.join(path))
    }

    fn shown_roots(&self) -> String {
        let all: Vec<String> = self.roots.iter().map(|r| r.display().to_string()).collect();
        all.join(", ")
    }
}

/// The package that holds folder `dir` (canonical): the nearest folder up with a `package.xml`,
/// else `dir`, or its parent when `dir` is named `urdf`.
fn package_of(dir: &Path) -> PathBuf {
    if let Some(p) = dir.ancestors().find(|a| a.join("package.xml").is_file()) {
        return p.to_path_buf();
    }
    match dir.parent() {
        Some(up) if dir.file_name() == Some(OsStr::new("urdf")) => up.to_path_buf(),
        _ => dir.to_path_buf(),
    }
}

/// A mesh file [`MeshRoots::resolve`] accepted: a regular file under a mesh root, by its
/// canonical path. Only `resolve` makes one, so a mesh read is always a checked one.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct MeshFile {
    path: PathBuf,
    /// Its device and inode when resolved: what is opened later must be the same file.
    id: (u64, u64),
}

impl MeshFile {
    /// Its canonical path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Opens it for reading ([`crate::io::open_regular`]): a FIFO or device swapped in since it
    /// was resolved is refused, not waited on, and so is any other file put in its place (a
    /// link to outside the roots).
    pub fn open(&self) -> std::result::Result<OpenMesh, String> {
        use std::os::unix::fs::MetadataExt;
        let (file, meta) =
            crate::io::open_regular(&self.path, "mesh file").map_err(|e| e.to_string())?;
        if (meta.dev(), meta.ino()) != self.id {
            return Err(format!(
                "{} was replaced since it was resolved: not read",
                self.path.display()
            ));
        }
        Ok(OpenMesh {
            file,
            len: meta.len(),
            path: self.path.clone(),
        })
    }
}

/// An opened [`MeshFile`], its size known before it is read.
#[derive(Debug)]
pub struct OpenMesh {
    file: std::fs::File,
    path: PathBuf,
    /// Its size when opened (bytes).
    pub len: u64,
}

impl OpenMesh {
    /// Its bytes, at most `limit` of them (a file grown past it since it was opened is refused).
    pub fn read(self, limit: u64) -> std::result::Result<Vec<u8>, String> {
        let mut bytes = Vec::with_capacity(self.len.min(limit) as usize);
        self.file
            .take(limit.saturating_add(1))
            .read_to_end(&mut bytes)
            .map_err(|e| format!("{}: {e}", self.path.display()))?;
        if bytes.len() as u64 > limit {
            return Err(format!(
                "{}: more than {limit} bytes, the most it may hold here",
                self.path.display()
            ));
        }
        Ok(bytes)
    }
}
