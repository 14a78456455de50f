//! A sequence of RGB8 frames as a looping GIF: one global palette, delta frames.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};

use super::Rgb;

/// Writes RGB8 frames as a looping GIF, `delay_cs` hundredths of a second each. One
/// global palette of the colours the frames use most keeps the scene's flat colours
/// exact; anti-aliased edges map to their nearest entry. Each frame after the first
/// stores only the rectangle that changed, unchanged pixels in it transparent, which
/// keeps a 350-step episode to a fraction of the size of full frames.
pub fn write_gif(
    path: &Path,
    frames: &[Vec<u8>],
    width: u32,
    height: u32,
    delay_cs: u16,
) -> Result<()> {
    let palette = build_palette(frames);
    let flat: Vec<u8> = palette.iter().flat_map(|c| [c.0, c.1, c.2]).collect();
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = gif::Encoder::new(BufWriter::new(f), width as u16, height as u16, &flat)
        .with_context(|| format!("writing {}", path.display()))?;
    enc.set_repeat(gif::Repeat::Infinite)
        .with_context(|| format!("writing {}", path.display()))?;
    let mut cache: HashMap<[u8; 3], u8> = HashMap::new();
    let mut indices = vec![0u8; (width * height) as usize];
    let mut prev: Option<Vec<u8>> = None;
    for rgb in frames {
        let mut last = ([0u8; 3], u8::MAX);
        for (px, out) in rgb.chunks_exact(3).zip(indices.iter_mut()) {
            let key = [px[0], px[1], px[2]];
            // Runs of one colour dominate a flat picture; skip the map for them.
            if key == last.0 && last.1 != u8::MAX {
                *out = last.1;
                continue;
            }
            let idx = *cache.entry(key).or_insert_with(|| nearest(&palette, key));
            last = (key, idx);
            *out = idx;
        }
        let frame = match &prev {
            None => gif::Frame {
                width: width as u16,
                height: height as u16,
                delay: delay_cs,
                dispose: gif::DisposalMethod::Keep,
                buffer: std::borrow::Cow::Borrowed(&indices),
                ..Default::default()
            },
            Some(p) => delta_frame(p, &indices, width as usize, height as usize, delay_cs),
        };
        enc.write_frame(&frame)
            .with_context(|| format!("writing {}", path.display()))?;
        prev = Some(indices.clone());
    }
    Ok(())
}

/// The palette index left free for the unchanged pixels of delta frames.
const TRANSPARENT: u8 = 255;

fn delta_frame(prev: &[u8], cur: &[u8], w: usize, h: usize, delay_cs: u16) -> gif::Frame<'static> {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0usize, 0usize);
    for y in 0..h {
        let row = y * w;
        for x in 0..w {
            if prev[row + x] != cur[row + x] {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    // A frame identical to the last still needs its time on screen: one transparent pixel.
    if x0 > x1 {
        (x0, y0, x1, y1) = (0, 0, 0, 0);
    }
    let (fw, fh) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut buf = Vec::with_capacity(fw * fh);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let i = y * w + x;
            buf.push(if prev[i] == cur[i] {
                TRANSPARENT
            } else {
                cur[i]
            });
        }
    }
    gif::Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: fw as u16,
        height: fh as u16,
        delay: delay_cs,
        dispose: gif::DisposalMethod::Keep,
        transparent: Some(TRANSPARENT),
        buffer: std::borrow::Cow::Owned(buf),
        ..Default::default()
    }
}

pub(super) fn build_palette(frames: &[Vec<u8>]) -> Vec<Rgb> {
    let mut counts: HashMap<[u8; 3], u64> = HashMap::new();
    // A handful of frames across the episode see every colour the scene uses.
    let picks: Vec<usize> = if frames.len() <= 8 {
        (0..frames.len()).collect()
    } else {
        (0..8).map(|k| k * (frames.len() - 1) / 7).collect()
    };
    for &i in &picks {
        for px in frames[i].chunks_exact(3) {
            *counts.entry([px[0], px[1], px[2]]).or_default() += 1;
        }
    }
    let mut v: Vec<([u8; 3], u64)> = counts.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut pal: Vec<Rgb> = v
        .iter()
        .take(200)
        .map(|(c, _)| Rgb(c[0], c[1], c[2]))
        .collect();
    // A coarse grey ramp covers the anti-aliased text and outlines the top colours miss.
    for k in 0..(255 - pal.len()).min(55) {
        let g = (k * 255 / 54) as u8;
        pal.push(Rgb(g, g, g));
    }
    // The last index stays free for the delta frames' transparency.
    pal.truncate(255);
    pal
}

pub(super) fn nearest(pal: &[Rgb], c: [u8; 3]) -> u8 {
    let d = |p: &Rgb| {
        let dr = p.0 as i32 - c[0] as i32;
        let dg = p.1 as i32 - c[1] as i32;
        let db = p.2 as i32 - c[2] as i32;
        2 * dr * dr + 4 * dg * dg + 3 * db * db
    };
    pal.iter()
        .enumerate()
        .min_by_key(|(_, p)| d(p))
        .map_or(0, |(i, _)| i as u8)
}
