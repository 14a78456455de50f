//! Dueling Q-network head (Wang et al. 2016): `Q(s, a) = V(s) + A(s, a) - mean_k A(s, k)`.
//!
//! The network is an ordinary [`Mlp`] (the "raw net") so the learner's
//! forward, backward, Adam, soft-update and publishing code stays unchanged.
//! Its sizes are `[obs, h_1, .., h_{L-1}, 2s, 1 + n]` with `s = h_L`: the
//! `2s` layer holds the value stream (units `0..s`) and the advantage stream
//! (units `s..2s`) side by side, and the output is `V` (row 0) followed by
//! `A_1..A_n`. The last layer is block structured: row 0 may only read the
//! value stream and rows `1..=n` only the advantage stream. The cross-block
//! weights are zeroed at init and their gradients zeroed every step, and since
//! Adam's update is zero while a parameter's moments and gradient are all zero,
//! they stay exactly zero for the whole of training.
//!
//! Actors do not need the head: [`DuelingHead::collapse`] folds it into a
//! plain `n`-output [`Mlp`] that computes the same Q-values.

use rand::Rng;

use super::{Mlp, NnError};

/// Raw-net sizes `[obs, h_1, .., h_{L-1}, 2 h_L, 1 + n_actions]` for a dueling network.
pub fn raw_sizes(
    obs_dim: usize,
    hidden: &[usize],
    n_actions: usize,
) -> Result<Vec<usize>, NnError> {
    let mut sizes = acting_sizes(obs_dim, hidden, n_actions)?;
    *sizes.last_mut().expect("acting_sizes is never empty") = 1 + n_actions;
    Ok(sizes)
}

/// Sizes `[obs, h_1, .., h_{L-1}, 2 h_L, n_actions]` of the plain net [`DuelingHead::collapse`] builds.
pub fn acting_sizes(
    obs_dim: usize,
    hidden: &[usize],
    n_actions: usize,
) -> Result<Vec<usize>, NnError> {
    let Some((&stream, trunk)) = hidden.split_last() else {
        return Err(NnError::InvalidHyperparameter(
            "a dueling network needs at least one hidden layer".into(),
        ));
    };
    if obs_dim == 0 || n_actions == 0 || hidden.contains(&0) {
        return Err(NnError::InvalidHyperparameter(format!(
            "dueling sizes must be positive: obs {obs_dim}, hidden {hidden:?}, actions {n_actions}"
        )));
    }
    let mut sizes = Vec::with_capacity(hidden.len() + 2);
    sizes.push(obs_dim);
    sizes.extend_from_slice(trunk);
    sizes.extend([2 * stream, n_actions]);
    Ok(sizes)
}

/// A fresh raw net: [`Mlp::new`] with the cross-block weights of the last layer zeroed.
pub fn init<R: Rng + ?Sized>(sizes: &[usize], rng: &mut R) -> Result<Mlp, NnError> {
    let mut net = Mlp::new(sizes, rng)?;
    DuelingHead::for_net(&net)?.mask(&mut net)?;
    Ok(net)
}

/// Shape of a dueling head: how to turn a raw net's `1 + n` outputs into `n` Q-values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DuelingHead {
    n_actions: usize,
    stream: usize,
}

impl DuelingHead {
    /// The head of a raw net whose last two sizes are `2s` and `1 + n` (`s, n >= 1`).
    pub fn for_net(net: &Mlp) -> Result<Self, NnError> {
        // At least input, the 2s stream layer and the output: the streams need a hidden layer.
        match *net.sizes() {
            [_, .., two_s, out] if two_s >= 2 && two_s % 2 == 0 && out >= 2 => Ok(Self {
                n_actions: out - 1,
                stream: two_s / 2,
            }),
            ref sizes => Err(NnError::Corrupt(format!(
                "{sizes:?} are not dueling raw-net sizes"
            ))),
        }
    }

    /// Number of actions (Q-values per sample).
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// Units per stream (`s`).
    pub fn stream(&self) -> usize {
        self.stream
    }

