//! Model files as numpy arrays: `load_model` reads a model file or a training checkpoint
//! (the network `eval --policy dqn --checkpoint` would fly), `save_model` writes a model
//! file (`checkpoint::ModelFile`) that it reads.
//!
//! Weights are given PyTorch's `nn.Linear` way: layer l's weight is an array of shape
//! (out, in) and its bias (out,), so `q = W[-1] @ relu(... relu(W[0] @ x + b[0]) ...) + b[-1]`.

use std::path::PathBuf;

use airsep::checkpoint::{CheckpointError, Kind, ModelFile, encode, write_atomic};
use airsep::nn::Mlp;
use airsep::obs::ObsLayout;
use airsep::sim::NUM_ACTIONS;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};

use crate::config::type_name;
use crate::policies::{SHIPPED_MODEL, model_net};

/// The network of a model file or checkpoint: a dict with `layout`, `obs_dim`, `sizes`,
/// `weights` (float32 arrays (out, in)), `biases` (float32 arrays (out,)), `kind`
/// ("model" or "checkpoint") and `provenance` (model files; None for checkpoints).
#[pyfunction]
pub fn load_model<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (net, layout, kind, provenance) = match ModelFile::read(&path) {
        Ok(m) => {
            let layout = ObsLayout::from_name(&m.layout).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "{}: unknown observation layout `{}`",
                    path.display(),
                    m.layout
                ))
            })?;
            (m.net, layout, "model", Some(m.provenance))
        }
        Err(CheckpointError::WrongKind { .. }) => {
            let (net, layout) = model_net(&path)?;
            (net, layout, "checkpoint", None)
        }
        Err(e) => return Err(PyValueError::new_err(e.to_string())),
    };
    let out = PyDict::new(py);
    out.set_item("layout", layout.name())?;
    out.set_item("obs_dim", layout.dim())?;
    out.set_item("sizes", net.sizes().to_vec())?;
    let weights = PyList::empty(py);
    let biases = PyList::empty(py);
    let params = net.params_slice();
    let mut off = 0;
    for w in net.sizes().windows(2) {
        let (inp, outp) = (w[0], w[1]);
        // Column-major (out x in) is row-major (in x out): transpose to (out, in).
        let flat = &params[off..off + inp * outp];
        let mut rows = vec![0f32; inp * outp];
        for c in 0..inp {
            for r in 0..outp {
                rows[r * inp + c] = flat[c * outp + r];
            }
        }
        weights.append(PyArray1::from_vec(py, rows).reshape([outp, inp])?)?;
        off += inp * outp;
        biases.append(PyArray1::from_slice(py, &params[off..off + outp]))?;
        off += outp;
    }
    out.set_item("weights", weights)?;
    out.set_item("biases", biases)?;
    out.set_item("kind", kind)?;
    out.set_item("provenance", provenance)?;
    Ok(out)
}

/// Writes a model file of the network `weights`/`biases` (layout as `load_model`
/// returns) reading the observation `layout`.
#[pyfunction]
#[pyo3(signature = (path, weights, biases, layout="thesis35", provenance=""))]
pub fn save_model(
    path: PathBuf,
    weights: &Bound<'_, PyAny>,
    biases: &Bound<'_, PyAny>,
    layout: &str,
    provenance: &str,
) -> PyResult<()> {
    let l = ObsLayout::from_name(layout).ok_or_else(|| {
        PyValueError::new_err(format!(
            "layout: expected one of {}, got `{layout}`",
            ObsLayout::ALL.map(|l| l.name()).join(", ")
        ))
    })?;
    let ws = float_arrays(weights, "weights")?;
    let bs = float_arrays(biases, "biases")?;
    if ws.is_empty() || ws.len() != bs.len() {
        return Err(PyValueError::new_err(format!(
            "weights and biases: expected one of each per layer (at least one), got {} \
             weights and {} biases",
            ws.len(),
            bs.len()
        )));
    }
    let mut sizes = vec![l.dim()];
    let mut params = Vec::new();
    for (k, ((w, wshape), (b, bshape))) in ws.iter().zip(&bs).enumerate() {
        let inp = *sizes.last().expect("non-empty");
        if wshape.len() != 2 || wshape[1] != inp {
            return Err(PyValueError::new_err(format!(
                "weights[{k}]: expected shape (out, {inp}) ({}), got {wshape:?}",
                if k == 0 {
                    format!("the `{layout}` observation has {inp} floats")
                } else {
                    "the previous layer's outputs".to_string()
                }
            )));
        }
        let outp = wshape[0];
        if bshape.as_slice() != [outp] {
            return Err(PyValueError::new_err(format!(
                "biases[{k}]: expected shape ({outp},), got {bshape:?}"
            )));
        }
        for (what, v) in [("weights", w), ("biases", b)] {
            if let Some(bad) = v.iter().position(|x| !x.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "{what}[{k}]: every value must be finite, element {bad} is {}",
                    v[bad]
                )));
            }
        }
        // Row-major (out, in) to the column-major flat layout of `Mlp`.
        for c in 0..inp {
            for r in 0..outp {
                params.push(w[r * inp + c]);
            }
        }
        params.extend_from_slice(b);
        sizes.push(outp);
    }
    if *sizes.last().expect("non-empty") != NUM_ACTIONS {
        return Err(PyValueError::new_err(format!(
            "weights[-1]: the last layer must have {NUM_ACTIONS} outputs (one per action), got {}",
            sizes.last().expect("non-empty")
        )));
    }
    let net = Mlp::from_params(&sizes, params).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let file = ModelFile::new(l.name().to_string(), net, provenance.to_string());
    write_atomic(&path, &encode(Kind::Model, &file))
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The bytes of the shipped model (`models/airsep-dqn.bin`), compiled into the module.
#[pyfunction]
pub fn shipped_model_bytes<'py>(py: Python<'py>) -> Bound<'py, PyBytes> {
    PyBytes::new(py, SHIPPED_MODEL)
}

/// A sequence of float arrays as (row-major values, shape); `what` names it in errors.
fn float_arrays(seq: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<(Vec<f32>, Vec<usize>)>> {
    let np = seq.py().import("numpy")?;
    let items = seq.try_iter().map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: expected a list of arrays, got {}",
            type_name(seq)
        ))
    })?;
    let mut out = Vec::new();
    for (k, item) in items.enumerate() {
        let arr = np.call_method1("asarray", (item?,))?;
        let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
        if kind != "f" {
            let dtype = arr.getattr("dtype")?.str()?.to_string();
            return Err(PyValueError::new_err(format!(
                "{what}[{k}]: expected a float array, got dtype {dtype}"
            )));
        }
        let arr = arr.call_method1("astype", ("float32",))?;
        let arr = arr
            .cast::<PyArrayDyn<f32>>()
            .map_err(|_| PyValueError::new_err(format!("{what}[{k}]: not a float32 array")))?;
        let shape = arr.shape().to_vec();
        let values: Vec<f32> = arr.readonly().as_array().iter().copied().collect();
        out.push((values, shape));
    }
    Ok(out)
}
