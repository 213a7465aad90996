//! `bodyschema view`: a recorded reach as one self-contained 3D page.

use std::path::PathBuf;

use anyhow::{Context, bail};
use bodyschema::body::RobotSource;
use bodyschema::io::trajectory::TrajectoryFile;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A trajectory file (.json) written by `reach --trajectory`.
    pub file: PathBuf,
    /// The page to write (default: the file's name with .html).
    #[arg(short, long, value_name = "FILE.html")]
    pub out: Option<PathBuf>,
    /// The robot, where the file does not name it (a built-in name).
    #[arg(long, value_name = "NAME", conflicts_with = "urdf")]
    pub robot: Option<String>,
    /// The robot from a URDF file, where the file does not name it (with --base and --tip).
    #[arg(long, value_name = "FILE", requires_all = ["base", "tip"])]
    pub urdf: Option<PathBuf>,
    /// URDF base link.
    #[arg(long, value_name = "LINK", requires = "urdf")]
    pub base: Option<String>,
    /// URDF tip link(s), comma-separated.
    #[arg(long, value_name = "LINK", value_delimiter = ',', requires = "urdf")]
    pub tip: Vec<String>,
    #[command(flatten)]
    pub meshes: super::robot::MeshArgs,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.file.extension().is_some_and(|e| e == "csv") {
        bail!(
            "{}: a CSV trajectory does not name its robot; write the reach with --trajectory FILE.json",
            a.file.display()
        );
    }
    let file = TrajectoryFile::read(&a.file)?;
    let source = match (&a.robot, &a.urdf) {
        (Some(name), _) => RobotSource::Builtin {
            builtin: name.clone(),
        },
        (None, Some(f)) => RobotSource::Urdf {
            urdf: f.display().to_string(),
            base: a.base.clone().unwrap_or_default(),
            tips: a.tip.clone(),
        },
        (None, None) => file.robot.clone().with_context(|| {
            format!(
                "{}: the file does not name its robot (written before 0.1's viewer); give --robot \
                 NAME or --urdf FILE --base LINK --tip LINK",
                a.file.display()
            )
        })?,
    };
    // The robot as a body's spec names it; a URDF's visual meshes beside it unless told not.
    let (model, visuals) = match &source {
        RobotSource::Urdf {
            urdf: f,
            base,
            tips,
        } if !a.meshes.no_meshes => {
            let tips: Vec<&str> = tips.iter().map(String::as_str).collect();
            let f = std::path::Path::new(f);
            let (m, v) = super::robot::urdf_visuals(f, base, &tips, &a.meshes.mesh_root)?;
            (std::sync::Arc::new(m), Some(v))
        }
        _ => (bodyschema::body::load_robot(&source)?, None),
    };
    let title = format!(
        "{}: {}",
        model.name,
        a.file
            .file_name()
            .map_or("reach".into(), |n| n.to_string_lossy().into_owned())
    );
    let mut view = bodyschema::view::reach::view(&model, &file, &title)
        .with_context(|| format!("{}", a.file.display()))?;
    if let Some(v) = visuals.filter(|v| !v.is_empty()) {
        view.add_robot_visuals(bodyschema::view::RobotId(0), &v)?;
    }
    let out = a.out.unwrap_or_else(|| a.file.with_extension("html"));
    view.write_html(&out)?;
    println!("view: {}", out.display());
    Ok(())
}
