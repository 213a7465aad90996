//! Fewer looks: the schema's posterior (its Jacobian, its band's coverage, what it cannot
//! identify) and looks chosen where it is least sure, against babbling.

use std::path::Path;

use bodyschema::kinematics::Limits;
use bodyschema::observe::active::{LookParams, next_looks};
use bodyschema::observe::camera::Camera;
use bodyschema::observe::looking::{Checkpoint, Choice, LookingParams, learn_by_looking};
use bodyschema::observe::real_body::RealBody;
use bodyschema::observe::{Observed, babble_seen};
use bodyschema::schema::ChainSchema;
use bodyschema::schema::chain_fit::{
    ChainFitParams, ChainShape, Observations, fit_chain, fit_chain_map,
};
use bodyschema::schema::prior::{DescriptionPrior, Tolerance};
use bodyschema::schema::uncertainty::{Part, Posterior, norm_quantile};
use nalgebra::DMatrix;

/// The TX90L off its description ([`crate::common::TX90L_REAL`]) with a tool it does not know of.
fn body_text() -> String {
    format!(
        "{}[tool]\noffset_mm = [20.0, -10.0, 80.0]\n",
        crate::common::TX90L_REAL
    )
}

fn body() -> RealBody {
    RealBody::parse(&body_text(), Path::new("body.toml")).unwrap()
}

/// The body with its deviations drawn by `seed`: a robot of the same make.
fn body_drawn(seed: u64) -> RealBody {
    let text = body_text().replace("seed = 4", &format!("seed = {seed}"));
    RealBody::parse(&text, Path::new("body.toml")).unwrap()
}

/// The tolerances the body's deviations are drawn with, as its user would state them.
const TOLERANCE: Tolerance = Tolerance {
    zero_offset_deg: 0.3,
    zero_offset_mm: 0.0,
    origin_mm: 2.0,
    origin_deg: 0.3,
};

/// The MAP fit under the description's prior, with its posterior.
fn fitted_map(b: &RealBody, seen: &Observed, tolerance: &Tolerance) -> (ChainSchema, Posterior) {
    let prior = DescriptionPrior::new(&b.nominal, tolerance).unwrap();
    let obs = Observations::new(&seen.data.q, &seen.data.x);
    let s = fit_chain_map(obs, None, &ChainFitParams::default(), &prior)
        .unwrap()
        .schema;
    let post = Posterior::of_fit_with(&s, obs, Some(&prior)).unwrap();
    (s, post)
}

/// Calls `f` with each fresh look's posture, the schema's prediction there and the truth.
fn on_fresh(s: &ChainSchema, fresh: &Observed, mut f: impl FnMut(&[f64], &[f64], &[f64])) {
    let (n, m, mf) = (s.dof(), s.n_outputs(), fresh.data.n_outputs());
    let mut ws = s.workspace();
    let mut x = vec![0.0; m];
    for (q, t) in fresh
        .data
        .q
        .chunks_exact(n)
        .zip(fresh.truth.chunks_exact(mf))
    {
        s.forward(&mut ws, q, &mut x);
        f(q, &x, t);
    }
}

/// The share of `fresh` points whose true error lies within the posterior's 95 % radius.
fn coverage_on(s: &ChainSchema, post: &Posterior, fresh: &Observed) -> (usize, usize) {
    let mut inside = 0;
    on_fresh(s, fresh, |q, x, t| {
        let d = x
            .iter()
            .zip(t)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
            * 1e3;
        let e = post.predicted_error(q).unwrap()[0];
        assert!(!e.unidentified);
        inside += usize::from(d <= e.p95_mm);
    });
    (inside, fresh.data.len())
}

fn camera(noise_mm: f64, seed: u64) -> Camera {
    Camera::parse(
        &format!("seed = {seed}\nangle_deg = 2.0\ndistance_mm = 20.0\nnoise_mm = {noise_mm}\n"),
        "camera.toml",
    )
    .unwrap()
}

/// The schema fitted to what was seen, from the description and random starts.
fn fitted(b: &RealBody, seen: &Observed) -> ChainSchema {
    let d = ChainSchema::of_chain(&b.nominal).unwrap();
    fit_chain(
        &ChainShape::of(&d),
        Observations::new(&seen.data.q, &seen.data.x),
        Some(&d),
        &ChainFitParams::default(),
        &mut |_, _| true,
    )
    .unwrap()
    .schema
}

/// The RMSE (mm) of a schema's first `points` points against the truth of fresh looks.
fn rmse_of_points_mm(s: &ChainSchema, fresh: &Observed, points: usize) -> f64 {
    let mut sq = 0.0;
    on_fresh(s, fresh, |_, x, t| {
        sq += (0..3 * points).map(|i| (x[i] - t[i]).powi(2)).sum::<f64>();
    });
    (sq / (fresh.data.len() * points) as f64).sqrt() * 1e3
}

/// The RMSE (mm) of a schema against the truth of fresh looks.
fn rmse_mm(s: &ChainSchema, fresh: &Observed) -> f64 {
    rmse_of_points_mm(s, fresh, s.n_outputs() / 3)
}

