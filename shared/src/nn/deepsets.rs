//! A permutation-invariant encoder (Deep Sets: a shared per-row network, then mean pooling)
//! expressed as an ordinary [`Mlp`], so kernels, checkpoints, weights IPC, model files and
//! the Python package see nothing new.
//!
//! The input is `k` rows of `row` floats followed by `own` floats (a knn observation). The
//! first `m` layers (the encoder widths `e_1..e_m`) are block diagonal: `k` intruder blocks
//! `row -> e_1 -> .. -> e_m`, all tied to the same weights, and one untied ownship block
//! `own -> e_1 -> .. -> e_m`, so layer `l` has `(k + 1) e_l` units. Mean pooling over the
//! intruder blocks is linear and folds into the next layer: its columns are `k` tied blocks
//! (the pooled weights over `k`) and the ownship block's own columns. Permuting the intruder
//! rows permutes the encoder's blocks and leaves every pooled sum, hence the output, unchanged.
//!
//! Structure is kept the way the dueling head keeps its cross-stream weights at zero: the
//! off-block weights start at zero and their gradients are zeroed every step, and each tied
//! block's gradient is replaced by the sum over the blocks (the gradient of the one shared
//! weight). Identical values and identical gradients give identical Adam moments and
//! updates, so the copies stay bit-identical through training, soft target updates and
//! multi-threaded learn steps (whose per-share gradients are each tied before summing).
//!
//! Absent rows (all zeros) still pass through the encoder and count in the mean; the rows'
//! present flag is what lets the network discount them.

use rand::Rng;

use super::{Mlp, NnError};

/// The block structure of a Deep Sets network over `k` rows of `row` floats and `own` floats.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeepSets {
    k: usize,
    row: usize,
    own: usize,
    widths: Vec<usize>,
}

/// Where one layer's weights sit in the flat parameters.
#[derive(Clone, Copy, Debug)]
struct Layer {
    off: usize,
    rows: usize,
    cols: usize,
}

impl Layer {
    #[inline]
    fn w(&self, r: usize, c: usize) -> usize {
        self.off + c * self.rows + r
    }
    #[inline]
    fn b(&self, r: usize) -> usize {
        self.off + self.rows * self.cols + r
    }
}

impl DeepSets {
    /// `k >= 1` rows of `row >= 1` floats, `own >= 1` ownship floats, encoder widths (at least one).
    pub fn new(k: usize, row: usize, own: usize, widths: &[usize]) -> Result<Self, NnError> {
        if k == 0 || row == 0 || own == 0 || widths.is_empty() || widths.contains(&0) {
            return Err(NnError::InvalidHyperparameter(format!(
                "deepsets needs k, row, own >= 1 and at least one positive encoder width, got \
                 k {k}, row {row}, own {own}, encoder_sizes {widths:?}"
            )));
        }
        Ok(Self {
            k,
            row,
            own,
            widths: widths.to_vec(),
        })
    }

    /// Floats per input: `k * row + own`.
    pub fn input_dim(&self) -> usize {
        self.k * self.row + self.own
    }

    /// The encoder's layer sizes in the network: `(k + 1) e_l` for each width.
    pub fn encoder_layer_sizes(&self) -> Vec<usize> {
        self.widths.iter().map(|&e| (self.k + 1) * e).collect()
    }

    /// Intruder and ownship input widths of encoder layer `l` (`l == m`: the pooling layer).
    fn block_inputs(&self, l: usize) -> (usize, usize) {
        match l {
            0 => (self.row, self.own),
            _ => (self.widths[l - 1], self.widths[l - 1]),
        }
    }

    /// The flat positions of layers `0..=m` of `net`, after checking its sizes fit.
    fn layers(&self, net: &Mlp) -> Result<Vec<Layer>, NnError> {
        let sizes = net.sizes();
        let m = self.widths.len();
        let enc = self.encoder_layer_sizes();
        let fits = sizes.len() >= m + 2 && sizes[0] == self.input_dim() && sizes[1..=m] == enc[..];
        if !fits {
            return Err(NnError::Corrupt(format!(
                "network sizes {sizes:?} do not fit a deepsets encoder of input {} ({} rows of {} \
                 plus {} ownship) and encoder layers {enc:?}",
                self.input_dim(),
                self.k,
                self.row,
                self.own
            )));
        }
        let mut off = 0;
        Ok((0..=m)
            .map(|l| {
                let (rows, cols) = (sizes[l + 1], sizes[l]);
                let layer = Layer { off, rows, cols };
                off += rows * cols + rows;
                layer
            })
            .collect())
    }

