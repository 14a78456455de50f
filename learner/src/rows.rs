//! The rows of the run's CSV files (metrics.csv, learner.csv) and of their TensorBoard
//! scalars: each row type lists its columns once, and the header, the CSV line and the
//! scalar tags all come from that list.

use airsep::metrics::{COLUMNS, EpisodeMetrics};

/// One column of a row: its name, the decimals metrics files print, its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Column name (CSV header, TensorBoard tag suffix).
    pub name: &'static str,
    /// Decimals printed in the CSV file (0 prints an integer).
    pub decimals: usize,
    /// The value.
    pub value: f64,
}

impl Cell {
    /// The value as the CSV file prints it.
    pub fn text(&self) -> String {
        format!("{:.*}", self.decimals, self.value)
    }
}

/// A row of one of the run's CSV files.
pub trait Row: Default {
    /// TensorBoard tag prefix of its scalars.
    const PREFIX: &'static str;
    /// The column whose value is the TensorBoard step.
    const STEP: &'static str;
    /// Its cells, in column order.
    fn cells(&self) -> Vec<Cell>;
    /// The column names, in order.
    fn header() -> Vec<&'static str> {
        Self::default().cells().iter().map(|c| c.name).collect()
    }
}

/// One row of `metrics.csv`: who flew the episode and when, then every column of
/// [`airsep::metrics::COLUMNS`], then the exploration rate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeRow {
    /// Episode number (run-wide, in finishing order).
    pub episode: u64,
    /// Actor id (0 inline).
    pub actor: u32,
    /// Weights version that flew it.
    pub policy_version: u64,
    /// Learner environment-step counter when it was recorded.
    pub env_steps: u64,
    /// Its metrics.
    pub metrics: EpisodeMetrics,
    /// Exploration rate at its end.
    pub epsilon: f64,
}

fn cell(name: &'static str, decimals: usize, value: f64) -> Cell {
    Cell {
        name,
        decimals,
        value,
    }
}

impl Row for EpisodeRow {
    const PREFIX: &'static str = "episode";
    const STEP: &'static str = "episode";
    fn cells(&self) -> Vec<Cell> {
        let mut v = vec![
            cell("episode", 0, self.episode as f64),
            cell("actor", 0, f64::from(self.actor)),
            cell("policy_version", 0, self.policy_version as f64),
            cell("env_steps", 0, self.env_steps as f64),
        ];
        v.extend(
            COLUMNS
                .iter()
                .map(|c| cell(c.name, c.decimals, (c.episode)(&self.metrics))),
        );
        v.push(cell("epsilon", 4, self.epsilon));
        v
    }
}

/// One row of `learner.csv`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LearnerRow {
    /// Training seconds so far.
    pub time_s: f64,
    /// Environment steps.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Learn steps.
    pub learn_steps: u64,
    /// Transitions inserted.
    pub transitions: u64,
    /// Last TD loss.
    pub loss: f64,
    /// Last mean Q of the taken actions.
    pub mean_q: f64,
    /// Exploration rate.
    pub epsilon: f64,
    /// Transitions inserted per second since the last row.
    pub transitions_per_s: f64,
    /// Learn steps per second since the last row.
    pub learn_steps_per_s: f64,
    /// Mean policy lag of the transitions since the last row (versions).
    pub policy_lag: f64,
    /// Replay buffer size.
    pub replay_size: usize,
    /// Transitions dropped on the way (IPC).
    pub dropped: u64,
}

impl Row for LearnerRow {
    const PREFIX: &'static str = "learner";
    const STEP: &'static str = "env_steps";
    fn cells(&self) -> Vec<Cell> {
        vec![
            cell("time_s", 2, self.time_s),
            cell("env_steps", 0, self.env_steps as f64),
            cell("episodes", 0, self.episodes as f64),
            cell("learn_steps", 0, self.learn_steps as f64),
            cell("transitions", 0, self.transitions as f64),
            cell("loss", 6, self.loss),
            cell("mean_q", 4, self.mean_q),
            cell("epsilon", 4, self.epsilon),
            cell("transitions_per_s", 1, self.transitions_per_s),
            cell("learn_steps_per_s", 1, self.learn_steps_per_s),
            cell("policy_lag", 2, self.policy_lag),
            cell("replay_size", 0, self.replay_size as f64),
            cell("dropped", 0, self.dropped as f64),
        ]
    }
}

/// The CSV fields of a row.
pub fn fields<R: Row>(row: &R) -> Vec<String> {
    row.cells().iter().map(Cell::text).collect()
}

/// The TensorBoard scalars of a row: step = its [`Row::STEP`] column, one tag
/// `<prefix>/<column>` for every other column.
pub fn scalars<R: Row>(row: &R) -> (u64, Vec<(String, f64)>) {
    let cells = row.cells();
    let step = cells
        .iter()
        .find(|c| c.name == R::STEP)
        .map_or(0, |c| c.value as u64);
    let v = cells
        .iter()
        .filter(|c| c.name != R::STEP)
        .map(|c| (format!("{}/{}", R::PREFIX, c.name), c.value))
        .collect();
    (step, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// metrics.csv and the TensorBoard tags hold every column of the metric table, in
    /// its order, between the episode's identity and epsilon; the old columns keep
    /// their names.
    #[test]
    fn episode_columns_come_from_the_metric_table() {
        let header = EpisodeRow::header();
        assert_eq!(
            header[..4],
            ["episode", "actor", "policy_version", "env_steps"]
        );
        assert_eq!(header.last(), Some(&"epsilon"));
        let metric: Vec<&str> = COLUMNS.iter().map(|c| c.name).collect();
        assert_eq!(header[4..header.len() - 1], metric[..]);
        let (_, tags) = scalars(&EpisodeRow::default());
        let tags: Vec<String> = tags.into_iter().map(|(t, _)| t).collect();
        for name in header.iter().filter(|n| **n != "episode") {
            assert!(tags.contains(&format!("episode/{name}")), "{name}");
        }
        assert_eq!(tags.len(), header.len() - 1);
    }

    #[test]
    fn fields_print_the_column_decimals() {
        let row = EpisodeRow {
            episode: 3,
            actor: 1,
            policy_version: 7,
            env_steps: 1234,
            metrics: EpisodeMetrics {
                reward: -1.23456,
                min_separation_nm: 4.5,
                simultaneous_conflicts: 2,
                ..Default::default()
            },
            epsilon: 0.5,
        };
        let f = fields(&row);
        let at = |n: &str| &f[EpisodeRow::header().iter().position(|h| *h == n).unwrap()];
        assert_eq!(at("episode"), "3");
        assert_eq!(at("reward"), "-1.2346");
        assert_eq!(at("min_separation_nm"), "4.500");
        assert_eq!(at("simultaneous_conflicts"), "2");
        assert_eq!(at("success"), "0");
        assert_eq!(at("epsilon"), "0.5000");
    }
}
