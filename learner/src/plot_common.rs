//! What the picture-making commands share: the embedded font, run colours, smoothing,
//! and encoding an RGB buffer as PNG.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result};
use plotters::style::{FontStyle, RGBColor, register_font};

/// The font family name every drawing asks for; it resolves to the embedded font.
pub const FONT: &str = "sans-serif";

/// DejaVu Sans (Bitstream Vera licence, see assets/DejaVuSans-LICENSE.txt), embedded so
/// text renders on machines without any system font.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font with plotters (idempotent).
pub fn init_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are compiled in and known good; a failure here is a broken build.
        if register_font(FONT, FontStyle::Normal, FONT_BYTES).is_err() {
            panic!("the embedded DejaVuSans.ttf does not parse");
        }
    });
}

/// Distinct line colours for runs on one chart (the tab10 palette).
pub const RUN_COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of run `k`.
pub fn run_colour(k: usize) -> RGBColor {
    RUN_COLOURS[k % RUN_COLOURS.len()]
}

/// Exponential moving average with TensorBoard's debiasing, so the first points are not
/// dragged towards zero: `weight` 0 is no smoothing, close to 1 very smooth.
pub fn ema(values: &[f64], weight: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(values.len());
    let mut acc = 0.0;
    let mut norm = 0.0;
    for &v in values {
        acc = acc * weight + (1.0 - weight) * v;
        norm = norm * weight + (1.0 - weight);
        out.push(if norm > 0.0 { acc / norm } else { v });
    }
    out
}

/// A colour from a perceptually ordered ramp (viridis, coarsely), `t` in [0, 1].
pub fn ramp(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 5] = [
        (68, 1, 84),
        (59, 82, 139),
        (33, 145, 140),
        (94, 201, 98),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Writes an RGB8 buffer as a PNG file.
pub fn write_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<()> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(BufWriter::new(f), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    w.write_image_data(rgb)
        .with_context(|| format!("writing {}", path.display()))?;
    w.finish()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Turns a plotters drawing error (not `Send + Sync` for every backend) into anyhow.
pub fn draw_err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("drawing {what}: {e:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ema_is_debiased_and_follows_a_step() {
        let v = ema(&[10.0, 10.0, 10.0, 0.0], 0.9);
        assert!((v[0] - 10.0).abs() < 1e-12);
        assert!((v[2] - 10.0).abs() < 1e-12);
        assert!(v[3] < 10.0 && v[3] > 5.0);
        assert_eq!(ema(&[1.0, 2.0], 0.0), vec![1.0, 2.0]);
    }

    #[test]
    fn ramp_ends() {
        assert_eq!(ramp(0.0), RGBColor(68, 1, 84));
        assert_eq!(ramp(1.0), RGBColor(253, 231, 37));
    }
}
