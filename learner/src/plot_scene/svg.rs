//! The SVG rendering of a scene: one `<g>` per group, classes and ids kept, so a test or
//! a browser's inspector can find each flight.

use std::fmt::Write as _;

use super::{Align, Paint, Rgb, Scene, Shape};

impl Rgb {
    fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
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
}
