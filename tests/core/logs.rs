//! Logs of what peers cause: a few lines a second per cause with a count of the rest, and never
//! more than 200 bytes of a peer's text in one.

use std::time::{Duration, Instant};

use bodyschema::logs::{PEER_ECHO_BYTES, Throttle, clip, clip_to};

#[test]
fn clip_cuts_a_peers_text_and_escapes_control_characters() {
    assert_eq!(clip("joint_1"), "joint_1");
    let long = "é".repeat(1000);
    let c = clip(&long);
    let kept = c.split('…').next().unwrap();
    assert!(kept.len() <= PEER_ECHO_BYTES && kept.len() >= PEER_ECHO_BYTES - 1);
    assert!(long.starts_with(kept), "cut inside a character");
    assert!(c.ends_with("(2000 bytes in all)"), "{c}");
    // A newline or escape would forge a line or colour the terminal.
    let forged = clip("a\nERROR fake\r\x1b[31m");
    assert_eq!(forged, "a\\nERROR fake\\r\\u{1b}[31m");
    assert!(clip_to(&"\n".repeat(300), 10).len() < 40);
}

#[test]
fn a_throttle_lets_a_few_lines_a_second_through_per_cause_and_counts_the_rest() {
    let t = Throttle::new(5);
    let t0 = Instant::now();
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    // A flood of 10,000 lines in 0.9 s: 5 through.
    let through = (0..10_000)
        .filter(|i| t.admit("goal frame_id", at(i / 12), "dropped").is_some())
        .count();
    assert_eq!(through, 5);
    // Another cause has its own budget.
    assert!(t.admit("joint_states name", at(900), "other").is_some());
    // Nothing to tell yet: the second is not over.
    assert!(t.flush(at(950)).is_empty());
    // The next line after the second says how many were held back.
    let l = t.admit("goal frame_id", at(1000), "dropped").unwrap();
    assert!(l.starts_with("dropped (9995 more like it"), "{l}");
    assert!(t.admit("goal frame_id", at(1001), "dropped").is_some());
    // A flood that stops is told by flush once its second is over.
    for i in 0..100 {
        t.admit("goal frame_id", at(1002 + i), "dropped");
    }
    assert!(t.flush(at(1500)).is_empty());
    let told = t.flush(at(2001));
    assert_eq!(told.len(), 1, "{told:?}");
    assert!(
        told[0].starts_with("goal frame_id: 97 more lines"),
        "{told:?}"
    );
    assert!(t.flush(at(3000)).is_empty(), "told twice");
    // drain tells what is held whether or not its second is over.
    for _ in 0..7 {
        t.admit("pose", at(3000), "x");
    }
    assert_eq!(
        t.drain(),
        vec!["pose: 2 more lines like the last, not shown (at most 5 a second)"]
    );
}

#[test]
fn invented_causes_cannot_grow_a_throttle_without_bound() {
    let t = Throttle::new(1);
    let now = Instant::now();
    // A peer that makes every line a new cause shares one budget past the table's size.
    let through = (0..100_000)
        .filter(|i| t.admit(&format!("cause {i}"), now, "x").is_some())
        .count();
    assert!(through <= 300, "{through} lines through");
    let told = t.drain();
    assert_eq!(told.len(), 1, "{told:?}");
    assert!(told[0].starts_with("(other causes): "), "{told:?}");
}
