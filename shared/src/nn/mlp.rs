//! A fully connected ReLU network with a linear output layer, evaluated on
//! whole batches at once and trained by explicit backpropagation.
//!
//! All weights and biases live in one flat `Vec<f32>` so the network can be
//! published to actors, checkpointed, soft-updated and stepped by Adam as a
//! single slice.
//!
//! The matrix products run on the kernels of [`super::kernel`]: AVX-512 or AVX2
//! register tiles chosen at run time (bit-identical to each other), or nalgebra's
//! `gemm` on other CPUs, which agrees to rounding, not to the bit.
//!
//! Flat layout, layer by layer (`l = 0..sizes.len() - 1`, `in = sizes[l]`,
//! `out = sizes[l + 1]`): the weight matrix `W_l` (out x in) in column-major
//! order, then the bias `b_l` (out).

use nalgebra::{DMatrixView, DVectorView};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::NnError;
use super::kernel::{Epilogue, Kernel, active_kernel, gemm, row_sums, transpose};

/// Multilayer perceptron: `sizes[0]` inputs, ReLU after every hidden layer,
/// `sizes[last]` linear outputs (Q-values may be negative).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpData")]
pub struct Mlp {
    sizes: Vec<usize>,
    params: Vec<f32>,
}

/// Unchecked wire form of [`Mlp`]; deserialisation goes through it so a
/// corrupt checkpoint is rejected instead of producing a network that panics.
#[derive(Deserialize)]
struct MlpData {
    sizes: Vec<usize>,
    params: Vec<f32>,
}

impl TryFrom<MlpData> for Mlp {
    type Error = NnError;

    fn try_from(d: MlpData) -> Result<Self, NnError> {
        Mlp::from_params(&d.sizes, d.params).map_err(|e| NnError::Corrupt(e.to_string()))
    }
}

/// Number of parameters of a network with these layer sizes, after checking them.
fn count_params(sizes: &[usize]) -> Result<usize, NnError> {
    if sizes.len() < 2 {
        return Err(NnError::TooFewLayers(sizes.len()));
    }
    if sizes.contains(&0) {
        return Err(NnError::ZeroSizedLayer(sizes.to_vec()));
    }
    Ok(sizes.windows(2).map(|w| w[1] * w[0] + w[1]).sum())
}

impl Mlp {
    /// A network with every parameter zero (useful as a buffer to `set_params` into).
    pub fn zeros(sizes: &[usize]) -> Result<Self, NnError> {
        let n = count_params(sizes)?;
        Ok(Self {
            sizes: sizes.to_vec(),
            params: vec![0.0; n],
        })
    }

    /// A network initialised like PyTorch's `nn.Linear`: every weight and bias
    /// drawn from U(-1/sqrt(in), 1/sqrt(in)).
    pub fn new<R: Rng + ?Sized>(sizes: &[usize], rng: &mut R) -> Result<Self, NnError> {
        let mut net = Self::zeros(sizes)?;
        for l in 0..net.num_layers() {
            let bound = 1.0 / (net.sizes[l] as f32).sqrt();
            let (off, len) = (net.layer_offset(l), net.layer_len(l));
            for p in &mut net.params[off..off + len] {
                *p = rng.random_range(-bound..bound);
            }
        }
        Ok(net)
    }

