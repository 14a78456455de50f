//! The record, the column table and the summaries.

use super::*;
use std::collections::HashSet;

#[test]
fn summary_means_and_success_rate() {
    let a = EpisodeMetrics {
        reward: 2.0,
        simultaneous_conflicts: 0,
        action_counts: [3, 1, 0, 0, 0, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    let b = EpisodeMetrics {
        reward: 4.0,
        simultaneous_conflicts: 6,
        aircraft_conflicts: 2,
        action_counts: [0, 0, 4, 0, 0, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    let s = MetricsSummary::from_episodes(&[a, b]);
    assert_eq!(s.episodes, 2);
    assert_eq!(s.value("success_rate_pct"), Some(50.0));
    assert_eq!(s.value("reward"), Some(3.0));
    assert_eq!(s.value("simultaneous_conflicts"), Some(3.0));
    assert_eq!(s.value("aircraft_conflicts"), Some(1.0));
    let shares: Vec<f64> = s.of_kind(Report::ActionShare).map(|(_, v)| v).collect();
    assert_eq!(shares.len(), NUM_ACTIONS);
    assert_eq!(shares[0], 37.5);
    assert_eq!(shares[2], 50.0);
    assert_eq!(s.value("no_such_metric"), None);
}

#[test]
fn an_empty_set_summarises_to_zeros() {
    let s = MetricsSummary::from_episodes(&[]);
    assert_eq!(s.episodes, 0);
    assert!(s.values().iter().all(|v| *v == 0.0));
}

#[test]
fn ratio_of_totals_is_not_the_mean_of_ratios() {
    // Two episodes of 1/1 and 0/3 give 1/4 as a ratio of totals, 1/2 as a mean of ratios.
    let ratio = Aggregate::RatioOfTotals {
        numerator: |m| f64::from(m.turns),
        denominator: |m| f64::from(m.steps),
        scale: 1.0,
    };
    let a = EpisodeMetrics {
        turns: 1,
        steps: 1,
        ..Default::default()
    };
    let b = EpisodeMetrics {
        turns: 0,
        steps: 3,
        ..Default::default()
    };
    assert_eq!(ratio.over(|_| 0.0, &[a, b]), 0.25);
    let per_episode = |m: &EpisodeMetrics| f64::from(m.turns) / f64::from(m.steps);
    assert_eq!(MEAN.over(per_episode, &[a, b]), 0.5);
    // A zero denominator gives 0, not NaN.
    assert_eq!(ratio.over(|_| 0.0, &[EpisodeMetrics::default()]), 0.0);
}

/// Every field of the record (each element of an array field too) changes the value of
/// some column: a field without a row in the table cannot exist unnoticed. The fields
/// are found by a serde round trip of the record, not from a hand-written list.
#[test]
fn the_table_covers_every_field_of_the_record() {
    let base = serde_json::to_value(EpisodeMetrics::default()).unwrap();
    let fields = base.as_object().unwrap();
    assert!(fields.len() >= 12, "{fields:?}");
    let values = |m: &EpisodeMetrics| COLUMNS.iter().map(|c| (c.episode)(m)).collect::<Vec<_>>();
    let before = values(&EpisodeMetrics::default());
    let mut leaves = 0;
    for (name, v) in fields {
        let len = v.as_array().map_or(1, Vec::len);
        for k in 0..len {
            let mut changed = base.clone();
            let slot = &mut changed[name.as_str()];
            let slot = if slot.is_array() { &mut slot[k] } else { slot };
            *slot = serde_json::json!(7);
            let m: EpisodeMetrics = serde_json::from_value(changed).unwrap();
            assert_ne!(
                values(&m),
                before,
                "field {name}[{k}] is read by no column of metrics::COLUMNS"
            );
            leaves += 1;
        }
    }
    assert!(leaves >= 12 + NUM_ACTIONS - 1);
}

#[test]
fn column_names_are_unique_and_found() {
    let names: HashSet<&str> = COLUMNS.iter().map(|c| c.name).collect();
    assert_eq!(names.len(), COLUMNS.len());
    let summaries: HashSet<&str> = COLUMNS.iter().map(|c| c.summary_name).collect();
    assert_eq!(summaries.len(), COLUMNS.len());
    for c in COLUMNS {
        assert!(
            c.name
                .chars()
                .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_'),
            "{}: a CSV column and TensorBoard tag must be snake case",
            c.name
        );
        assert_eq!(column(c.name).map(|x| x.label), Some(c.label));
        assert_eq!(column(c.summary_name).map(|x| x.label), Some(c.label));
    }
    assert_eq!(
        COLUMNS
            .iter()
            .filter(|c| c.report == Report::ActionShare)
            .count(),
        NUM_ACTIONS
    );
}
