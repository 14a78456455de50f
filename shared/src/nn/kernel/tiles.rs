//! The register-tile walk the SIMD kernels share: the output cut into MR x NR
//! blocks, each handed to the kernel's own tile routine with its operand addresses.

use super::{Epilogue, Operands};

/// One MR x NR (or smaller, at the edges) block of the output.
pub(super) struct Tile {
    /// Inner dimension of the product.
    pub k: usize,
    /// The block's first row of `a` (column-major, leading dimension `lda`).
    pub a: *const f32,
    /// Leading dimension of `a`.
    pub lda: usize,
    /// Entry (0, first column of the block) of `b`.
    pub b: *const f32,
    /// Row stride of `b`.
    pub rsb: usize,
    /// Column stride of `b`.
    pub csb: usize,
    /// The block's first entry of `c` (column-major, leading dimension `ldc`).
    pub c: *mut f32,
    /// Leading dimension of `c` (and of `mask`).
    pub ldc: usize,
    /// Rows of the block (MR but at the bottom edge).
    pub rows: usize,
    /// The block's first bias entry, or null.
    pub bias: *const f32,
    /// Whether ReLU is applied before the store.
    pub relu: bool,
    /// The block's first activation entry for the ReLU derivative, or null.
    pub mask: *const f32,
}

/// Calls `tile(t, cols)` for every MR x NR block of `c = ops`, columns outer, in
/// the order both SIMD kernels have always run (each entry is computed by one
/// block alone, so the order does not move a bit). Inlined into the caller's
/// `#[target_feature]` function, so `tile`'s intrinsics compile there.
#[inline(always)]
pub(super) fn for_each_tile<const MR: usize, const NR: usize>(
    ops: Operands<'_>,
    c: &mut [f32],
    mut tile: impl FnMut(&Tile, usize),
) {
    let Operands {
        dims: (m, n, k),
        a,
        b: (b, rsb, csb),
        bias,
        epi,
    } = ops;
    let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    let bias = bias.map_or(std::ptr::null(), <[f32]>::as_ptr);
    let (relu, mask) = match epi {
        Epilogue::Linear => (false, std::ptr::null()),
        Epilogue::Relu => (true, std::ptr::null()),
        Epilogue::ReluGrad(act) => (false, act.as_ptr()),
    };
    let offset = |p: *const f32, by: usize| if p.is_null() { p } else { p.wrapping_add(by) };
    for j in (0..n).step_by(NR) {
        let cols = (n - j).min(NR);
        for i in (0..m).step_by(MR) {
            let t = Tile {
                k,
                a: a.wrapping_add(i),
                lda: m,
                b: b.wrapping_add(j * csb),
                rsb,
                csb,
                c: c.wrapping_add(i + j * m),
                ldc: m,
                rows: (m - i).min(MR),
                bias: offset(bias, i),
                relu,
                mask: offset(mask, i + j * m),
            };
            tile(&t, cols);
        }
    }
}
