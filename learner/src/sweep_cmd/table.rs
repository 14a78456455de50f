//! The results of a sweep: the Markdown and CSV tables (a column per swept parameter,
//! then every metric of the eval report) and the parallel-coordinates picture.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use airsep::eval::EvalReport;
use airsep::metrics::{COLUMNS, Column, column};

use super::grid::describe;
use crate::plot_parallel::{PcAxis, fmt_num, write_parallel_png};

/// One evaluated setting.
pub struct Outcome {
    /// Run name.
    pub run: String,
    /// The parameter values, in parameter order.
    pub setting: Vec<(String, String)>,
    /// Its evaluation.
    pub report: EvalReport,
    /// Training wall-clock seconds.
    pub train_s: f64,
}

impl Outcome {
    /// The summary value named `name` (NaN if the table has no such column).
    pub fn metric(&self, name: &str) -> f64 {
        self.report.summary.value(name).unwrap_or(f64::NAN)
    }
}

/// The metric columns of the tables with their index in the summary: those of the
/// eval JSON's `metrics` object, in table order.
fn metric_columns() -> impl Iterator<Item = (usize, &'static Column)> {
    COLUMNS
        .iter()
        .enumerate()
        .filter(|(_, c)| c.report.in_metrics_object())
}

/// `sweep.csv`: run, the parameters, the metrics (summary names), training seconds.
pub fn csv_table(names: &[&str], rows: &[Outcome]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["run"];
    header.extend_from_slice(names);
    header.extend(metric_columns().map(|(_, c)| c.summary_name));
    header.push("train_s");
    w.write_record(&header)?;
    for o in rows {
        let mut rec = vec![o.run.clone()];
        rec.extend(o.setting.iter().map(|(_, v)| v.clone()));
        let values = o.report.summary.values();
        rec.extend(metric_columns().map(|(k, _)| format!("{:.4}", values[k])));
        rec.push(format!("{:.1}", o.train_s));
        w.write_record(&rec)?;
    }
    Ok(w.into_inner()?)
}

/// `sweep.md`: the same table for people, the best setting in bold.
pub fn markdown(names: &[&str], rows: &[Outcome], info: &str, failed: &[String]) -> String {
    let mut s = format!(
        "# Sweep: {} settings\n\n{info}\n\n",
        rows.len() + failed.len()
    );
    let best = rows.iter().enumerate().max_by(|a, b| {
        let key = |o: &Outcome| (o.metric("success_rate_pct"), o.metric("reward"));
        key(a.1)
            .partial_cmp(&key(b.1))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    if let Some((_, o)) = best {
        let _ = writeln!(
            s,
            "Best: {} ({}), success rate {:.1}%, reward {:.2}.\n",
            o.run,
            describe(&o.setting),
            o.metric("success_rate_pct"),
            o.metric("reward")
        );
    }
    s.push_str("| run |");
    for n in names {
        let _ = write!(s, " {n} |");
    }
    for (_, c) in metric_columns() {
        let _ = write!(s, " {} |", c.label);
    }
    s.push('\n');
    s.push_str("|---|");
    s.push_str(&"---|".repeat(names.len()));
    s.push_str(&"---:|".repeat(metric_columns().count()));
    s.push('\n');
    let best_k = best.map(|(k, _)| k);
    for (k, o) in rows.iter().enumerate() {
        let mark = if Some(k) == best_k { "**" } else { "" };
        let _ = write!(s, "| {mark}{}{mark} |", o.run);
        for (_, v) in &o.setting {
            let _ = write!(s, " {v} |");
        }
        let values = o.report.summary.values();
        for (k, _) in metric_columns() {
            let _ = write!(s, " {:.2} |", values[k]);
        }
        s.push('\n');
    }
    if !failed.is_empty() {
        s.push_str("\nFailed settings:\n\n");
        for f in failed {
            let _ = writeln!(s, "- {}", f.lines().next().unwrap_or_default());
        }
    }
    s
}

/// The metrics drawn as axes after the parameters (summary names); the last one colours
/// the lines.
const PARALLEL_AXES: [&str; 4] = [
    "reward",
    "aircraft_conflicts",
    "min_separation_nm",
    "success_rate_pct",
];

/// `parallel_coordinates.png`: an axis per parameter, then the [`PARALLEL_AXES`].
pub fn write_parallel(path: &Path, names: &[&str], rows: &[Outcome]) -> Result<()> {
    let mut axes: Vec<PcAxis> = names
        .iter()
        .enumerate()
        .map(|(i, n)| PcAxis {
            name: n.to_string(),
            values: rows.iter().map(|o| o.setting[i].1.clone()).collect(),
        })
        .collect();
    for name in PARALLEL_AXES {
        axes.push(PcAxis {
            name: column(name).map_or(name, |c| c.label).to_string(),
            values: rows.iter().map(|o| fmt_num(o.metric(name))).collect(),
        });
    }
    // Colour by success rate, unless every setting ties on it: then reward tells them apart.
    let success = &axes[axes.len() - 1].values;
    let (colour_by, by) = if success.iter().all(|v| *v == success[0]) {
        (names.len(), "reward")
    } else {
        (axes.len() - 1, "success rate")
    };
    let title = format!("Sweep of {} settings, coloured by {by}", rows.len());
    write_parallel_png(path, &title, &axes, colour_by)
}

#[cfg(test)]
mod tests {
    use super::*;
    use airsep::metrics::{EpisodeMetrics, MetricsSummary};

    fn outcome() -> Outcome {
        let eps = [EpisodeMetrics {
            reward: 1.5,
            arrived: 10,
            ..Default::default()
        }];
        Outcome {
            run: "sweep-000".into(),
            setting: vec![("dqn.lr".into(), "0.001".into())],
            report: EvalReport::new("dqn", 1, 10, MetricsSummary::from_episodes(&eps)),
            train_s: 3.25,
        }
    }

    /// Every metric of the eval report is a sweep column, named and labelled as the
    /// column table says.
    #[test]
    fn sweep_columns_are_the_report_metrics() {
        let rows = [outcome()];
        let csv = String::from_utf8(csv_table(&["dqn.lr"], &rows).unwrap()).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let want: Vec<&str> = metric_columns().map(|(_, c)| c.summary_name).collect();
        assert_eq!(header[..2], ["run", "dqn.lr"]);
        assert_eq!(header[2..header.len() - 1], want[..]);
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        let at = |n: &str| row[header.iter().position(|h| *h == n).unwrap()];
        assert_eq!(at("reward"), "1.5000");
        assert_eq!(at("success_rate_pct"), "100.0000");
        assert_eq!(at("train_s"), "3.2");
        let md = markdown(&["dqn.lr"], &rows, "info", &[]);
        for (_, c) in metric_columns() {
            assert!(md.contains(&format!(" {} |", c.label)), "{}", c.label);
        }
        assert!(md.contains("Best: sweep-000 (dqn.lr=0.001), success rate 100.0%, reward 1.50."));
        for name in PARALLEL_AXES {
            assert!(column(name).is_some(), "{name}");
        }
    }
}
