//! The picture of one step of an episode, as `airsep-learner render` draws it (thesis
//! Fig. 3.2): the sector, each flight with its separation circle (radius d_min/2, so two
//! circles touch exactly at a loss of separation) and alert circle (radius d_alert/2),
//! coloured clear / alert / conflict, its target and its trail. Shared with the Python
//! package's `render_mode="rgb_array"` (python/src/render.rs includes this file), so both
//! draw the same picture.

use airsep::sim::{Env, FlightStatus};
use airsep::units::m_to_nm;

use crate::plot_scene::{Align, Group, Rgb, Scene, Shape, paint};

/// A flight's separation state as drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Clear,
    Alert,
    Conflict,
    Arrived,
    Exited,
    /// Not yet entered (continuous traffic): not drawn.
    Pending,
}

impl State {
    fn class(self) -> &'static str {
        match self {
            State::Clear => "clear",
            State::Alert => "alert",
            State::Conflict => "conflict",
            State::Arrived => "arrived",
            State::Exited => "exited",
            State::Pending => "pending",
        }
    }
    fn colour(self) -> Rgb {
        match self {
            State::Clear => GREEN,
            State::Alert => ORANGE,
            State::Conflict => RED,
            State::Arrived | State::Exited | State::Pending => GREY,
        }
    }
}

const GREEN: Rgb = Rgb(0, 153, 51);
const ORANGE: Rgb = Rgb(240, 140, 0);
const RED: Rgb = Rgb(210, 20, 20);
const GREY: Rgb = Rgb(150, 150, 150);
const INK: Rgb = Rgb(40, 40, 40);
const SECTOR_FILL: Rgb = Rgb(236, 241, 248);
const SECTOR_EDGE: Rgb = Rgb(60, 70, 110);
const WHITE: Rgb = Rgb(255, 255, 255);

/// One flight at one step, in NM.
#[derive(Debug, Clone, Copy)]
struct FlightSnap {
    pos: (f64, f64),
    track_rad: f64,
    target: (f64, f64),
    state: State,
}

/// The episode at one step.
#[derive(Debug, Clone)]
pub struct Snap {
    step: u32,
    flights: Vec<FlightSnap>,
    pairs_now: usize,
    pair_steps_so_far: u32,
}

/// The state of `env` as drawn at its current step.
pub fn snapshot(env: &Env) -> Snap {
    let si = env.si();
    let n = env.flights().len();
    let mut in_conflict = vec![false; n];
    for &(i, j) in env.conflict_pairs() {
        in_conflict[i as usize] = true;
        in_conflict[j as usize] = true;
    }
    let flights = env
        .flights()
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let state = match f.status {
                FlightStatus::Arrived => State::Arrived,
                FlightStatus::Exited => State::Exited,
                FlightStatus::Pending => State::Pending,
                FlightStatus::Active if in_conflict[i] => State::Conflict,
                FlightStatus::Active if env.d_closest_m(i) < si.d_alert_m => State::Alert,
                FlightStatus::Active => State::Clear,
            };
            FlightSnap {
                pos: (m_to_nm(f.pos.x), m_to_nm(f.pos.y)),
                track_rad: f.track_rad,
                target: (m_to_nm(f.target.x), m_to_nm(f.target.y)),
                state,
            }
        })
        .collect();
    Snap {
        step: env.step_count(),
        flights,
        pairs_now: env.conflict_pairs().len(),
        pair_steps_so_far: env.metrics().simultaneous_conflicts,
    }
}

/// NM to pixels: north up, the sector and its circles fitted into the map area.
struct View {
    x0: f64,
    y1: f64,
    scale: f64,
    left: f64,
    top: f64,
}

impl View {
    fn px(&self, p: (f64, f64)) -> (f64, f64) {
        (
            self.left + (p.0 - self.x0) * self.scale,
            self.top + (self.y1 - p.1) * self.scale,
        )
    }
}

/// Everything fixed across the episode's pictures.
pub struct Layout {
    view: View,
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    sector: Vec<(f64, f64)>,
    r_min_px: f64,
    r_alert_px: f64,
    title: String,
    last_step: u32,
    /// Text and header sizes relative to a 720-pixel map.
    ts: f64,
    /// The key and the scale bar need two footer rows on a narrow picture.
    footer_rows: u32,
    bar_nm: f64,
}

const HEADER_PX: f64 = 58.0;
const FOOTER_PX: f64 = 34.0;
const KEY: [(State, &str); 4] = [
    (State::Clear, "clear"),
    (State::Alert, "alert (< d_alert)"),
    (State::Conflict, "loss of separation (< d_min)"),
    (State::Arrived, "done"),
];

