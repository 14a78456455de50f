//! The offline tools from the outside: `eval` and `simulate` as a user runs them,
//! including every way a scenario file can be wrong.

use airsep_tests::{bin, eval_json, fails, ok, scratch};

#[test]
fn eval_compares_policies_on_identical_scenarios_and_writes_json() {
    let d = scratch("eval");
    let json = d.join("e.json");
    let (out, v) = eval_json("none,roa,mvp", 20, 1, &json);
    assert!(
        out.contains("success rate (%)") && out.contains("d(none)"),
        "{out}"
    );
    let arr = v.as_array().expect("several policies give an array");
    assert_eq!(arr.len(), 3);
    for (k, name) in ["none", "roa", "mvp"].iter().enumerate() {
        assert_eq!(arr[k]["policy"], *name);
        assert_eq!(arr[k]["episodes"], 20);
        assert_eq!(arr[k]["actions_pct"].as_array().unwrap().len(), 10);
        for key in [
            "success_rate_pct",
            "reward",
            "simultaneous_conflicts",
            "aircraft_conflicts",
            "min_separation_nm",
            "turns",
            "distance_left_nm",
            "extra_distance_nm",
            "arrived",
            "exited",
            "unfinished",
        ] {
            assert!(arr[k]["metrics"][key].is_number(), "{name}: {key}");
        }
    }
    // The geometric methods beat doing nothing on the same scenarios.
    let s = |k: usize| arr[k]["metrics"]["success_rate_pct"].as_f64().unwrap();
    assert!(s(1) > s(0) && s(2) > s(0));
    // One policy gives one object; the same seeds give the same numbers.
    let one = d.join("one.json");
    let (_, v1) = eval_json("none", 20, 1, &one);
    assert_eq!(v1["metrics"], arr[0]["metrics"]);
}

/// The exit shield through the command line: the same policy, named `+shield`, keeps
/// every flight inside the sector on the same scenarios.
#[test]
fn the_exit_shield_keeps_flights_in_the_sector() {
    let d = scratch("shield");
    let json = d.join("s.json");
    let (_, v) = eval_json("roa,roa+shield", 30, 1, &json);
    let m = |k: usize, key: &str| v[k]["metrics"][key].as_f64().unwrap();
    assert_eq!(v[1]["policy"], "roa+shield");
    assert!(
        m(0, "exited") > 0.0,
        "roa loses flights at the boundary on these seeds"
    );
    assert_eq!(m(1, "exited"), 0.0);
    assert!(m(1, "arrived") > m(0, "arrived"));
}

#[test]
fn eval_refuses_bad_flags_by_name() {
    let e = fails(bin("airsep-learner").args(["eval", "--policy", "magic", "--episodes", "2"]));
    assert!(e.contains("--policy") && e.contains("magic"), "{e}");
    let e = fails(bin("airsep-learner").args(["eval", "--policy", "magic+shield"]));
    assert!(e.contains("magic+shield") && e.contains("+shield"), "{e}");
    let e = fails(bin("airsep-learner").args([
        "eval",
        "--policy",
        "dqn",
        "--episodes",
        "2",
        "--checkpoint",
        "/nonexistent/c.bin",
    ]));
    assert!(e.contains("/nonexistent/c.bin"), "{e}");
    let e = fails(bin("airsep-learner").args(["eval", "--policy", "none", "--episodes", "0"]));
    assert!(e.contains("--episodes"), "{e}");
    let e = fails(bin("airsep-learner").args(["eval", "--policy", "none", "--flights", "0"]));
    assert!(e.contains("sim.flights"), "{e}");
    let d = scratch("badckpt");
    let f = d.join("x.bin");
    std::fs::write(&f, b"not a checkpoint").unwrap();
    let e = fails(
        bin("airsep-learner")
            .args(["eval", "--policy", "dqn", "--checkpoint"])
            .arg(&f),
    );
    assert!(
        e.contains("x.bin") && e.contains("not an airsep checkpoint"),
        "{e}"
    );
}

#[test]
fn simulate_round_trips_scenarios_and_writes_a_trace() {
    let d = scratch("sim");
    let (sc, tr) = (d.join("s.json"), d.join("t.jsonl"));
    let first = ok(bin("airsep-learner")
        .args([
            "simulate",
            "--seed",
            "4",
            "--policy",
            "mvp",
            "--export-scenario",
        ])
        .arg(&sc)
        .arg("--trace")
        .arg(&tr));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&tr)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() > 10);
    assert_eq!(lines[0]["step"], 0);
    assert!(lines[0]["flights"][0]["action"].is_null());
    assert_eq!(lines[0]["flights"].as_array().unwrap().len(), 10);
    assert_eq!(lines[0]["flights"][0]["obs"].as_array().unwrap().len(), 35);
    // Flying the exported scenario again gives the same episode.
    let again = ok(bin("airsep-learner")
        .args(["simulate", "--policy", "mvp", "--scenario"])
        .arg(&sc));
    assert_eq!(first, again);
}

