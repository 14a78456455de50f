//! The thesis mode stays bit-identical while realistic traffic grows around it: the
//! shipped model's 1,000-episode table (seeds 1..1000) for none, roa, mvp and dqn, to
//! the precision `eval` prints, as measured before the realistic-traffic mechanics.

use airsep_tests::{eval_json, scratch};

/// (policy, [(metric, printed value)]) as `eval --episodes 1000 --seed 1` printed them.
const PINNED: [(&str, [(&str, &str); 8]); 4] = [
    (
        "none",
        [
            ("success_rate_pct", "19.90"),
            ("reward", "28.42"),
            ("simultaneous_conflicts", "14.90"),
            ("aircraft_conflicts", "1.66"),
            ("min_separation_nm", "3.01"),
            ("turns", "0.00"),
            ("arrived", "10.00"),
            ("exited", "0.00"),
        ],
    ),
    (
        "roa",
        [
            ("success_rate_pct", "100.00"),
            ("reward", "51.19"),
            ("simultaneous_conflicts", "0.00"),
            ("aircraft_conflicts", "0.00"),
            ("min_separation_nm", "14.64"),
            ("turns", "51.25"),
            ("arrived", "9.52"),
            ("exited", "0.42"),
        ],
    ),
    (
        "mvp",
        [
            ("success_rate_pct", "100.00"),
            ("reward", "50.60"),
            ("simultaneous_conflicts", "0.00"),
            ("aircraft_conflicts", "0.00"),
            ("min_separation_nm", "14.98"),
            ("turns", "39.64"),
            ("arrived", "9.55"),
            ("exited", "0.45"),
        ],
    ),
    (
        "dqn",
        [
            ("success_rate_pct", "100.00"),
            ("reward", "50.14"),
            ("simultaneous_conflicts", "0.00"),
            ("aircraft_conflicts", "0.00"),
            ("min_separation_nm", "12.35"),
            ("turns", "180.72"),
            ("arrived", "9.71"),
            ("exited", "0.28"),
        ],
    ),
];

#[test]
fn thesis_table_of_the_shipped_model_is_pinned() {
    let d = scratch("thesis-pin");
    let json = d.join("e.json");
    let (_, v) = eval_json("none,roa,mvp,dqn", 1000, 1, &json);
    let arr = v.as_array().expect("an array, one object per policy");
    for (k, (policy, metrics)) in PINNED.iter().enumerate() {
        assert_eq!(arr[k]["policy"], *policy);
        for (name, want) in metrics {
            let got = arr[k]["metrics"][name].as_f64().unwrap_or(f64::NAN);
            assert_eq!(format!("{got:.2}"), *want, "{policy} {name}");
        }
    }
}