    /// A network with the given layer sizes and flat parameters (layout in the module doc).
    pub fn from_params(sizes: &[usize], params: Vec<f32>) -> Result<Self, NnError> {
        let n = count_params(sizes)?;
        if params.len() != n {
            return Err(NnError::ParamLength {
                expected: n,
                got: params.len(),
            });
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            params,
        })
    }

    /// Layer sizes, input first, output last.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of inputs (observation dimension).
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Number of outputs (actions).
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Number of weight layers (`sizes.len() - 1`).
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Total number of weights and biases.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Copy of the flat parameter vector.
    pub fn params(&self) -> Vec<f32> {
        self.params.clone()
    }

    /// The flat parameter vector, borrowed.
    pub fn params_slice(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter vector, mutably (its length is fixed by the layer sizes).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Writes the flat parameters into `out`, which must be exactly `num_params` long.
    pub fn write_params(&self, out: &mut [f32]) -> Result<(), NnError> {
        if out.len() != self.params.len() {
            return Err(NnError::ParamLength {
                expected: self.params.len(),
                got: out.len(),
            });
        }
        out.copy_from_slice(&self.params);
        Ok(())
    }

    /// Replaces every parameter from a flat vector exactly `num_params` long.
    pub fn set_params(&mut self, p: &[f32]) -> Result<(), NnError> {
        if p.len() != self.params.len() {
            return Err(NnError::ParamLength {
                expected: self.params.len(),
                got: p.len(),
            });
        }
        self.params.copy_from_slice(p);
        Ok(())
    }

    /// Offset of layer `l`'s weights in the flat vector.
    fn layer_offset(&self, l: usize) -> usize {
        self.sizes[..=l]
            .windows(2)
            .map(|w| w[1] * w[0] + w[1])
            .sum()
    }

    /// Number of weights plus biases of layer `l`.
    fn layer_len(&self, l: usize) -> usize {
        self.sizes[l + 1] * self.sizes[l] + self.sizes[l + 1]
    }

    /// Weight matrix (out x in) and bias of layer `l`, or `None` past the last layer.
    pub fn layer(&self, l: usize) -> Option<(DMatrixView<'_, f32>, DVectorView<'_, f32>)> {
        if l >= self.num_layers() {
            return None;
        }
        let (rows, cols) = (self.sizes[l + 1], self.sizes[l]);
        let off = self.layer_offset(l);
        let (w, b) = self.params[off..off + rows * cols + rows].split_at(rows * cols);
        Some((
            DMatrixView::from_slice(w, rows, cols),
            DVectorView::from_slice(b, rows),
        ))
    }

    /// Checks that `input` holds `n` observations of `input_dim` floats.
    fn check_input(&self, input: &[f32], n: usize) -> Result<(), NnError> {
        let dim = self.input_dim();
        if input.len() != dim * n {
            return Err(NnError::InputLength {
                expected: dim * n,
                got: input.len(),
                n,
                dim,
            });
        }
        Ok(())
    }

    /// Evaluates the network on `n` observations stored back to back in `input`
    /// (one observation per column of an `input_dim x n` column-major matrix)
    /// and returns the `output_dim x n` outputs, which live in `ws`.
    ///
    /// The workspace keeps every layer's activations for a following
    /// [`backward`](Self::backward); it only allocates when `n` or the layer
    /// sizes differ from its previous use.
    pub fn forward<'w>(
        &self,
        input: &[f32],
        n: usize,
        ws: &'w mut MlpWorkspace,
    ) -> Result<DMatrixView<'w, f32>, NnError> {
        self.forward_with(active_kernel(), input, n, ws)
    }

    fn forward_with<'w>(
        &self,
        kernel: Kernel,
        input: &[f32],
        n: usize,
        ws: &'w mut MlpWorkspace,
    ) -> Result<DMatrixView<'w, f32>, NnError> {
        self.check_input(input, n)?;
        ws.prepare(&self.sizes, n);
        let last = self.num_layers() - 1;
        let mut off = 0;
        for l in 0..=last {
            let (rows, cols) = (self.sizes[l + 1], self.sizes[l]);
            let (w, b) = self.params[off..off + rows * cols + rows].split_at(rows * cols);
            off += rows * cols + rows;
            let (done, rest) = ws.acts.split_at_mut(l);
            let x = if l == 0 { input } else { &done[l - 1] };
            let epi = if l < last {
                Epilogue::Relu
            } else {
                Epilogue::Linear
            };
            // Z = W X + b: X column j is sample j, so X is read with strides (1, cols).
            gemm(
                kernel,
                (rows, n, cols),
                w,
                (x, 1, cols),
                &mut rest[0],
                Some(b),
                epi,
            );
        }
        ws.forward_valid = true;
        Ok(ws.output())
    }

    /// Backpropagates the output gradient held in
    /// [`MlpWorkspace::output_grad_mut`] through the forward pass last run in
    /// `ws` and leaves dLoss/dParams in [`MlpWorkspace::grads`] (same layout
    /// as the parameters). `input` must be the input of that forward pass.
    pub fn backward(&self, input: &[f32], ws: &mut MlpWorkspace) -> Result<(), NnError> {
        self.backward_with(active_kernel(), input, ws)
    }

    fn backward_with(
        &self,
        kernel: Kernel,
        input: &[f32],
        ws: &mut MlpWorkspace,
    ) -> Result<(), NnError> {
        let n = ws.batch;
        if n == 0 {
            return Err(NnError::EmptyBatch);
        }
        if !ws.forward_valid || ws.sizes != self.sizes {
            return Err(NnError::NoForwardPass { batch: n });
        }
        self.check_input(input, n)?;
        let MlpWorkspace {
            acts,
            deltas,
            grads,
            wt,
            ..
        } = ws;
        grads.resize(self.params.len(), 0.0);
        for l in (0..self.num_layers()).rev() {
            let (rows, cols) = (self.sizes[l + 1], self.sizes[l]);
            let off = self.layer_offset(l);
            let (gw, gb) = grads[off..off + rows * cols + rows].split_at_mut(rows * cols);
            let (lower, upper) = deltas.split_at_mut(l);
            let delta = &upper[0][..];
            let x = if l == 0 { input } else { &acts[l - 1][..] };
            // dW = D X^T; X^T's entry (sample j, input i) sits at i + j * cols.
            gemm(
                kernel,
                (rows, cols, n),
                delta,
                (x, cols, 1),
                gw,
                None,
                Epilogue::Linear,
            );
            row_sums(kernel, delta, gb);
            if l > 0 {
                // dX = (W^T D) masked by ReLU activity. The kernel wants its left
                // operand column-major, so W^T is materialised once per layer
                // (cheaper than reading W across its columns in the inner loop).
                let w = &self.params[off..off + rows * cols];
                wt.resize(rows * cols, 0.0);
                transpose(kernel, (rows, cols), w, wt);
                let mask = Epilogue::ReluGrad(&acts[l - 1]);
                gemm(
                    kernel,
                    (cols, n, rows),
                    wt,
                    (delta, 1, rows),
                    &mut lower[l - 1],
                    None,
                    mask,
                );
            }
        }
        Ok(())
    }
}

