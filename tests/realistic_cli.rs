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
    assert_eq!(b.lines().count(), 121);
    // The file holds NM and degrees, so positions agree to rounding; the entry
    // schedule, waits, noise draws, statuses and conflicts replay exactly.
    for (la, lb) in a.lines().zip(b.lines()) {
        let (va, vb): (serde_json::Value, serde_json::Value) = (
            serde_json::from_str(la).unwrap(),
            serde_json::from_str(lb).unwrap(),
        );
        assert_eq!(va["conflict_pairs"], vb["conflict_pairs"], "{la}");
        let (fa, fb) = (
            va["flights"].as_array().unwrap(),
            vb["flights"].as_array().unwrap(),
        );
        assert_eq!(fa.len(), fb.len());
        for (x, y) in fa.iter().zip(fb) {
            assert_eq!(x["status"], y["status"], "step {}", va["step"]);
            assert_eq!(x["action"], y["action"], "step {}", va["step"]);
            let d = (x["x_nm"].as_f64().unwrap() - y["x_nm"].as_f64().unwrap()).abs();
            assert!(d < 1e-6, "step {} flight {}: {d}", va["step"], x["id"]);
        }
    }
    // Replaying the file again is exact.
    let t3 = d.join("t3.jsonl");
    ok(bin("airsep-learner")
        .args(common)
        .arg("--scenario")
        .arg(&scen)
        .arg("--trace")
        .arg(&t3));
    assert_eq!(b, std::fs::read_to_string(&t3).unwrap());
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
    let e =
        fails(bin("airsep-learner").args(["eval", "--policy", "none", "--preset", "realistic-30"]));
    assert!(e.contains("--preset") && e.contains("realistic-30"), "{e}");
    let e = fails(bin("airsep-learner").args([
        "eval",
        "--policy",
        "none",
        "--preset",
        "realistic-25",
        "--set",
        "sim.bank_deg=75",
    ]));
    assert!(e.contains("bank_deg"), "{e}");
}

#[test]
fn mvp_bs_flies_by_name_in_bank_dynamics_and_is_refused_under_instant_turns() {
    let out = ok(bin("airsep-learner").args([
        "eval",
        "--preset",
        "realistic-10",
        "--policy",
        "mvp,mvp_bs",
        "--episodes",
        "1",
        "--set",
        "sim.duration_min=5",
    ]));
    // Continuous traffic has no fixed flight count: the header names density and duration.
    let header = out.lines().next().unwrap_or_default();
    assert!(
        header.contains("10 flights per 10,000 NM^2") && header.contains("5 min"),
        "{out}"
    );
    assert!(out.contains("mvp_bs"), "{out}");
    let thesis = ok(bin("airsep-learner").args(["eval", "--policy", "none", "--episodes", "1"]));
    assert!(
        thesis.starts_with("1 episodes, seeds 1..1, 10 flights\n"),
        "{thesis}"
    );
    for cmd in ["eval", "simulate"] {
        let mut c = bin("airsep-learner");
        c.args([cmd, "--policy", "mvp_bs"]);
        if cmd == "eval" {
            c.args(["--episodes", "1"]);
        } else {
            c.args(["--seed", "1"]);
        }
        let e = fails(&mut c);
        assert!(
            e.contains("mvp_bs") && e.contains("sim.dynamics"),
            "{cmd}: {e}"
        );
    }
}

#[test]
fn dqn_under_a_realistic_preset_flies_the_model_shipped_for_it() {
    let d = scratch("preset-model");
    let ws = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped25 = ws.join("models/airsep-dqn-realistic-25.bin");
    let fly = |preset: &str, model: Option<&std::path::Path>, out: &str| {
        let mut c = bin("airsep-learner");
        c.env_remove("AIRSEP_MODEL").args([
            "eval",
            "--preset",
            preset,
            "--policy",
            "dqn",
            "--episodes",
            "1",
            "--set",
            "sim.duration_min=5",
            "--json",
        ]);
        c.arg(d.join(out));
        if let Some(m) = model {
            c.arg("--checkpoint").arg(m);
        }
        let o = airsep_tests::output(&mut c);
        assert!(o.status.success(), "{}", airsep_tests::text(&o));
        let v = airsep_tests::read_json(&d.join(out));
        (v, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // --preset realistic-25+noise picks models/airsep-dqn-realistic-25.bin ...
    let (picked, _) = fly("realistic-25+noise", None, "picked.json");
    let (named, _) = fly("realistic-25+noise", Some(&shipped25), "named.json");
    assert_eq!(picked["metrics"], named["metrics"]);
    // ... not the thesis model, which flies other actions on the same scenario.
    let (thesis, _) = fly(
        "realistic-25+noise",
        Some(&ws.join("models/airsep-dqn.bin")),
        "thesis.json",
    );
    assert_ne!(picked["metrics"], thesis["metrics"]);
    // A density without a model of its own flies the realistic-25 one and says so.
    let (fallback, err) = fly("realistic-10", None, "fallback.json");
    let (named10, _) = fly("realistic-10", Some(&shipped25), "named10.json");
    assert_eq!(fallback["metrics"], named10["metrics"]);
    assert!(
        err.contains("airsep-dqn-realistic-10.bin") && err.contains("realistic-25"),
        "{err}"
    );
    // realistic-50 has its own model, and flies it without a note.
    let shipped50 = ws.join("models/airsep-dqn-realistic-50.bin");
    let (own50, err50) = fly("realistic-50", None, "own50.json");
    let (named50, _) = fly("realistic-50", Some(&shipped50), "named50.json");
    let (r25_at_50, _) = fly("realistic-50", Some(&shipped25), "r25at50.json");
    assert_eq!(own50["metrics"], named50["metrics"]);
    assert_ne!(own50["metrics"], r25_at_50["metrics"]);
    assert!(!err50.contains("note: no model"), "{err50}");
}
