//! A parallel-coordinates picture (thesis Fig. 3.7): one vertical axis per swept
//! parameter and metric, one polyline per setting, coloured by one of the axes.

use std::path::Path;

use anyhow::{Result, bail};

use crate::plot_common::{ramp, write_png};
use crate::plot_scene::{Align, Group, Rgb, Scene, Shape, paint};

/// One axis: its name and each line's value on it, as text (numbers are recognised).
#[derive(Debug, Clone)]
pub struct PcAxis {
    /// Axis title.
    pub name: String,
    /// One value per line.
    pub values: Vec<String>,
}

/// How an axis places its values.
enum Scale {
    Linear(f64, f64),
    Log(f64, f64),
    Categories(Vec<String>),
}

impl Scale {
    fn of(values: &[String]) -> Self {
        let nums: Option<Vec<f64>> = values
            .iter()
            .map(|v| v.trim().parse::<f64>().ok())
            .collect();
        match nums {
            Some(n) if n.iter().all(|v| v.is_finite()) && !n.is_empty() => {
                let lo = n.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = n.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                // Learning rates and buffer sizes are swept by factors, not steps.
                if lo > 0.0 && hi / lo >= 50.0 {
                    Scale::Log(lo, hi)
                } else {
                    Scale::Linear(lo, hi)
                }
            }
            _ => {
                let mut cats: Vec<String> = Vec::new();
                for v in values {
                    if !cats.contains(v) {
                        cats.push(v.clone());
                    }
                }
                Scale::Categories(cats)
            }
        }
    }

    /// Position in [0, 1], 0 at the bottom.
    fn pos(&self, v: &str) -> f64 {
        match self {
            Scale::Linear(lo, hi) => {
                let x: f64 = v.trim().parse().unwrap_or(*lo);
                if hi > lo { (x - lo) / (hi - lo) } else { 0.5 }
            }
            Scale::Log(lo, hi) => {
                let x: f64 = v.trim().parse().unwrap_or(*lo);
                (x.ln() - lo.ln()) / (hi.ln() - lo.ln())
            }
            Scale::Categories(c) => {
                let i = c.iter().position(|x| x == v).unwrap_or(0);
                if c.len() > 1 {
                    i as f64 / (c.len() - 1) as f64
                } else {
                    0.5
                }
            }
        }
    }

    /// Tick labels and their positions.
    fn ticks(&self) -> Vec<(f64, String)> {
        match self {
            Scale::Linear(lo, hi) if hi > lo => (0..=4)
                .map(|k| (k as f64 / 4.0, fmt_num(lo + (hi - lo) * k as f64 / 4.0)))
                .collect(),
            Scale::Linear(lo, _) => vec![(0.5, fmt_num(*lo))],
            Scale::Log(lo, hi) => (0..=4)
                .map(|k| (k as f64 / 4.0, fmt_num(lo * (hi / lo).powf(k as f64 / 4.0))))
                .collect(),
            Scale::Categories(c) => c.iter().map(|s| (self.pos(s), s.clone())).collect(),
        }
    }
}

