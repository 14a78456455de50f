//! The dense products behind [`super::Mlp`]: `C = A B (+ bias)` with a fused
//! epilogue, on the fastest kernel this CPU runs (detected at run time, so one
//! binary serves every x86-64 CPU) or on the one a run asks for.
//!
//! - [`Kernel::Avx512`]: 32-row x 12-column register tiles in zmm registers.
//! - [`Kernel::Avx2`]: 16-row x 6-column tiles in ymm registers.
//! - [`Kernel::Portable`]: nalgebra's `gemm` (the `matrixmultiply` kernels), any CPU.
//!
//! The two SIMD kernels accumulate every output entry by the same FMA sequence, so
//! they give bit-identical results (a test checks it) and `auto` can pick either
//! without moving a trained model by one bit; it picks AVX2 (below). The portable kernel agrees with them
//! to rounding only.
//!
//! Measured side by side on the learn bench (`cargo bench -p airsep --bench learn`,
//! `learn_steps_per_cpu_second_kernel_*`: the default 35-64-64-64-10 network at batch
//! 64, on a 2-core Xeon (Ice Lake) VM loaded by other work, 2026-12-16, five runs):
//! AVX2 ran 1.24-2.27x nalgebra/matrixmultiply (median 1.54x) and AVX-512 1.41-1.74x
//! (median 1.55x), so the hand-written kernels stay. AVX-512 gains little over AVX2 on that machine because
//! it has one 512-bit FMA unit per core (the bench measures it), the same FMA
//! throughput as two 256-bit units; on a core with two 512-bit units it has twice
//! AVX2's arithmetic peak.
//!
//! On a 2-core AMD EPYC (Zen 3, AVX2 + two 256-bit FMA pipes, ~3.2 GHz boost) VM
//! loaded by other work, 2026-12-18, five alternating runs: AVX2 ran 1.31-1.39x
//! nalgebra (median 1.36x) per CPU second, the learn step spending ~87% of its
//! samples in the products and ~7% in Adam (its square roots and divisions).
//!
//! On a 2-core AMD EPYC with AVX-512 (Zen 4: its 512-bit operations run as two 256-bit
//! halves), quiet, 2026-12-20, three runs: AVX-512 ran 0.55-0.66x AVX2 (6.4-7.3k against
//! 9.7-13.0k learn steps/s) and below nalgebra. `auto` chose AVX-512 until then, which
//! cost the learner that much; it now prefers AVX2, which ties AVX-512 on Ice Lake and
//! wins on Zen 4. `train.kernel = "avx512"` still asks for the wide kernel.

use std::sync::atomic::{AtomicU8, Ordering};

use serde::{Deserialize, Serialize};

use super::NnError;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod portable;
#[cfg(target_arch = "x86_64")]
mod tiles;
mod transpose;

pub(crate) use transpose::{row_sums, transpose};

/// Which product kernel the networks use (`train.kernel` of a run's configuration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// AVX2 where the CPU has it, else AVX-512, else portable: AVX2 was never slower
    /// than AVX-512 where both were measured (module docs).
    #[default]
    Auto,
    /// AVX-512F register tiles (bit-identical to `avx2`).
    Avx512,
    /// AVX2 + FMA register tiles.
    Avx2,
    /// nalgebra / matrixmultiply: any CPU, rounds differently.
    Portable,
}

impl Kernel {
    /// Every kernel a configuration can name, `auto` first.
    pub const ALL: [Kernel; 4] = [Kernel::Auto, Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    /// The configuration name (`auto`, `avx512`, `avx2`, `portable`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Auto => "auto",
            Kernel::Avx512 => "avx512",
            Kernel::Avx2 => "avx2",
            Kernel::Portable => "portable",
        }
    }

    /// Whether this CPU can run the kernel (`auto` always can).
    pub fn available(self) -> bool {
        match self {
            Kernel::Auto | Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Kernel::Avx2 | Kernel::Avx512 => false,
        }
    }

    /// The concrete kernel `auto` stands for on this CPU; any other kernel is itself.
    pub fn resolve(self) -> Kernel {
        match self {
            Kernel::Auto => Self::PREFERENCE
                .into_iter()
                .find(|k| k.available())
                .unwrap_or(Kernel::Portable),
            k => k,
        }
    }

    /// The concrete kernels in the order `auto` prefers them.
    const PREFERENCE: [Kernel; 3] = [Kernel::Avx2, Kernel::Avx512, Kernel::Portable];

    /// The concrete kernels this CPU runs, `auto`'s choice first.
    pub fn available_kernels() -> Vec<Kernel> {
        Self::PREFERENCE
            .into_iter()
            .filter(|k| k.available())
            .collect()
    }

    fn code(self) -> u8 {
        self as u8
    }

    fn from_code(code: u8) -> Kernel {
        Kernel::ALL
            .get(usize::from(code))
            .copied()
            .unwrap_or_default()
    }
}

