//! Tools become part of the body (SPEC §5): practise with a rigid tool, learn the map from the
//! hand(s) to the tool tip with a one-hidden-layer logistic network, attach it distally, and reach
//! with the tip — the force flows `J_toolᵀ` to the hands and on to the joints.

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::forward_model::{AffineMap, BodyMap, LearntMap};
use super::network::{NetworkWorkspace, PmpNetwork};
use crate::babble::{Dataset, DatasetMeta};
use crate::error::{Error, Result};
use crate::kinematics::TwoArms;
use crate::schema::Activation;
use crate::schema::Schema;
use crate::schema::fit::fit;
use crate::schema::train::{Observer, SplitSizes, TrainParams};

/// A rigid tool and the hand points that hold it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RigidTool {
    /// A stick held in both hands: its tip lies `beyond_mm` past the right palm, on the line from
    /// the left palm to the right palm.
    Stick {
        /// How far past the right palm the tip lies (mm).
        beyond_mm: f64,
    },
    /// A rod held in the right hand, continuing the wrist → palm direction `length_mm` past the
    /// palm.
    Rod {
        /// How far past the palm the tip lies (mm).
        length_mm: f64,
    },
}

impl RigidTool {
    /// The tool's name: `stick` or `rod`.
    pub fn name(&self) -> &'static str {
        match self {
            RigidTool::Stick { .. } => "stick",
            RigidTool::Rod { .. } => "rod",
        }
    }

    /// The length is a tool's: positive and at most 10 m.
    pub fn validate(&self) -> Result<()> {
        let l = match self {
            RigidTool::Stick { beyond_mm } => *beyond_mm,
            RigidTool::Rod { length_mm } => *length_mm,
        };
        if !(l.is_finite() && l > 0.0 && l <= 10_000.0) {
            return Err(Error::Invalid(format!(
                "{} length {l:e} mm: a tool is longer than 0 and at most 10,000 mm",
                self.name()
            )));
        }
        Ok(())
    }

    /// The tool tip's point name.
    pub fn tip_point(&self) -> String {
        format!("{}_tip", self.name())
    }

    /// The body points the tool reads (three inputs each), from the robot's arms: a stick is
    /// held by the right hand and the left hand, a rod by the right hand and the right arm's
    /// second point (the iCub's wrist), which sets its direction.
    pub fn held_at<'a>(&self, arms: &'a TwoArms) -> Result<[&'a str; 2]> {
        match self {
            RigidTool::Stick { .. } => Ok([arms.right.hand(), arms.left.hand()]),
            RigidTool::Rod { .. } => match arms.right.points.get(1) {
                Some(p) => Ok([arms.right.hand(), p.as_str()]),
                None => Err(Error::Invalid(format!(
                    "a rod is held at the right hand and a second point of the right arm, which \
                     gives the rod's direction; chain '{}' has only '{}'",
                    arms.right.chain,
                    arms.right.hand()
                ))),
            },
        }
    }

    /// The true tip (mm) for the holding points' positions (mm, three each).
    pub fn tip(&self, held: &[f64]) -> [f64; 3] {
        let (a, b) = (&held[0..3], &held[3..6]);
        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
        let l = match self {
            RigidTool::Stick { beyond_mm } => *beyond_mm,
            RigidTool::Rod { length_mm } => *length_mm,
        };
        [
            a[0] + l * d[0] / n,
            a[1] + l * d[1] / n,
            a[2] + l * d[2] / n,
        ]
    }

    /// Practice: random postures of `body` (which must give the holding points), the holding
    /// points and the tip as vision sees it (Gaussian noise of `noise_mm` per coordinate). For
    /// the stick, only postures whose hands are `grip_mm` apart (± 10 %) count: the hands hold
    /// one stick. Positions are stored in metres, like the body's babbling.
    pub fn babble(
        &self,
        body: &PmpNetwork,
        samples: usize,
        seed: u64,
        noise_mm: f64,
        grip_mm: f64,
        arms: &TwoArms,
    ) -> Result<Dataset> {
        self.validate()?;
        let held_at = self.held_at(arms)?;
        let held: Vec<usize> = held_at
            .iter()
            .map(|p| body.point_index(p))
            .collect::<Result<_>>()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut ws: NetworkWorkspace = body.workspace();
        let (mut q, mut x) = (Vec::new(), Vec::new());
        let mut draws = 0u64;
        while q.len() < 6 * samples {
            draws += 1;
            if draws > 1000 * samples as u64 + 10_000 {
                return Err(Error::Invalid(format!(
                    "tool babbling: only {} of {draws} postures held the {} (grip {grip_mm} mm)",
                    q.len() / 6,
                    self.name()
                )));
            }
            let posture: Vec<f64> = body
                .limits
                .iter()
                .map(|l| l.min + l.span() * rng.random::<f64>())
                .collect();
            body.positions(&mut ws, &posture)?;
            let mut h = [0.0; 6];
            for (k, &p) in held.iter().enumerate() {
                h[3 * k..3 * k + 3].copy_from_slice(&ws.x[3 * p..3 * p + 3]);
            }
            if let RigidTool::Stick { .. } = self {
                let d =
                    ((h[0] - h[3]).powi(2) + (h[1] - h[4]).powi(2) + (h[2] - h[5]).powi(2)).sqrt();
                if (d - grip_mm).abs() > 0.1 * grip_mm {
                    continue;
                }
            }
            let tip = self.tip(&h);
            q.extend(h.iter().map(|v| v * 1e-3));
            for v in tip {
                let n: f64 = rng.sample(StandardNormal);
                x.push((v + noise_mm * n) * 1e-3);
            }
        }
        let inputs: Vec<String> = held_at
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}")))
            .collect();
        Ok(Dataset {
            meta: DatasetMeta {
                format: "bodyschema-dataset/1".into(),
                robot: format!("{} tool", self.name()),
                chain: self.name().into(),
                joint_units: vec!["m".into(); inputs.len()],
                joints: inputs,
                points: vec![self.tip_point()],
                position_unit: "m".into(),
                samples,
                seed: Some(seed),
                noise_mm,
                workspace_box_m: None,
                joint_ranges: None,
                draws: Some(draws),
                command: None,
                crate_version: env!("CARGO_PKG_VERSION").into(),
            },
            q,
            x,
        })
    }

    /// Learns the tool map: inputs the holding points, one hidden layer of `hidden` logistic
    /// units, a linear output (SPEC §5).
    pub fn learn(
        &self,
        data: &Dataset,
        hidden: usize,
        params: &TrainParams,
        observer: &mut dyn Observer,
    ) -> Result<Schema> {
        let n = data.len();
        let split = SplitSizes {
            train: n * 7 / 10,
            val: n * 15 / 100,
            test: n - n * 7 / 10 - n * 15 / 100,
        };
        let (mut schema, _, _) = fit(
            data,
            split,
            &[hidden],
            &[Activation::Logistic],
            params,
            observer,
        )?;
        schema.meta.input_unit = "m".into();
        Ok(schema)
    }
}

