//! What `render_mode="rgb_array"` adds to the render command's scene code: its title,
//! and (for the tests that compare the two) reading back a GIF the command wrote.

use std::fs::File;
use std::path::PathBuf;

use airsep::sim::Env;
use numpy::{PyArray1, PyArray4, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The header's first line, as `airsep-learner render --seed S --policy P` writes it.
pub fn title(seed: u64, policy: &str, env: &Env) -> String {
    let m = env.metrics();
    format!(
        "seed {seed} · policy {policy} · {} flights · {} conflict pair-steps, min separation {:.1} NM",
        env.flights().len(),
        m.simultaneous_conflicts,
        m.min_separation_nm
    )
}

/// The frames of a GIF, composed as a viewer shows them, RGB uint8 [frames, height,
/// width, 3]: for comparing `render_mode="rgb_array"` with `airsep-learner render`.
#[pyfunction]
pub fn decode_gif_frames<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<Bound<'py, PyArray4<u8>>> {
    let err = |e: &dyn std::fmt::Display| PyValueError::new_err(format!("{}: {e}", path.display()));
    let file = File::open(&path).map_err(|e| err(&e))?;
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(file).map_err(|e| err(&e))?;
    let (w, h) = (dec.width() as usize, dec.height() as usize);
    let mut canvas = vec![0u8; w * h * 3];
    let mut out: Vec<u8> = Vec::new();
    let mut count = 0usize;
    while let Some(frame) = dec.read_next_frame().map_err(|e| err(&e))? {
        let (fl, ft) = (frame.left as usize, frame.top as usize);
        let fw = frame.width as usize;
        for (k, px) in frame.buffer.chunks_exact(4).enumerate() {
            let (x, y) = (fl + k % fw, ft + k / fw);
            if px[3] == 0 || x >= w || y >= h {
                continue;
            }
            let at = (y * w + x) * 3;
            canvas[at..at + 3].copy_from_slice(&px[..3]);
        }
        out.extend_from_slice(&canvas);
        count += 1;
    }
    let arr = PyArray1::from_vec(py, out);
    arr.reshape([count, h, w, 3])
}
