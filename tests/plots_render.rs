//! The picture-making tools from the outside: `plot` (learning curves of one and two
//! runs), `render` (an SVG of one step, a GIF of a whole episode) and `sweep` (a grid of
//! tiny trainings, its tables and parallel-coordinates plot), decoding what they write.

use std::collections::HashSet;
use std::fs::File;
use std::path::Path;

use airsep_tests::{bin, fails, ok, output, scratch, text};

/// Decodes a PNG into (width, height, distinct RGB colours).
fn png_colours(path: &Path) -> (u32, u32, HashSet<[u8; 3]>) {
    let f = File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut r = png::Decoder::new(std::io::BufReader::new(f))
        .read_info()
        .expect("a PNG");
    let mut buf = vec![0u8; r.output_buffer_size().expect("size")];
    let info = r.next_frame(&mut buf).expect("PNG data");
    let ch = info.color_type.samples();
    assert!(
        ch >= 3,
        "{}: expected colour, got {:?}",
        path.display(),
        info.color_type
    );
    let colours = buf[..info.buffer_size()]
        .chunks_exact(ch)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, colours)
}

/// Asserts a PNG is a real picture: sensible size, many colours, not one flat fill.
fn assert_not_blank(path: &Path) -> HashSet<[u8; 3]> {
    let (w, h, colours) = png_colours(path);
    assert!(w >= 300 && h >= 200, "{}: {w}x{h}", path.display());
    assert!(
        colours.len() >= 8,
        "{}: only {} colours",
        path.display(),
        colours.len()
    );
    colours
}

fn train(runs: &Path, name: &str, seed: &str) {
    ok(bin("airsep-learner")
        .args([
            "train",
            "--inline",
            "--run",
            name,
            "--seed",
            seed,
            "--env-steps",
            "3000",
            "--runs-dir",
        ])
        .arg(runs));
}

/// The first two run colours of the charts (tab10 blue and orange).
const BLUE: [u8; 3] = [31, 119, 180];
const ORANGE: [u8; 3] = [255, 127, 14];

#[test]
fn plot_draws_learning_curves_of_one_and_of_two_runs() {
    let d = scratch("plot");
    let runs = d.join("runs");
    train(&runs, "a", "1");
    train(&runs, "b", "2");

    let one = d.join("one");
    let listed = ok(bin("airsep-learner")
        .args(["plot", "--run", "a", "--runs-dir"])
        .arg(&runs)
        .arg("--out")
        .arg(&one));
    for chart in [
        "reward",
        "success_rate",
        "simultaneous_conflicts",
        "aircraft_conflicts",
        "min_separation",
        "distance_left",
        "extra_distance",
        "turns",
        "epsilon",
        "overview",
    ] {
        let p = one.join(format!("{chart}.png"));
        assert!(
            listed.contains(&p.display().to_string()),
            "{chart} not listed: {listed}"
        );
        let colours = assert_not_blank(&p);
        assert!(
            colours.contains(&BLUE),
            "{chart}: the run's colour is missing"
        );
        assert!(
            !colours.contains(&ORANGE),
            "{chart}: a second run's colour with one run"
        );
    }

    let two = d.join("two");
    ok(bin("airsep-learner")
        .args([
            "plot",
            "--run",
            "a",
            "--run",
            "b",
            "--x",
            "env-steps",
            "--runs-dir",
        ])
        .arg(&runs)
        .arg("--out")
        .arg(&two));
    for chart in ["reward", "min_separation", "overview"] {
        let colours = assert_not_blank(&two.join(format!("{chart}.png")));
        assert!(
            colours.contains(&BLUE) && colours.contains(&ORANGE),
            "{chart}: both runs drawn"
        );
    }

    let err = fails(
        bin("airsep-learner")
            .args(["plot", "--run", "missing", "--runs-dir"])
            .arg(&runs)
            .arg("--out")
            .arg(&two),
    );
    assert!(err.contains("--run missing"), "{err}");
}

/// `r="..."` of every `<circle class="CLASS"` in `svg`.
fn radii(svg: &str, class: &str) -> Vec<f64> {
    let pat = format!("<circle class=\"{class}\"");
    svg.match_indices(&pat)
        .map(|(i, _)| {
            let rest = &svg[i..];
            let r = rest.find(" r=\"").expect("r") + 4;
            rest[r..r + rest[r..].find('"').unwrap()].parse().unwrap()
        })
        .collect()
}

