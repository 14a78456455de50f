//! TensorBoard event files read back by the real TensorBoard: a short inline training,
//! its event file (written live, or exported from the CSV files with the hidden
//! `tb-export`), and TensorBoard's own `EventAccumulator` from PyPI, whose scalars must
//! equal the rows of metrics.csv and learner.csv.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use airsep_tests::{bin, ok, output, scratch, text};

/// The cached virtual environment with `tensorboard` installed: `$AIRSEP_TB_VENV`, else
/// `target/tb-venv` of the workspace. Created and filled on first use; a failed install
/// fails the test, since skipping would hide exactly what this test is for.
fn tb_python() -> PathBuf {
    let venv = match std::env::var_os("AIRSEP_TB_VENV") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("target/tb-venv"),
    };
    let python = venv.join("bin/python");
    let importable = |py: &Path| {
        Command::new(py)
            .args([
                "-c",
                "import tensorboard.backend.event_processing.event_accumulator",
            ])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if python.exists() && importable(&python) {
        return python;
    }
    let o = output(Command::new("python3").args(["-m", "venv"]).arg(&venv));
    assert!(
        o.status.success(),
        "creating the virtual environment {} failed (is python3-venv installed?): {}",
        venv.display(),
        text(&o)
    );
    let o = output(Command::new(venv.join("bin/pip")).args([
        "install",
        "--quiet",
        "--disable-pip-version-check",
        "tensorboard",
    ]));
    assert!(
        o.status.success(),
        "pip install tensorboard into {} failed: {}",
        venv.display(),
        text(&o)
    );
    assert!(
        importable(&python),
        "tensorboard installed into {} but does not import",
        venv.display()
    );
    python
}

/// Rows of a CSV file as maps from column name to value; `COLUMN#tol` holds half a unit
/// of the last decimal the CSV printed, the rounding the comparison must allow.
fn csv_rows(path: &Path) -> Vec<HashMap<String, f64>> {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = t.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut row = HashMap::new();
            for (h, f) in header.iter().zip(l.split(',')) {
                let decimals = f.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
                row.insert(h.to_string(), f.parse::<f64>().unwrap());
                row.insert(format!("{h}#tol"), 0.5 * 10f64.powi(-decimals));
            }
            row
        })
        .collect()
}

/// Each CSV row must appear under `prefix/<column>` at the step of its `step_col`.
fn assert_rows_match(
    scalars: &serde_json::Map<String, serde_json::Value>,
    rows: &[HashMap<String, f64>],
    prefix: &str,
    step_col: &str,
) {
    let mut columns: Vec<&String> = rows[0]
        .keys()
        .filter(|c| *c != step_col && !c.ends_with("#tol"))
        .collect();
    columns.sort();
    for col in columns {
        let tag = format!("{prefix}/{col}");
        let events = scalars
            .get(&tag)
            .and_then(|v| v.as_array())
            .unwrap_or_else(|| {
                panic!(
                    "TensorBoard shows no scalar {tag}; it has {:?}",
                    scalars.keys()
                )
            });
        assert_eq!(
            events.len(),
            rows.len(),
            "{tag}: {} events for {} CSV rows",
            events.len(),
            rows.len()
        );
        for (ev, row) in events.iter().zip(rows) {
            let step = ev[0].as_f64().unwrap();
            let value = ev[1].as_f64().unwrap();
            assert_eq!(step, row[step_col], "{tag}: step");
            let want = row[col.as_str()];
            // The CSV rounds to a few decimals and the event stores an f32.
            let tol = row[&format!("{col}#tol")] + 1e-6 * want.abs();
            assert!(
                (value - want).abs() <= tol,
                "{tag} at step {step}: TensorBoard {value}, CSV {want}"
            );
        }
    }
}

#[test]
fn tensorboard_reads_the_scalars_of_metrics_csv() {
    let python = tb_python();
    let d = scratch("tensorboard");
    let runs = d.join("runs");
    // Three seconds of training: enough episodes, and at least one learner row (every 2 s).
    ok(bin("airsep-learner")
        .args([
            "train",
            "--inline",
            "--run",
            "tb",
            "--seed",
            "5",
            "--minutes",
            "0.05",
            "--runs-dir",
        ])
        .arg(&runs));
    let run = runs.join("tb");
    let has_events = |dir: &Path| {
        std::fs::read_dir(dir).unwrap().flatten().any(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
        })
    };
    // Live logging writes the file during training; otherwise convert the CSV files.
    if !has_events(&run) {
        ok(bin("airsep-learner")
            .args(["tb-export", "--run", "tb", "--runs-dir"])
            .arg(&runs));
    }
    assert!(has_events(&run), "no event file in {}", run.display());
    // A second export beside it would draw every curve twice: refused, naming --out.
    let o = output(
        bin("airsep-learner")
            .args(["tb-export", "--run", "tb", "--runs-dir"])
            .arg(&runs),
    );
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--out"),
        "{}",
        text(&o)
    );

    let reader = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/tb_read.py");
    let json = ok(Command::new(&python).arg(&reader).arg(&run));
    let v: serde_json::Value = serde_json::from_str(&json).expect("reader prints JSON");
    assert_eq!(
        v["file_version"].as_f64(),
        Some(2.0),
        "file_version event brain.Event:2 first"
    );
    let scalars = v["scalars"].as_object().expect("scalars");

    let episodes = csv_rows(&run.join("metrics.csv"));
    assert!(
        episodes.len() >= 3,
        "expected several episodes, got {}",
        episodes.len()
    );
    assert_rows_match(scalars, &episodes, "episode", "episode");
    let learner = csv_rows(&run.join("learner.csv"));
    assert!(
        !learner.is_empty(),
        "three seconds of training write a learner row"
    );
    assert_rows_match(scalars, &learner, "learner", "env_steps");
    for tag in [
        "episode/reward",
        "episode/min_separation_nm",
        "episode/epsilon",
        "learner/loss",
    ] {
        assert!(scalars.contains_key(tag), "{tag}");
    }
}
