//! What a hostile user or an unlucky operator does to a run, with real processes: a
//! second actor with a live id, an actor with other dynamics, two learners of one run,
//! impossible configurations, a checkpoint copied in from another run, leftovers of a
//! learner killed mid-write, and a failure while training that must reach the log.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use airsep_tests::{Guard, bin, read, scratch, sigterm, text, wait_exit, wait_for};

/// Exit code of a configuration the learner refuses (learner/src/exit_code.rs).
const EXIT_CONFIG: i32 = 3;
/// Exit code of a run locked by another learner.
const EXIT_LOCKED: i32 = 4;

fn learner_cmd(runs: &Path, run: &str, extra: &[&str]) -> Command {
    let mut c = bin("airsep-learner");
    c.args(["train", "--run", run, "--runs-dir"])
        .arg(runs)
        .args(["--set", "dqn.replay_capacity=20000"])
        .args(extra);
    c
}

fn inline(runs: &Path, run: &str, extra: &[&str]) -> Output {
    let mut c = learner_cmd(runs, run, &["--inline", "--seed", "3"]);
    c.args(["--set", "dqn.learning_starts=300"]).args(extra);
    airsep_tests::output(&mut c)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn actor_cmd(runs: &Path, run: &str, id: u32, extra: &[&str], log: &Path) -> Command {
    let mut c = bin("airsep-actor");
    c.args(["--run", run, "--id", &id.to_string(), "--runs-dir"])
        .arg(runs)
        .args(["--connect-timeout-s", "60"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap());
    c
}

/// Starts a learner of `run` in the background, its output discarded, and waits up to
/// 60 s for the run's config.toml: from then on the learner holds the run.
fn started_learner(runs: &Path, run: &str, extra: &[&str]) -> Guard {
    let dir = runs.join(run);
    let learner = Guard(
        learner_cmd(runs, run, extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for(
        60.0,
        "config.toml",
        || read(&dir.join("learner.log")),
        || dir.join("config.toml").exists(),
    );
    learner
}

/// Starts actor `id` (its log in `<runs>/actor-<tag>.log`), which the learner must refuse:
/// asserts that it exits non-zero with every one of `actor_says` in its log, and that the
/// learner's log shows `learner_says` within 10 s.
fn assert_refused(
    runs: &Path,
    run: &str,
    (id, extra, tag): (u32, &[&str], &str),
    actor_says: &[&str],
    learner_says: &str,
) {
    let log = runs.join(format!("actor-{tag}.log"));
    let mut actor = actor_cmd(runs, run, id, extra, &log).spawn().unwrap();
    assert_ne!(wait_exit(&mut actor, 90), 0, "{}", read(&log));
    let said = read(&log);
    for want in actor_says {
        assert!(
            said.contains(want),
            "actor `{tag}`: `{want}` missing from {said}"
        );
    }
    let learner_log = runs.join(run).join("learner.log");
    wait_for(
        10.0,
        &format!("the refusal of actor `{tag}` in the learner log"),
        || read(&learner_log),
        || read(&learner_log).contains(learner_says),
    );
}

/// The learner's count of env steps in its closing line (`N env steps (...`).
fn learner_env_steps(log: &str) -> u64 {
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains("env steps (") && l.contains("this run"))
        .unwrap_or_else(|| panic!("no closing line in\n{log}"));
    let head = line.split(" env steps").next().unwrap();
    head.rsplit(' ').next().unwrap().parse().unwrap()
}

/// The actor's count of env steps in its closing line (`stopping: N env steps`).
fn actor_env_steps(log: &str) -> u64 {
    let tail = log
        .split("stopping: ")
        .nth(1)
        .unwrap_or_else(|| panic!("no stopping line in\n{log}"));
    tail.split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn a_second_actor_with_a_live_id_and_an_actor_with_other_dynamics_are_refused() {
    let runs = scratch("rel-dup");
    let run = format!("dup{}", std::process::id());
    let dir = runs.join(&run);
    let log = dir.join("learner.log");
    let mut l = started_learner(&runs, &run, &["--minutes", "5"]);
    let first_log = runs.join("actor-first.log");
    let mut first = Guard(actor_cmd(&runs, &run, 0, &[], &first_log).spawn().unwrap());
    wait_for(
        60.0,
        "the first actor to join",
        || read(&log),
        || read(&log).contains("actor 0 joined"),
    );

    // The same id while the first is alive: refused, and both sides say why.
    assert_refused(
        &runs,
        &run,
        (0, &[], "dup"),
        &["actor id 0 is already in use", "pid"],
        "refused actor 0: actor id 0 is already in use",
    );
    // Other dynamics: refused on the configuration digest; the actor names the field.
    assert_refused(
        &runs,
        &run,
        (1, &["--set", "sim.dt_s=1"], "dt"),
        &["config_digest", "sim.dt_s = 5"],
        "refused actor 1: incompatible peer: config_digest",
    );

    // The learner counted no more steps than the one accepted actor flew.
    std::thread::sleep(Duration::from_secs(2));
    sigterm(l.0.id());
    assert_eq!(wait_exit(&mut l.0, 60), 0, "{}", read(&log));
    assert_eq!(wait_exit(&mut first.0, 30), 0, "{}", read(&first_log));
    let counted = learner_env_steps(&read(&log));
    let flown = actor_env_steps(&read(&first_log));
    assert!(
        counted <= flown,
        "the learner counted {counted} env steps, the only accepted actor flew {flown}"
    );
    std::fs::remove_dir_all(&runs).ok();
}

#[test]
fn a_second_learner_of_a_run_is_refused_naming_the_holder() {
    let runs = scratch("rel-lock");
    let run = "locked";
    let dir = runs.join(run);
    let mut first = started_learner(&runs, run, &["--inline", "--minutes", "5"]);
    // Its log must be still before it is compared below.
    wait_for(
        60.0,
        "the first learner's start",
        || read(&dir.join("learner.log")),
        || read(&dir.join("learner.log")).contains("training locked inline"),
    );
    let log_before = read(&dir.join("learner.log"));
    for extra in [&["--inline"][..], &[][..]] {
        let mut args = vec!["--resume", "--minutes", "1"];
        args.extend_from_slice(extra);
        let o = airsep_tests::output(&mut learner_cmd(&runs, run, &args));
        assert_eq!(o.status.code(), Some(EXIT_LOCKED), "{}", text(&o));
        let err = stderr(&o);
        assert!(
            err.contains("in use by another learner")
                && err.contains(&format!("pid {}", first.0.id())),
            "{err}"
        );
        assert!(!err.contains("ExceedsMaxSupportedSubscribers"), "{err}");
    }
    // The refused learners touched nothing of the run.
    assert_eq!(read(&dir.join("learner.log")), log_before);
    sigterm(first.0.id());
    assert_eq!(wait_exit(&mut first.0, 60), 0);
    std::fs::remove_dir_all(&runs).ok();
}

#[test]
fn impossible_configurations_are_refused_before_allocating_with_a_distinct_code() {
    let runs = scratch("rel-mem");
    let cases: [(&str, &[&str]); 3] = [
        (
            "dqn.hidden_sizes=[100000,100000]",
            &["needs about", "parameters", "limit"],
        ),
        (
            "dqn.replay_capacity=4000000000",
            &["needs about", "4000000000 records", "limit"],
        ),
        (
            "dqn.replay_capacity=10",
            &["dqn.replay_capacity", "batch_size (64)"],
        ),
    ];
    for (k, (set, want)) in cases.iter().enumerate() {
        let run = format!("mem{k}");
        let o = inline(&runs, &run, &["--env-steps", "1000", "--set", set]);
        assert_eq!(o.status.code(), Some(EXIT_CONFIG), "{set}: {}", text(&o));
        let err = stderr(&o);
        for w in *want {
            assert!(err.contains(w), "{set}: `{w}` missing from {err}");
        }
        assert!(!runs.join(&run).join("config.toml").exists(), "{set}");
    }
    // An explicit limit applies too, and says where it comes from.
    let o = inline(
        &runs,
        "memcap",
        &["--env-steps", "1000", "--max-memory-mb", "1"],
    );
    assert_eq!(o.status.code(), Some(EXIT_CONFIG), "{}", text(&o));
    assert!(stderr(&o).contains("--max-memory-mb 1"), "{}", text(&o));
    std::fs::remove_dir_all(&runs).ok();
}

fn only_checkpoint(runs: &Path, run: &str) -> PathBuf {
    let mut v: Vec<PathBuf> = std::fs::read_dir(runs.join(run).join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    v.sort();
    v.pop().expect("a checkpoint")
}

#[test]
fn resume_refuses_a_foreign_checkpoint_and_names_a_changed_field_and_cleans_leftovers() {
    let runs = scratch("rel-resume");
    let o = inline(&runs, "home", &["--env-steps", "500"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = inline(
        &runs,
        "other",
        &["--env-steps", "500", "--set", "dqn.hidden_sizes=[32]"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let home = runs.join("home");
    let config_before = read(&home.join("config.toml"));

    // A leftover of a learner killed mid-write (its pid is never alive).
    let leftover = home.join("checkpoints/ckpt-000000000600.tmp4294967295");
    std::fs::write(&leftover, b"half a checkpoint").unwrap();
    // Another run's checkpoint copied in, named newer.
    let foreign = home.join("checkpoints/ckpt-000000009999.bin");
    std::fs::copy(only_checkpoint(&runs, "other"), &foreign).unwrap();
    let o = inline(&runs, "home", &["--resume", "--env-steps", "100"]);
    assert_eq!(o.status.code(), Some(EXIT_CONFIG), "{}", text(&o));
    let err = stderr(&o);
    assert!(
        err.contains("does not belong to this run")
            && err.contains("[35, 64, 64, 64, 10]")
            && err.contains("[35, 32, 10]"),
        "{err}"
    );
    assert_eq!(
        read(&home.join("config.toml")),
        config_before,
        "config.toml kept"
    );
    assert!(
        !leftover.exists(),
        "the dead writer's temporary is removed at start"
    );
    assert!(read(&home.join("learner.log")).contains("tmp4294967295"));
    std::fs::remove_file(&foreign).unwrap();

    // A resume that changes the dynamics names the field.
    let o = inline(
        &runs,
        "home",
        &["--resume", "--env-steps", "100", "--set", "sim.dt_s=1"],
    );
    assert_eq!(o.status.code(), Some(EXIT_CONFIG), "{}", text(&o));
    assert!(stderr(&o).contains("sim.dt_s = 5"), "{}", text(&o));
    std::fs::remove_dir_all(&runs).ok();
}

#[test]
fn a_failure_while_training_is_in_the_learner_log() {
    let runs = scratch("rel-fail");
    let dir = runs.join("broken");
    let mut l = started_learner(
        &runs,
        "broken",
        &[
            "--inline",
            "--minutes",
            "5",
            "--set",
            "train.checkpoint_every_s=0.5",
        ],
    );
    // The checkpoint directory becomes a file: the next checkpoint cannot be written,
    // as on a full disk.
    std::fs::remove_dir_all(dir.join("checkpoints")).unwrap();
    std::fs::write(dir.join("checkpoints"), b"not a directory").unwrap();
    let code = wait_exit(&mut l.0, 60);
    assert_eq!(code, 1, "{}", read(&dir.join("learner.log")));
    let log = read(&dir.join("learner.log"));
    let error = log
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_else(|| {
            panic!("no error line in learner.log:\n{log}");
        });
    assert!(error.contains("checkpoints"), "{error}");
    std::fs::remove_dir_all(&runs).ok();
}