/// The RMSE (mm) at a schema's first point against the first point of fresh looks.
fn rmse_at_effector_mm(s: &ChainSchema, fresh: &Observed) -> f64 {
    rmse_of_points_mm(s, fresh, 1)
}

#[test]
fn the_quantile_of_a_gaussian_norm_matches_the_chi_distribution() {
    // χ with 3 and 1 degrees of freedom at 0.95: √7.8147 and 1.95996.
    let three = norm_quantile(&[1.0, 1.0, 1.0], 0.95);
    let one = norm_quantile(&[1.0, 0.0, 0.0], 0.95);
    assert!((three / 7.8147f64.sqrt() - 1.0).abs() < 0.005, "{three}");
    assert!((one / 1.95996 - 1.0).abs() < 0.013, "{one}");
    // 0.5 for one axis: the median of |N(0,1)| is 0.6745.
    let median = norm_quantile(&[4.0, 0.0, 0.0], 0.5);
    assert!((median / (2.0 * 0.6745) - 1.0).abs() < 0.04, "{median}");
}

#[test]
fn the_posteriors_jacobian_is_the_schemas_along_the_identifiable_numbers() {
    let b = body();
    let seen = babble_seen(&b, &camera(1.0, 1), 200, 1, None).unwrap();
    let s = fitted(&b, &seen);
    let post = Posterior::of_fit(&s, &seen.data.q, &seen.data.x).unwrap();
    // 6 rotations: 4 numbers each, and 3 for the point.
    assert_eq!(post.numbers(), 27);
    assert!(
        post.observability().complete(),
        "{:?}",
        post.observability()
    );
    let q = [0.3, -0.4, 1.1, 0.2, -0.7, 0.5];
    let (m, np, r) = (s.n_outputs(), s.n_params(), post.numbers());
    let mut ws = s.workspace();
    let (mut x, mut rows, mut j) = (vec![0.0; m], vec![0.0; m * np], DMatrix::zeros(m, r));
    post.jacobian(&mut ws, &q, &mut x, &mut rows, &mut j);
    // Along each identifiable number the schema's numbers move by the basis column; finite
    // differences of its positions give the column of the Jacobian.
    let mut dense = DMatrix::zeros(m, np);
    let mut xp = vec![0.0; m];
    let mut xm = vec![0.0; m];
    let p0 = s.params();
    for c in 0..np {
        let h = 1e-6;
        let mut sp = s.clone();
        let mut v = p0.clone();
        v[c] += h;
        sp.set_params(&v);
        sp.forward(&mut ws, &q, &mut xp);
        let mut sm = s.clone();
        v[c] -= 2.0 * h;
        sm.set_params(&v);
        sm.forward(&mut ws, &q, &mut xm);
        for k in 0..m {
            dense[(k, c)] = (xp[k] - xm[k]) / (2.0 * h);
        }
    }
    let dparams = DMatrix::from_row_slice(m, np, &rows);
    assert!(
        (&dparams - &dense).norm() < 1e-6 * dense.norm(),
        "param Jacobian off by {}",
        (&dparams - &dense).norm()
    );
    // What the identifiable numbers leave out moves nothing: the axis along itself and the
    // point along its axis, so the Jacobian over them keeps every bit of the full one.
    assert!(
        (j.norm() - dparams.norm()).abs() < 1e-9 * dparams.norm(),
        "identifiable {} against full {}",
        j.norm(),
        dparams.norm()
    );
}

#[test]
fn the_95_percent_band_holds_the_true_error_about_95_percent_of_the_time() {
    // Over 12 seeds of looks and noise, fresh points: the share of true errors within the
    // predicted 95 % radius.
    let b = body();
    let (n, m) = (6, 3);
    let (mut inside, mut total) = (0usize, 0usize);
    // BODYSCHEMA_LOOKS_SEEDS_FROM runs the same check on another set of 12 seeds.
    let off: u64 = std::env::var("BODYSCHEMA_LOOKS_SEEDS_FROM")
        .map(|v| {
            v.parse()
                .expect("BODYSCHEMA_LOOKS_SEEDS_FROM: a whole number")
        })
        .unwrap_or(0);
    for seed in off..off + 12 {
        let cam = camera(2.0, 100 + seed);
        let seen = babble_seen(&b, &cam, 60, seed, None).unwrap();
        let s = fitted(&b, &seen);
        let post = Posterior::of_fit(&s, &seen.data.q, &seen.data.x).unwrap();
        let mut ws = s.workspace();
        let mut x = vec![0.0; m];
        let truth = babble_seen(&b, &cam.clean(), 100, 9, None).unwrap();
        for (q, t) in truth
            .data
            .q
            .chunks_exact(n)
            .zip(truth.truth.chunks_exact(m))
        {
            s.forward(&mut ws, q, &mut x);
            let d = x
                .iter()
                .zip(t)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
                * 1e3;
            let e = post.predicted_error(q).unwrap()[0];
            assert!(!e.unidentified);
            inside += usize::from(d <= e.p95_mm);
            total += 1;
        }
    }
    let coverage = inside as f64 / total as f64;
    // With the description's prior: robots of the make drawn per seed (the prior is calibrated
    // over the make, not for one robot), 30 looks.
    let (mut inside_p, mut total_p) = (0usize, 0usize);
    for seed in off..off + 12 {
        let b = body_drawn(50 + seed);
        let cam = camera(2.0, 100 + seed);
        let seen = babble_seen(&b, &cam, 30, seed, None).unwrap();
        let (s, post) = fitted_map(&b, &seen, &TOLERANCE);
        let fresh = babble_seen(&b, &cam.clean(), 100, 9, None).unwrap();
        let (i, t) = coverage_on(&s, &post, &fresh);
        inside_p += i;
        total_p += t;
    }
    let coverage_p = inside_p as f64 / total_p as f64;
    eprintln!("coverage {coverage:.4}, with the prior {coverage_p:.4}");
    for (c, what) in [
        (coverage, "the looks alone"),
        (coverage_p, "with the prior"),
    ] {
        assert!(
            (0.90..=0.985).contains(&c),
            "{what}: the 95 % band held {:.1} % of the true errors",
            100.0 * c
        );
    }
}