/// Estimated width of the key's entry for `label` (DejaVu Sans averages 0.55 em).
fn key_width(label: &str, ts: f64) -> f64 {
    (30.0 + 7.0 * label.len() as f64) * ts
}

/// The layout of `env`'s episode pictures, `size` pixels wide; `last_step` is the
/// step count the header shows as the episode's length.
pub fn layout(env: &Env, size: u32, title: String, last_step: u32) -> Layout {
    let si = env.si();
    let r_alert_nm = m_to_nm(si.d_alert_m) / 2.0;
    let sector: Vec<(f64, f64)> = env
        .airspace()
        .vertices()
        .iter()
        .map(|v| (m_to_nm(v.x), m_to_nm(v.y)))
        .collect();
    let margin = r_alert_nm + 2.0;
    let x0 = sector.iter().map(|p| p.0).fold(f64::INFINITY, f64::min) - margin;
    let x1 = sector.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max) + margin;
    let y0 = sector.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) - margin;
    let y1 = sector.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max) + margin;
    let scale = size as f64 / (x1 - x0);
    let map_h = ((y1 - y0) * scale).ceil();
    let ts = (size as f64 / 720.0).clamp(0.72, 1.6);
    // A scale bar of a round NM length about a sixth of the map wide.
    let want_nm = size as f64 / 6.0 / scale;
    let bar_nm = [5.0, 10.0, 20.0, 25.0, 50.0, 100.0, 200.0]
        .into_iter()
        .rfind(|&b| b <= want_nm)
        .unwrap_or(5.0);
    let key_w: f64 = 10.0 + KEY.iter().map(|(_, l)| key_width(l, ts)).sum::<f64>();
    let footer_rows = if key_w + bar_nm * scale + 30.0 > size as f64 {
        2
    } else {
        1
    };
    let view = View {
        x0,
        y1,
        scale,
        left: 0.0,
        top: HEADER_PX * ts,
    };
    Layout {
        view,
        width: size,
        height: ((HEADER_PX + FOOTER_PX * footer_rows as f64) * ts + map_h) as u32,
        sector,
        r_min_px: m_to_nm(si.d_min_m) / 2.0 * scale,
        r_alert_px: r_alert_nm * scale,
        title,
        last_step,
        ts,
        footer_rows,
        bar_nm,
    }
}

/// The picture of step `k` (trails from `snaps[..=k]`).
pub fn scene(l: &Layout, snaps: &[Snap], k: usize) -> Scene {
    let v = &l.view;
    let now = &snaps[k];
    let mut groups = Vec::new();
    groups.push(Group {
        class: "sector".into(),
        id: "sector".into(),
        shapes: vec![Shape::Polygon {
            class: "sector",
            points: l.sector.iter().map(|&p| v.px(p)).collect(),
            fill: Some(paint(SECTOR_FILL, 1.0)),
            stroke: Some((paint(SECTOR_EDGE, 1.0), 2.0)),
        }],
    });
    for (i, f) in now.flights.iter().enumerate() {
        if f.state == State::Pending {
            continue;
        }
        let colour = f.state.colour();
        let mut shapes = Vec::new();
        let trail: Vec<(f64, f64)> = snaps[..=k]
            .iter()
            .filter(|s| s.flights[i].state != State::Pending)
            .map(|s| v.px(s.flights[i].pos))
            .collect();
        if trail.len() > 1 {
            shapes.push(Shape::Line {
                class: "trail",
                points: trail,
                stroke: (paint(Rgb(90, 90, 90), 0.55), 1.5),
                dashed: false,
            });
        }
        let p = v.px(f.pos);
        let t = v.px(f.target);
        let active = matches!(f.state, State::Clear | State::Alert | State::Conflict);
        if active {
            shapes.push(Shape::Line {
                class: "to-target",
                points: vec![p, t],
                stroke: (paint(colour, 0.45), 1.0),
                dashed: true,
            });
            shapes.push(Shape::Circle {
                class: "alert-zone",
                centre: p,
                r: l.r_alert_px,
                fill: Some(paint(colour, 0.10)),
                stroke: Some((paint(colour, 0.75), 1.0)),
                dashed: true,
            });
            shapes.push(Shape::Circle {
                class: "separation",
                centre: p,
                r: l.r_min_px,
                fill: Some(paint(colour, 0.35)),
                stroke: Some((paint(colour, 1.0), 1.5)),
                dashed: false,
            });
            shapes.push(aircraft(
                p,
                f.track_rad,
                (l.r_min_px * 0.8).clamp(8.0, 24.0),
                colour,
            ));
        } else {
            shapes.push(Shape::Circle {
                class: "done",
                centre: p,
                r: 3.0,
                fill: Some(paint(GREY, 1.0)),
                stroke: None,
                dashed: false,
            });
        }
        // The target: a small square in the flight's colour while it still flies there.
        let h = 4.0;
        shapes.push(Shape::Polygon {
            class: "target",
            points: vec![
                (t.0 - h, t.1 - h),
                (t.0 + h, t.1 - h),
                (t.0 + h, t.1 + h),
                (t.0 - h, t.1 + h),
            ],
            fill: Some(paint(
                if active { colour } else { GREY },
                if active { 0.9 } else { 0.5 },
            )),
            stroke: Some((paint(INK, 0.8), 1.0)),
        });
        if active {
            shapes.push(Shape::Text {
                at: (t.0 + 7.0, t.1),
                text: format!("{i}"),
                size: 11.0,
                colour: GREY,
                align: Align::Left,
            });
        }
        shapes.push(Shape::Text {
            at: (p.0 + 8.0, p.1 - 10.0),
            text: format!("{i}"),
            size: 13.0,
            colour: INK,
            align: Align::Left,
        });
        groups.push(Group {
            class: format!("flight {}", f.state.class()),
            id: format!("flight-{i}"),
            shapes,
        });
    }
    groups.push(header(l, now));
    groups.push(footer(l));
    Scene {
        width: l.width,
        height: l.height,
        background: WHITE,
        groups,
    }
}