#[test]
fn malformed_scenarios_are_refused_naming_the_field() {
    use serde_json::json;
    let d = scratch("badsc");
    let square = json!([[-50, -50], [50, -50], [50, 50], [-50, 50]]);
    let flight = |pos: serde_json::Value, kt: f64| json!({"position": pos, "target": [50, 0], "speed_kt": kt, "track_deg": 90});
    let ok_flight = flight(json!([0, 0]), 450.0);
    let cases: Vec<(&str, String, &str)> = vec![
        ("json", "{\"airspace\": [".to_string(), "EOF"),
        (
            "missing",
            json!({"airspace": square, "flights": [{"position": [0, 0], "target": [50, 0], "track_deg": 90}]}).to_string(),
            "speed_kt",
        ),
        (
            "nonconvex",
            json!({"airspace": [[0, 0], [100, 0], [50, 20], [100, 100], [0, 100]], "flights": [flight(json!([10, 10]), 450.0)]}).to_string(),
            "not convex",
        ),
        (
            "degenerate",
            json!({"airspace": [[0, 0], [10, 10], [20, 20]], "flights": [ok_flight]}).to_string(),
            "degenerate",
        ),
        (
            "outside",
            json!({"airspace": square, "flights": [flight(json!([80, 0]), 450.0)]}).to_string(),
            "flights[0].position",
        ),
        (
            "speed",
            json!({"airspace": square, "flights": [ok_flight, flight(json!([0, 30]), 650.0)]}).to_string(),
            "flights[1].speed_kt",
        ),
        (
            "type",
            json!({"airspace": square, "flights": [flight(json!("here"), 450.0)]}).to_string(),
            "flights[0].position",
        ),
        (
            "config",
            json!({"airspace": square, "flights": [ok_flight], "config": {"dt_s": -1}}).to_string(),
            "config.dt_s",
        ),
        ("empty", json!({"airspace": square, "flights": []}).to_string(), "flights"),
    ];
    for (tag, body, want) in cases {
        let f = d.join(format!("{tag}.json"));
        std::fs::write(&f, body).unwrap();
        let e = fails(
            bin("airsep-learner")
                .args(["simulate", "--scenario"])
                .arg(&f),
        );
        assert!(e.contains(want), "{tag}: expected `{want}` in: {e}");
        assert!(
            e.contains(&format!("{tag}.json")),
            "{tag}: the message names the file: {e}"
        );
    }
    let e = fails(bin("airsep-learner").args(["simulate", "--scenario", "/nonexistent/s.json"]));
    assert!(e.contains("/nonexistent/s.json"), "{e}");
}

/// `curve` flies every checkpoint of a run on the same validation seeds, after the
/// baselines, in training order, and refuses a run without checkpoints by name.
#[test]
fn curve_flies_each_checkpoint_on_the_validation_set() {
    let d = scratch("curve");
    let runs = d.join("runs");
    ok(bin("airsep-learner").args([
        "train",
        "--inline",
        "--run",
        "c",
        "--runs-dir",
        runs.to_str().unwrap(),
        "--preset",
        "realistic-10",
        "--set",
        "sim.duration_min=5",
        "--env-steps",
        "600",
        // Two checkpoints: the periodic one is never due, the budget's one and a resume's.
    ]));
    ok(bin("airsep-learner").args([
        "train",
        "--inline",
        "--resume",
        "--run",
        "c",
        "--runs-dir",
        runs.to_str().unwrap(),
        "--env-steps",
        "300",
        "--set",
        "train.keep_checkpoints=5",
    ]));
    let run = runs.join("c");
    let out = ok(bin("airsep-learner").args([
        "curve",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "2",
        "--baseline",
        "none,mvp",
        "--threads",
        "2",
    ]));
    assert!(out.contains("LoS/fh"), "{out}");
    let csv = std::fs::read_to_string(run.join("curve.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let policies: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(policies, ["none", "mvp", "dqn", "dqn"], "{csv}");
    let steps: Vec<u64> = rows[2..].iter().map(|r| r[3].parse().unwrap()).collect();
    assert_eq!(steps, [600, 900], "{csv}");
    // The baselines fly the validation set as eval does: none loses separation, mvp less so.
    let los = |r: &Vec<&str>| r[5].parse::<f64>().unwrap();
    assert!(los(&rows[0]) > los(&rows[1]), "{csv}");
    let e = fails(bin("airsep-learner").args(["curve", "--run", d.to_str().unwrap()]));
    assert!(e.contains("--run") && e.contains("no checkpoints"), "{e}");
}
