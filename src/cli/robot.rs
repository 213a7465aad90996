//! Naming a robot on the command line: a built-in by name, or a URDF file with base and tip links.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, bail};
use bodyschema::kinematics::{Chain, Model, builtin, urdf};

#[derive(clap::Args, Debug, Clone)]
pub struct RobotArgs {
    /// Built-in robot (see `bodyschema robots`), e.g. icub, icub-v2, staubli-tx90l.
    pub robot: Option<String>,
    /// Load the robot from a URDF file instead (with --base and --tip).
    #[arg(long, value_name = "FILE", conflicts_with = "robot")]
    pub urdf: Option<PathBuf>,
    /// URDF base link: the root frame of the chain.
    #[arg(long, value_name = "LINK", requires = "urdf")]
    pub base: Option<String>,
    /// URDF tip link(s), comma-separated: the effector points.
    #[arg(long, value_name = "LINK", value_delimiter = ',', requires = "urdf")]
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

    pub fn model(&self) -> anyhow::Result<Arc<Model>> {
        match (&self.robot, &self.urdf) {
            (Some(name), None) => Ok(builtin::load(name)?),
            (None, Some(file)) => {
                let (base, tips) = self.urdf_chain()?;
                Ok(Arc::new(urdf::load_file(file, base, &tips)?))
            }
            _ => bail!(
                "name a robot ({}) or give --urdf FILE --base LINK --tip LINK",
                builtin::names().join(", ")
            ),
        }
    }

    /// The model to draw, with its URDF visual meshes unless `no_meshes` (a built-in robot has
    /// none: it is drawn as capsules), read from the mesh roots ([`urdf_visuals`]).
    pub fn view_model(
        &self,
        no_meshes: bool,
        mesh_roots: &[PathBuf],
    ) -> anyhow::Result<(Arc<Model>, Option<bodyschema::kinematics::visual::Visuals>)> {
        match (&self.urdf, no_meshes) {
            (Some(file), false) => {
                let (base, tips) = self.urdf_chain()?;
                let (m, v) = urdf_visuals(file, base, &tips, mesh_roots)?;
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

impl RobotArgs {
    /// The front door's builder for this robot, chain and points (how it knows itself is the
    /// caller's to add).
    #[cfg_attr(not(any(feature = "service", feature = "ros2")), allow(dead_code))]
    pub fn body_builder(&self) -> anyhow::Result<bodyschema::body::BodyBuilder> {
        let mut b = match (&self.robot, &self.urdf) {
            (Some(name), None) => bodyschema::body::Body::builtin(name),
            (None, Some(file)) => {
                let base = self
                    .base
                    .as_deref()
                    .context("--urdf needs --base LINK (the chain's root link)")?;
                let tip = match self.tip.as_slice() {
                    [t] => t,
                    [] => bail!("--urdf needs --tip LINK (the effector link)"),
                    _ => bail!("this command drives one tip: give one --tip LINK"),
                };
                bodyschema::body::Body::urdf(file, base, tip)
            }
            _ => bail!(
                "name a robot ({}) or give --urdf FILE --base LINK --tip LINK",
                builtin::names().join(", ")
            ),
        };
        if let Some(c) = &self.chain {
            b = b.chain(c);
        }
        if !self.points.is_empty() {
            let pts: Vec<&str> = self.points.iter().map(String::as_str).collect();
            b = b.points(&pts);
        }
        Ok(b)
    }
}

/// A robot named on the command line (default: the iCub) and how its body is known: what the
/// commands that do not build a [`bodyschema::body::Body`] work from.
pub struct KnownRobot {
    /// The robot arguments, with the default robot filled in.
    #[cfg_attr(not(any(feature = "service", feature = "ros2")), allow(dead_code))]
    pub robot: RobotArgs,
    pub model: Arc<Model>,
    /// A built-in iCub (both arms and the torso available).
    pub is_icub: bool,
    pub knowledge: bodyschema::pmp::preset::Knowledge,
}

/// The body for `--exact`, `--schema FILE` or, for a built-in robot with one, its shipped schema.
pub fn known_robot(
    robot: &RobotArgs,
    schema: Option<&std::path::Path>,
    exact: bool,
) -> anyhow::Result<KnownRobot> {
    use bodyschema::pmp::preset::Knowledge;
    use bodyschema::schema::{Schema, shipped};
    let mut robot = robot.clone();
    if robot.robot.is_none() && robot.urdf.is_none() {
        robot.robot = Some("icub".into());
    }
    let model = robot.model()?;
    let is_icub = model.name.starts_with("icub") && robot.urdf.is_none();
    let knowledge = if exact {
        Knowledge::Exact
    } else if let Some(f) = schema {
        Knowledge::Schema(Box::new(Schema::load(f)?))
    } else if let Some(name) = shipped::default_for(&model.name).filter(|_| robot.urdf.is_none()) {
        Knowledge::Schema(Box::new(shipped::load(name)?))
    } else {
        bail!(
            "robot '{}' has no shipped schema: give --schema FILE (see `bodyschema train`) or \
             --exact",
            model.name
        )
    };
    Ok(KnownRobot {
        robot,
        model,
        is_icub,
        knowledge,
    })
}
