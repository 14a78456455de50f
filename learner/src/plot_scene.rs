//! A retained picture of simple shapes in pixel coordinates, written either as SVG text
//! (with one `<g>` per object, so tools and tests can find each flight) or rasterised
//! with plotters into an RGB buffer, and a GIF encoder for a sequence of such buffers.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot_common::{FONT, draw_err, init_font};

/// An opaque colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
    fn plotters(self, alpha: f64) -> RGBAColor {
        RGBColor(self.0, self.1, self.2).mix(alpha)
    }
}

/// Fill or stroke paint: a colour and its opacity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paint {
    /// Colour.
    pub colour: Rgb,
    /// Opacity in [0, 1].
    pub alpha: f64,
}

/// Shorthand for a paint.
pub fn paint(colour: Rgb, alpha: f64) -> Paint {
    Paint { colour, alpha }
}

impl Paint {
    /// The raster stroke of this paint, `width` pixels wide (at least one).
    fn stroke(self, width: f64) -> ShapeStyle {
        self.colour
            .plotters(self.alpha)
            .stroke_width(width.round().max(1.0) as u32)
    }
}

/// Horizontal text alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// Text starts at the point.
    Left,
    /// Text is centred on the point.
    Centre,
}

/// A primitive, in pixels (y down).
#[derive(Debug, Clone)]
pub enum Shape {
    /// A closed polygon.
    Polygon {
        /// SVG class.
        class: &'static str,
        /// Vertices.
        points: Vec<(f64, f64)>,
        /// Fill, if any.
        fill: Option<Paint>,
        /// Outline and its width.
        stroke: Option<(Paint, f64)>,
    },
    /// A circle.
    Circle {
        /// SVG class.
        class: &'static str,
        /// Centre.
        centre: (f64, f64),
        /// Radius.
        r: f64,
        /// Fill, if any.
        fill: Option<Paint>,
        /// Outline and its width.
        stroke: Option<(Paint, f64)>,
        /// Draw the outline dashed.
        dashed: bool,
    },
    /// An open polyline.
    Line {
        /// SVG class.
        class: &'static str,
        /// Points.
        points: Vec<(f64, f64)>,
        /// Colour and width.
        stroke: (Paint, f64),
        /// Draw it dashed.
        dashed: bool,
    },
    /// A line of text; the point is its vertical centre.
    Text {
        /// Anchor point.
        at: (f64, f64),
        /// Content.
        text: String,
        /// Font size, px.
        size: f64,
        /// Colour.
        colour: Rgb,
        /// Alignment.
        align: Align,
    },
}

/// A named group of shapes (an SVG `<g>`).
#[derive(Debug, Clone, Default)]
pub struct Group {
    /// SVG class attribute.
    pub class: String,
    /// SVG id attribute.
    pub id: String,
    /// Contents, drawn in order.
    pub shapes: Vec<Shape>,
}

/// A whole picture.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Background.
    pub background: Rgb,
    /// Groups, drawn in order.
    pub groups: Vec<Group>,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn pts(points: &[(f64, f64)]) -> String {
    let mut s = String::new();
    for (k, (x, y)) in points.iter().enumerate() {
        let _ = write!(s, "{}{x:.1},{y:.1}", if k > 0 { " " } else { "" });
    }
    s
}

fn fill_attr(f: Option<Paint>) -> String {
    match f {
        Some(p) => format!(
            "fill=\"{}\" fill-opacity=\"{:.2}\"",
            p.colour.hex(),
            p.alpha
        ),
        None => "fill=\"none\"".to_string(),
    }
}

fn stroke_attr(s: Option<(Paint, f64)>, dashed: bool) -> String {
    match s {
        Some((p, w)) => format!(
            "stroke=\"{}\" stroke-opacity=\"{:.2}\" stroke-width=\"{w:.1}\"{}",
            p.colour.hex(),
            p.alpha,
            if dashed {
                " stroke-dasharray=\"5 4\""
            } else {
                ""
            }
        ),
        None => String::new(),
    }
}

