//! `airsep-learner train --inline` from the outside: determinism, exact resume through
//! checkpoint files, fallback past a damaged checkpoint, and refusing to overwrite a run.

use std::path::Path;

use airsep_tests::{bin, fails, ok, scratch};

fn train(runs: &Path, run: &str, extra: &[&str]) -> String {
    let mut c = bin("airsep-learner");
    c.args([
        "train",
        "--inline",
        "--run",
        run,
        "--seed",
        "5",
        "--runs-dir",
    ])
    .arg(runs)
    .args([
        "--set",
        "dqn.learning_starts=300",
        "--set",
        "dqn.replay_capacity=3000",
    ])
    .args(extra);
    let o = airsep_tests::output(&mut c);
    assert!(o.status.success(), "{}", airsep_tests::text(&o));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn newest(runs: &Path, run: &str) -> std::path::PathBuf {
    let mut v: Vec<_> = std::fs::read_dir(runs.join(run).join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v.pop().expect("a checkpoint")
}

/// The dqn policy's evaluation of a checkpoint: a fingerprint of its weights.
fn eval(ckpt: &Path) -> String {
    ok(bin("airsep-learner")
        .args([
            "eval",
            "--policy",
            "dqn",
            "--episodes",
            "3",
            "--seed",
            "1",
            "--checkpoint",
        ])
        .arg(ckpt))
}

#[test]
fn same_seed_same_weights_and_resume_equals_one_go() {
    let runs = scratch("train-det");
    train(&runs, "a", &["--env-steps", "1500"]);
    train(&runs, "b", &["--env-steps", "1500"]);
    let (a, b) = (newest(&runs, "a"), newest(&runs, "b"));
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(ba.len(), bb.len());
    assert_eq!(eval(&a), eval(&b));
    // Another seed learns something else.
    let mut c = bin("airsep-learner");
    c.args([
        "train",
        "--inline",
        "--run",
        "c",
        "--seed",
        "6",
        "--env-steps",
        "1500",
        "--runs-dir",
    ])
    .arg(&runs)
    .args([
        "--set",
        "dqn.learning_starts=300",
        "--set",
        "dqn.replay_capacity=3000",
    ]);
    ok(&mut c);
    // 900 steps, stop, resume for 600 = 1500 in one go.
    train(&runs, "r", &["--env-steps", "900"]);
    let log = train(&runs, "r", &["--resume", "--env-steps", "600"]);
    assert!(log.contains("resuming r from"), "{log}");
    let r = newest(&runs, "r");
    assert!(r.ends_with("ckpt-000000001500.bin"), "{r:?}");
    assert_eq!(
        eval(&r),
        eval(&a),
        "resumed run differs from the one-go run"
    );
    assert_ne!(eval(&newest(&runs, "c")), eval(&a));
    // metrics.csv has one row per episode, no duplicates after the resume.
    let rows = |run: &str| std::fs::read_to_string(runs.join(run).join("metrics.csv")).unwrap();
    assert_eq!(rows("r"), rows("a"));
}

#[test]
fn a_damaged_newest_checkpoint_is_skipped_with_a_warning() {
    let runs = scratch("train-damaged");
    train(&runs, "d", &["--env-steps", "500"]);
    train(&runs, "d", &["--resume", "--env-steps", "500"]);
    let newest_ckpt = newest(&runs, "d");
    let bytes = std::fs::read(&newest_ckpt).unwrap();
    std::fs::write(&newest_ckpt, &bytes[..bytes.len() / 3]).unwrap();
    let log = train(&runs, "d", &["--resume", "--env-steps", "10"]);
    assert!(
        log.contains("warning: skipping invalid checkpoint") && log.contains("truncated"),
        "{log}"
    );
    assert!(
        log.contains("(env steps 500,"),
        "fell back to the older checkpoint: {log}"
    );
}

#[test]
fn an_existing_run_is_not_overwritten_and_bad_flags_are_named() {
    let runs = scratch("train-refuse");
    train(&runs, "x", &["--env-steps", "50"]);
    // Inline training in `runs` with `args`, expected to be refused.
    let refused = |args: &[&str]| {
        let mut c = bin("airsep-learner");
        c.args(["train", "--inline", "--runs-dir"])
            .arg(&runs)
            .args(args);
        fails(&mut c)
    };
    let e = refused(&["--run", "x", "--env-steps", "50"]);
    assert!(
        e.contains("--resume") && e.contains("already has checkpoints"),
        "{e}"
    );
    let e = refused(&["--run", "y", "--env-steps", "0", "--minutes", "0"]);
    assert!(e.contains("no budget"), "{e}");
    let e = refused(&["--run", "y", "--set", "dqn.lr=-1"]);
    assert!(e.contains("dqn"), "{e}");
    let e = refused(&[
        "--run",
        "x",
        "--resume",
        "--set",
        "sim.flights=20",
        "--env-steps",
        "5",
    ]);
    assert!(e.contains("keeps its [sim]"), "{e}");
}

/// Regression (issue 11.8): a metrics.csv with a row that is not UTF-8 was read as empty
/// on resume and every row dropped without a word, and a torn last line was kept as a
/// short row. Now every valid row survives, the damage is dropped and named on stderr.
#[test]
fn resume_keeps_the_valid_rows_of_a_damaged_metrics_csv_and_says_what_it_dropped() {
    let runs = scratch("train-damaged-csv");
    train(&runs, "m", &["--env-steps", "2000"]);
    let path = runs.join("m").join("metrics.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() >= 5, "too few episodes to damage: {text}");
    // Line 3 (the second row) gets a byte that is not UTF-8; a half row is appended.
    let mut bytes = Vec::new();
    for (k, l) in lines.iter().enumerate() {
        if k == 2 {
            bytes.extend_from_slice(&l.as_bytes()[..4]);
            bytes.push(0xff);
            bytes.extend_from_slice(&l.as_bytes()[5..]);
        } else {
            bytes.extend_from_slice(l.as_bytes());
        }
        bytes.push(b'\n');
    }
    let half = &lines[1][..lines[1].len() / 2];
    bytes.extend_from_slice(half.as_bytes());
    std::fs::write(&path, &bytes).unwrap();

    let log = train(&runs, "m", &["--resume", "--env-steps", "10"]);
    assert!(
        log.contains("dropped line 3: not UTF-8"),
        "the damaged row is named: {log}"
    );
    assert!(
        log.contains(&format!("dropped line {}: torn last line", lines.len() + 1)),
        "the torn tail is named: {log}"
    );
    let after = std::fs::read_to_string(&path).unwrap();
    let kept: Vec<&str> = after.lines().collect();
    let want: Vec<&str> = lines
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != 2)
        .map(|(_, l)| *l)
        .collect();
    assert_eq!(
        kept[..want.len()],
        want[..],
        "every valid row survives, in order"
    );
    assert!(
        kept[want.len()..]
            .iter()
            .all(|l| l.split(',').count() == header_len(&after)),
        "no short row: {after}"
    );
}

fn header_len(csv: &str) -> usize {
    csv.lines().next().map_or(0, |h| h.split(',').count())
}
