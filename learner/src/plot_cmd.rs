//! `airsep-learner plot`: PNG learning curves of one or several runs (thesis Figs.
//! 4.11-4.18, 4.27): each metric per episode as a faded raw line under its exponential
//! moving average, one colour per run.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use plotters::coord::Shift;
use plotters::prelude::*;

use airsep::run_dir::RunDir;

use crate::plot_common::{FONT, draw_err, ema, init_font, run_colour, write_png};

/// Flags of `plot`.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run to plot (repeat to compare several runs on each chart).
    #[arg(long, required = true, value_name = "NAME")]
    pub run: Vec<String>,
    /// Where runs live.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    pub runs_dir: PathBuf,
    /// Output directory (default: RUNS_DIR/<first run>/plots).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Horizontal axis.
    #[arg(long, value_enum, default_value_t = XAxis::Episode)]
    pub x: XAxis,
    /// Moving-average weight in [0, 1): 0 draws the raw values only, 0.99 is very smooth
    /// (lowered for a short series, so the average spans at most a fifth of its points).
    #[arg(long, default_value_t = 0.9, value_name = "W")]
    pub smoothing: f64,
}

/// What the horizontal axis counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum XAxis {
    /// Finished episodes.
    Episode,
    /// Environment steps.
    EnvSteps,
}

/// A CSV file as named numeric columns.
#[derive(Debug, Clone, Default)]
pub struct Table {
    names: Vec<String>,
    cols: Vec<Vec<f64>>,
}

impl Table {
    /// Reads a CSV file whose every field is a number.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        // A live run may be writing its last line: plot the whole lines only.
        let whole = match bytes.iter().rposition(|&b| b == b'\n') {
            Some(end) => &bytes[..=end],
            None => &bytes[..],
        };
        Self::parse(whole).with_context(|| path.display().to_string())
    }

    /// Parses CSV text whose first line is the header.
    pub fn parse(text: &[u8]) -> Result<Self> {
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(text);
        let names: Vec<String> = reader
            .headers()
            .context("reading the header")?
            .iter()
            .map(str::to_string)
            .collect();
        if names.is_empty() {
            bail!("empty file: no header");
        }
        let mut cols = vec![Vec::new(); names.len()];
        for rec in reader.records() {
            let rec = rec.context("reading a row")?;
            let line = rec.position().map_or(0, |p| p.line());
            if rec.len() != names.len() {
                bail!(
                    "line {line}: {} fields, the header has {}",
                    rec.len(),
                    names.len()
                );
            }
            for ((c, f), name) in cols.iter_mut().zip(rec.iter()).zip(&names) {
                c.push(
                    f.parse()
                        .with_context(|| format!("line {line}, column {name}: `{f}`"))?,
                );
            }
        }
        Ok(Self { names, cols })
    }

    /// The column `name`, if present.
    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.cols[i].as_slice())
    }

    /// Data rows.
    pub fn rows(&self) -> usize {
        self.cols.first().map_or(0, Vec::len)
    }
}

/// One run's files.
struct RunData {
    name: String,
    episodes: Table,
    learner: Option<Table>,
}