/// A number in a few significant digits.
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-2..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Draws the axes and one line per setting, coloured by axis `colour_by`, into a PNG.
pub fn write_parallel_png(
    path: &Path,
    title: &str,
    axes: &[PcAxis],
    colour_by: usize,
) -> Result<()> {
    if axes.len() < 2 || colour_by >= axes.len() {
        bail!("a parallel-coordinates plot needs at least two axes");
    }
    let lines = axes[0].values.len();
    if axes.iter().any(|a| a.values.len() != lines) {
        bail!("every axis needs one value per line");
    }
    let (w, h) = (1300u32, 640u32);
    let (left, right, top, bottom) = (90.0, 150.0, 90.0, 50.0);
    let span_x = w as f64 - left - right;
    let span_y = h as f64 - top - bottom;
    let xs: Vec<f64> = (0..axes.len())
        .map(|k| left + span_x * k as f64 / (axes.len() - 1) as f64)
        .collect();
    let y_of = |p: f64| top + (1.0 - p) * span_y;
    let scales: Vec<Scale> = axes.iter().map(|a| Scale::of(&a.values)).collect();
    let ink = Rgb(40, 40, 40);

    let mut lines_g = Group {
        class: "lines".into(),
        id: "lines".into(),
        shapes: Vec::new(),
    };
    let colour_pos = |i: usize| scales[colour_by].pos(&axes[colour_by].values[i]);
    // The best lines are drawn last so they stay visible where lines cross.
    let mut order: Vec<usize> = (0..lines).collect();
    order.sort_by(|&a, &b| colour_pos(a).total_cmp(&colour_pos(b)));
    for i in order {
        let c = ramp(colour_pos(i));
        let points = axes
            .iter()
            .zip(&scales)
            .zip(&xs)
            .map(|((a, s), &x)| (x, y_of(s.pos(&a.values[i]))))
            .collect();
        lines_g.shapes.push(Shape::Line {
            class: "setting",
            points,
            stroke: (paint(Rgb(c.0, c.1, c.2), 0.9), 2.5),
            dashed: false,
        });
    }

    let mut axes_g = Group {
        class: "axes".into(),
        id: "axes".into(),
        shapes: Vec::new(),
    };
    for ((a, s), &x) in axes.iter().zip(&scales).zip(&xs) {
        axes_g.shapes.push(Shape::Line {
            class: "axis",
            points: vec![(x, top), (x, top + span_y)],
            stroke: (paint(ink, 1.0), 1.5),
            dashed: false,
        });
        axes_g.shapes.push(Shape::Text {
            at: (x, top - 22.0),
            text: a.name.clone(),
            size: 14.0,
            colour: ink,
            align: Align::Centre,
        });
        for (p, label) in s.ticks() {
            let y = y_of(p);
            axes_g.shapes.push(Shape::Line {
                class: "tick",
                points: vec![(x - 4.0, y), (x, y)],
                stroke: (paint(ink, 1.0), 1.0),
                dashed: false,
            });
            // A white backing keeps the label legible where lines run along the axis ends.
            let tw = 0.6 * 12.0 * label.chars().count() as f64;
            axes_g.shapes.push(Shape::Polygon {
                class: "label-bg",
                points: vec![
                    (x + 3.0, y - 8.0),
                    (x + 7.0 + tw, y - 8.0),
                    (x + 7.0 + tw, y + 8.0),
                    (x + 3.0, y + 8.0),
                ],
                fill: Some(paint(Rgb(255, 255, 255), 0.85)),
                stroke: None,
            });
            axes_g.shapes.push(Shape::Text {
                at: (x + 5.0, y),
                text: label,
                size: 12.0,
                colour: Rgb(50, 50, 50),
                align: Align::Left,
            });
        }
    }
    axes_g.shapes.push(Shape::Text {
        at: (left - 60.0, 24.0),
        text: title.to_string(),
        size: 17.0,
        colour: ink,
        align: Align::Left,
    });

    // Colour key: a vertical ramp beside the last axis.
    let kx = w as f64 - 75.0;
    let steps = 40;
    for k in 0..steps {
        let p0 = k as f64 / steps as f64;
        let p1 = (k + 1) as f64 / steps as f64;
        let c = ramp((p0 + p1) / 2.0);
        axes_g.shapes.push(Shape::Polygon {
            class: "key",
            points: vec![
                (kx, y_of(p0)),
                (kx + 16.0, y_of(p0)),
                (kx + 16.0, y_of(p1)),
                (kx, y_of(p1)),
            ],
            fill: Some(paint(Rgb(c.0, c.1, c.2), 1.0)),
            stroke: None,
        });
    }
    let kt = scales[colour_by].ticks();
    for (p, label) in [kt.first(), kt.last()].into_iter().flatten() {
        axes_g.shapes.push(Shape::Text {
            at: (kx + 22.0, y_of(*p)),
            text: label.clone(),
            size: 12.0,
            colour: ink,
            align: Align::Left,
        });
    }

    let scene = Scene {
        width: w,
        height: h,
        background: Rgb(255, 255, 255),
        groups: vec![lines_g, axes_g],
    };
    let buf = scene.rasterise()?;
    write_png(path, &buf, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_place_numbers_factors_and_names() {
        let s = Scale::of(&["1".into(), "3".into(), "2".into()]);
        assert_eq!(s.pos("2"), 0.5);
        let s = Scale::of(&["0.001".into(), "0.1".into()]);
        assert!(matches!(s, Scale::Log(..)));
        assert!((s.pos("0.01") - 0.5).abs() < 1e-9);
        let s = Scale::of(&["relu".into(), "tanh".into(), "relu".into()]);
        assert_eq!(s.pos("tanh"), 1.0);
        assert_eq!(fmt_num(0.0005), "5.0e-4");
        assert_eq!(fmt_num(42.31), "42.3");
    }
}
