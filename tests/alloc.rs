//! A reach allocates nothing while it runs: a counting global allocator watches a warmed-up
//! relaxation, learnt and exact, one arm and two.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use bodyschema::kinematics::builtin;
use bodyschema::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use bodyschema::pmp::*;
use bodyschema::schema::shipped;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_warm_reach_allocates_nothing() {
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    for (arms, knowledge) in [
        (Arms::Right, Knowledge::Schema(Box::new(schema.clone()))),
        (Arms::Right, Knowledge::Exact),
        (Arms::Both, Knowledge::Schema(Box::new(schema.clone()))),
    ] {
        let net = preset::two_arms(
            &model,
            arms,
            &knowledge,
            ArmsAdmittance::default(),
            true,
            &[],
        )
        .unwrap();
        let q0 = preset::icub_start(&net);
        let mut attractors = vec![
            Attractor::new(
                &net,
                "r_palm",
                [-300.0, 60.0, 30.0],
                Stiffness::Isotropic(1.0),
            )
            .unwrap(),
        ];
        if arms == Arms::Both {
            attractors.push(
                Attractor::new(
                    &net,
                    "l_palm",
                    [-300.0, -60.0, 30.0],
                    Stiffness::Isotropic(1.0),
                )
                .unwrap(),
            );
        }
        let fields = Fields {
            attractors,
            joint: JointField::default(),
        };
        let params = RelaxParams::default();
        let mut relax = Relaxation::new(&net);
        relax.relax(&fields, &q0, &params, None).unwrap();
        let before = ALLOCS.load(Ordering::SeqCst);
        let s = relax.relax(&fields, &q0, &params, None).unwrap();
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(s.verdict, Verdict::Reached);
        assert_eq!(
            after - before,
            0,
            "{arms:?}: {} allocations in a warm reach",
            after - before
        );
    }
}