/// Where a chart's values come from.
#[derive(Clone, Copy)]
enum Source {
    Episode(&'static str),
    SuccessPct,
    Learner(&'static str),
}

/// One chart: file name, title, vertical-axis label, values, whether to smooth them.
struct ChartSpec {
    file: &'static str,
    title: &'static str,
    y: &'static str,
    source: Source,
    smooth: bool,
}

const CHARTS: [ChartSpec; 10] = [
    ChartSpec {
        file: "reward",
        title: "Episode reward",
        y: "reward",
        source: Source::Episode("reward"),
        smooth: true,
    },
    ChartSpec {
        file: "success_rate",
        title: "Success rate",
        y: "conflict-free episodes (%)",
        source: Source::SuccessPct,
        smooth: true,
    },
    ChartSpec {
        file: "simultaneous_conflicts",
        title: "Simultaneous conflicts",
        y: "pair-steps in conflict",
        source: Source::Episode("simultaneous_conflicts"),
        smooth: true,
    },
    ChartSpec {
        file: "aircraft_conflicts",
        title: "Aircraft conflicts",
        y: "pairs ever in conflict",
        source: Source::Episode("aircraft_conflicts"),
        smooth: true,
    },
    ChartSpec {
        file: "min_separation",
        title: "Minimum separation",
        y: "NM",
        source: Source::Episode("min_separation_nm"),
        smooth: true,
    },
    ChartSpec {
        file: "distance_left",
        title: "Distance left",
        y: "NM",
        source: Source::Episode("distance_left_nm"),
        smooth: true,
    },
    ChartSpec {
        file: "extra_distance",
        title: "Extra distance",
        y: "NM",
        source: Source::Episode("extra_distance_nm"),
        smooth: true,
    },
    ChartSpec {
        file: "turns",
        title: "Turns",
        y: "flight-steps turning",
        source: Source::Episode("turns"),
        smooth: true,
    },
    ChartSpec {
        file: "epsilon",
        title: "Exploration rate ε",
        y: "ε",
        source: Source::Episode("epsilon"),
        smooth: false,
    },
    ChartSpec {
        file: "loss",
        title: "TD loss",
        y: "loss",
        source: Source::Learner("loss"),
        smooth: true,
    },
];

/// The charts the overview grid holds (the loss is left out: it has its own scale of
/// interest and may be missing).
const OVERVIEW: usize = 9;

/// One run's line on a chart.
struct Series {
    name: String,
    colour: RGBColor,
    xs: Vec<f64>,
    ys: Vec<f64>,
}

/// Runs `plot`.
pub fn run(a: PlotArgs) -> Result<()> {
    if !(0.0..1.0).contains(&a.smoothing) {
        bail!("--smoothing {}: expected a weight in [0, 1)", a.smoothing);
    }
    let mut runs = Vec::new();
    for name in &a.run {
        let dir = RunDir::at(&a.runs_dir, name);
        let metrics = dir.metrics();
        if !metrics.exists() {
            bail!("--run {name}: no {} (has it trained?)", metrics.display());
        }
        let episodes = Table::read(&metrics)?;
        let learner_path = dir.learner_metrics();
        let learner = if learner_path.exists() {
            Some(Table::read(&learner_path)?)
        } else {
            None
        };
        runs.push(RunData {
            name: name.clone(),
            episodes,
            learner,
        });
    }
    if runs.iter().all(|r| r.episodes.rows() == 0) {
        bail!(
            "--run {}: no finished episode to plot yet",
            a.run.join(", ")
        );
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| RunDir::at(&a.runs_dir, &a.run[0]).plots_dir());
    fs::create_dir_all(&out).with_context(|| format!("--out {}", out.display()))?;
    init_font();

    let x_label = match a.x {
        XAxis::Episode => "episode",
        XAxis::EnvSteps => "environment steps",
    };
    let mut written = Vec::new();
    let mut all_series = Vec::new();
    for spec in &CHARTS {
        let series = chart_series(&runs, spec.source, a.x)?;
        if series.iter().all(|s| s.xs.is_empty()) {
            all_series.push(series);
            continue;
        }
        let (w, h) = (1000u32, 600u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err(spec.file))?;
            draw_chart(&root, spec, &series, x_label, a.smoothing, 1.0)?;
            root.present().map_err(draw_err(spec.file))?;
        }
        let path = out.join(format!("{}.png", spec.file));
        write_png(&path, &buf, w, h)?;
        written.push(path);
        all_series.push(series);
    }

    let (w, h) = (1800u32, 1200u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err("overview"))?;
        let cells = root.split_evenly((3, 3));
        for ((cell, spec), series) in cells.iter().zip(&CHARTS[..OVERVIEW]).zip(&all_series) {
            if series.iter().any(|s| !s.xs.is_empty()) {
                draw_chart(cell, spec, series, x_label, a.smoothing, 0.8)?;
            }
        }
        root.present().map_err(draw_err("overview"))?;
    }
    let path = out.join("overview.png");
    write_png(&path, &buf, w, h)?;
    written.push(path);
    for p in &written {
        println!("{}", p.display());
    }
    Ok(())
}

/// Each run's (x, y) points for a chart; a run without the needed file or column gives
/// an empty series rather than failing the whole plot.
fn chart_series(runs: &[RunData], source: Source, x: XAxis) -> Result<Vec<Series>> {
    let mut out = Vec::new();
    for (k, r) in runs.iter().enumerate() {
        let (table, x_col, y): (Option<&Table>, &str, Option<Vec<f64>>) = match source {
            Source::Episode(c) => {
                let xc = if x == XAxis::Episode {
                    "episode"
                } else {
                    "env_steps"
                };
                (
                    Some(&r.episodes),
                    xc,
                    r.episodes.col(c).map(<[f64]>::to_vec),
                )
            }
            Source::SuccessPct => {
                let xc = if x == XAxis::Episode {
                    "episode"
                } else {
                    "env_steps"
                };
                let y = r
                    .episodes
                    .col("success")
                    .map(|v| v.iter().map(|s| 100.0 * s).collect());
                (Some(&r.episodes), xc, y)
            }
            Source::Learner(c) => {
                let xc = if x == XAxis::Episode {
                    "episodes"
                } else {
                    "env_steps"
                };
                (
                    r.learner.as_ref(),
                    xc,
                    r.learner
                        .as_ref()
                        .and_then(|t| t.col(c))
                        .map(<[f64]>::to_vec),
                )
            }
        };
        let xs = table.and_then(|t| t.col(x_col)).map(<[f64]>::to_vec);
        let (xs, ys) = match (xs, y) {
            (Some(xs), Some(ys)) => (xs, ys),
            _ => (Vec::new(), Vec::new()),
        };
        out.push(Series {
            name: r.name.clone(),
            colour: run_colour(k),
            xs,
            ys,
        });
    }
    Ok(out)
}

