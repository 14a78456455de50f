//! Actions from Python: any integer array-like of the right shape, checked before it
//! reaches the simulator (whose out-of-range actions are caller bugs that panic).

use airsep::sim::NUM_ACTIONS;
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::config::type_name;

/// Reads `obj` (shape `shape`, integer dtype) into `out` (row-major, same length).
/// Entries whose `needed(flat index)` is false may hold anything and read as 0; the
/// others must be actions `0..NUM_ACTIONS`. `what` names the argument in errors.
pub fn read_actions(
    obj: &Bound<'_, PyAny>,
    shape: &[usize],
    what: &str,
    needed: impl Fn(usize) -> bool,
    out: &mut [u8],
) -> PyResult<()> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,)).map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: expected an integer array of shape {shape:?}, got {}",
            type_name(obj)
        ))
    })?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind != "i" && kind != "u" {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(PyValueError::new_err(format!(
            "{what}: expected an integer array (action indices 0..{NUM_ACTIONS}), got dtype {dtype}"
        )));
    }
    let arr = arr.call_method1("astype", ("int64",))?;
    let arr = arr
        .cast::<PyArrayDyn<i64>>()
        .map_err(|_| PyValueError::new_err(format!("{what}: not convertible to int64")))?;
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape {shape:?}, got {:?}",
            arr.shape()
        )));
    }
    let ro = arr.readonly();
    let view = ro.as_array();
    for (k, (&a, slot)) in view.iter().zip(out.iter_mut()).enumerate() {
        if !needed(k) {
            *slot = 0;
            continue;
        }
        if !(0..NUM_ACTIONS as i64).contains(&a) {
            let index = unflatten(k, shape);
            return Err(PyValueError::new_err(format!(
                "{what}{index:?}: action {a} out of range, expected 0..{} for a flight \
                 still flying",
                NUM_ACTIONS - 1
            )));
        }
        *slot = a as u8;
    }
    Ok(())
}

/// The multi-index of flat index `k` in `shape`.
fn unflatten(mut k: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (d, &n) in shape.iter().enumerate().rev() {
        idx[d] = k % n.max(1);
        k /= n.max(1);
    }
    idx
}
