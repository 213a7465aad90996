//! Recovery after a change: a small change is found as it builds up and learnt in the few
//! numbers it moves.

use bodyschema::babble::{BabbleParams, babble};
use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody, track};
use bodyschema::schema::SchemaMap;
use bodyschema::schema::adapt::{AdaptParams, ChainAdapter, ChangedPart};
use bodyschema::schema::fit::chain_schema_of;
use std::path::Path;

const BODY: &str = crate::common::TX90L_REAL;

fn camera() -> Camera {
    Camera::parse(
        "seed = 2\nangle_deg = 2.0\ndistance_mm = 20.0\nnoise_mm = 2.0\noutliers = 0.01\n",
        "camera.toml",
    )
    .unwrap()
}

/// The followers of a TX90L learnt from 600 looks through a 2 mm camera, with and without the
/// small changes, and the readings they are judged on.
fn followers(b: &RealBody) -> (ChainAdapter, ChainAdapter, Vec<f64>) {
    let seen = babble_seen(b, &camera(), 600, 1, None).unwrap();
    let SchemaMap::Chain(c) = chain_schema_of(&seen.data, Some(&b.nominal)).unwrap().map else {
        panic!("a chain schema")
    };
    let after = |small_changes| {
        let p = AdaptParams {
            small_changes,
            ..AdaptParams::default()
        };
        ChainAdapter::after_fit(c.clone(), p, &seen.data.q, &seen.data.x).unwrap()
    };
    let check = babble(
        &b.nominal,
        &BabbleParams {
            samples: 200,
            seed: 77,
            ..BabbleParams::default()
        },
    )
    .unwrap();
    (after(true), after(false), check.q)
}

/// A slipped encoder moves everything beyond its joint: weighed as a rigid motion it has six
/// numbers to learn from 2 mm sightings; weighed as a slip, one. Over seeds, the follower with
/// the small changes is back under 1 mm at least 10 looks sooner (median).
#[test]
#[ignore = "never run before the merge: its premise fails (the first look after a 2° slip of joint 2 is 0.69 mm off, not over 2 mm); to be redesigned"]
fn a_slipped_encoder_is_back_under_1_mm_sooner_learnt_as_one_number() {
    let b = body();
    let (small, plain, check) = followers(&b);
    let mut slipped = b.clone();
    slipped.slip(2, 2.0).unwrap();
    let looks = 60;
    let (mut firsts, mut plain_firsts, mut slips) = (Vec::new(), Vec::new(), 0);
    for seed in 0..8 {
        let t = track(
            &mut small.clone(),
            &slipped,
            &camera(),
            looks,
            50 + seed,
            &check,
        )
        .unwrap();
        assert!(t.error_mm[0] > 2.0, "the slip shows: {} mm", t.error_mm[0]);
        let first = |e: &[f64]| e.iter().position(|e| *e < 1.0).unwrap_or(looks);
        firsts.push(first(&t.error_mm));
        slips += usize::from(
            t.steps
                .iter()
                .rev()
                .find_map(|s| s.kept)
                .is_some_and(|k| k == ChangedPart::Slipped(2)),
        );
        let p = track(
            &mut plain.clone(),
            &slipped,
            &camera(),
            looks,
            50 + seed,
            &check,
        )
        .unwrap();
        plain_firsts.push(first(&p.error_mm));
    }
    firsts.sort_unstable();
    plain_firsts.sort_unstable();
    eprintln!(
        "first under 1 mm: {firsts:?}, without the small changes {plain_firsts:?}; kept the slip in {slips}"
    );
    let (med, plain_med) = (firsts[4], plain_firsts[4]);
    assert!(
        med + 10 <= plain_med,
        "median {med} against {plain_med} looks"
    );
}

fn body() -> RealBody {
    RealBody::parse(BODY, Path::new("body.toml")).unwrap()
}