#[test]
fn a_joint_no_look_moves_is_reported_unidentified_and_its_error_unbounded() {
    let b = body();
    let mut ranges = b.nominal.limits();
    // The wrist roll (joint 3) never moves: its axis cannot be told from the looks.
    ranges[3] = Limits { min: 0.0, max: 0.0 };
    let seen = babble_seen(&b, &camera(1.0, 1), 200, 1, Some(ranges)).unwrap();
    let s = fitted(&b, &seen);
    let post = Posterior::of_fit(&s, &seen.data.q, &seen.data.x).unwrap();
    let obs = post.observability();
    assert!(!obs.complete());
    assert_eq!(obs.numbers - obs.rank, 4, "{obs:?}");
    let named: Vec<Part> = obs
        .unidentified
        .iter()
        .flat_map(|u| u.parts.iter().map(|p| p.0))
        .collect();
    assert!(
        named.contains(&Part::JointAxis(3)) && named.contains(&Part::JointPoint(3)),
        "{named:?}"
    );
    assert!(
        named
            .iter()
            .all(|p| matches!(p, Part::JointAxis(3) | Part::JointPoint(3))),
        "only joint 3 is unidentified: {named:?}"
    );
    let still = post
        .predicted_error(&[0.3, -0.4, 1.1, 0.0, -0.7, 0.5])
        .unwrap()[0];
    let turned = post
        .predicted_error(&[0.3, -0.4, 1.1, 0.8, -0.7, 0.5])
        .unwrap()[0];
    assert!(!still.unidentified, "{still:?}");
    assert!(turned.unidentified, "{turned:?}");
    // The next look turns the joint: the choice goes where nothing is known.
    let limits = b.nominal.limits();
    let next = next_looks(&post, &limits, None, 1, &LookParams::default(), &|_| true).unwrap();
    assert!(next[0].q[3].abs() > 0.2, "{:?}", next[0].q);
    // And a refused posture is never chosen.
    let next = next_looks(&post, &limits, None, 3, &LookParams::default(), &|q| {
        q[0] > 0.0
    })
    .unwrap();
    assert!(next.iter().all(|c| c.q[0] > 0.0));
}

fn run(b: &RealBody, cam: &Camera, seed: u64, choice: Choice, at: &[usize]) -> Vec<Checkpoint> {
    let params = LookingParams {
        batch: 4,
        ..LookingParams::new(14, choice, seed)
    };
    learn_by_looking(b, cam, at, &params).unwrap().checkpoints
}

#[test]
fn looks_chosen_where_the_schema_is_unsure_need_fewer_than_babbling() {
    // The same first looks and camera noise for both choices, 12 seeds: at 40 and 46 looks the
    // chosen looks leave a whole-range error at least 5 % below babbling's.
    let b = body();
    let at = [40, 46];
    let (mut active, mut random) = ([0.0; 2], [0.0; 2]);
    let seeds = 12;
    for seed in 0..seeds {
        let cam = camera(2.0, 200 + seed);
        let fresh = babble_seen(&b, &cam.clean(), 1000, 9, None).unwrap();
        let look = LookParams {
            candidates: 400,
            seed,
            ..LookParams::default()
        };
        let a = run(&b, &cam, seed, Choice::Active(look), &at);
        let r = run(&b, &cam, seed, Choice::Random, &at);
        for k in 0..at.len() {
            active[k] += rmse_mm(&a[k].schema, &fresh) / seeds as f64;
            random[k] += rmse_mm(&r[k].schema, &fresh) / seeds as f64;
        }
    }
    eprintln!("active {active:.3?} random {random:.3?}");
    for k in 0..at.len() {
        assert!(
            active[k] <= 0.95 * random[k],
            "at {} looks: active {:.3} mm, random {:.3} mm (means over {seeds} seeds)",
            at[k],
            active[k],
            random[k]
        );
    }
}