/// A small arrowhead pointing along the track (compass angle, y up in NM = up on screen).
fn aircraft(p: (f64, f64), track_rad: f64, len: f64, colour: Rgb) -> Shape {
    let (s, c) = track_rad.sin_cos();
    let fwd = (s, -c);
    let side = (c, s);
    let k = len / 14.0;
    let at = |f: f64, w: f64| {
        (
            p.0 + (fwd.0 * f + side.0 * w) * k,
            p.1 + (fwd.1 * f + side.1 * w) * k,
        )
    };
    Shape::Polygon {
        class: "aircraft",
        points: vec![at(9.0, 0.0), at(-5.0, 5.0), at(-2.0, 0.0), at(-5.0, -5.0)],
        fill: Some(paint(colour, 1.0)),
        stroke: Some((paint(INK, 1.0), 1.0)),
    }
}

fn header(l: &Layout, now: &Snap) -> Group {
    let active = now
        .flights
        .iter()
        .filter(|f| matches!(f.state, State::Clear | State::Alert | State::Conflict))
        .count();
    let text = |x: f64, y: f64, s: String, size: f64, colour: Rgb| Shape::Text {
        at: (x, y),
        text: s,
        size,
        colour,
        align: Align::Left,
    };
    let ts = l.ts;
    let shapes = vec![
        text(10.0, 16.0 * ts, l.title.clone(), 15.0 * ts, INK),
        text(
            10.0,
            40.0 * ts,
            format!(
                "step {}/{} · active flights {} · conflict pairs now {} · conflict pair-steps so far {}",
                now.step, l.last_step, active, now.pairs_now, now.pair_steps_so_far
            ),
            13.0 * ts,
            INK,
        ),
    ];
    Group {
        class: "header".into(),
        id: "header".into(),
        shapes,
    }
}

fn footer(l: &Layout) -> Group {
    let ts = l.ts;
    let row = FOOTER_PX * ts;
    let y = l.height as f64 - row * l.footer_rows as f64 + row / 2.0;
    let mut shapes = Vec::new();
    let mut x = 10.0;
    for (state, label) in KEY {
        shapes.push(Shape::Circle {
            class: "key",
            centre: (x + 6.0 * ts, y),
            r: 6.0 * ts,
            fill: Some(paint(state.colour(), 0.6)),
            stroke: Some((paint(state.colour(), 1.0), 1.5)),
            dashed: false,
        });
        shapes.push(Shape::Text {
            at: (x + 17.0 * ts, y),
            text: label.into(),
            size: 12.0 * ts,
            colour: INK,
            align: Align::Left,
        });
        x += key_width(label, ts);
    }
    let bar_nm = l.bar_nm;
    let bar_px = bar_nm * l.view.scale;
    let y = y + row * (l.footer_rows - 1) as f64;
    let x1 = l.width as f64 - 14.0;
    let x0 = x1 - bar_px;
    shapes.push(Shape::Line {
        class: "scale",
        points: vec![
            (x0, y - 4.0),
            (x0, y + 4.0),
            (x0, y),
            (x1, y),
            (x1, y - 4.0),
            (x1, y + 4.0),
        ],
        stroke: (paint(INK, 1.0), 1.5),
        dashed: false,
    });
    shapes.push(Shape::Text {
        at: ((x0 + x1) / 2.0, y - 10.0 * ts),
        text: format!("{bar_nm} NM"),
        size: 11.0 * ts,
        colour: INK,
        align: Align::Centre,
    });
    Group {
        class: "legend".into(),
        id: "legend".into(),
        shapes,
    }
}
