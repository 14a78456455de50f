//! AVX2/FMA product kernel for the small matrices of a DQN (tens of rows and
//! columns, all resident in L1).
//!
//! At these sizes a general-purpose GEMM spends as long packing its operands
//! (scalar copies for every strided one) and allocating packing buffers as
//! multiplying. Here `a` is already column-major, so each 16-row column slice
//! is two vector loads, and `b` is only ever read by scalar broadcasts, which
//! work for any stride: nothing is packed or allocated. Bias, ReLU and ReLU
//! derivative are applied in registers before the single store.
//!
//! Each output entry is `bias + sum_p a[i, p] * b[p, j]` accumulated by one FMA per
//! `p` in increasing `p`, the same sequence the AVX-512 kernel runs, so the two
//! give bit-identical results.

use std::arch::x86_64::*;

use super::Operands;
use super::tiles::{Tile, for_each_tile};

/// Rows per register tile: two 8-lane vectors.
const MR: usize = 16;
/// Columns per register tile: 2 x 6 accumulators plus two `a` vectors and
/// one broadcast use 15 of the 16 ymm registers.
const NR: usize = 6;

/// Kernel behind [`super::gemm`], same contract.
///
/// # Safety
/// The CPU must support AVX2 and FMA, and the slices must satisfy the
/// bounds [`super::gemm`] asserts.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm(ops: Operands<'_>, c: &mut [f32]) {
    for_each_tile::<MR, NR>(ops, c, |t, cols| {
        macro_rules! run {
            ($full:literal) => {
                match cols {
                    6 => tile_of::<6, $full>(t),
                    5 => tile_of::<5, $full>(t),
                    4 => tile_of::<4, $full>(t),
                    3 => tile_of::<3, $full>(t),
                    2 => tile_of::<2, $full>(t),
                    _ => tile_of::<1, $full>(t),
                }
            };
        }
        // SAFETY: the tile lies inside the operands checked by the caller.
        unsafe {
            if t.rows == MR {
                run!(true)
            } else {
                run!(false)
            }
        }
    });
}

/// Computes one tile. `FULL` tiles have all MR rows; edge tiles mask the
/// missing rows, whose (possibly out-of-range) addresses are never accessed.
///
/// # Safety
/// AVX2 and FMA must be available and every unmasked address valid.
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_of<const COLS: usize, const FULL: bool>(t: &Tile) {
    // SAFETY: per the function contract.
    unsafe {
        let zero = _mm256_setzero_ps();
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let m0 = _mm256_cmpgt_epi32(_mm256_set1_epi32(t.rows.min(8) as i32), lanes);
        let m1 = _mm256_cmpgt_epi32(_mm256_set1_epi32(t.rows.saturating_sub(8) as i32), lanes);
        macro_rules! load2 {
            ($p:expr) => {{
                let p: *const f32 = $p;
                if FULL {
                    (_mm256_loadu_ps(p), _mm256_loadu_ps(p.wrapping_add(8)))
                } else {
                    (
                        _mm256_maskload_ps(p, m0),
                        _mm256_maskload_ps(p.wrapping_add(8), m1),
                    )
                }
            }};
        }
        let mut acc = [[zero; 2]; COLS];
        if !t.bias.is_null() {
            let (b0, b1) = load2!(t.bias);
            acc = [[b0, b1]; COLS];
        }
        // One base pointer per column and one shared offset: every broadcast address
        // is then base + offset, so the addresses of one step do not wait on each
        // other. (Walking a single pointer across the columns made LLVM chain six
        // dependent adds per step, 7 cycles against the 6 the 12 FMAs need on two
        // pipes.)
        let cols: [*const f32; COLS] = std::array::from_fn(|col| t.b.wrapping_add(col * t.csb));
        let mut ap = t.a;
        let mut off = 0usize;
        for _ in 0..t.k {
            let (a0, a1) = load2!(ap);
            for (acc, &col) in acc.iter_mut().zip(&cols) {
                let bv = _mm256_broadcast_ss(&*col.wrapping_add(off));
                acc[0] = _mm256_fmadd_ps(a0, bv, acc[0]);
                acc[1] = _mm256_fmadd_ps(a1, bv, acc[1]);
            }
            ap = ap.wrapping_add(t.lda);
            off += t.rsb;
        }
        for (col, acc) in acc.iter().enumerate() {
            let (mut v0, mut v1) = (acc[0], acc[1]);
            if t.relu {
                // max(0, v) returns v when v is NaN, as the portable path does.
                v0 = _mm256_max_ps(zero, v0);
                v1 = _mm256_max_ps(zero, v1);
            }
            if !t.mask.is_null() {
                let (k0, k1) = load2!(t.mask.wrapping_add(col * t.ldc));
                v0 = _mm256_and_ps(v0, _mm256_cmp_ps::<_CMP_GT_OQ>(k0, zero));
                v1 = _mm256_and_ps(v1, _mm256_cmp_ps::<_CMP_GT_OQ>(k1, zero));
            }
            let cp = t.c.wrapping_add(col * t.ldc);
            if FULL {
                _mm256_storeu_ps(cp, v0);
                _mm256_storeu_ps(cp.wrapping_add(8), v1);
            } else {
                _mm256_maskstore_ps(cp, m0, v0);
                _mm256_maskstore_ps(cp.wrapping_add(8), m1, v1);
            }
        }
    }
}
