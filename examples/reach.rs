//! Reach with the iCub's shipped kinematic-chain schema and check where the true hand ends.
//! `cargo run --release --example reach`

use bodyschema::body::Body;

fn main() -> bodyschema::Result<()> {
    // The right arm and torso, known by the shipped schema; the description judges the result.
    let body = Body::builtin("icub")
        .chain("right_arm_torso")
        .shipped()
        .build()?;
    let target = [-0.30, 0.10, 0.05]; // m, the iCub's root frame
    let r = body.reach(target)?;
    println!(
        "{:?}; the true palm is {:.4} mm from the target",
        r.verdict,
        r.true_miss_m(target) * 1e3
    );
    Ok(())
}