/// Reusable buffers for [`Mlp::forward`] and [`Mlp::backward`]: activations,
/// per-layer error signals and the parameter gradient. Not serialised; it
/// is rebuilt on first use.
#[derive(Clone, Debug, Default)]
pub struct MlpWorkspace {
    sizes: Vec<usize>,
    batch: usize,
    /// `acts[l]`: output of layer `l` (`sizes[l + 1] x batch`), post-ReLU except the last.
    acts: Vec<Vec<f32>>,
    /// `deltas[l]`: dLoss/d(pre-activation of layer `l`), same shape as `acts[l]`.
    deltas: Vec<Vec<f32>>,
    grads: Vec<f32>,
    /// Scratch for one layer's transposed weights during `backward`.
    wt: Vec<f32>,
    /// Whether `acts` hold a forward pass that `backward` may differentiate.
    forward_valid: bool,
}

impl MlpWorkspace {
    /// An empty workspace; buffers are sized on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sizes the buffers for `sizes` and `batch`, reusing capacity.
    fn prepare(&mut self, sizes: &[usize], batch: usize) {
        if self.sizes != sizes {
            self.sizes = sizes.to_vec();
            self.acts = vec![Vec::new(); sizes.len() - 1];
            self.deltas = vec![Vec::new(); sizes.len() - 1];
            self.grads.clear();
            self.batch = usize::MAX;
        }
        if self.batch != batch {
            for (l, (a, d)) in self.acts.iter_mut().zip(&mut self.deltas).enumerate() {
                a.resize(sizes[l + 1] * batch, 0.0);
                d.resize(sizes[l + 1] * batch, 0.0);
            }
            self.batch = batch;
        }
        self.forward_valid = false;
    }

    /// Batch size of the last forward pass.
    pub fn batch(&self) -> usize {
        if self.sizes.is_empty() { 0 } else { self.batch }
    }