#[test]
fn bad_settings_of_the_looks_are_refused_naming_them() {
    let b = body();
    let seen = babble_seen(&b, &camera(1.0, 1), 60, 1, None).unwrap();
    let s = fitted(&b, &seen);
    let post = Posterior::of_fit(&s, &seen.data.q, &seen.data.x).unwrap();
    let limits = b.nominal.limits();
    let zero = LookParams {
        candidates: 0,
        ..LookParams::default()
    };
    let e = next_looks(&post, &limits, None, 1, &zero, &|_| true).unwrap_err();
    assert!(e.to_string().contains("candidates = 0"), "{e}");
    let e = next_looks(
        &post,
        &limits[..3],
        None,
        1,
        &LookParams::default(),
        &|_| true,
    )
    .unwrap_err();
    assert!(e.to_string().contains("3 limits for a 6-joint"), "{e}");
    let e = next_looks(&post, &limits, None, 1, &LookParams::default(), &|_| false).unwrap_err();
    assert!(e.to_string().contains("accepted"), "{e}");
    let e = post.predicted_error(&[0.0; 5]).unwrap_err();
    assert!(e.to_string().contains("5 joint values"), "{e}");
    let e = post.predicted_error(&[f64::NAN; 6]).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    let too_few = LookingParams {
        initial: 3,
        batch: 4,
        choice: Choice::Random,
        fit: ChainFitParams::default(),
        seed: 1,
        ranges: None,
        prior: None,
        check: Default::default(),
    };
    let e = learn_by_looking(&b, &camera(1.0, 1), &[10], &too_few).unwrap_err();
    assert!(e.to_string().contains("give at least"), "{e}");
}

#[test]
fn a_description_prior_recovers_a_perturbed_body_better_than_the_looks_alone() {
    // Robots of one make (deviations drawn per seed within the stated tolerances), 16 babbled
    // looks with 2 mm noise (48 coordinates for 27 identifiable numbers): the MAP fit under the
    // description's prior against the looks alone.
    let seeds = 6;
    let (mut alone, mut with_prior) = (0.0, 0.0);
    for seed in 0..seeds {
        let b = body_drawn(30 + seed);
        let cam = camera(2.0, 300 + seed);
        let seen = babble_seen(&b, &cam, 16, seed, None).unwrap();
        let fresh = babble_seen(&b, &cam.clean(), 500, 9, None).unwrap();
        alone += rmse_mm(&fitted(&b, &seen), &fresh) / seeds as f64;
        with_prior += rmse_mm(&fitted_map(&b, &seen, &TOLERANCE).0, &fresh) / seeds as f64;
    }
    eprintln!("looks alone {alone:.3} mm, with the prior {with_prior:.3} mm");
    assert!(
        with_prior <= 0.9 * alone,
        "with the prior {with_prior:.3} mm, looks alone {alone:.3} mm (means over {seeds} seeds)"
    );
}

#[test]
fn the_prior_leaves_the_cameras_pose_and_the_tool_free() {
    // A camera 10° and 150 mm off and a 200 mm tool: nothing the description knows. The MAP
    // fit still finds them: its whole-range error is that of the looks' noise, not the offsets'.
    let mut b = body_drawn(5);
    b.grasp([60.0, -40.0, 200.0]).unwrap();
    let cam = Camera::parse(
        "seed = 3\nangle_deg = 10.0\ndistance_mm = 150.0\nnoise_mm = 1.0\n",
        "camera.toml",
    )
    .unwrap();
    let seen = babble_seen(&b, &cam, 60, 2, None).unwrap();
    let fresh = babble_seen(&b, &cam.clean(), 500, 9, None).unwrap();
    let (s, post) = fitted_map(&b, &seen, &TOLERANCE);
    let e = rmse_mm(&s, &fresh);
    let alone = rmse_mm(&fitted(&b, &seen), &fresh);
    eprintln!("with the prior {e:.3} mm, the looks alone {alone:.3} mm");
    // Held to the description, the offsets would leave tens of mm.
    assert!(
        e < 2.0 && e <= 1.1 * alone,
        "whole-range error {e:.3} mm with the prior, {alone:.3} mm alone"
    );
    // The tool's point is the looks' alone: its spread is what 60 looks at 1 mm leave.
    let tool = post
        .part_sigmas()
        .into_iter()
        .find(|(p, _)| *p == Part::Effector(0))
        .unwrap()
        .1;
    assert!(tool > 0.1 && tool < 2.0, "the tool point's 1σ {tool:.3} mm");
}

