//! Writing a schema file: each kind's tensors and metadata.

use std::collections::HashMap;

use serde::Serialize;

use super::*;

pub(super) type Tensors = Vec<(String, Vec<usize>, Vec<u8>)>;

pub(super) fn mlp_tensors(
    net: &Network,
    prefix: &str,
    tensors: &mut Tensors,
    meta: &mut HashMap<String, String>,
) {
    for (i, l) in net.layers.iter().enumerate() {
        let (r, c) = l.weights.shape();
        let row_major: Vec<f64> = (0..r)
            .flat_map(|i| l.weights.row(i).iter().copied().collect::<Vec<_>>())
            .collect();
        tensors.push((
            format!("{prefix}layer{i}.weight"),
            vec![r, c],
            f64_bytes(&row_major),
        ));
        tensors.push((
            format!("{prefix}layer{i}.bias"),
            vec![r],
            f64_bytes(l.bias.as_slice()),
        ));
    }
    for (name, s) in [("input", &net.input), ("output", &net.output)] {
        tensors.push((
            format!("{prefix}{name}.offset"),
            vec![s.offset.len()],
            f64_bytes(&s.offset),
        ));
        tensors.push((
            format!("{prefix}{name}.scale"),
            vec![s.scale.len()],
            f64_bytes(&s.scale),
        ));
    }
    let acts: Vec<&str> = net.layers.iter().map(|l| l.activation.name()).collect();
    meta.insert(format!("{prefix}activations"), json(&acts));
    meta.insert(format!("{prefix}layers"), json(&net.sizes()));
    if net.encoding.iter().any(|&e| e != JointEncoding::Linear) {
        let enc: Vec<&str> = net.encoding.iter().map(|e| e.name()).collect();
        meta.insert(format!("{prefix}input_encoding"), json(&enc));
    }
}

pub(super) fn chain_tensors(
    c: &ChainSchema,
    tensors: &mut Tensors,
    meta: &mut HashMap<String, String>,
) {
    let n = c.dof();
    let axes: Vec<f64> = c
        .joints
        .iter()
        .flat_map(|j| j.axis.iter().copied())
        .collect();
    let points: Vec<f64> = c
        .joints
        .iter()
        .flat_map(|j| j.point.iter().copied())
        .collect();
    let eff: Vec<f64> = c
        .effectors
        .iter()
        .flat_map(|e| e.point.iter().copied())
        .collect();
    tensors.push(("joint.axis".into(), vec![n, 3], f64_bytes(&axes)));
    tensors.push(("joint.point".into(), vec![n, 3], f64_bytes(&points)));
    tensors.push((
        "effector.point".into(),
        vec![c.effectors.len(), 3],
        f64_bytes(&eff),
    ));
    let header = ChainHeader {
        joint_kinds: c.joints.iter().map(|j| j.kind).collect(),
        moved_by: c.effectors.iter().map(|e| e.moved_by).collect(),
    };
    meta.insert("chain_schema".into(), json(&header));
}

pub(super) fn json<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("serialisable")
}