#[test]
fn render_svg_has_the_sector_and_a_circle_group_per_flight() {
    let d = scratch("render-svg");
    let svg_path = d.join("start.svg");
    ok(bin("airsep-learner")
        .args([
            "render",
            "--policy",
            "none",
            "--seed",
            "3",
            "--flights",
            "6",
            "--step",
            "0",
            "--out",
        ])
        .arg(&svg_path));
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
    assert_eq!(
        svg.matches("<polygon class=\"sector\"").count(),
        1,
        "one sector polygon"
    );
    assert_eq!(
        svg.matches("<g class=\"flight ").count(),
        6,
        "one group per flight"
    );
    for k in 0..6 {
        assert!(svg.contains(&format!("id=\"flight-{k}\"")), "flight {k}");
    }
    // At step 0 every flight flies: each has both circles; d_min/2 against d_alert/2 is
    // the 5 NM / 15 NM of the defaults, so touching inner circles mean lost separation.
    let sep = radii(&svg, "separation");
    let alert = radii(&svg, "alert-zone");
    assert_eq!((sep.len(), alert.len()), (6, 6));
    for (s, a) in sep.iter().zip(&alert) {
        assert!((a / s - 3.0).abs() < 0.05, "alert {a} vs separation {s}");
    }
    assert_eq!(
        svg.matches("<polygon class=\"target\"").count(),
        6,
        "a target per flight"
    );

    // The default is the last step; an out-of-range step is refused naming the flag.
    let last = d.join("last.svg");
    ok(bin("airsep-learner")
        .args(["render", "--policy", "mvp", "--seed", "3", "--out"])
        .arg(&last));
    let svg = std::fs::read_to_string(&last).unwrap();
    assert_eq!(svg.matches("<g class=\"flight ").count(), 10);
    assert!(svg.contains("class=\"trail\""));
    let err = fails(
        bin("airsep-learner")
            .args(["render", "--seed", "3", "--step", "100000", "--out"])
            .arg(d.join("x.svg")),
    );
    assert!(err.contains("--step"), "{err}");
    let err = fails(
        bin("airsep-learner")
            .args(["render", "--seed", "3", "--out"])
            .arg(d.join("x.png")),
    );
    assert!(err.contains("--out"), "{err}");
}

#[test]
fn render_gif_has_a_frame_per_step_plus_the_start() {
    let d = scratch("render-gif");
    let trace = d.join("t.jsonl");
    ok(bin("airsep-learner")
        .args([
            "simulate",
            "--seed",
            "4",
            "--policy",
            "mvp",
            "--flights",
            "6",
            "--trace",
        ])
        .arg(&trace));
    let lines = std::fs::read_to_string(&trace).unwrap().lines().count();
    assert!(lines > 10, "{lines} trace lines");

    let gif_path = d.join("e.gif");
    let rendered = output(
        bin("airsep-learner")
            .args([
                "render",
                "--policy",
                "mvp",
                "--seed",
                "4",
                "--flights",
                "6",
                "--size",
                "400",
                "--out",
            ])
            .arg(&gif_path),
    );
    assert!(
        rendered.status.success(),
        "render failed: {}",
        text(&rendered)
    );
    // Drawing the frames is the slow part with thousands of flights: it shows progress.
    let stderr = String::from_utf8_lossy(&rendered.stderr);
    assert!(
        stderr.contains(&format!("render frames: {lines}/{lines}")),
        "no frame progress on stderr: {stderr}"
    );
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts
        .read_info(File::open(&gif_path).unwrap())
        .expect("a GIF");
    assert_eq!(dec.width(), 400);
    let mut frames = 0;
    let mut first_colours = HashSet::new();
    while let Some(f) = dec.read_next_frame().expect("GIF frame") {
        if frames == 0 {
            first_colours = f
                .buffer
                .chunks_exact(4)
                .map(|p| [p[0], p[1], p[2]])
                .collect();
        }
        frames += 1;
    }
    assert_eq!(frames, lines, "one frame per trace line (steps + 1)");
    assert!(
        first_colours.len() >= 8,
        "first frame has {} colours",
        first_colours.len()
    );
}

#[test]
fn sweep_trains_a_grid_and_tabulates_its_evaluations() {
    let d = scratch("sweep");
    let out = d.join("sweep");
    ok(bin("airsep-learner")
        .args([
            "sweep",
            "--param",
            "dqn.lr=0.001,0.0005",
            "--env-steps",
            "3000",
            "--eval-episodes",
            "5",
            "--out",
        ])
        .arg(&out));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "header and two settings:\n{csv}");
    assert!(
        rows[0].starts_with("run,dqn.lr,success_rate_pct,reward"),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].starts_with("sweep-000,0.001,") && rows[2].starts_with("sweep-001,0.0005,"),
        "{csv}"
    );
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    let table: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(table.len(), 4, "header, rule and two rows:\n{md}");
    assert!(
        table[0].contains("dqn.lr") && table[0].contains("success rate (%)"),
        "{md}"
    );
    for run in ["sweep-000", "sweep-001"] {
        let eval: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("runs").join(run).join("eval.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(eval["policy"], "dqn");
        assert_eq!(eval["episodes"], 5);
        assert_eq!(
            eval["seed"], 1_000_000,
            "every setting flies the same seeds"
        );
    }
    assert_not_blank(&out.join("parallel_coordinates.png"));
    // The same directory again would mix two sweeps.
    let err = fails(
        bin("airsep-learner")
            .args([
                "sweep",
                "--param",
                "dqn.lr=0.001",
                "--env-steps",
                "10",
                "--out",
            ])
            .arg(&out),
    );
    assert!(err.contains("--out"), "{err}");
}

#[test]
fn sweep_refuses_bad_params_naming_the_flag() {
    let d = scratch("sweep-bad");
    for bad in [
        "dqn.lr",
        "dqn.lr=",
        "dqn.lr=0.1,,0.2",
        "=1,2",
        "dqn.no_such_key=1,2",
        "dqn.lr=fast",
    ] {
        let err = fails(
            bin("airsep-learner")
                .args(["sweep", "--param", bad, "--env-steps", "100", "--out"])
                .arg(d.join("o")),
        );
        assert!(err.contains("--param"), "--param {bad}: {err}");
    }
    assert!(
        !d.join("o").join("runs").exists(),
        "nothing trained for a refused sweep"
    );
}