#[test]
fn a_tolerance_that_is_not_a_number_or_negative_is_refused_naming_it() {
    let b = body();
    for (t, field) in [
        (
            Tolerance {
                origin_mm: -1.0,
                ..TOLERANCE
            },
            "origin_mm",
        ),
        (
            Tolerance {
                zero_offset_deg: f64::NAN,
                ..TOLERANCE
            },
            "zero_offset_deg",
        ),
        (
            Tolerance {
                origin_deg: f64::INFINITY,
                ..TOLERANCE
            },
            "origin_deg",
        ),
    ] {
        let e = DescriptionPrior::new(&b.nominal, &t).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let zero = Tolerance {
        zero_offset_deg: 0.0,
        zero_offset_mm: 0.0,
        origin_mm: 0.0,
        origin_deg: 0.0,
    };
    let e = DescriptionPrior::new(&b.nominal, &zero).unwrap_err();
    assert!(e.to_string().contains("every field is 0"), "{e}");
    let bad = LookingParams {
        prior: Some(Tolerance {
            origin_mm: -2.0,
            ..TOLERANCE
        }),
        ..LookingParams::new(14, Choice::Random, 1)
    };
    let e = learn_by_looking(&b, &camera(1.0, 1), &[20], &bad).unwrap_err();
    assert!(e.to_string().contains("origin_mm = -2"), "{e}");
}

/// A TX90L body known by a chain schema learnt from 30 babbled looks (2 mm noise), its file
/// carrying the posterior, and that schema file.
pub(crate) fn learnt_from_few_looks() -> (bodyschema::body::Body, bodyschema::schema::Schema) {
    use bodyschema::observe::looking::Looker;
    use rand::SeedableRng;
    let b = body();
    let cam = camera(2.0, 3);
    let mut looker = Looker::new(&b.nominal, LookingParams::new(24, Choice::Random, 5)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut ws = b.workspace();
    let mut x = vec![0.0; b.nominal.n_outputs()];
    for q in looker.next(30).unwrap() {
        let l = bodyschema::observe::look(&b, &cam, &mut rng, &mut ws, &q, &mut x).unwrap();
        looker
            .add(&q, l.as_ref().map(|l| l.seen.as_slice()))
            .unwrap();
    }
    let file = looker.schema_file().unwrap();
    let body = bodyschema::body::Body::of_chain(&b.nominal)
        .schema(file.clone())
        .build()
        .unwrap();
    (body, file)
}

#[test]
fn a_reach_says_how_sure_the_schema_is_where_it_ends() {
    use bodyschema::body::{Body, RelaxParams};
    let (mut learnt, file) = learnt_from_few_looks();
    assert!(
        learnt.posterior().is_some(),
        "the schema file records its posterior"
    );
    // The posterior as the file holds it, rebuilt apart from the body.
    let post = file.posterior().unwrap().unwrap();
    let q0 = [0.3, -0.4, 1.1, 0.2, -0.7, 0.5];
    let target = learnt.fk(&q0).unwrap()[0];
    let tight = RelaxParams {
        reach_tolerance_mm: 0.05,
        ..RelaxParams::default()
    };
    learnt.set_relax_params(tight).unwrap();
    let r = learnt.reach(target).unwrap();
    assert!(r.reached(), "{:?}", r.verdict);
    let e = r
        .sureness
        .clone()
        .expect("a posterior gives the expected error");
    let at_end = post.predicted_error(&r.q).unwrap()[0];
    assert_eq!((e.sigma_mm, e.p95_mm), (at_end.sigma_mm, at_end.p95_mm));
    assert_eq!(e.tolerance_mm, 0.05);
    // 30 looks at 2 mm per axis leave far more than 0.05 mm at 95 %: unsure, though reached.
    assert!(e.p95_mm > 0.5 && e.p95_mm > e.sigma_mm, "{e:?}");
    assert!(r.unsure() && e.reason().unwrap().contains("beyond the tolerance"));
    // The imagined reach and the multi-point reach say the same at their own ends.
    let im = learnt.imagine(target, learnt.start(), 100.0).unwrap();
    let ie = im.reach.sureness.as_ref().unwrap();
    assert_eq!(
        ie.p95_mm,
        post.predicted_error(&im.reach.q).unwrap()[0].p95_mm
    );
    assert!(im.reach.unsure());
    let goals = learnt
        .goals_mm(vec![vec![target.map(|v| v * 1e3)]])
        .unwrap();
    let pr = learnt.reach_points(&goals).unwrap().remove(0);
    let pe = pr.sureness.as_ref().unwrap();
    assert_eq!(pe.p95_mm, post.predicted_error(&pr.q).unwrap()[0].p95_mm);
    assert!(pr.unsure());
    // A tolerance far beyond that error: sure.
    let loose = RelaxParams {
        reach_tolerance_mm: 50.0,
        ..RelaxParams::default()
    };
    learnt.set_relax_params(loose).unwrap();
    let r = learnt.reach(target).unwrap();
    let e = r.sureness.clone().unwrap();
    assert!(r.reached() && !r.unsure() && e.reason().is_none(), "{e:?}");
    assert_eq!(e.p95_mm, post.predicted_error(&r.q).unwrap()[0].p95_mm);
    // The exact body has no posterior: no figures, never unsure.
    let exact = Body::of_chain(&body().nominal).exact().build().unwrap();
    let r = exact.reach(exact.fk(&q0).unwrap()[0]).unwrap();
    assert!(r.sureness.is_none() && !r.unsure());
}

#[test]
fn a_marker_board_puts_three_points_its_lever_from_the_effector_on_the_description_and_truth() {
    let b = body();
    let board = b.with_marker_board(50.0).unwrap();
    assert_eq!(board.nominal.n_outputs(), 12);
    let names: Vec<&str> = board.nominal.point_names().collect();
    assert_eq!(names, ["tcp", "tcp+x", "tcp+y", "tcp+z"]);
    // The file's field gives the same body.
    let text = body_text().replacen("seed = 4", "seed = 4\nmarkers_mm = 50.0", 1);
    let from_file = RealBody::parse(&text, Path::new("body.toml")).unwrap();
    let (mut wn, mut wt, mut wf) = (
        board.nominal.workspace(),
        board.workspace(),
        from_file.workspace(),
    );
    let (mut xn, mut xt, mut xf) = ([0.0; 12], [0.0; 12], [0.0; 12]);
    let seen = babble_seen(&b, &camera(0.0, 1), 20, 3, None).unwrap();
    for q in seen.data.q.chunks_exact(b.nominal.dof()) {
        board.nominal.positions(&mut wn, q, &mut xn).unwrap();
        board.positions(&mut wt, q, &mut xt).unwrap();
        from_file.positions(&mut wf, q, &mut xf).unwrap();
        assert_eq!(xt, xf);
        for x in [&xn, &xt] {
            let arm = |k: usize| nalgebra::Vector3::from_fn(|i, _| x[3 * k + i] - x[i]);
            for k in 1..4 {
                assert!((arm(k).norm() - 0.05).abs() < 1e-9, "{}", arm(k).norm());
                for l in k + 1..4 {
                    assert!(arm(k).dot(&arm(l)).abs() < 1e-9);
                }
            }
        }
        // The truth's board is carried by the tool: the real tcp is where the nominal one is not.
        assert!((xt[0] - xn[0]).abs() + (xt[1] - xn[1]).abs() + (xt[2] - xn[2]).abs() > 1e-3);
    }
    for bad in ["0.0", "-5.0", "nan", "20000.0"] {
        let text = body_text().replacen("seed = 4", &format!("seed = 4\nmarkers_mm = {bad}"), 1);
        let e = RealBody::parse(&text, Path::new("body.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("body.toml") && e.contains("markers_mm"), "{e}");
    }
}

#[test]
fn a_marker_board_learns_the_body_from_the_same_looks_better_than_one_point() {
    // Four points a look give four times the coordinates: the error at the effector falls,
    // though the board's three points are numbers to learn too. Mean over 4 seeds of 30 looks.
    let b = body();
    let board = b.with_marker_board(50.0).unwrap();
    let (mut one, mut four) = (0.0, 0.0);
    for seed in 0..4 {
        let cam = camera(2.0, 300 + seed);
        let fresh = babble_seen(&b, &cam.clean(), 500, 9, None).unwrap();
        one += rmse_mm(
            &fitted(&b, &babble_seen(&b, &cam, 30, seed, None).unwrap()),
            &fresh,
        );
        let s = fitted(&board, &babble_seen(&board, &cam, 30, seed, None).unwrap());
        four += rmse_at_effector_mm(&s, &fresh);
    }
    eprintln!(
        "one point {:.3} mm, a board {:.3} mm (sums over 4 seeds)",
        one, four
    );
    assert!(
        four < 0.8 * one,
        "one point {one:.3} mm, a board {four:.3} mm"
    );
}

#[test]
fn a_looker_whose_first_frames_were_dropped_babbles_on_until_it_can_fit() {
    use bodyschema::observe::looking::Looker;
    let b = body();
    let least = LookingParams::default_initial(&b.nominal).unwrap();
    let mut looker = Looker::new(
        &b.nominal,
        LookingParams::new(least, Choice::Active(LookParams::default()), 1),
    )
    .unwrap();
    for q in looker.next(least).unwrap() {
        looker.add(&q, None).unwrap();
    }
    assert_eq!(looker.looks(), least);
    assert!(!looker.can_fit());
    // No fit is possible yet: the next looks are babbled, not an error.
    let more = looker.next(least).unwrap();
    assert_eq!(more.len(), least);
    let mut ws = b.workspace();
    let mut x = vec![0.0; b.nominal.n_outputs()];
    for q in &more {
        b.positions(&mut ws, q, &mut x).unwrap();
        looker.add(q, Some(&x)).unwrap();
    }
    assert!(looker.can_fit());
    let chosen = looker.next(2).unwrap();
    assert_eq!(chosen.len(), 2);
    assert!(
        looker.plan_ms_per_look() > 0.0,
        "the looks after a fit are chosen"
    );
}

/// Clean looks at the body with noise added that a depth camera at `eye` would make: `ray_mm`
/// along the line of sight and `across_mm` across it at 1 m, both growing as the distance
/// squared. The looks, and each sighting's covariance (9 values, m²).
fn seen_by_depth_camera(
    b: &RealBody,
    looks: usize,
    seed: u64,
    ray_mm: f64,
    across_mm: f64,
) -> (Observed, Vec<f64>) {
    use rand::{RngExt, SeedableRng};
    let eye = nalgebra::Vector3::new(1.6, -0.4, 0.9);
    let mut seen = babble_seen(b, &camera(0.0, 1).clean(), looks, seed, None).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xdeb7);
    let mut noise = Vec::new();
    for p in seen.data.x.chunks_exact_mut(3) {
        let v = nalgebra::Vector3::new(p[0], p[1], p[2]) - eye;
        let (z2, d) = (v.norm_squared(), v.normalize());
        let (sr, sa) = (ray_mm * 1e-3 * z2, across_mm * 1e-3 * z2);
        let g = nalgebra::Vector3::from_fn(|_, _| rng.sample::<f64, _>(rand_distr::StandardNormal));
        let along = g.dot(&d);
        let e = (g - d * along) * sa + d * (along * sr);
        for k in 0..3 {
            p[k] += e[k];
        }
        let c = nalgebra::Matrix3::identity() * (sa * sa) + d * d.transpose() * (sr * sr - sa * sa);
        noise.extend(c.transpose().iter());
    }
    (seen, noise)
}

#[test]
fn sightings_weighed_by_their_stated_covariance_learn_the_body_better_and_keep_the_band() {
    use bodyschema::schema::fit::{chain_schema_of, chain_schema_of_sightings};
    let b = body();
    let fresh = babble_seen(&b, &camera(0.0, 1).clean(), 100, 9, None).unwrap();
    let (mut ratios, mut inside, mut total) = (Vec::new(), 0, 0);
    for seed in 0..8 {
        let (seen, noise) = seen_by_depth_camera(&b, 60, 30 + seed, 4.0, 0.4);
        let plain = chain_schema_of(&seen.data, Some(&b.nominal)).unwrap();
        let weighed =
            chain_schema_of_sightings(&seen.data, Some(&noise), Some(&b.nominal)).unwrap();
        let (p, w) = (
            plain.chain_schema().unwrap(),
            weighed.chain_schema().unwrap(),
        );
        ratios.push(rmse_mm(w, &fresh) / rmse_mm(p, &fresh));
        let post = weighed.posterior().unwrap().expect("a posterior");
        let (i, t) = coverage_on(w, &post, &fresh);
        (inside, total) = (inside + i, total + t);
    }
    ratios.sort_by(f64::total_cmp);
    let coverage = inside as f64 / total as f64;
    eprintln!("weighed / plain error: {ratios:.3?}; weighed coverage {coverage:.4}");
    // Generalised least squares against ordinary: far below for a 10:1 ray.
    assert!(ratios[4] < 0.6, "weighed / plain error {ratios:.3?}");
    assert!(ratios[7] < 0.8, "weighed / plain error {ratios:.3?}");
    assert!(
        (0.90..=0.985).contains(&coverage),
        "the weighed fit's 95 % band held {:.1} % of the true errors",
        100.0 * coverage
    );
}

#[test]
fn the_same_covariance_for_every_sighting_weighs_as_none_and_a_bad_one_is_refused() {
    use bodyschema::schema::chain_fit::sighting_weights;
    use bodyschema::schema::fit::{chain_schema_of, chain_schema_of_sightings};
    let b = body();
    let seen = babble_seen(&b, &camera(2.0, 4), 40, 4, None).unwrap();
    let r = 3e-6;
    let iso = [r, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r];
    let noise: Vec<f64> = iso.repeat(seen.data.len());
    let w = sighting_weights(&noise).unwrap();
    let one = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    assert!(
        w.chunks_exact(9)
            .all(|f| f.iter().zip(&one).all(|(a, b)| (a - b).abs() < 1e-12))
    );
    let plain = chain_schema_of(&seen.data, Some(&b.nominal)).unwrap();
    let stated = chain_schema_of_sightings(&seen.data, Some(&noise), Some(&b.nominal)).unwrap();
    let (a, c) = (
        plain.chain_schema().unwrap().params(),
        stated.chain_schema().unwrap().params(),
    );
    let apart = crate::common::largest_difference(&a, &c);
    assert!(
        apart < 1e-7,
        "the same noise for all, stated or not: {apart} apart"
    );

    for (k, bad, why) in [
        (2, [r, 1e-7, 0.0, 0.0, r, 0.0, 0.0, 0.0, r], "symmetric"),
        (
            5,
            [r, 0.0, 0.0, 0.0, -r, 0.0, 0.0, 0.0, r],
            "positive definite",
        ),
        (
            7,
            [f64::NAN, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r],
            "covariance 7",
        ),
    ] {
        let mut n = noise.clone();
        n[9 * k..9 * k + 9].copy_from_slice(&bad);
        let e = chain_schema_of_sightings(&seen.data, Some(&n), Some(&b.nominal))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("covariance {k}")) && e.contains(why),
            "{e}"
        );
    }
    let e = chain_schema_of_sightings(&seen.data, Some(&noise[9..]), Some(&b.nominal))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("covariance values") && e.contains("each takes 9"),
        "{e}"
    );
}

