//! AVX-512F product kernel: the AVX2 kernel's scheme (column-major `a` read by
//! vector loads, `b` by scalar broadcasts at any stride, nothing packed, the
//! epilogue applied in registers) on 16-lane zmm registers and twice the tile.
//!
//! Each output entry is `bias + sum_p a[i, p] * b[p, j]` accumulated by one FMA per
//! `p` in increasing `p`, exactly as in the AVX2 kernel, so results are
//! bit-identical to it. Edge rows use mask registers instead of blend masks.

use std::arch::x86_64::*;

use super::Operands;
use super::tiles::{Tile, for_each_tile};

/// Rows per register tile: two 16-lane vectors.
const MR: usize = 32;
/// Columns per register tile: 2 x 12 accumulators plus two `a` vectors and a
/// broadcast use 27 of the 32 zmm registers.
const NR: usize = 12;

/// Kernel behind [`super::gemm`], same contract.
///
/// # Safety
/// The CPU must support AVX-512F, and the slices must satisfy the bounds
/// [`super::gemm`] asserts.
#[target_feature(enable = "avx512f,fma")]
pub(super) unsafe fn gemm(ops: Operands<'_>, c: &mut [f32]) {
    for_each_tile::<MR, NR>(ops, c, |t, cols| {
        macro_rules! run {
            ($v:literal) => {
                match cols {
                    12 => tile_of::<12, $v>(t),
                    11 => tile_of::<11, $v>(t),
                    10 => tile_of::<10, $v>(t),
                    9 => tile_of::<9, $v>(t),
                    8 => tile_of::<8, $v>(t),
                    7 => tile_of::<7, $v>(t),
                    6 => tile_of::<6, $v>(t),
                    5 => tile_of::<5, $v>(t),
                    4 => tile_of::<4, $v>(t),
                    3 => tile_of::<3, $v>(t),
                    2 => tile_of::<2, $v>(t),
                    _ => tile_of::<1, $v>(t),
                }
            };
        }
        // SAFETY: the tile lies inside the operands checked by the caller.
        // A tile of 16 rows or fewer (the 10-action output layer) needs one
        // vector per column, not two.
        unsafe { if t.rows > 16 { run!(2) } else { run!(1) } }
    });
}

/// Computes one tile of `V` vectors (16 rows each) per column. Rows past
/// `t.rows` are masked off, so their (possibly out-of-range) addresses are
/// never accessed.
///
/// # Safety
/// AVX-512F must be available and every unmasked address valid.
#[target_feature(enable = "avx512f,fma")]
unsafe fn tile_of<const COLS: usize, const V: usize>(t: &Tile) {
    // SAFETY: per the function contract.
    unsafe {
        let zero = _mm512_setzero_ps();
        // Macros rather than closures, so every intrinsic is compiled inside this
        // AVX-512 function and inlined.
        let mut masks: [__mmask16; V] = [0; V];
        for (v, mask) in masks.iter_mut().enumerate() {
            let rows = t.rows.saturating_sub(16 * v).min(16);
            *mask = ((1u32 << rows) - 1) as __mmask16;
        }
        macro_rules! load {
            ($p:expr) => {{
                let p: *const f32 = $p;
                let mut out = [zero; V];
                for (v, o) in out.iter_mut().enumerate() {
                    *o = _mm512_maskz_loadu_ps(masks[v], p.wrapping_add(16 * v));
                }
                out
            }};
        }
        let mut acc = [[zero; V]; COLS];
        if !t.bias.is_null() {
            acc = [load!(t.bias); COLS];
        }
        // One base pointer per column and a shared offset, so the broadcast
        // addresses of a step do not form a chain of dependent adds (see avx2.rs).
        let cols: [*const f32; COLS] = std::array::from_fn(|col| t.b.wrapping_add(col * t.csb));
        let mut ap = t.a;
        let mut off = 0usize;
        for _ in 0..t.k {
            let av = load!(ap);
            for (acc, &col) in acc.iter_mut().zip(&cols) {
                let bv = _mm512_set1_ps(*col.wrapping_add(off));
                for v in 0..V {
                    acc[v] = _mm512_fmadd_ps(av[v], bv, acc[v]);
                }
            }
            ap = ap.wrapping_add(t.lda);
            off += t.rsb;
        }
        for (col, acc) in acc.iter().enumerate() {
            let keep = if t.mask.is_null() {
                None
            } else {
                Some(load!(t.mask.wrapping_add(col * t.ldc)))
            };
            for v in 0..V {
                let mut out = acc[v];
                if t.relu {
                    // max(0, v) returns v when v is NaN, as the other kernels do.
                    out = _mm512_max_ps(zero, out);
                }
                if let Some(keep) = keep {
                    let active = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(keep[v], zero);
                    out = _mm512_maskz_mov_ps(active, out);
                }
                _mm512_mask_storeu_ps(t.c.wrapping_add(col * t.ldc + 16 * v), masks[v], out);
            }
        }
    }
}
