//! The column table: how each episode metric is named, labelled, printed and summarised.
//! Every output of metrics is drawn from [`COLUMNS`]; none lists metrics by hand.

use super::EpisodeMetrics;
use crate::sim::NUM_ACTIONS;

/// How a column's episode values become one summary value over many episodes.
#[derive(Debug, Clone, Copy)]
pub enum Aggregate {
    /// `scale` × the mean over episodes of the column's episode value.
    Mean {
        /// Factor applied to the mean (100 turns a 0/1 value into percent).
        scale: f64,
    },
    /// `scale` × Σ `numerator` / Σ `denominator` over all episodes (0 when the
    /// denominator sums to 0), e.g. LoS per flight-hour = total LoS / total flight-hours.
    RatioOfTotals {
        /// Per-episode numerator.
        numerator: fn(&EpisodeMetrics) -> f64,
        /// Per-episode denominator.
        denominator: fn(&EpisodeMetrics) -> f64,
        /// Factor applied to the ratio.
        scale: f64,
    },
}

/// The plain mean over episodes.
pub const MEAN: Aggregate = Aggregate::Mean { scale: 1.0 };

impl Aggregate {
    /// The summary over `eps` of the column whose episode value is `episode`.
    pub fn over(&self, episode: fn(&EpisodeMetrics) -> f64, eps: &[EpisodeMetrics]) -> f64 {
        if eps.is_empty() {
            return 0.0;
        }
        match *self {
            Aggregate::Mean { scale } => {
                scale * eps.iter().map(episode).sum::<f64>() / eps.len() as f64
            }
            Aggregate::RatioOfTotals {
                numerator,
                denominator,
                scale,
            } => {
                let den = eps.iter().map(denominator).sum::<f64>();
                if den == 0.0 {
                    0.0
                } else {
                    scale * eps.iter().map(numerator).sum::<f64>() / den
                }
            }
        }
    }
}

/// Where a column's summary appears in the evaluation report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Report {
    /// A row of the thesis comparison table and a key of the JSON `metrics` object (and
    /// a sweep column).
    Thesis,
    /// A key of the JSON `metrics` object and a sweep column, not a row of the thesis
    /// table (whose text must not change).
    Extra,
    /// An entry of the JSON `actions_pct` array and a row of the table's action section.
    ActionShare,
    /// Only in the per-episode outputs (metrics.csv, TensorBoard).
    EpisodeOnly,
}

impl Report {
    /// True when the summary is a key of the JSON `metrics` object and a sweep column.
    pub fn in_metrics_object(self) -> bool {
        matches!(self, Report::Thesis | Report::Extra)
    }
}

/// One metric as every output shows it.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    /// Per-episode name: the metrics.csv column and the TensorBoard tag `episode/<name>`.
    pub name: &'static str,
    /// Summary name: the key of the eval JSON `metrics` object and the sweep.csv column.
    pub summary_name: &'static str,
    /// Human label: the row of the eval table and the title in the sweep table.
    pub label: &'static str,
    /// Unit of the summary value ("" for counts).
    pub unit: &'static str,
    /// Decimals of the episode value in metrics.csv (0 prints an integer).
    pub decimals: usize,
    /// The episode value.
    pub episode: fn(&EpisodeMetrics) -> f64,
    /// How episode values are summarised.
    pub aggregate: Aggregate,
    /// Where the summary appears in the evaluation report.
    pub report: Report,
}

impl Column {
    /// The summary of this column over `eps`.
    pub fn summarise(&self, eps: &[EpisodeMetrics]) -> f64 {
        self.aggregate.over(self.episode, eps)
    }
}

/// A column whose summary is the plain mean and whose names are the field's; in the
/// thesis table unless a [`Report`] variant is given last.
macro_rules! mean_column {
    ($field:ident, $label:expr, $unit:expr, $decimals:expr, $report:ident) => {
        Column {
            report: Report::$report,
            ..mean_column!($field, $label, $unit, $decimals)
        }
    };
    ($field:ident, $label:expr, $unit:expr, $decimals:expr) => {
        Column {
            name: stringify!($field),
            summary_name: stringify!($field),
            label: $label,
            unit: $unit,
            decimals: $decimals,
            episode: |m| m.$field as f64,
            aggregate: MEAN,
            report: Report::Thesis,
        }
    };
}

/// The count of one action in an episode, summarised as its share of all flight-steps.
macro_rules! action_column {
    ($k:literal, $name:literal, $label:literal) => {
        Column {
            name: $name,
            summary_name: $name,
            label: $label,
            unit: "% of flight-steps",
            decimals: 0,
            episode: |m| m.action_counts[$k] as f64,
            aggregate: Aggregate::RatioOfTotals {
                numerator: |m| m.action_counts[$k] as f64,
                denominator: |m| m.action_counts.iter().sum::<u64>() as f64,
                scale: 100.0,
            },
            report: Report::ActionShare,
        }
    };
}

