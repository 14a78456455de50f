//! The product through nalgebra's `gemm` (the `matrixmultiply` kernels) and plain
//! loops: any CPU. It rounds differently from the SIMD kernels (matrixmultiply
//! blocks the sum), so results agree with them to rounding, not to the bit.

use nalgebra::{DMatrixView, DMatrixViewMut, Dyn};

use super::{Epilogue, Operands};

/// Strided read-only matrix view: a transpose is the same data with the strides swapped.
type View<'a> = DMatrixView<'a, f32, Dyn, Dyn>;

/// [`super::gemm`] through nalgebra, same contract.
pub(super) fn gemm(ops: Operands<'_>, c: &mut [f32]) {
    let Operands {
        dims: (m, n, k),
        a,
        b: (b, rsb, csb),
        bias,
        epi,
    } = ops;
    let av = View::from_slice_with_strides(a, m, k, 1, m);
    let bv = View::from_slice_with_strides(b, k, n, rsb, csb);
    let mut cv = DMatrixViewMut::from_slice(c, m, n);
    // nalgebra 0.34's own fallback for products with a dimension of 5 or less
    // indexes strided operands out of bounds, so those are done here.
    const NALGEBRA_SMALL_DIM: usize = 5;
    if m > NALGEBRA_SMALL_DIM && n > NALGEBRA_SMALL_DIM && k > NALGEBRA_SMALL_DIM {
        cv.gemm(1.0, &av, &bv, 0.0);
    } else {
        for j in 0..n {
            for i in 0..m {
                cv[(i, j)] = (0..k).map(|p| av[(i, p)] * bv[(p, j)]).sum();
            }
        }
    }
    for (j, col) in c.chunks_exact_mut(m).enumerate() {
        if let Some(bias) = bias {
            col.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
        }
        match epi {
            Epilogue::Linear => {}
            // `<` rather than `max` so a NaN propagates instead of hiding.
            Epilogue::Relu => col
                .iter_mut()
                .for_each(|v| *v = if *v < 0.0 { 0.0 } else { *v }),
            // A select, not a branch: activity is data-dependent and mispredicts.
            Epilogue::ReluGrad(act) => {
                for (v, &a) in col.iter_mut().zip(&act[j * m..(j + 1) * m]) {
                    *v = if a > 0.0 { *v } else { 0.0 };
                }
            }
        }
    }
}