    /// Calls `f(positions of one tied parameter in every intruder block)` for every tied
    /// parameter, and `zero(position)` for every off-block weight.
    fn visit(
        &self,
        layers: &[Layer],
        mut tied: impl FnMut(&mut dyn Iterator<Item = usize>),
        mut zero: impl FnMut(usize),
    ) {
        let k = self.k;
        let m = self.widths.len();
        for (l, ly) in layers.iter().enumerate().take(m) {
            let (ii, io) = self.block_inputs(l);
            let out = self.widths[l];
            for c in 0..ly.cols {
                let cb = if c < k * ii { c / ii } else { k };
                for r in 0..ly.rows {
                    if r / out != cb {
                        zero(ly.w(r, c));
                    }
                }
            }
            debug_assert_eq!(ly.cols, k * ii + io);
            for cc in 0..ii {
                for rr in 0..out {
                    tied(&mut (0..k).map(|b| ly.w(b * out + rr, b * ii + cc)));
                }
            }
            for rr in 0..out {
                tied(&mut (0..k).map(|b| ly.b(b * out + rr)));
            }
        }
        let pool = layers[m];
        let (ii, _) = self.block_inputs(m);
        for cc in 0..ii {
            for r in 0..pool.rows {
                tied(&mut (0..k).map(|b| pool.w(r, b * ii + cc)));
            }
        }
    }

    /// Zeroes the off-block weights of the gradient `grads` (laid out like `net`) and sets
    /// every tied parameter's gradient in every block to the sum over the blocks.
    pub fn tie_grads(&self, net: &Mlp, grads: &mut [f32]) -> Result<(), NnError> {
        if grads.len() != net.num_params() {
            return Err(NnError::ParamLength {
                expected: net.num_params(),
                got: grads.len(),
            });
        }
        let layers = self.layers(net)?;
        let mut idx = Vec::with_capacity(self.k);
        let cell = std::cell::RefCell::new(grads);
        self.visit(
            &layers,
            |it| {
                let g = &mut *cell.borrow_mut();
                idx.clear();
                idx.extend(it);
                let sum: f32 = idx.iter().map(|&i| g[i]).sum();
                idx.iter().for_each(|&i| g[i] = sum);
            },
            |i| cell.borrow_mut()[i] = 0.0,
        );
        Ok(())
    }

    /// Whether `net` has exactly this structure: off-block weights zero, tied blocks equal.
    pub fn holds(&self, net: &Mlp) -> Result<bool, NnError> {
        let layers = self.layers(net)?;
        let p = net.params_slice();
        let ok = std::cell::Cell::new(true);
        let mut idx = Vec::with_capacity(self.k);
        self.visit(
            &layers,
            |it| {
                idx.clear();
                idx.extend(it);
                let same = idx.iter().all(|&i| p[i].to_bits() == p[idx[0]].to_bits());
                ok.set(ok.get() && same);
            },
            |i| ok.set(ok.get() && p[i] == 0.0),
        );
        Ok(ok.get())
    }

    /// Re-draws the encoder and pooling layers of `net` (made by [`Mlp::new`]) with this
    /// structure: each block like `nn.Linear` of its own fan-in, the pooled weights of fan-in
    /// `2 e_m` (pooled intruders and ownship) divided by `k` into the tied blocks.
    pub fn init<R: Rng + ?Sized>(&self, net: &mut Mlp, rng: &mut R) -> Result<(), NnError> {
        let layers = self.layers(net)?;
        let (k, m) = (self.k, self.widths.len());
        let p = net.params_mut();
        let mut draw = |bound: f32| rng.random_range(-bound..bound);
        for (l, ly) in layers.iter().enumerate().take(m) {
            p[ly.off..ly.off + ly.rows * ly.cols + ly.rows].fill(0.0);
            let (ii, io) = self.block_inputs(l);
            let out = self.widths[l];
            let bi = 1.0 / (ii as f32).sqrt();
            for cc in 0..ii {
                for rr in 0..out {
                    let v = draw(bi);
                    (0..k).for_each(|b| p[ly.w(b * out + rr, b * ii + cc)] = v);
                }
            }
            for rr in 0..out {
                let v = draw(bi);
                (0..k).for_each(|b| p[ly.b(b * out + rr)] = v);
            }
            let bo = 1.0 / (io as f32).sqrt();
            for cc in 0..io {
                for rr in 0..out {
                    p[ly.w(k * out + rr, k * ii + cc)] = draw(bo);
                }
            }
            for rr in 0..out {
                p[ly.b(k * out + rr)] = draw(bo);
            }
        }
        let pool = layers[m];
        let (ii, io) = self.block_inputs(m);
        let bound = 1.0 / ((ii + io) as f32).sqrt();
        for cc in 0..ii {
            for r in 0..pool.rows {
                let v = draw(bound) / k as f32;
                (0..k).for_each(|b| p[pool.w(r, b * ii + cc)] = v);
            }
        }
        for cc in 0..io {
            for r in 0..pool.rows {
                p[pool.w(r, k * ii + cc)] = draw(bound);
            }
        }
        for r in 0..pool.rows {
            p[pool.b(r)] = draw(bound);
        }
        Ok(())
    }
}

#[cfg(test)]
#[path = "deepsets_tests.rs"]
mod tests;
