//! Naming a robot on the command line: a built-in by name, or a URDF file with base and tip links.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, bail};
use bodyschema::body::{BodySpec, Knows, RobotSource};
use bodyschema::kinematics::{Chain, Model, builtin, urdf};

#[derive(clap::Args, Debug, Clone)]
pub struct RobotArgs {
    /// Built-in robot (see `bodyschema robots`), e.g. icub, icub-v2, staubli-tx90l.
    pub robot: Option<String>,
    /// Load the robot from a URDF file instead (with --base and --tip).
    #[arg(long, value_name = "FILE", conflicts_with = "robot")]
    pub urdf: Option<PathBuf>,
    /// URDF base link: the root frame of the chain.
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// URDF tip link(s), comma-separated: the effector points.
    #[arg(long, value_name = "LINK", value_delimiter = ',')]
    pub tip: Vec<String>,
    /// Chain of the robot to use (default: the robot's first chain).
    #[arg(long, value_name = "CHAIN")]
    pub chain: Option<String>,
    /// Effector points to use instead of the chain's (comma-separated frame names).
    #[arg(long, value_name = "FRAME", value_delimiter = ',')]
    pub points: Vec<String>,
}

impl RobotArgs {
    /// `--base` and `--tip` of a URDF robot.
    fn urdf_chain(&self) -> anyhow::Result<(&str, Vec<&str>)> {
        let base = self
            .base
            .as_deref()
            .context("--urdf needs --base LINK (the chain's root link)")?;
        if self.tip.is_empty() {
            bail!("--urdf needs --tip LINK (the effector link)");
        }
        Ok((base, self.tip.iter().map(String::as_str).collect()))
    }

    /// The robot as a body's spec names it: the built-in robot, or the URDF file with its base
    /// and tip links.
    pub fn source(&self) -> anyhow::Result<RobotSource> {
        if self.urdf.is_none() && (self.base.is_some() || !self.tip.is_empty()) {
            bail!("--base and --tip pick the chain of a URDF robot: give --urdf FILE");
        }
        match (&self.robot, &self.urdf) {
            (Some(name), None) => Ok(RobotSource::Builtin {
                builtin: name.clone(),
            }),
            (None, Some(file)) => {
                let (base, tips) = self.urdf_chain()?;
                Ok(RobotSource::Urdf {
                    urdf: file.display().to_string(),
                    base: base.to_string(),
                    tips: tips.iter().map(|t| t.to_string()).collect(),
                })
            }
            _ => bail!(
                "name a robot ({}) or give --urdf FILE --base LINK --tip LINK",
                builtin::names().join(", ")
            ),
        }
    }

    /// The spec of this robot, its chain and points (known exactly until the caller says).
    pub fn spec(&self) -> anyhow::Result<BodySpec> {
        let mut spec = BodySpec::new(Some(self.source()?));
        spec.chain.clone_from(&self.chain);
        spec.points.clone_from(&self.points);
        Ok(spec)
    }

    pub fn model(&self) -> anyhow::Result<Arc<Model>> {
        Ok(bodyschema::body::load_robot(&self.source()?)?)
    }

    /// These arguments with the iCub as the robot where none is named.
    pub fn or_icub(&self) -> RobotArgs {
        let mut r = self.clone();
        if r.robot.is_none() && r.urdf.is_none() {
            r.robot = Some("icub".into());
        }
        r
    }

    /// A built-in iCub (any version) with no chain named: its arms and torso move.
    pub fn icub_arms(&self) -> bool {
        self.urdf.is_none()
            && self.chain.is_none()
            && self
                .robot
                .as_deref()
                .is_none_or(bodyschema::body::start::is_icub)
    }

    /// The model to draw, with its URDF visual meshes unless `--no-meshes` (a built-in robot
    /// has none: it is drawn as capsules), read from the mesh roots ([`urdf_visuals`]).
    pub fn view_model(
        &self,
        meshes: &MeshArgs,
    ) -> anyhow::Result<(Arc<Model>, Option<bodyschema::kinematics::visual::Visuals>)> {
        match (&self.urdf, meshes.no_meshes) {
            (Some(file), false) => {
                let (base, tips) = self.urdf_chain()?;
                let (m, v) = urdf_visuals(file, base, &tips, &meshes.mesh_root)?;
                Ok((Arc::new(m), Some(v).filter(|v| !v.is_empty())))
            }
            _ if self.robot.is_none() && self.urdf.is_none() => Ok((builtin::load("icub")?, None)),
            _ => Ok((self.model()?, None)),
        }
    }