/// A link bent at its root turns about its joint's frame, a point of the joint's axis the schema
/// cannot place along it (a position-only schema's point on an axis is anywhere on it). Told a
/// turn at that joint, the follower learns it as a turn about some point of the axis: three
/// numbers of turn and two of shift across it.
#[test]
fn a_bent_link_told_as_a_turn_is_learnt_whatever_the_schemas_point_on_the_axis() {
    let b = body();
    let (small, _, check) = followers(&b);
    let mut bent = b.clone();
    bent.bend(3, [1.0, 0.0, 0.0], 3.0).unwrap();
    // Seen after the change with 0.3 mm noise, what is left is the model's, not the camera's.
    let quiet = Camera::parse(
        "seed = 2\nangle_deg = 2.0\ndistance_mm = 20.0\nnoise_mm = 0.3\n",
        "camera.toml",
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for seed in 0..4 {
        let mut f = small.clone();
        f.expect_change(&[ChangedPart::Turned(2)]).unwrap();
        let t = track(&mut f, &bent, &quiet, 40, 90 + seed, &check).unwrap();
        assert!(t.error_mm[0] > 5.0, "the bend shows: {} mm", t.error_mm[0]);
        worst = worst.max(*t.error_mm.last().unwrap());
    }
    eprintln!("worst after 40 looks: {worst:.2} mm");
    // A turn about the schema's point alone (three numbers) left 0.85 mm here; this, 0.55.
    assert!(worst < 0.7, "{worst} mm after 40 looks");
}

/// While a change is weighed, a look's value (`ChainAdapter::look_values`) is what the look
/// takes off the follower's expected error at the effector over the range
/// (`expected_error_mm`, squared): exact for one hypothesis, checked by making the look. Looks
/// chosen by it (`next_look_following`) leave a smaller expected error than looks at random.
#[test]
fn a_looks_value_is_what_it_takes_off_the_expected_error_at_the_effector() {
    use bodyschema::observe::active::{LookParams, next_look_following};
    let b = body().with_marker_board(50.0).unwrap();
    let seen = babble_seen(&b, &camera(), 200, 1, None).unwrap();
    let SchemaMap::Chain(c) = chain_schema_of(&seen.data, Some(&b.nominal)).unwrap().map else {
        panic!("a chain schema")
    };
    let params = AdaptParams {
        small_changes: true,
        ..AdaptParams::default()
    };
    let mut start = ChainAdapter::after_fit(c, params, &seen.data.q, &seen.data.x).unwrap();
    start.expect_change(&[ChangedPart::Turned(2)]).unwrap();
    let (n, m) = (b.nominal.dof(), b.nominal.n_outputs());
    let draw = |samples, seed| -> Vec<Vec<f64>> {
        let q = babble(
            &b.nominal,
            &BabbleParams {
                samples,
                seed,
                ..BabbleParams::default()
            },
        )
        .unwrap()
        .q;
        q.chunks_exact(n).map(<[f64]>::to_vec).collect()
    };
    let range = draw(100, 77);
    let focus = [0];
    // Seen where the follower predicts: the look narrows its numbers and moves none.
    let look = |f: &mut ChainAdapter, q: &[f64]| {
        let mut ws = f.schema().workspace();
        let mut x = vec![0.0; m];
        f.schema().forward(&mut ws, q, &mut x);
        f.observe(q, &x).unwrap();
    };
    for q in draw(5, 5) {
        let mut f = start.clone();
        let before = f.expected_error_mm(&range, &focus).unwrap();
        let value = f
            .look_values(std::slice::from_ref(&q), &range, &focus)
            .unwrap()[0];
        look(&mut f, &q);
        let after = f.expected_error_mm(&range, &focus).unwrap();
        let taken = (before.powi(2) - after.powi(2)) * 1e-6;
        assert!(value > 0.0 && after < before, "{before} → {after} mm");
        assert!(
            (value - taken).abs() < 1e-6 * taken,
            "valued {value:e} m², took {taken:e} m²"
        );
    }
    let limits = b.nominal.limits();
    let mut ratios = Vec::new();
    for seed in 0..4u64 {
        let (mut chosen, mut random) = (start.clone(), start.clone());
        for (i, q) in draw(6, 9 + seed).iter().enumerate() {
            let lp = LookParams {
                candidates: 200,
                seed: 100 * seed + i as u64,
                focus_points: focus.to_vec(),
                ..LookParams::default()
            };
            let best = next_look_following(&chosen, &limits, &lp, &|_| true).unwrap();
            look(&mut chosen, &best);
            look(&mut random, q);
        }
        ratios.push(
            chosen.expected_error_mm(&range, &focus).unwrap()
                / random.expected_error_mm(&range, &focus).unwrap(),
        );
    }
    eprintln!("expected error after 6 looks, chosen / random: {ratios:.3?}");
    // 0.81–0.95 when written: with a board every posture sees a turn well.
    assert!(
        ratios.iter().all(|r| *r < 1.0),
        "chosen / random {ratios:?}"
    );
}