/// A tick label with as many decimals as the axis span needs; thousands as `k`.
fn tick(v: f64, span: f64) -> String {
    if v.abs() >= 10_000.0 && span >= 10_000.0 {
        let k = v / 1000.0;
        return if (k - k.round()).abs() < 1e-9 {
            format!("{k:.0}k")
        } else {
            format!("{k:.1}k")
        };
    }
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else if span >= 0.2 {
        2
    } else {
        3
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".to_string()
    } else {
        s
    }
}

/// The EMA weight for a series of `n` points: `w`, but no more than an averaging window
/// (1 / (1 - w) points) of a fifth of the series, so a dozen learner rows are not
/// flattened into their first value.
fn weight_for(w: f64, n: usize) -> f64 {
    if n == 0 {
        w
    } else {
        w.min(1.0 - 5.0 / n as f64).max(0.0)
    }
}

/// Bounds with a margin, never empty.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = if lo.abs() > 1e-9 { lo.abs() * 0.1 } else { 1.0 };
        return (lo - d, hi + d);
    }
    let m = 0.05 * (hi - lo);
    (lo - m, hi + m)
}

/// Draws one chart into `area`; `scale` shrinks the text for the overview grid.
fn draw_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    spec: &ChartSpec,
    series: &[Series],
    x_label: &str,
    smoothing: f64,
    scale: f64,
) -> Result<()> {
    let px = |s: f64| (s * scale).round() as u32;
    let fold = |f: fn(&Series) -> &Vec<f64>, pick: fn(f64, f64) -> f64, init: f64| {
        series
            .iter()
            .flat_map(|s| f(s).iter().copied())
            .filter(|v| v.is_finite())
            .fold(init, pick)
    };
    let (x0, x1) = padded(
        fold(|s| &s.xs, f64::min, f64::INFINITY),
        fold(|s| &s.xs, f64::max, f64::NEG_INFINITY),
    );
    let (y0, y1) = padded(
        fold(|s| &s.ys, f64::min, f64::INFINITY),
        fold(|s| &s.ys, f64::max, f64::NEG_INFINITY),
    );
    let mut chart = ChartBuilder::on(area)
        .caption(spec.title, (FONT, px(26.0)))
        .margin(px(14.0))
        .x_label_area_size(px(50.0))
        .y_label_area_size(px(75.0))
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_err(spec.file))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(spec.y)
        .label_style((FONT, px(15.0)))
        .axis_desc_style((FONT, px(17.0)))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(TRANSPARENT)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .draw()
        .map_err(draw_err(spec.file))?;
    // A schedule such as epsilon is smooth already: averaging it would only make it lag.
    let smoothing = if spec.smooth { smoothing } else { 0.0 };
    if smoothing > 0.0 {
        for s in series {
            let raw = s.xs.iter().copied().zip(s.ys.iter().copied());
            chart
                .draw_series(LineSeries::new(raw, s.colour.mix(0.3).stroke_width(1)))
                .map_err(draw_err(spec.file))?;
        }
    }
    for s in series {
        let smooth = ema(&s.ys, weight_for(smoothing, s.ys.len()));
        let colour = s.colour;
        chart
            .draw_series(LineSeries::new(
                s.xs.iter().copied().zip(smooth),
                colour.stroke_width(px(3.0).max(2)),
            ))
            .map_err(draw_err(spec.file))?
            .label(s.name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FONT, px(15.0)))
        .draw()
        .map_err(draw_err(spec.file))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_parses_columns_and_names_bad_fields() {
        let t = Table::parse(b"a,b\n1,2\n3,4.5\n").unwrap();
        assert_eq!(t.col("b"), Some(&[2.0, 4.5][..]));
        assert_eq!(t.rows(), 2);
        let e = Table::parse(b"a,b\n1,x\n").unwrap_err();
        assert!(format!("{e:#}").contains("column b"), "{e:#}");
    }

    #[test]
    fn short_series_get_a_shorter_average() {
        assert_eq!(weight_for(0.9, 1000), 0.9);
        assert!((weight_for(0.95, 20) - 0.75).abs() < 1e-12);
        assert_eq!(weight_for(0.9, 3), 0.0);
    }

    #[test]
    fn padding_never_collapses() {
        assert_eq!(padded(2.0, 2.0), (1.8, 2.2));
        assert_eq!(padded(0.0, 0.0), (-1.0, 1.0));
        let (a, b) = padded(0.0, 10.0);
        assert!(a < 0.0 && b > 10.0);
    }
}