    pub fn chain(&self) -> anyhow::Result<Chain> {
        let model = self.model()?;
        let name = match &self.chain {
            Some(c) => c.clone(),
            None => model
                .chains
                .first()
                .map(|c| c.name.clone())
                .context("the robot defines no chain")?,
        };
        let chain = Chain::named(model, &name)?;
        if self.points.is_empty() {
            Ok(chain)
        } else {
            let pts: Vec<&str> = self.points.iter().map(String::as_str).collect();
            Ok(chain.with_points(&pts)?)
        }
    }
}

/// How a URDF robot is drawn: by its visual meshes, read from its mesh roots, or as capsules.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct MeshArgs {
    /// Draw a URDF robot as capsules, not by its visual meshes.
    #[arg(long)]
    pub no_meshes: bool,
    /// A folder a URDF robot's meshes may also be read from (repeatable); its package and the
    /// ROS package folders of ROS_PACKAGE_PATH and AMENT_PREFIX_PATH always may.
    #[arg(long, value_name = "DIR", conflicts_with = "no_meshes")]
    pub mesh_root: Vec<PathBuf>,
}

impl MeshArgs {
    /// Refuses the mesh options without the drawing they are for (`flag`, e.g. `--view`).
    pub fn only_with(&self, drawn: bool, flag: &str) -> anyhow::Result<()> {
        if !drawn && (self.no_meshes || !self.mesh_root.is_empty()) {
            bail!("--no-meshes and --mesh-root choose how {flag} draws the robot: give {flag}");
        }
        Ok(())
    }
}

/// A URDF robot and its visuals, meshes read only from its mesh roots: its package, the ROS
/// package folders of the environment and `mesh_roots` (`--mesh-root`).
pub fn urdf_visuals(
    file: &std::path::Path,
    base: &str,
    tips: &[&str],
    mesh_roots: &[PathBuf],
) -> anyhow::Result<(Model, bodyschema::kinematics::visual::Visuals)> {
    let roots = bodyschema::kinematics::visual::MeshRoots::of_urdf(file)?
        .with_ros_env()
        .with_roots(mesh_roots)
        .context("--mesh-root")?;
    Ok(urdf::load_file_with_mesh_roots(file, base, tips, &roots)?)
}

/// A body named on the command line: the robot (the iCub by default) and how it knows itself.
#[derive(clap::Args, Debug, Clone)]
pub struct BodyArgs {
    /// The robot: a built-in (see `bodyschema robots`; default icub) or --urdf with --base and
    /// --tip.
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Know the body by this learnt schema (safetensors).
    #[arg(long, value_name = "FILE", conflicts_with = "exact")]
    pub schema: Option<PathBuf>,
    /// Know the body by its description (exact kinematics) instead of a learnt schema. Without
    /// it a built-in robot uses its shipped schema (the iCub's right arm + torso, the TX90L's
    /// links); other robots need --schema or --exact.
    #[arg(long)]
    pub exact: bool,
}

impl BodyArgs {
    /// The robot arguments, the iCub where none is named.
    pub fn robot(&self) -> RobotArgs {
        self.robot.or_icub()
    }

    /// The body's spec: the robot, its chain and points, known by `--exact`, `--schema FILE`
    /// or, for a built-in robot with one, its shipped schema.
    pub fn spec(&self) -> anyhow::Result<BodySpec> {
        let robot = self.robot();
        let mut spec = robot.spec()?;
        spec.knows = match (&self.schema, self.exact) {
            (_, true) => Knows::Exact,
            (Some(f), false) => Knows::SchemaFile(f.clone()),
            (None, false)
                if spec
                    .builtin_name()
                    .and_then(bodyschema::schema::shipped::default_for)
                    .is_some() =>
            {
                Knows::Shipped
            }
            (None, false) => bail!(
                "robot '{}' has no shipped schema: give --schema FILE (see `bodyschema train`) or \
                 --exact",
                robot.model()?.name
            ),
        };
        Ok(spec)
    }
}