/// The learnt tool as a map for [`super::NetworkBuilder::tool`].
pub fn tool_map(schema: &Schema) -> Result<BodyMap> {
    Ok(BodyMap::Learnt(LearntMap::from_schema(schema)?))
}

/// The grip of a two-handed tool as an exact map: `grip = right − left` (mm). An attractor on it
/// at its starting value keeps the hands holding the tool while the tip is pulled.
pub fn grip_map(right: &str, left: &str) -> BodyMap {
    let mut m = DMatrix::zeros(3, 6);
    for k in 0..3 {
        m[(k, k)] = 1.0;
        m[(k, 3 + k)] = -1.0;
    }
    BodyMap::Affine(AffineMap {
        matrix: m,
        offset: vec![0.0; 3],
        inputs: [right, left]
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}")))
            .collect(),
        points: vec!["grip".into()],
    })
}

/// Learns `tool`'s map by practice on `truth` (the real body holding it, at the grip `truth`
/// gives at posture `q`), held as `arms` say: 4,000 samples, 16 logistic units, seeded.
pub fn learn_on(
    tool: RigidTool,
    truth: &PmpNetwork,
    q: &[f64],
    seed: u64,
    arms: &TwoArms,
) -> Result<Schema> {
    let grip = held_vector(tool, truth, q, arms)?;
    let len = grip.iter().map(|v| v * v).sum::<f64>().sqrt();
    let data = tool.babble(truth, 4000, seed, 0.0, len, arms)?;
    // The tool figures (reports, demo) were measured with trainlm's damping rule; the gain
    // ratio has only been measured on body schemas.
    let params = TrainParams {
        lm_epochs: 60,
        max_fail: 20,
        mu_update: crate::schema::train::MuUpdate::Classic,
        ..Default::default()
    };
    tool.learn(&data, 16, &params, &mut |_: &_, _: &_| Ok(true))
}

/// The vector between the tool's two holding points at posture `q` (mm): for the stick, the grip
/// (right − left palm) to keep while the tip is pulled.
fn held_vector(tool: RigidTool, net: &PmpNetwork, q: &[f64], arms: &TwoArms) -> Result<[f64; 3]> {
    let mut ws = net.workspace();
    net.positions(&mut ws, q)?;
    let [a, b] = tool.held_at(arms)?.map(|p| net.point_index(p));
    let (a, b) = (a?, b?);
    Ok(std::array::from_fn(|k| ws.x[3 * a + k] - ws.x[3 * b + k]))
}

/// Makes `tool` (its learnt map `schema`) part of the body and of its exact twin, distal to the
/// points of `arms` holding it; a stick also gets its grip (an exact map). Returns, for the
/// stick, the grip to hold: its value on the true body at posture `q` (mm).
pub fn attach(
    twin: &mut super::preset::Twin,
    tool: RigidTool,
    schema: &Schema,
    q: &[f64],
    arms: &TwoArms,
) -> Result<Option<[f64; 3]>> {
    let held = tool.held_at(arms)?;
    for p in held {
        twin.body.point_index(p).map_err(|_| {
            Error::Invalid(format!(
                "the {} is held at '{p}', which the body does not give (points: {})",
                tool.name(),
                twin.body.points.join(", ")
            ))
        })?;
    }
    let stick = matches!(tool, RigidTool::Stick { .. });
    let grip = if stick {
        Some(held_vector(tool, &twin.truth, q, arms)?)
    } else {
        None
    };
    let rebuild = |net: &PmpNetwork| -> Result<PmpNetwork> {
        let mut b = net
            .rebuild(|e| Ok(e.map.clone()))?
            .tool(tool.name(), tool_map(schema)?, &held);
        if stick {
            b = b.tool("grip", grip_map(held[0], held[1]), &held);
        }
        b.build()
    };
    twin.body = rebuild(&twin.body)?;
    twin.truth = rebuild(&twin.truth)?;
    Ok(grip)
}
