//! Transposing a layer's weights for the input-gradient product of backpropagation
//! (`dX = W^T D` wants `W^T` column-major), and the bias gradient (row sums of `D`).
//!
//! Both only move or add data in a fixed order, so every kernel gives the same bits;
//! the AVX2 paths exist because the scalar transpose reads one float per cache line
//! (W is column-major) and showed up at ~4% of a learn step.

use super::Kernel;

/// `dst = src^T`: `src` is a column-major `rows x cols` matrix, `dst` the column-major
/// `cols x rows` one (`dst[i + o * cols] = src[o + i * rows]`).
pub(crate) fn transpose(
    kernel: Kernel,
    (rows, cols): (usize, usize),
    src: &[f32],
    dst: &mut [f32],
) {
    assert!(
        src.len() == rows * cols && dst.len() == rows * cols,
        "transpose operand sizes"
    );
    #[cfg(target_arch = "x86_64")]
    if matches!(kernel.resolve(), Kernel::Avx2 | Kernel::Avx512) && Kernel::Avx2.available() {
        // SAFETY: AVX2 is available (checked just above) and the lengths are asserted.
        unsafe { transpose_avx2((rows, cols), src, dst) };
        return;
    }
    let _ = kernel;
    transpose_scalar((rows, cols), (0, 0), src, dst);
}

/// `sums[i] = sum_j m[i + j * rows]` over the `m.len() / rows` columns, added in
/// column order from 0 (the bias gradient of a layer whose pre-activation gradient
/// is `m`).
pub(crate) fn row_sums(kernel: Kernel, m: &[f32], sums: &mut [f32]) {
    let rows = sums.len();
    assert!(
        rows > 0 && m.len().is_multiple_of(rows),
        "row_sums operand sizes"
    );
    #[cfg(target_arch = "x86_64")]
    if matches!(kernel.resolve(), Kernel::Avx2 | Kernel::Avx512) && Kernel::Avx2.available() {
        // SAFETY: AVX2 is available (checked just above).
        unsafe { row_sums_avx2(m, sums) };
        return;
    }
    let _ = kernel;
    row_sums_scalar(m, sums);
}

#[inline(always)]
fn row_sums_scalar(m: &[f32], sums: &mut [f32]) {
    sums.fill(0.0);
    for col in m.chunks_exact(sums.len()) {
        sums.iter_mut().zip(col).for_each(|(s, v)| *s += v);
    }
}

/// [`row_sums_scalar`] compiled for AVX2: the same adds in the same order, on ymm
/// vectors (no FMA contraction happens in Rust).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_sums_avx2(m: &[f32], sums: &mut [f32]) {
    row_sums_scalar(m, sums);
}

/// The entries of `dst = src^T` with source row `>= o0` or source column `>= i0`
/// (all of them from (0, 0)): the edges the 8 x 8 blocks leave.
fn transpose_scalar(
    (rows, cols): (usize, usize),
    (o0, i0): (usize, usize),
    src: &[f32],
    dst: &mut [f32],
) {
    for o in 0..rows {
        let from = if o < o0 { i0 } else { 0 };
        for i in from..cols {
            dst[i + o * cols] = src[o + i * rows];
        }
    }
}

/// [`transpose`] in 8 x 8 blocks of ymm registers, the edges scalar.
///
/// # Safety
/// The CPU must support AVX2, and both slices hold `rows * cols` floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transpose_avx2((rows, cols): (usize, usize), src: &[f32], dst: &mut [f32]) {
    use std::arch::x86_64::*;
    let (ob, ib) = (rows / 8 * 8, cols / 8 * 8);
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    // SAFETY: every block read is rows o..o+8 of columns i..i+8 of `src` with
    // o + 8 <= rows and i + 8 <= cols, every write the transposed block of `dst`.
    unsafe {
        for o in (0..ob).step_by(8) {
            for i in (0..ib).step_by(8) {
                let r: [__m256; 8] =
                    std::array::from_fn(|c| _mm256_loadu_ps(s.add(o + (i + c) * rows)));
                let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let out = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (rr, v) in out.iter().enumerate() {
                    _mm256_storeu_ps(d.add(i + (o + rr) * cols), *v);
                }
            }
        }
    }
    transpose_scalar((rows, cols), (ob, ib), src, dst);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_kernel_transposes_and_sums_rows_exactly_like_the_scalar_loops() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut shapes = vec![(64, 64), (10, 64), (64, 35), (8, 8), (1, 1), (9, 17)];
        for _ in 0..30 {
            shapes.push((rng.random_range(1..40), rng.random_range(1..40)));
        }
        for (rows, cols) in shapes {
            let src: Vec<f32> = (0..rows * cols)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut want = vec![0.0f32; rows * cols];
            for o in 0..rows {
                for i in 0..cols {
                    want[i + o * cols] = src[o + i * rows];
                }
            }
            let mut want_sums = vec![0.0f32; rows];
            for col in src.chunks_exact(rows) {
                for (s, v) in want_sums.iter_mut().zip(col) {
                    *s += v;
                }
            }
            for kernel in Kernel::available_kernels() {
                let mut got = vec![f32::NAN; rows * cols];
                transpose(kernel, (rows, cols), &src, &mut got);
                assert_eq!(got, want, "{kernel:?} {rows}x{cols}");
                let mut sums = vec![f32::NAN; rows];
                row_sums(kernel, &src, &mut sums);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&sums), bits(&want_sums), "{kernel:?} {rows}x{cols}");
            }
        }
    }
}
