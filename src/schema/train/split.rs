//! The random split of a data set into training, validation and test sets, scaled to network
//! units.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::{Prepared, Samples, SplitSizes};
use crate::babble::Dataset;
use crate::error::{Error, Result};
use crate::schema::mlp::{Encoder, JointEncoding, Scaling, encoded_width};

impl Prepared {
    /// Draw a random split of `data` (seeded) and scale it: inputs to [-1, 1] over the training
    /// range, outputs centred with one common scale (so the loss is isotropic in metres).
    pub fn split(data: &Dataset, sizes: SplitSizes, seed: u64) -> Result<Prepared> {
        let linear = vec![JointEncoding::Linear; data.n_joints()];
        Prepared::split_scaled(data, sizes, seed, None, &linear)
    }

    /// The same split with the joints entering as `encoding` says, and in a given (input,
    /// output) scaling when there is one, e.g. that of a network to continue training from,
    /// whose weights only mean something in their own units.
    pub fn split_scaled(
        data: &Dataset,
        sizes: SplitSizes,
        seed: u64,
        scaling: Option<(&Scaling, &Scaling)>,
        encoding: &[JointEncoding],
    ) -> Result<Prepared> {
        check_split(data, sizes, encoding)?;
        let mut idx: Vec<usize> = (0..data.len()).collect();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let (tr, rest) = idx.split_at(sizes.train);
        let (va, rest) = rest.split_at(sizes.val);
        let te = &rest[..sizes.test];
        let (input, output) = match scaling {
            Some((i, o)) => given_scaling(data, i, o)?,
            None => fitted_scaling(data, tr, encoding),
        };
        let take = |ids: &[usize]| samples(data, ids, encoding, &input, &output);
        Ok(Prepared {
            train: take(tr),
            val: take(va),
            test: take(te),
            input,
            output,
            encoding: encoding.to_vec(),
        })
    }
}

/// Whether `encoding` has one entry per joint and the data set holds the split.
fn check_split(data: &Dataset, sizes: SplitSizes, encoding: &[JointEncoding]) -> Result<()> {
    let n = data.len();
    if encoding.len() != data.n_joints() {
        return Err(Error::Invalid(format!(
            "an input encoding of {} joints for a data set of {}",
            encoding.len(),
            data.n_joints()
        )));
    }
    let need = sizes.train + sizes.val + sizes.test;
    if n == 0 {
        return Err(Error::Invalid("the data set has no samples".into()));
    }
    if sizes.train == 0 || sizes.val == 0 || sizes.test == 0 || need > n {
        return Err(Error::Invalid(format!(
            "split {}/{}/{} (train/val/test) needs at least one sample in each part and \
             {need} in all; the data set has {n}",
            sizes.train, sizes.val, sizes.test
        )));
    }
    Ok(())
}

/// A given (input, output) scaling, checked to fit the data set and to have one common output
/// scale.
fn given_scaling(data: &Dataset, i: &Scaling, o: &Scaling) -> Result<(Scaling, Scaling)> {
    let (nj, no) = (data.n_joints(), data.n_outputs());
    if i.offset.len() != nj || o.offset.len() != no {
        return Err(Error::Invalid(format!(
            "a scaling for {} inputs and {} outputs, but the data set has {nj} and {no}",
            i.offset.len(),
            o.offset.len()
        )));
    }
    if o.scale.iter().any(|&v| v != o.scale[0]) {
        return Err(Error::Invalid(format!(
            "the output scaling {:?} is not one common scale, so the loss would not be \
             isotropic in metres",
            o.scale
        )));
    }
    Ok((i.clone(), o.clone()))
}

/// The scaling fitted to the training samples `tr`: each linear joint to [-1, 1] over its
/// range, the outputs centred on their mean with the largest coordinate's standard deviation.
fn fitted_scaling(data: &Dataset, tr: &[usize], encoding: &[JointEncoding]) -> (Scaling, Scaling) {
    let (nj, no) = (data.n_joints(), data.n_outputs());
    let mut lo = vec![f64::INFINITY; nj];
    let mut hi = vec![f64::NEG_INFINITY; nj];
    let mut mean = vec![0.0; no];
    for &i in tr {
        for (k, &v) in data.joints_of(i).iter().enumerate() {
            lo[k] = lo[k].min(v);
            hi[k] = hi[k].max(v);
        }
        for (k, &v) in data.positions_of(i).iter().enumerate() {
            mean[k] += v / tr.len() as f64;
        }
    }
    let mut var: f64 = 0.0;
    for (k, m) in mean.iter().enumerate() {
        let v = tr
            .iter()
            .map(|&i| (data.positions_of(i)[k] - m).powi(2))
            .sum::<f64>()
            / tr.len() as f64;
        var = var.max(v);
    }
    let sd = var.sqrt().max(1e-9);
    (
        Scaling {
            offset: lo
                .iter()
                .zip(&hi)
                .zip(encoding)
                .map(|((a, b), e)| match e {
                    JointEncoding::Linear => 0.5 * (a + b),
                    JointEncoding::Periodic => 0.0,
                })
                .collect(),
            scale: lo
                .iter()
                .zip(&hi)
                .zip(encoding)
                .map(|((a, b), e)| match e {
                    JointEncoding::Linear if b > a => 2.0 / (b - a),
                    _ => 1.0,
                })
                .collect(),
        },
        Scaling {
            offset: mean,
            scale: vec![sd; no],
        },
    )
}

/// The samples `ids` encoded and scaled to network units.
fn samples(
    data: &Dataset,
    ids: &[usize],
    encoding: &[JointEncoding],
    input: &Scaling,
    output: &Scaling,
) -> Samples {
    let enc = Encoder {
        encoding,
        offset: &input.offset,
        scale: &input.scale,
    };
    let nf = encoded_width(encoding);
    Samples {
        u: ids
            .iter()
            .flat_map(|&i| {
                let mut u = vec![0.0; nf];
                enc.encode(data.joints_of(i), &mut u);
                u
            })
            .collect(),
        z: ids
            .iter()
            .flat_map(|&i| {
                data.positions_of(i)
                    .iter()
                    .enumerate()
                    .map(|(k, v)| (v - output.offset[k]) / output.scale[k])
                    .collect::<Vec<_>>()
            })
            .collect(),
        n_in: nf,
        n_out: data.n_outputs(),
    }
}
