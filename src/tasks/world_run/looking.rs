//! Learning the body by looking through a world: the [`Looker`] says where to look, the servos
//! take the body there, the encoders are read and the camera looks, as on a robot. Each look is
//! a motion, a frame the camera could not use (a marker hidden or out of view) included. The
//! world's referee judges each checkpoint's schema on fresh looks.

use std::time::Instant;

use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::observe::Observed;
use crate::observe::active::LookParams;
use crate::observe::feasible::LookCheck;
use crate::observe::looking::{Checkpoint, Choice, Judged, Looker, LookingParams};
use crate::schema::Schema;
use crate::world::{Babbled, Referee, Seen, Settle, World, check_matches, move_to};

/// What a run of looking through a world does.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldLookingParams {
    /// Looks (motions) at which the schema is fitted afresh and judged, increasing.
    pub checkpoints: Vec<usize>,
    /// Babbled looks before the first fit (default: [`LookingParams::default_initial`]).
    pub initial: Option<usize>,
    /// Looks chosen per batch.
    pub batch: usize,
    /// Seed of the looker (its babbling, candidates and fits).
    pub seed: u64,
    /// How a commanded posture is waited for.
    pub settle: Settle,
    /// The links' radius the postures must keep clear of one another with (m; none: not
    /// checked). The markers are kept in the world's [`World::view`] where it has one.
    pub link_radius: Option<f64>,
}

impl Default for WorldLookingParams {
    fn default() -> Self {
        WorldLookingParams {
            checkpoints: vec![20, 30, 50],
            initial: None,
            batch: 5,
            seed: 1,
            settle: Settle::default(),
            link_radius: None,
        }
    }
}

/// One checkpoint of looking through a world.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldLookPoint {
    /// Looks made (motions).
    pub looks: usize,
    /// Looks whose frame showed every marker (what the schema learnt from).
    pub kept: usize,
    /// The schema against the referee's truth on the fresh looks.
    pub judged: Judged,
}

/// What looking through a world gave.
#[derive(Debug, Clone)]
pub struct WorldLooking {
    /// Per checkpoint.
    pub points: Vec<WorldLookPoint>,
    /// The schema at each checkpoint.
    pub checkpoints: Vec<Checkpoint>,
    /// Simulated time of the looking (s).
    pub sim_seconds: f64,
    /// Wall time of the looking (s).
    pub wall_seconds: f64,
}

/// Make `count` looks the looker asks for through `world`: each posture commanded and settled,
/// then the encoders and the camera read and handed back. Returns how many frames showed every
/// marker.
pub fn look_through<W: World + ?Sized>(
    world: &mut W,
    looker: &mut Looker,
    count: usize,
    settle: &Settle,
) -> Result<usize> {
    let mut q = vec![0.0; world.joints().len()];
    let mut seen = Vec::with_capacity(3 * world.markers().len());
    let mut complete = 0;
    for target in looker.next(count)? {
        move_to(world, &target, settle, &mut q)?;
        let look = world.look()?;
        seen.clear();
        if look.complete() {
            seen.extend(look.markers.iter().flatten().flatten());
            complete += 1;
        }
        let noise = look.stated_noise();
        looker.add_with_noise(
            &q,
            look.complete().then_some(seen.as_slice()),
            noise.as_deref(),
        )?;
    }
    Ok(complete)
}

/// Learn `nominal`'s schema by looking through `world`, the looks after the first chosen by
/// `choice`, judged at each checkpoint on `fresh` (looks the world's referee knows the truth
/// of, taken apart: [`crate::world::babble`]). `progress(looks)` may stop it (returns false).
pub fn learn_by_looking_in<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    choice: Choice,
    params: &WorldLookingParams,
    fresh: &Observed,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<WorldLooking> {
    check_matches(world, nominal)?;
    let cps = &params.checkpoints;
    let initial = match params.initial {
        Some(i) => i,
        None => LookingParams::default_initial(nominal)?,
    };
    if cps.is_empty() || cps.windows(2).any(|w| w[0] >= w[1]) || cps[0] < initial {
        return Err(Error::Invalid(format!(
            "looking in a world: checkpoints {cps:?} are not increasing from the {initial} first \
             looks"
        )));
    }
    let check = LookCheck {
        view: world.view(),
        link_radius: params.link_radius,
    };
    let mut looker = Looker::new(
        nominal,
        LookingParams {
            batch: params.batch,
            check,
            ..LookingParams::new(initial, choice, params.seed)
        },
    )?;
    world.reset()?;
    let (sim0, t0) = (world.time(), Instant::now());
    let (mut points, mut checkpoints) = (Vec::new(), Vec::new());
    let settle = &params.settle;
    look_through(world, &mut looker, initial, settle)?;
    let mut make = |looker: &mut Looker, count: usize| -> Result<()> {
        if !progress(looker.looks()) {
            return Err(Error::Invalid(format!(
                "looking stopped after {} looks",
                looker.looks()
            )));
        }
        look_through(world, looker, count, settle)?;
        Ok(())
    };
    for &stop in cps {
        let c = looker.look_until(stop, &mut make)?;
        points.push(WorldLookPoint {
            looks: c.looks,
            kept: looker.kept(),
            judged: c.judge(fresh, fresh.data.len())?,
        });
        checkpoints.push(c);
    }
    Ok(WorldLooking {
        points,
        checkpoints,
        sim_seconds: world.time() - sim0,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Learn `nominal`'s schema from `looks` motions through `world`, the looks after the first
/// chosen where they most reduce the schema's predicted variance over the joint range, every
/// one kept to what the robot can make (the markers in the world's view, the description's
/// links `link_radius` clear of one another): the looks, as [`crate::world::babble`] gives
/// them, and the schema with its posterior. `progress(looks)` may stop it (returns false).
pub fn look_actively<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    looks: usize,
    seed: u64,
    link_radius: Option<f64>,
    settle: &Settle,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<(Babbled, Schema)> {
    check_matches(world, nominal)?;
    let initial = LookingParams::default_initial(nominal)?;
    if looks <= initial {
        return Err(Error::Invalid(format!(
            "looking actively: {looks} looks leave none to choose after the {initial} babbled \
             first; give more than {initial}"
        )));
    }
    let choice = Choice::Active(LookParams {
        seed,
        ..LookParams::default()
    });
    let mut looker = Looker::new(
        nominal,
        LookingParams {
            check: LookCheck {
                view: world.view(),
                link_radius,
            },
            ..LookingParams::new(initial, choice, seed)
        },
    )?;
    let mut seen = Seen::new(world, looker.dataset());
    let mut make = |looker: &mut Looker, count: usize| -> Result<()> {
        if !progress(looker.looks()) {
            return Err(Error::Invalid(format!(
                "looking stopped after {} of {looks} looks",
                looker.looks()
            )));
        }
        for target in looker.next(count)? {
            let l = seen.look(world, &target, settle)?;
            looker.add_with_noise(l.q, l.markers, l.noise)?;
        }
        Ok(())
    };
    looker.look_until(looks, &mut make)?;
    let schema = looker.schema_file()?;
    Ok((seen.finish(world), schema))
}