    /// Offset of the last layer in `net`'s flat parameters, after checking `net` has this head.
    fn last_layer_offset(&self, net: &Mlp) -> Result<usize, NnError> {
        if Self::for_net(net)? != *self {
            return Err(NnError::Corrupt(format!(
                "network sizes {:?} do not fit {self:?}",
                net.sizes()
            )));
        }
        let rows = 1 + self.n_actions;
        Ok(net.num_params() - rows * 2 * self.stream - rows)
    }

    /// Zeroes the cross-block entries of a flat vector whose last layer starts at `off`.
    fn zero_cross(&self, flat: &mut [f32], off: usize) {
        let cols = flat[off..].chunks_exact_mut(1 + self.n_actions);
        for (c, col) in cols.take(2 * self.stream).enumerate() {
            if c < self.stream {
                col[1..].fill(0.0);
            } else {
                col[0] = 0.0;
            }
        }
    }

    /// Zeroes the last layer's cross-block weights (V reading advantage units, A reading value units).
    pub fn mask(&self, net: &mut Mlp) -> Result<(), NnError> {
        let off = self.last_layer_offset(net)?;
        self.zero_cross(net.params_mut(), off);
        Ok(())
    }

    /// Zeroes the cross-block entries of a flat gradient laid out like `net`'s parameters.
    pub fn zero_masked_grads(&self, net: &Mlp, grads: &mut [f32]) -> Result<(), NnError> {
        let off = self.last_layer_offset(net)?;
        if grads.len() != net.num_params() {
            return Err(NnError::ParamLength {
                expected: net.num_params(),
                got: grads.len(),
            });
        }
        self.zero_cross(grads, off);
        Ok(())
    }

    /// Q-values (`n x batch`) into `q` from raw outputs (`(1 + n) x batch`), column-major.
    pub fn combine(&self, raw: &[f32], batch: usize, q: &mut Vec<f32>) -> Result<(), NnError> {
        let (n, rows) = (self.n_actions, 1 + self.n_actions);
        check_len("raw dueling outputs", rows * batch, raw.len())?;
        q.resize(n * batch, 0.0);
        for (r, qc) in raw.chunks_exact(rows).zip(q.chunks_exact_mut(n)) {
            let (v, a) = (r[0], &r[1..]);
            let mean = a.iter().sum::<f32>() / n as f32;
            qc.iter_mut().zip(a).for_each(|(q, &a)| *q = v + (a - mean));
        }
        Ok(())
    }

    /// dLoss/dRaw into `grad_raw` (overwritten) from dLoss/dQ, the chain rule through [`Self::combine`].
    pub fn combine_backward(
        &self,
        grad_q: &[f32],
        batch: usize,
        grad_raw: &mut [f32],
    ) -> Result<(), NnError> {
        let (n, rows) = (self.n_actions, 1 + self.n_actions);
        check_len("Q-value gradient", n * batch, grad_q.len())?;
        check_len("raw dueling gradient", rows * batch, grad_raw.len())?;
        for (g, gr) in grad_q.chunks_exact(n).zip(grad_raw.chunks_exact_mut(rows)) {
            // V enters every Q_a once; A_j enters Q_j once and every Q_a through the mean.
            let total = g.iter().sum::<f32>();
            let mean = total / n as f32;
            gr[0] = total;
            gr[1..].iter_mut().zip(g).for_each(|(r, &g)| *r = g - mean);
        }
        Ok(())
    }

    /// A plain [`Mlp`] of [`acting_sizes`] whose outputs are `combine(net.forward(x))` for every `x`.
    ///
    /// The cross-block weights are never read, so the result only equals the
    /// raw net's Q-values while they are zero (as [`Self::mask`] keeps them).
    pub fn collapse(&self, net: &Mlp) -> Result<Mlp, NnError> {
        let off = self.last_layer_offset(net)?;
        let (n, rows, s) = (self.n_actions, 1 + self.n_actions, self.stream);
        let p = net.params_slice();
        let (w, b) = p[off..].split_at(rows * 2 * s);
        let mean = |x: &[f32]| x.iter().sum::<f32>() / n as f32;
        let mut out = Vec::with_capacity(off + n * 2 * s + n);
        out.extend_from_slice(&p[..off]);
        for (c, col) in w.chunks_exact(rows).enumerate() {
            if c < s {
                // Every action's Q reads V's value-stream weight unchanged.
                out.extend(std::iter::repeat_n(col[0], n));
            } else {
                let m = mean(&col[1..]);
                out.extend(col[1..].iter().map(|&a| a - m));
            }
        }
        let m = mean(&b[1..]);
        out.extend(b[1..].iter().map(|&a| b[0] + (a - m)));
        let mut sizes = net.sizes().to_vec();
        *sizes.last_mut().expect("checked by for_net") = n;
        Mlp::from_params(&sizes, out)
    }
}