/// The process-wide choice; `Auto` until [`use_kernel`] says otherwise.
static CHOSEN: AtomicU8 = AtomicU8::new(0);

/// Makes every network of this process use `kernel` and returns the concrete kernel
/// it resolved to; refused (and nothing changed) when the CPU lacks it.
pub fn use_kernel(kernel: Kernel) -> Result<Kernel, NnError> {
    if !kernel.available() {
        return Err(NnError::InvalidHyperparameter(format!(
            "kernel `{}` needs CPU features this machine lacks (available: auto, {})",
            kernel.name(),
            Kernel::available_kernels()
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    CHOSEN.store(kernel.code(), Ordering::Relaxed);
    Ok(kernel.resolve())
}

/// The concrete kernel the networks use now.
pub fn active_kernel() -> Kernel {
    Kernel::from_code(CHOSEN.load(Ordering::Relaxed)).resolve()
}

/// What happens to each product entry before it is stored.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Epilogue<'a> {
    /// Stored as is.
    Linear,
    /// ReLU (a NaN stays NaN rather than being hidden as 0).
    Relu,
    /// ReLU derivative: zeroed wherever the activation (same layout as the
    /// output) is not positive.
    ReluGrad(&'a [f32]),
}

/// The operands of one product, as [`gemm`] takes them, handed to a kernel whole.
#[derive(Clone, Copy)]
struct Operands<'a> {
    /// (m, n, k): `c` is m x n, `a` m x k.
    dims: (usize, usize, usize),
    /// Column-major m x k.
    a: &'a [f32],
    /// k x n, entry (p, j) at `p * rsb + j * csb`: (data, rsb, csb).
    b: (&'a [f32], usize, usize),
    /// Added to row i, when present.
    bias: Option<&'a [f32]>,
    /// Applied before the store.
    epi: Epilogue<'a>,
}

/// `c = a * b (+ bias[i] on row i)`, then `epi`, on `kernel`; `c` (m x n) and `a`
/// (m x k) are contiguous column-major, `b` (k x n) has entry (p, j) at
/// `p * rsb + j * csb`, so a transposed operand costs nothing.
///
/// The slice checks here are what make the unchecked kernels sound; the
/// shapes come from a validated network, so a failure is a bug, not bad input.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    kernel: Kernel,
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    (b, rsb, csb): (&[f32], usize, usize),
    c: &mut [f32],
    bias: Option<&[f32]>,
    epi: Epilogue<'_>,
) {
    assert!(a.len() == m * k && c.len() == m * n, "gemm operand sizes");
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        k > 0 && (k - 1) * rsb + (n - 1) * csb < b.len(),
        "gemm rhs bounds"
    );
    assert!(bias.is_none_or(|x| x.len() == m), "gemm bias length");
    if let Epilogue::ReluGrad(act) = epi {
        assert_eq!(act.len(), m * n, "gemm mask length");
    }
    let kernel = kernel.resolve();
    assert!(kernel.available(), "gemm on a kernel this CPU lacks");
    let ops = Operands {
        dims: (m, n, k),
        a,
        b: (b, rsb, csb),
        bias,
        epi,
    };
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (asserted above), and the assertions above
        // bound every address the kernel reads or writes.
        Kernel::Avx512 => unsafe { avx512::gemm(ops, c) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, with AVX2 and FMA.
        Kernel::Avx2 => unsafe { avx2::gemm(ops, c) },
        _ => portable::gemm(ops, c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// One random product of the given shape through `kernel`, with a transposed
    /// right operand when `transposed`.
    #[allow(clippy::too_many_arguments)]
    fn product(
        kernel: Kernel,
        (m, n, k): (usize, usize, usize),
        a: &[f32],
        b: &[f32],
        transposed: bool,
        bias: Option<&[f32]>,
        epi: Epilogue<'_>,
    ) -> Vec<f32> {
        let mut c = vec![f32::NAN; m * n];
        let (rsb, csb) = if transposed { (n, 1) } else { (1, k) };
        gemm(kernel, (m, n, k), a, (b, rsb, csb), &mut c, bias, epi);
        c
    }

    #[test]
    fn kernels_agree_on_random_layers() {
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        let kernels = Kernel::available_kernels();
        let mut shapes = vec![
            (64, 64, 35),
            (10, 64, 64),
            (64, 35, 64),
            (1, 1, 1),
            (33, 13, 7),
        ];
        for _ in 0..40 {
            shapes.push((
                rng.random_range(1..80),
                rng.random_range(1..40),
                rng.random_range(1..70),
            ));
        }
        let mut compared = 0;
        for &(m, n, k) in &shapes {
            let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let bias: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let act: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            for transposed in [false, true] {
                for (bias, epi) in [
                    (Some(&bias[..]), Epilogue::Relu),
                    (Some(&bias[..]), Epilogue::Linear),
                    (None, Epilogue::ReluGrad(&act)),
                ] {
                    let results: Vec<(Kernel, Vec<f32>)> = kernels
                        .iter()
                        .map(|&kern| {
                            (
                                kern,
                                product(kern, (m, n, k), &a, &b, transposed, bias, epi),
                            )
                        })
                        .collect();
                    let (_, reference) = results.last().expect("portable always runs");
                    for (kern, c) in &results {
                        assert!(
                            c.iter().all(|v| v.is_finite()),
                            "{kern:?} left entries unwritten"
                        );
                        for (x, y) in c.iter().zip(reference) {
                            assert!(
                                (x - y).abs() <= 1e-5 * (1.0 + y.abs()) * k as f32,
                                "{kern:?} {m}x{n}x{k}: {x} vs portable {y}"
                            );
                        }
                    }
                    // The SIMD kernels run the same FMA sequence: equal to the bit.
                    let simd: Vec<&Vec<f32>> = results
                        .iter()
                        .filter(|(kern, _)| *kern != Kernel::Portable)
                        .map(|(_, c)| c)
                        .collect();
                    for pair in simd.windows(2) {
                        let bits = |c: &Vec<f32>| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(pair[0]),
                            bits(pair[1]),
                            "SIMD kernels differ at {m}x{n}x{k}"
                        );
                        compared += 1;
                    }
                }
            }
        }
        if kernels.len() > 2 {
            assert!(compared > 0);
        }
    }

    #[test]
    fn relu_epilogue_keeps_nan_and_zeroes_negatives_on_every_kernel() {
        let a = [1.0f32, -1.0, f32::NAN, 2.0];
        let b = [1.0f32];
        for kern in Kernel::available_kernels() {
            let c = product(kern, (4, 1, 1), &a, &b, false, None, Epilogue::Relu);
            assert_eq!(c[0], 1.0, "{kern:?}");
            assert_eq!(c[1], 0.0, "{kern:?}");
            assert!(c[2].is_nan(), "{kern:?}");
            assert_eq!(c[3], 2.0, "{kern:?}");
        }
    }

    #[test]
    fn auto_resolves_to_an_available_kernel_and_unavailable_ones_are_refused() {
        let auto = Kernel::Auto.resolve();
        assert!(auto != Kernel::Auto && auto.available());
        assert_eq!(Kernel::available_kernels()[0], auto);
        // Only refusals and `auto`: switching kernels here would race other tests
        // of this process that compare two forward passes bit for bit.
        for kern in Kernel::ALL.into_iter().filter(|k| !k.available()) {
            assert!(use_kernel(kern).is_err(), "{kern:?}");
        }
        assert_eq!(use_kernel(Kernel::Auto).unwrap(), auto);
        assert_eq!(active_kernel(), auto);
        let names: Vec<&str> = Kernel::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names, ["auto", "avx512", "avx2", "portable"]);
    }
}
