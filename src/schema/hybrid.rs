//! The hybrid schema: a kinematic-chain schema for what a rigid chain explains, plus a small
//! MLP for the residual it does not (elastic sag, a cable's pull): x(q) = chain(q) + mlp(q).

use super::chain::{ChainSchema, ChainSchemaWorkspace};
use super::mlp::{NetWorkspace, Network};

/// A chain schema and the network of its residual (same joints in, same points out, m).
#[derive(Debug, Clone, PartialEq)]
pub struct HybridSchema {
    /// The chain schema: what a rigid chain explains.
    pub chain: ChainSchema,
    /// The MLP of what the chain leaves: joints in, a correction to every coordinate out (m).
    pub residual: Network,
}

/// Scratch state of a hybrid evaluation.
#[derive(Debug, Clone)]
pub struct HybridWorkspace {
    chain: ChainSchemaWorkspace,
    net: NetWorkspace,
    x: Vec<f64>,
    jac: nalgebra::DMatrix<f64>,
}

impl HybridSchema {
    /// Scratch state sized for this schema, to reuse across evaluations.
    pub fn workspace(&self) -> HybridWorkspace {
        let m = self.chain.n_outputs();
        HybridWorkspace {
            chain: self.chain.workspace(),
            net: self.residual.workspace(),
            x: vec![0.0; m],
            jac: nalgebra::DMatrix::zeros(m, self.chain.dof()),
        }
    }

    /// Positions (m), three per point.
    pub fn forward(&self, ws: &mut HybridWorkspace, q: &[f64], x: &mut [f64]) {
        self.chain.forward(&mut ws.chain, q, x);
        self.residual.forward(&mut ws.net, q, &mut ws.x);
        for (a, b) in x.iter_mut().zip(&ws.x) {
            *a += b;
        }
    }

    /// Positions and the Jacobian, row-major (3·points × dof): the chain's exact one plus the
    /// network's from its weights.
    pub fn jacobian(&self, ws: &mut HybridWorkspace, q: &[f64], x: &mut [f64], jac: &mut [f64]) {
        self.chain.jacobian(&mut ws.chain, q, x, jac);
        self.residual
            .jacobian(&mut ws.net, q, &mut ws.x, &mut ws.jac);
        let n = self.chain.dof();
        for (r, a) in x.iter_mut().enumerate() {
            *a += ws.x[r];
            for c in 0..n {
                jac[r * n + c] += ws.jac[(r, c)];
            }
        }
    }
}