/// Checks a column-major matrix slice has the length its shape implies.
fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), NnError> {
    if expected == got {
        Ok(())
    } else {
        Err(NnError::BatchLength {
            what,
            expected,
            got,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Adam, AdamConfig, MlpWorkspace};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn random(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// Flat indices of the cross-block weights, worked out from the layout independently.
    fn masked_indices(net: &Mlp) -> Vec<usize> {
        let sizes = net.sizes();
        let (two_s, rows) = (sizes[sizes.len() - 2], sizes[sizes.len() - 1]);
        let off = net.num_params() - rows * two_s - rows;
        let s = two_s / 2;
        let a_reading_value = (0..s).flat_map(|c| (1..rows).map(move |i| off + c * rows + i));
        a_reading_value
            .chain((s..two_s).map(|c| off + c * rows))
            .collect()
    }

    #[test]
    fn combine_subtracts_the_mean_advantage() {
        let head =
            DuelingHead::for_net(&Mlp::zeros(&raw_sizes(2, &[4], 3).unwrap()).unwrap()).unwrap();
        let raw = [1.0, 1.0, 2.0, 6.0, -2.0, 0.0, 3.0, -3.0];
        let mut q = vec![9.0; 1];
        head.combine(&raw, 2, &mut q).unwrap();
        assert_eq!(q, [-1.0, 0.0, 4.0, -2.0, 1.0, -5.0]);
    }

    #[test]
    fn gradient_agrees_with_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut net = init(&[3, 4, 6, 5], &mut rng).unwrap();
        let head = DuelingHead::for_net(&net).unwrap();
        let batch = 5;
        let x = random(&mut rng, 3 * batch);
        let c = random(&mut rng, 4 * batch);
        let (mut ws, mut q) = (MlpWorkspace::new(), Vec::new());
        let mut loss = |net: &Mlp| -> f64 {
            net.forward(&x, batch, &mut ws).unwrap();
            head.combine(ws.output_slice(), batch, &mut q).unwrap();
            q.iter().zip(&c).map(|(&q, &c)| f64::from(q * c)).sum()
        };
        let mut ws = MlpWorkspace::new();
        net.forward(&x, batch, &mut ws).unwrap();
        head.combine_backward(&c, batch, ws.output_grad_mut())
            .unwrap();
        net.backward(&x, &mut ws).unwrap();
        let analytic = ws.grads().to_vec();
        let eps = 1e-3;
        for (k, &a) in analytic.iter().enumerate() {
            let orig = net.params_slice()[k];
            net.params_mut()[k] = orig + eps;
            let up = loss(&net);
            net.params_mut()[k] = orig - eps;
            let down = loss(&net);
            net.params_mut()[k] = orig;
            let numeric = (up - down) / (2.0 * f64::from(eps));
            let a = f64::from(a);
            assert!(
                (a - numeric).abs() <= 1e-2 * (0.1 + numeric.abs()),
                "param {k}: analytic {a} vs numeric {numeric}"
            );
        }
    }

    #[test]
    fn collapsed_net_computes_the_same_q_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let sizes = raw_sizes(5, &[8, 6], 4).unwrap();
        let mut net = init(&sizes, &mut rng).unwrap();
        let head = DuelingHead::for_net(&net).unwrap();
        let acting = head.collapse(&net).unwrap();
        assert_eq!(acting.sizes(), acting_sizes(5, &[8, 6], 4).unwrap());
        let batch = 9;
        let x = random(&mut rng, 5 * batch);
        let (mut ws, mut q) = (MlpWorkspace::new(), Vec::new());
        net.forward(&x, batch, &mut ws).unwrap();
        let raw = ws.output_slice().to_vec();
        head.combine(&raw, batch, &mut q).unwrap();
        acting.forward(&x, batch, &mut ws).unwrap();
        let out = ws.output_slice().to_vec();
        let argmax = |v: &[f32]| (0..v.len()).max_by(|&i, &j| v[i].total_cmp(&v[j])).unwrap();
        for j in 0..batch {
            let (qj, oj) = (&q[j * 4..(j + 1) * 4], &out[j * 4..(j + 1) * 4]);
            for (a, b) in qj.iter().zip(oj) {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{qj:?} vs {oj:?}");
            }
            assert_eq!(argmax(oj), argmax(&raw[j * 5 + 1..(j + 1) * 5]));
        }
        // Cross-block weights are ignored by construction, not assumed to be zero.
        for k in masked_indices(&net) {
            net.params_mut()[k] = 7.0;
        }
        assert_eq!(head.collapse(&net).unwrap(), acting);
    }

    #[test]
    fn masked_weights_stay_exactly_zero_under_adam() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut net = init(&raw_sizes(4, &[6, 5], 3).unwrap(), &mut rng).unwrap();
        let head = DuelingHead::for_net(&net).unwrap();
        let masked = masked_indices(&net);
        assert_eq!(masked.len(), 5 * 3 + 5);
        assert!(masked.iter().all(|&k| net.params_slice()[k] == 0.0));
        let before = net.params();
        let mut adam = Adam::new(net.num_params(), AdamConfig::default()).unwrap();
        let batch = 8;
        let (mut ws, mut g) = (MlpWorkspace::new(), Vec::new());
        for _ in 0..4 {
            let x = random(&mut rng, 4 * batch);
            let gq = random(&mut rng, 3 * batch);
            net.forward(&x, batch, &mut ws).unwrap();
            head.combine_backward(&gq, batch, ws.output_grad_mut())
                .unwrap();
            net.backward(&x, &mut ws).unwrap();
            g.clear();
            g.extend_from_slice(ws.grads());
            // The raw gradient does reach the cross-block weights, so the mask is what holds them.
            assert!(masked.iter().any(|&k| g[k] != 0.0));
            head.zero_masked_grads(&net, &mut g).unwrap();
            adam.step(net.params_mut(), &g).unwrap();
        }
        let p = net.params_slice();
        assert!(masked.iter().all(|&k| p[k] == 0.0));
        // Dead ReLU units leave some weights still; the last layer's biases always learn.
        let moved = (0..p.len()).filter(|&k| p[k] != before[k]).count();
        assert!(moved > (p.len() - masked.len()) / 2, "only {moved} moved");
        assert!((p.len() - 4..p.len()).all(|k| p[k] != before[k]));
    }

    #[test]
    fn bad_shapes_are_refused() {
        assert_eq!(raw_sizes(35, &[64, 64], 10).unwrap(), [35, 64, 128, 11]);
        assert!(raw_sizes(3, &[], 4).is_err());
        assert!(raw_sizes(3, &[4, 0], 4).is_err());
        assert!(raw_sizes(3, &[4], 0).is_err());
        assert!(acting_sizes(0, &[4], 2).is_err());
        let not_dueling = [&[3, 6][..], &[3, 5, 4], &[3, 6, 1]];
        assert!(
            not_dueling
                .iter()
                .all(|s| DuelingHead::for_net(&Mlp::zeros(s).unwrap()).is_err())
        );
        let mut net = Mlp::zeros(&[3, 8, 5]).unwrap();
        let head = DuelingHead::for_net(&net).unwrap();
        assert_eq!((head.n_actions(), head.stream()), (4, 4));
        let mut other = Mlp::zeros(&[3, 6, 5]).unwrap();
        assert!(head.mask(&mut other).is_err());
        assert!(head.collapse(&other).is_err());
        assert!(head.zero_masked_grads(&net, &mut [0.0; 3]).is_err());
        assert!(head.combine(&[0.0; 9], 2, &mut Vec::new()).is_err());
        assert!(head.combine_backward(&[0.0; 8], 2, &mut [0.0; 9]).is_err());
        assert!(head.mask(&mut net).is_ok());
    }
}