impl Scene {
    /// The picture as an SVG document.
    pub fn to_svg(&self) -> String {
        let mut s = String::new();
        let (w, h) = (self.width, self.height);
        let _ = writeln!(
            s,
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
             font-family=\"DejaVu Sans, Verdana, sans-serif\">"
        );
        let _ = writeln!(
            s,
            "<rect width=\"{w}\" height=\"{h}\" fill=\"{}\"/>",
            self.background.hex()
        );
        for g in &self.groups {
            let _ = writeln!(
                s,
                "<g class=\"{}\" id=\"{}\">",
                xml_escape(&g.class),
                xml_escape(&g.id)
            );
            for shape in &g.shapes {
                match shape {
                    Shape::Polygon {
                        class,
                        points,
                        fill,
                        stroke,
                    } => {
                        let _ = writeln!(
                            s,
                            "  <polygon class=\"{class}\" points=\"{}\" {} {}/>",
                            pts(points),
                            fill_attr(*fill),
                            stroke_attr(*stroke, false)
                        );
                    }
                    Shape::Circle {
                        class,
                        centre,
                        r,
                        fill,
                        stroke,
                        dashed,
                    } => {
                        let _ = writeln!(
                            s,
                            "  <circle class=\"{class}\" cx=\"{:.1}\" cy=\"{:.1}\" r=\"{r:.1}\" {} {}/>",
                            centre.0,
                            centre.1,
                            fill_attr(*fill),
                            stroke_attr(*stroke, *dashed)
                        );
                    }
                    Shape::Line {
                        class,
                        points,
                        stroke,
                        dashed,
                    } => {
                        let _ = writeln!(
                            s,
                            "  <polyline class=\"{class}\" points=\"{}\" fill=\"none\" {} stroke-linejoin=\"round\"/>",
                            pts(points),
                            stroke_attr(Some(*stroke), *dashed)
                        );
                    }
                    Shape::Text {
                        at,
                        text,
                        size,
                        colour,
                        align,
                    } => {
                        let anchor = match align {
                            Align::Left => "start",
                            Align::Centre => "middle",
                        };
                        let _ = writeln!(
                            s,
                            "  <text x=\"{:.1}\" y=\"{:.1}\" font-size=\"{size:.1}\" fill=\"{}\" text-anchor=\"{anchor}\" \
                             dominant-baseline=\"central\">{}</text>",
                            at.0,
                            at.1,
                            colour.hex(),
                            xml_escape(text)
                        );
                    }
                }
            }
            let _ = writeln!(s, "</g>");
        }
        s.push_str("</svg>\n");
        s
    }