/// A rate summarised as the ratio of its totals over all episodes (realistic-traffic
/// figures, docs/model.md, Realistic traffic), kept out of the thesis table.
macro_rules! ratio_column {
    ($name:literal, $label:literal, $unit:literal, $num:ident / $den:ident) => {
        ratio_column!($name, $label, $unit, |m| m.$num as f64, |m| m.$den as f64)
    };
    ($name:literal, $label:literal, $unit:literal, $num:expr, $den:expr) => {
        Column {
            name: $name,
            summary_name: $name,
            label: $label,
            unit: $unit,
            decimals: 6,
            episode: |m| {
                let num: fn(&EpisodeMetrics) -> f64 = $num;
                let den: fn(&EpisodeMetrics) -> f64 = $den;
                let (n, d) = (num(m), den(m));
                if d > 0.0 { n / d } else { 0.0 }
            },
            aggregate: Aggregate::RatioOfTotals {
                numerator: $num,
                denominator: $den,
                scale: 1.0,
            },
            report: Report::Extra,
        }
    };
}

const _: () = assert!(NUM_ACTIONS == 10, "one action column per action");

/// Every metric, in the order of the thesis table (Table 4.4) and of metrics.csv.
///
/// A new metric is a field of [`EpisodeMetrics`] and one row here; a derived one (a
/// rate) is only a row, e.g. a per-flight-hour rate summarised as total events over
/// total hours: `Column { name: "los_per_flight_hour", ..., episode: |m| per-episode
/// rate, aggregate: Aggregate::RatioOfTotals { numerator: |m| events, denominator: |m|
/// hours, scale: 1.0 }, report: Report::Extra }`. `Report::Extra` keeps it out of the
/// thesis table, whose text must not change.
// One row a line: the table reads as a table.
#[rustfmt::skip]
pub const COLUMNS: &[Column] = &[
    Column {
        name: "success",
        summary_name: "success_rate_pct",
        label: "success rate (%)",
        unit: "%",
        decimals: 0,
        episode: |m| f64::from(u8::from(m.success())),
        aggregate: Aggregate::Mean { scale: 100.0 },
        report: Report::Thesis,
    },
    mean_column!(reward, "reward", "", 4),
    mean_column!(simultaneous_conflicts, "simultaneous conflicts", "pair-steps", 0),
    mean_column!(aircraft_conflicts, "aircraft conflicts", "pairs", 0),
    mean_column!(min_separation_nm, "min separation (NM)", "NM", 3),
    mean_column!(turns, "turns", "flight-steps", 0),
    mean_column!(distance_left_nm, "distance left (NM)", "NM", 3),
    mean_column!(extra_distance_nm, "extra distance (NM)", "NM", 3),
    mean_column!(arrived, "arrived", "flights", 0),
    mean_column!(exited, "exited", "flights", 0),
    mean_column!(unfinished, "unfinished", "flights", 0),
    mean_column!(steps, "steps", "steps", 0, EpisodeOnly),
    mean_column!(los_events, "LoS events", "events", 0, Extra),
    ratio_column!("los_per_flight_hour", "LoS / flight-hour", "events/h", los_events / flight_hours),
    ratio_column!("los_severity", "LoS severity", "", los_severity_sum / los_events),
    ratio_column!("dep", "DEP", "", dep_new_events / dep_none_events),
    mean_column!(flight_hours, "flight-hours", "h", 4, Extra),
    mean_column!(flights, "flights", "flights", 0, Extra),
    // The raw totals behind the ratios, so that every field reaches metrics.csv.
    mean_column!(los_severity_sum, "LoS severity sum", "", 6, EpisodeOnly),
    mean_column!(dep_new_events, "DEP new events", "events", 0, EpisodeOnly),
    mean_column!(dep_none_events, "DEP none events", "events", 0, EpisodeOnly),
    ratio_column!("arrived_per_flight", "arrived / flight", "", arrived / flights),
    ratio_column!("exited_per_flight", "exited / flight", "", exited / flights),
    ratio_column!("extra_nm_per_flight", "extra NM / arrived", "NM", extra_distance_nm / arrived),
    ratio_column!("turns_per_flight_hour", "turns / flight-hour", "turns/h", turns / flight_hours),
    action_column!(0, "action_keep", "0 keep"),
    action_column!(1, "action_direct", "1 direct"),
    action_column!(2, "action_right_15", "2 right 15"),
    action_column!(3, "action_right_30", "3 right 30"),
    action_column!(4, "action_right_45", "4 right 45"),
    action_column!(5, "action_left_15", "5 left 15"),
    action_column!(6, "action_left_30", "6 left 30"),
    action_column!(7, "action_left_45", "7 left 45"),
    action_column!(8, "action_faster", "8 faster"),
    action_column!(9, "action_slower", "9 slower"),
];

/// The column named `name` (per-episode name or summary name).
pub fn column(name: &str) -> Option<&'static Column> {
    COLUMNS
        .iter()
        .find(|c| c.name == name || c.summary_name == name)
}