/// A camera 1.8 m from the TX90L's base, looking at it along its −z.
fn depth_camera_pose() -> nalgebra::Isometry3<f64> {
    let eye = nalgebra::Point3::new(1.6, -0.4, 0.9);
    nalgebra::Isometry3::look_at_rh(&eye, &nalgebra::Point3::origin(), &nalgebra::Vector3::z())
        .inverse()
}

/// Covariances of sightings at `points` that a depth camera at `camera` would state: `a z^α`
/// across the ray and `b z^β` along it (m², z the depth in m).
fn stated_by_law(camera: &nalgebra::Isometry3<f64>, points: &[f64], law: [f64; 4]) -> Vec<f64> {
    let [a, alpha, b, beta] = law;
    let eye = nalgebra::Point3::from(camera.translation.vector);
    points
        .chunks_exact(3)
        .flat_map(|p| {
            let p = nalgebra::Point3::new(p[0], p[1], p[2]);
            let z = -camera.inverse_transform_point(&p).z;
            let d = (p - eye).normalize();
            let (off, on) = (a * z.powf(alpha), b * z.powf(beta));
            let c = nalgebra::Matrix3::identity() * off + d * d.transpose() * (on - off);
            c.transpose().iter().copied().collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn the_sighting_noise_model_recovers_a_depth_cameras_law_and_its_looks_come_nearer() {
    use bodyschema::observe::active::{SightingNoise, next_looks_seen_by};
    let b = body();
    let seen = babble_seen(&b, &camera(2.0, 8), 60, 3, None).unwrap();
    let pose = depth_camera_pose();
    let law = [4e-8, 2.0, 1e-6, 6.0];
    let noise = stated_by_law(&pose, &seen.data.x, law);
    let model = SightingNoise::fit(&pose, &seen.data.x, &noise).expect("a model");
    for z in [0.8, 1.5, 2.5] {
        let (on, off) = model.variances(z);
        let (want_on, want_off) = (law[2] * z.powf(law[3]), law[0] * z.powf(law[1]));
        assert!(
            (on / want_on - 1.0).abs() < 1e-9 && (off / want_off - 1.0).abs() < 1e-9,
            "at {z} m: {on:e} / {off:e} m², the law {want_on:e} / {want_off:e}"
        );
    }
    assert!(SightingNoise::fit(&pose, &seen.data.x[..21], &noise[..63]).is_none());

    // Far sightings tell little: looks chosen knowing it bring the effector nearer the camera.
    let s = fitted(&b, &seen);
    let post = Posterior::of_fit(&s, &seen.data.q, &seen.data.x).unwrap();
    let limits = b.nominal.limits();
    let depth_of = |q: &[f64]| {
        let mut x = vec![0.0; 3];
        s.forward(&mut s.workspace(), q, &mut x);
        -pose
            .inverse_transform_point(&nalgebra::Point3::new(x[0], x[1], x[2]))
            .z
    };
    for seed in 0..3 {
        let lp = LookParams {
            candidates: 300,
            seed,
            ..LookParams::default()
        };
        let mean_depth = |m: Option<&SightingNoise>| {
            let chosen = next_looks_seen_by(&post, &limits, None, 5, &lp, &|_| true, m).unwrap();
            chosen.iter().map(|c| depth_of(&c.q)).sum::<f64>() / 5.0
        };
        let (told, blind) = (mean_depth(Some(&model)), mean_depth(None));
        eprintln!("seed {seed}: the effector {told:.3} m deep told of the noise, {blind:.3} m not");
        assert!(
            told < blind - 0.1,
            "seed {seed}: chosen looks' effector {told:.3} m deep told of the noise, {blind:.3} m not"
        );
    }
}

#[test]
fn a_looks_information_weighs_its_points_by_their_stated_covariance() {
    use bodyschema::schema::uncertainty::{look_information, look_information_seen};
    let b = body();
    let s = fitted(&b, &babble_seen(&b, &camera(2.0, 5), 40, 5, None).unwrap());
    let q: Vec<f64> = b
        .nominal
        .limits()
        .iter()
        .map(|l| 0.3 * l.min + 0.7 * l.max)
        .collect();
    let sigma = 2e-3;
    let r = sigma * sigma;
    let plain = look_information(&s, &q).unwrap();
    let iso = look_information_seen(
        &s,
        &q,
        Some((&[r, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r], sigma)),
    )
    .unwrap();
    assert!((&iso - &plain).abs().max() < 1e-9 * plain.abs().max());
    // Loose along z: what the look tells is less, by a positive semidefinite amount, and it is
    // the x and y rows' information alone in the limit.
    let loose = [r, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, 1e6 * r];
    let less = &plain - look_information_seen(&s, &q, Some((&loose, sigma))).unwrap();
    let least = nalgebra::SymmetricEigen::new(less.clone())
        .eigenvalues
        .min();
    assert!(least > -1e-9 * plain.abs().max(), "{least}");
    assert!(
        less.trace() > 0.1 * plain.trace() / 3.0,
        "{} of {}",
        less.trace(),
        plain.trace()
    );
    let e = look_information_seen(&s, &q, Some((&loose[..8], sigma)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("covariance values"), "{e}");
}