    /// The picture as an RGB8 buffer (width x height x 3).
    pub fn rasterise(&self) -> Result<Vec<u8>> {
        init_font();
        let (w, h) = (self.width, self.height);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let bg = self.background;
            root.fill(&RGBColor(bg.0, bg.1, bg.2))
                .map_err(draw_err("the scene"))?;
            let ip = |p: &(f64, f64)| (p.0.round() as i32, p.1.round() as i32);
            for g in &self.groups {
                for shape in &g.shapes {
                    match shape {
                        Shape::Polygon {
                            points,
                            fill,
                            stroke,
                            ..
                        } => {
                            let v: Vec<(i32, i32)> = points.iter().map(ip).collect();
                            if let Some(f) = fill {
                                root.draw(&Polygon::new(
                                    v.clone(),
                                    f.colour.plotters(f.alpha).filled(),
                                ))
                                .map_err(draw_err("a polygon"))?;
                            }
                            if let Some((p, width)) = stroke {
                                let mut closed = v.clone();
                                closed.extend(v.first().copied());
                                let style = p.stroke(*width);
                                root.draw(&PathElement::new(closed, style))
                                    .map_err(draw_err("a polygon"))?;
                            }
                        }
                        Shape::Circle {
                            centre,
                            r,
                            fill,
                            stroke,
                            dashed,
                            ..
                        } => {
                            let c = ip(centre);
                            let r = r.round().max(1.0) as i32;
                            if let Some(f) = fill {
                                root.draw(&Circle::new(c, r, f.colour.plotters(f.alpha).filled()))
                                    .map_err(draw_err("a circle"))?;
                            }
                            if let Some((p, width)) = stroke {
                                let style = p.stroke(*width);
                                if *dashed {
                                    let ring = ring_points(c, r as f64);
                                    root.draw(&DashedPathElement::new(ring, 5, 4, style))
                                        .map_err(draw_err("a circle"))?;
                                } else {
                                    root.draw(&Circle::new(c, r, style))
                                        .map_err(draw_err("a circle"))?;
                                }
                            }
                        }
                        Shape::Line {
                            points,
                            stroke: (p, width),
                            dashed,
                            ..
                        } => {
                            let v: Vec<(i32, i32)> = points.iter().map(ip).collect();
                            let style = p.stroke(*width);
                            if *dashed {
                                root.draw(&DashedPathElement::new(v, 4, 4, style))
                                    .map_err(draw_err("a line"))?;
                            } else {
                                root.draw(&PathElement::new(v, style))
                                    .map_err(draw_err("a line"))?;
                            }
                        }
                        Shape::Text {
                            at,
                            text,
                            size,
                            colour,
                            align,
                        } => {
                            let h = match align {
                                Align::Left => HPos::Left,
                                Align::Centre => HPos::Center,
                            };
                            let style = (FONT, *size)
                                .into_font()
                                .color(&RGBColor(colour.0, colour.1, colour.2))
                                .pos(Pos::new(h, VPos::Center));
                            root.draw(&Text::new(text.clone(), ip(at), style))
                                .map_err(draw_err("text"))?;
                        }
                    }
                }
            }
            root.present().map_err(draw_err("the scene"))?;
        }
        Ok(buf)
    }
}

fn ring_points(c: (i32, i32), r: f64) -> Vec<(i32, i32)> {
    let n = ((r * 0.8) as usize).clamp(24, 180);
    (0..=n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            (
                (c.0 as f64 + r * a.cos()).round() as i32,
                (c.1 as f64 + r * a.sin()).round() as i32,
            )
        })
        .collect()
}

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

fn build_palette(frames: &[Vec<u8>]) -> Vec<Rgb> {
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

fn nearest(pal: &[Rgb], c: [u8; 3]) -> u8 {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene {
            width: 60,
            height: 40,
            background: Rgb(255, 255, 255),
            groups: vec![Group {
                class: "flight".into(),
                id: "flight-0".into(),
                shapes: vec![
                    Shape::Circle {
                        class: "separation",
                        centre: (20.0, 20.0),
                        r: 10.0,
                        fill: Some(paint(Rgb(0, 153, 51), 1.0)),
                        stroke: None,
                        dashed: false,
                    },
                    Shape::Text {
                        at: (40.0, 20.0),
                        text: "a<b".into(),
                        size: 12.0,
                        colour: Rgb(0, 0, 0),
                        align: Align::Left,
                    },
                ],
            }],
        }
    }

    #[test]
    fn svg_has_groups_and_escapes_text() {
        let svg = scene().to_svg();
        assert!(svg.contains("<g class=\"flight\" id=\"flight-0\">"));
        assert!(svg.contains("<circle class=\"separation\""));
        assert!(svg.contains("a&lt;b"));
    }

    #[test]
    fn raster_paints_the_circle_and_the_palette_keeps_it_exact() {
        let s = scene();
        let buf = s.rasterise().unwrap();
        let at = |x: usize, y: usize| &buf[(y * 60 + x) * 3..(y * 60 + x) * 3 + 3];
        assert_eq!(at(20, 20), [0, 153, 51]);
        assert_eq!(at(2, 2), [255, 255, 255]);
        let pal = build_palette(&[buf]);
        assert!(pal.contains(&Rgb(0, 153, 51)));
        assert_eq!(pal[nearest(&pal, [0, 153, 51]) as usize], Rgb(0, 153, 51));
    }
}
