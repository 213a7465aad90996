//! Helpers shared by the integration tests.
#![allow(dead_code)]

use bodyschema::kinematics::{Chain, builtin};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn chain(robot: &str, chain: &str) -> Chain {
    Chain::named(builtin::load(robot).unwrap(), chain).unwrap()
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A uniform random posture inside the chain's limits.
pub fn random_posture(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
    chain
        .limits()
        .iter()
        .map(|l| l.min + l.span() * rng.random::<f64>())
        .collect()
}

/// The largest difference between two slices' values, side by side.
pub fn largest_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f64::max)
}

pub fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|d| d.to_radians()).collect()
}

pub fn positions(chain: &Chain, q: &[f64]) -> Vec<f64> {
    let mut ws = chain.workspace();
    let mut x = vec![0.0; chain.n_outputs()];
    chain.positions(&mut ws, q, &mut x).unwrap();
    x
}

/// Central-difference Jacobian (`n_out × q.len()`) of `f` at `q`.
pub fn finite_difference_jacobian(
    mut f: impl FnMut(&[f64], &mut [f64]),
    q: &[f64],
    n_out: usize,
    h: f64,
) -> nalgebra::DMatrix<f64> {
    let mut fd = nalgebra::DMatrix::zeros(n_out, q.len());
    let (mut xp, mut xm) = (vec![0.0; n_out], vec![0.0; n_out]);
    let mut qp = q.to_vec();
    for i in 0..q.len() {
        qp[i] = q[i] + h;
        f(&qp, &mut xp);
        qp[i] = q[i] - h;
        f(&qp, &mut xm);
        qp[i] = q[i];
        for r in 0..n_out {
            fd[(r, i)] = (xp[r] - xm[r]) / (2.0 * h);
        }
    }
    fd
}

/// A TCP port free on 127.0.0.1 now (the kernel's pick), for a Zenoh peer to listen on.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `tcp/127.0.0.1:<a free port>`, a Zenoh endpoint.
pub fn free_endpoint() -> String {
    format!("tcp/127.0.0.1:{}", free_port())
}

/// A child process SIGKILLed and reaped when dropped, so that a failed test leaves none behind.
pub struct Killed(pub std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A TX90L whose joints sit off its description (encoders 0.3°, origins 2 mm and 0.3°), seen
/// at its tcp: a real-body file.
pub const TX90L_REAL: &str = r#"
robot = "staubli-tx90l"
points = ["tcp"]
seed = 4
[deviations]
zero_offset_sigma_deg = 0.3
origin_sigma_mm = 2.0
origin_sigma_deg = 0.3
"#;
