//! The realistic presets through the command line: eval, simulate (scenario file and
//! trace) and render work in continuous traffic, and a recorded continuous scenario
//! replays to the same trace.

use airsep_tests::{bin, fails, ok, scratch};

#[test]
fn a_recorded_continuous_scenario_replays_to_the_same_trace() {
    let d = scratch("realistic-sim");
    let (scen, t1, t2) = (d.join("s.json"), d.join("t1.jsonl"), d.join("t2.jsonl"));
    let common = [
        "simulate",
        "--preset",
        "realistic-10+noise+delay",
        "--policy",
        "mvp",
    ];
    ok(bin("airsep-learner")
        .args(common)
        .args(["--seed", "5", "--set", "sim.duration_min=10"])
        .arg("--export-scenario")
        .arg(&scen)
        .arg("--trace")
        .arg(&t1));
    ok(bin("airsep-learner")
        .args(common)
        .arg("--scenario")
        .arg(&scen)
        .arg("--trace")
        .arg(&t2));
    let (a, b) = (
        std::fs::read_to_string(&t1).unwrap(),
        std::fs::read_to_string(&t2).unwrap(),
    );
    // 10 minutes of 5 s steps, plus the line right after reset.
    assert_eq!(a.lines().count(), 121);
    assert_eq!(a, b);
    let s = std::fs::read_to_string(&scen).unwrap();
    assert!(
        s.contains("entry_step") && s.contains("\"continuous\""),
        "{s}"
    );
    assert!(a.contains("\"pending\""));
}

#[test]
fn eval_and_render_fly_every_preset_and_refuse_unknown_ones() {
    let d = scratch("realistic-eval");
    for preset in ["thesis", "realistic-25", "realistic-50+delay"] {
        let out = ok(bin("airsep-learner").args([
            "eval",
            "--preset",
            preset,
            "--policy",
            "none,mvp",
            "--episodes",
            "1",
            "--seed",
            "1",
            "--set",
            "sim.duration_min=5",
        ]));
        assert!(out.contains("success rate (%)"), "{out}");
    }
    let svg = d.join("r.svg");
    ok(bin("airsep-learner")
        .args([
            "render",
            "--preset",
            "realistic-25",
            "--seed",
            "2",
            "--policy",
            "mvp",
        ])
        .args(["--set", "sim.duration_min=5", "--out"])
        .arg(&svg));
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    let e = fails(bin("airsep-learner").args(["eval", "--preset", "realistic-30"]));
    assert!(e.contains("--preset") && e.contains("realistic-30"), "{e}");
    let e = fails(bin("airsep-learner").args([
        "eval",
        "--preset",
        "realistic-25",
        "--set",
        "sim.bank_deg=75",
    ]));
    assert!(e.contains("bank_deg"), "{e}");
}
