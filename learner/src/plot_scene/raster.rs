//! The raster rendering of a scene: plotters drawing into an RGB8 buffer with the
//! embedded font, for PNG stills and GIF frames.

use anyhow::Result;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{Align, Paint, Rgb, Scene, Shape};
use crate::plot_common::{FONT, draw_err, init_font};

impl Rgb {
    fn plotters(self, alpha: f64) -> RGBAColor {
        RGBColor(self.0, self.1, self.2).mix(alpha)
    }
}

impl Paint {
    /// The raster stroke of this paint, `width` pixels wide (at least one).
    fn stroke(self, width: f64) -> ShapeStyle {
        self.colour
            .plotters(self.alpha)
            .stroke_width(width.round().max(1.0) as u32)
    }
}

impl Scene {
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