    /// Outputs of the last forward pass (`output_dim x batch`).
    pub fn output(&self) -> DMatrixView<'_, f32> {
        match (self.sizes.last(), self.acts.last()) {
            (Some(&rows), Some(a)) => DMatrixView::from_slice(a, rows, self.batch),
            _ => DMatrixView::from_slice(&[], 0, 0),
        }
    }

    /// Outputs of the last forward pass as a flat column-major slice
    /// (`output_dim` consecutive values per sample).
    pub fn output_slice(&self) -> &[f32] {
        self.acts.last().map_or(&[], |a| &a[..])
    }

    /// Buffer for dLoss/dOutputs (`output_dim x batch`, column-major) that
    /// [`Mlp::backward`] starts from.
    pub fn output_grad_mut(&mut self) -> &mut [f32] {
        self.deltas.last_mut().map_or(&mut [], |d| &mut d[..])
    }

    /// Outputs of the last forward pass and the output-gradient buffer at once,
    /// so a loss can read one and write the other.
    pub fn output_and_grad_mut(&mut self) -> (&[f32], &mut [f32]) {
        match (self.acts.last(), self.deltas.last_mut()) {
            (Some(a), Some(d)) => (&a[..], &mut d[..]),
            _ => (&[], &mut []),
        }
    }

    /// dLoss/dParams from the last [`Mlp::backward`] (empty before the first).
    pub fn grads(&self) -> &[f32] {
        &self.grads
    }

    /// The parameter gradients, mutably (to hold structurally zero weights at zero).
    pub fn grads_mut(&mut self) -> &mut [f32] {
        &mut self.grads
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// d loss / d p[k] by a central difference of step 1e-6 (p[k] is restored).
    fn central_difference(loss: &impl Fn(&[f64]) -> f64, p: &mut [f64], k: usize) -> f64 {
        let h = 1e-6;
        let orig = p[k];
        p[k] = orig + h;
        let up = loss(p);
        p[k] = orig - h;
        let down = loss(p);
        p[k] = orig;
        (up - down) / (2.0 * h)
    }

    /// Straightforward f64 forward pass, written independently of the batched one.
    fn reference_forward(net: &Mlp, params: &[f64], x: &[f64]) -> Vec<f64> {
        let mut a = x.to_vec();
        let mut off = 0;
        for l in 0..net.num_layers() {
            let (rows, cols) = (net.sizes[l + 1], net.sizes[l]);
            let mut z = vec![0.0; rows];
            for (i, zi) in z.iter_mut().enumerate() {
                *zi = params[off + rows * cols + i];
                for (k, ak) in a.iter().enumerate() {
                    *zi += params[off + k * rows + i] * ak;
                }
            }
            off += rows * cols + rows;
            if l + 1 < net.num_layers() {
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            a = z;
        }
        a
    }

    /// Every kernel this machine can run, so each is tested where possible.
    fn kernels() -> Vec<Kernel> {
        Kernel::available_kernels()
    }

    fn random_input(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-2.0f32..2.0)).collect()
    }

    #[test]
    fn default_shape_has_expected_parameter_count() {
        let net = Mlp::zeros(&[35, 64, 64, 64, 10]).unwrap();
        assert_eq!(
            net.num_params(),
            35 * 64 + 64 + 2 * (64 * 64 + 64) + 64 * 10 + 10
        );
        assert_eq!(
            (net.input_dim(), net.output_dim(), net.num_layers()),
            (35, 10, 4)
        );
        assert_eq!(Mlp::zeros(&[3]), Err(NnError::TooFewLayers(1)));
        assert!(matches!(
            Mlp::zeros(&[3, 0, 2]),
            Err(NnError::ZeroSizedLayer(_))
        ));
    }

    #[test]
    fn forward_matches_reference_and_outputs_can_be_negative() {
        for kernel in kernels() {
            check_forward(kernel);
        }
    }

    fn check_forward(kernel: Kernel) {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::new(&[7, 16, 9, 4], &mut rng).unwrap();
        let p64: Vec<f64> = net.params.iter().map(|&p| f64::from(p)).collect();
        let mut ws = MlpWorkspace::new();
        let mut saw_negative = false;
        for n in [1usize, 13, 3] {
            let x = random_input(&mut rng, 7 * n);
            let out = net
                .forward_with(kernel, &x, n, &mut ws)
                .unwrap()
                .clone_owned();
            assert_eq!(out.shape(), (4, n));
            for j in 0..n {
                let xj: Vec<f64> = x[j * 7..(j + 1) * 7]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                let r = reference_forward(&net, &p64, &xj);
                for i in 0..4 {
                    assert!(
                        (f64::from(out[(i, j)]) - r[i]).abs() < 1e-5,
                        "{} vs {}",
                        out[(i, j)],
                        r[i]
                    );
                    saw_negative |= out[(i, j)] < 0.0;
                }
            }
        }
        assert!(
            saw_negative,
            "a linear output layer should produce some negative values"
        );
    }

    #[test]
    fn gradients_agree_with_finite_differences() {
        // The first shape is above nalgebra's small-matrix cut-off, so the strided
        // matrixmultiply kernels are checked; the second runs the small-matrix path.
        for kernel in kernels() {
            check_gradients(kernel, &[9, 12, 8, 6], 11);
            check_gradients(kernel, &[3, 4, 2], 3);
            // Edge tiles of the AVX2 kernel: row counts around 8 and 16, column counts around 6.
            check_gradients(kernel, &[17, 23, 9, 8], 13);
        }
    }

    fn check_gradients(kernel: Kernel, sizes: &[usize], n: usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let net = Mlp::new(sizes, &mut rng).unwrap();
        let (din, dout) = (sizes[0], sizes[sizes.len() - 1]);
        let x = random_input(&mut rng, din * n);
        let upstream: Vec<f32> = random_input(&mut rng, dout * n);
        let mut ws = MlpWorkspace::new();
        net.forward_with(kernel, &x, n, &mut ws).unwrap();
        ws.output_grad_mut().copy_from_slice(&upstream);
        net.backward_with(kernel, &x, &mut ws).unwrap();
        let analytic = ws.grads().to_vec();

        // Loss = sum(upstream .* output), differentiated in f64 where h can be tiny.
        let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let loss = |p: &[f64]| -> f64 {
            (0..n)
                .map(|j| {
                    let out = reference_forward(&net, p, &x64[j * din..(j + 1) * din]);
                    out.iter()
                        .zip(&upstream[j * dout..(j + 1) * dout])
                        .map(|(o, u)| o * f64::from(*u))
                        .sum::<f64>()
                })
                .sum()
        };
        let mut p: Vec<f64> = net.params.iter().map(|&v| f64::from(v)).collect();
        let mut worst = 0.0f64;
        for (k, &grad) in analytic.iter().enumerate() {
            let numeric = central_difference(&loss, &mut p, k);
            let err = (f64::from(grad) - numeric).abs() / (1.0 + numeric.abs());
            worst = worst.max(err);
        }
        assert!(
            worst < 1e-4,
            "{kernel:?} {sizes:?}: worst relative gradient error {worst}"
        );
    }

    #[test]
    fn huber_gradient_through_network_agrees_with_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let net = Mlp::new(&[6, 10, 7], &mut rng).unwrap();
        let n = 8;
        let x = random_input(&mut rng, 6 * n);
        let actions: Vec<u8> = (0..n).map(|j| (j * 3 % 7) as u8).collect();
        // Targets spread so both Huber branches are exercised.
        let targets: Vec<f32> = (0..n).map(|j| j as f32 * 0.6 - 2.0).collect();
        let mut ws = MlpWorkspace::new();
        net.forward(&x, n, &mut ws).unwrap();
        let (q, g) = ws.output_and_grad_mut();
        super::super::huber_selected(q, 7, &actions, &targets, 1.0, g).unwrap();
        net.backward(&x, &mut ws).unwrap();
        let analytic = ws.grads().to_vec();

        let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let loss = |p: &[f64]| -> f64 {
            (0..n)
                .map(|j| {
                    let out = reference_forward(&net, p, &x64[j * 6..(j + 1) * 6]);
                    let d = out[actions[j] as usize] - f64::from(targets[j]);
                    if d.abs() < 1.0 {
                        0.5 * d * d
                    } else {
                        d.abs() - 0.5
                    }
                })
                .sum::<f64>()
                / n as f64
        };
        let mut p: Vec<f64> = net.params.iter().map(|&v| f64::from(v)).collect();
        for (k, &grad) in analytic.iter().enumerate() {
            let numeric = central_difference(&loss, &mut p, k);
            assert!(
                (f64::from(grad) - numeric).abs() < 1e-4 * (1.0 + numeric.abs()),
                "param {k}"
            );
        }
    }

    #[test]
    fn kernels_agree_on_the_default_network() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let net = Mlp::new(&[35, 64, 64, 64, 10], &mut rng).unwrap();
        let n = 64;
        let x = random_input(&mut rng, 35 * n);
        let g = random_input(&mut rng, 10 * n);
        let run = |kernel| {
            let mut ws = MlpWorkspace::new();
            let out = net
                .forward_with(kernel, &x, n, &mut ws)
                .unwrap()
                .iter()
                .copied()
                .collect::<Vec<_>>();
            ws.output_grad_mut().copy_from_slice(&g);
            net.backward_with(kernel, &x, &mut ws).unwrap();
            (out, ws.grads().to_vec())
        };
        let (o1, g1) = run(Kernel::Portable);
        let close = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-5 * (1.0 + x.abs()))
        };
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let simd: Vec<_> = kernels()
            .into_iter()
            .filter(|&k| k != Kernel::Portable)
            .map(run)
            .collect();
        for (o2, g2) in &simd {
            assert!(close(&o1, o2) && close(&g1, g2));
        }
        // AVX-512 and AVX2 differ in width, not in arithmetic: equal to the bit.
        for pair in simd.windows(2) {
            assert_eq!(bits(&pair[0].0), bits(&pair[1].0));
            assert_eq!(bits(&pair[0].1), bits(&pair[1].1));
        }
    }

    #[test]
    fn relu_keeps_nan_visible() {
        // A NaN input must surface in the outputs rather than be silently clipped to 0.
        for kernel in kernels() {
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let net = Mlp::new(&[8, 16, 7], &mut rng).unwrap();
            let mut x = random_input(&mut rng, 8 * 7);
            x[3] = f32::NAN;
            let mut ws = MlpWorkspace::new();
            let out = net.forward_with(kernel, &x, 7, &mut ws).unwrap();
            assert!(out.column(0).iter().all(|v| v.is_nan()), "{kernel:?}");
            assert!(out.column(1).iter().all(|v| v.is_finite()), "{kernel:?}");
        }
    }

    #[test]
    fn flat_parameter_view_round_trips_and_checks_lengths() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = Mlp::new(&[5, 8, 3], &mut rng).unwrap();
        let mut b = Mlp::zeros(&[5, 8, 3]).unwrap();
        let mut buf = vec![0.0; a.num_params()];
        a.write_params(&mut buf).unwrap();
        assert_eq!(buf, a.params());
        b.set_params(&buf).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            b.set_params(&buf[1..]),
            Err(NnError::ParamLength {
                expected: buf.len(),
                got: buf.len() - 1
            })
        );
        assert!(a.write_params(&mut [0.0; 3]).is_err());
        let (w, bias) = a.layer(1).unwrap();
        assert_eq!((w.shape(), bias.len()), ((3, 8), 3));
        // Past layer 0 (5 x 8 weights + 8 biases), column 1 of a 3-row matrix, row 2.
        assert_eq!(w[(2, 1)], a.params[5 * 8 + 8 + 3 + 2]);
        assert!(a.layer(2).is_none());
    }

    #[test]
    fn serde_round_trip_gives_bit_identical_outputs() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let net = Mlp::new(&[35, 64, 64, 64, 10], &mut rng).unwrap();
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&net, cfg).unwrap();
        let (back, used): (Mlp, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(used, bytes.len());
        let x = random_input(&mut rng, 35 * 20);
        let (mut w1, mut w2) = (MlpWorkspace::new(), MlpWorkspace::new());
        let o1 = net.forward(&x, 20, &mut w1).unwrap();
        let o2 = back.forward(&x, 20, &mut w2).unwrap();
        assert!(
            o1.iter()
                .zip(o2.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn corrupt_serialised_network_is_rejected() {
        #[derive(Serialize)]
        struct Fake {
            sizes: Vec<usize>,
            params: Vec<f32>,
        }
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(
            Fake {
                sizes: vec![2, 2],
                params: vec![0.0; 5],
            },
            cfg,
        )
        .unwrap();
        let r: Result<(Mlp, usize), _> = bincode::serde::decode_from_slice(&bytes, cfg);
        assert!(r.is_err());
    }

    #[test]
    fn bad_input_and_missing_forward_are_errors() {
        let net = Mlp::zeros(&[4, 3, 2]).unwrap();
        let mut ws = MlpWorkspace::new();
        assert!(matches!(
            net.forward(&[0.0; 7], 2, &mut ws),
            Err(NnError::InputLength { expected: 8, .. })
        ));
        assert!(matches!(
            net.backward(&[0.0; 8], &mut ws),
            Err(NnError::EmptyBatch | NnError::NoForwardPass { .. })
        ));
        net.forward(&[0.0; 8], 2, &mut ws).unwrap();
        assert!(net.backward(&[0.0; 4], &mut ws).is_err());
        let other = Mlp::zeros(&[4, 5, 2]).unwrap();
        assert_eq!(
            other.backward(&[0.0; 8], &mut ws),
            Err(NnError::NoForwardPass { batch: 2 })
        );
        assert_eq!(net.forward(&[], 0, &mut ws).unwrap().shape(), (2, 0));
    }
}
