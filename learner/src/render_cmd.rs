//! `airsep-learner render`: one episode drawn like the thesis' Fig. 3.2: the sector, each
//! flight with its separation circle (radius d_min/2, so two circles touch exactly at a
//! loss of separation) and alert circle (radius d_alert/2), coloured clear / alert /
//! conflict, its target and its trail; one step as SVG, or the whole episode as a GIF.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use airsep::eval::fly_episode;
use airsep::sim::{Env, FlightStatus};
use airsep::units::m_to_nm;

use crate::plot_scene::{Align, Group, Rgb, Scene, Shape, paint, write_gif};
use crate::simulate_cmd::{Episode, EpisodeArgs};

/// Flags of `render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    /// Output: FILE.svg (one step) or FILE.gif (the whole episode, one frame per step).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Step drawn in an SVG (0 = right after reset; default: the last step).
    #[arg(long, value_name = "K")]
    pub step: Option<u32>,
    /// Width of the map in pixels.
    #[arg(long, default_value_t = 720, value_name = "PX")]
    pub size: u32,
    /// GIF frame duration in milliseconds.
    #[arg(long, default_value_t = 60, value_name = "MS")]
    pub frame_ms: u32,
}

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
struct Snap {
    step: u32,
    flights: Vec<FlightSnap>,
    pairs_now: usize,
    pair_steps_so_far: u32,
}

fn snapshot(env: &Env) -> Snap {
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
struct Layout {
    view: View,
    width: u32,
    height: u32,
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

fn layout(env: &Env, size: u32, title: String, last_step: u32) -> Layout {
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
fn scene(l: &Layout, snaps: &[Snap], k: usize) -> Scene {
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

/// Output kind, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Svg,
    Gif,
}

fn kind_of(path: &Path) -> Result<Kind> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("svg") => Ok(Kind::Svg),
        Some("gif") => Ok(Kind::Gif),
        _ => bail!(
            "--out {}: expected a .svg or .gif file name",
            path.display()
        ),
    }
}

/// Runs `render`.
pub fn run(a: RenderArgs) -> Result<()> {
    let kind = kind_of(&a.out)?;
    if kind == Kind::Gif && a.step.is_some() {
        bail!("--step selects the one step of an SVG; a GIF shows every step");
    }
    if !(200..=4000).contains(&a.size) {
        bail!("--size {}: expected 200 to 4000 pixels", a.size);
    }
    let Episode {
        scenario,
        sim_cfg,
        mut policy,
        origin,
    } = a.episode.prepare()?;
    let mut env = Env::new(sim_cfg)?;
    env.reset_to(&scenario);
    let mut snaps = vec![snapshot(&env)];
    fly_episode(&mut env, policy.as_mut(), |e, _| snaps.push(snapshot(e)));
    let m = env.metrics();
    let last = env.step_count();
    let title = format!(
        "{origin} · policy {} · {} flights · {} conflict pair-steps, min separation {:.1} NM",
        a.episode.policy,
        env.flights().len(),
        m.simultaneous_conflicts,
        m.min_separation_nm
    );
    let l = layout(&env, a.size, title, last);
    if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("--out {}", a.out.display()))?;
    }
    match kind {
        Kind::Svg => {
            let k = a.step.unwrap_or(last);
            if k > last {
                bail!("--step {k}: the episode has steps 0 to {last}");
            }
            let svg = scene(&l, &snaps, k as usize).to_svg();
            std::fs::write(&a.out, svg).with_context(|| format!("--out {}", a.out.display()))?;
        }
        Kind::Gif => {
            let mut frames = Vec::with_capacity(snaps.len());
            for k in 0..snaps.len() {
                frames.push(scene(&l, &snaps, k).rasterise()?);
            }
            let delay_cs = (a.frame_ms / 10).clamp(2, u16::MAX as u32) as u16;
            write_gif(&a.out, &frames, l.width, l.height, delay_cs)?;
        }
    }
    println!(
        "{}: {} steps, {} flights, conflicts {} pair-steps / {} pairs",
        a.out.display(),
        last,
        env.flights().len(),
        m.simultaneous_conflicts,
        m.aircraft_conflicts
    );
    Ok(())
}
