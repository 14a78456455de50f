//! A retained picture of simple shapes in pixel coordinates: the shape model lives here,
//! its two renderings beside it (`svg`: text with one `<g>` per object, so tools and tests
//! can find each flight; `raster`: plotters into an RGB buffer), and `animation` encodes a
//! sequence of such buffers as a GIF.

mod animation;
mod raster;
mod svg;

pub use animation::write_gif;

/// An opaque colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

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

#[cfg(test)]
mod tests {
    use super::animation::{build_palette, nearest};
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
