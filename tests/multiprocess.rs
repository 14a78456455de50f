//! The actor/learner system with real processes and real iceoryx2 services: a learner
//! and two actors learn together, stop, resume; a killed actor is restarted; a killed
//! learner resumes; a mismatched actor is refused; killed processes leave no shared
//! memory behind.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use airsep_tests::{Guard, bin, read, scratch, sigkill, sigterm, wait_exit, wait_for, workspace};

/// (actor id, policy version, env_steps) of every episode row.
fn episode_rows(run: &Path) -> Vec<(u32, u64, u64)> {
    read(&run.join("metrics.csv"))
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((
                f.get(1)?.parse().ok()?,
                f.get(2)?.parse().ok()?,
                f.get(3)?.parse().ok()?,
            ))
        })
        .collect()
}

fn learner(runs: &Path, run: &str, extra: &[&str]) -> Guard {
    Guard(
        bin("airsep-learner")
            .args(["train", "--run", run, "--runs-dir"])
            .arg(runs)
            .args([
                "--set",
                "train.checkpoint_every_s=2",
                "--set",
                "dqn.replay_capacity=20000",
            ])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

fn actor_cmd(runs: &Path, run: &str, id: u32, extra: &[&str]) -> Command {
    let mut c = bin("airsep-actor");
    c.args([
        "--run",
        run,
        "--id",
        &id.to_string(),
        "--num-actors",
        "2",
        "--runs-dir",
    ])
    .arg(runs)
    .args(extra)
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    c
}

fn actor(runs: &Path, run: &str, id: u32, extra: &[&str]) -> Guard {
    Guard(actor_cmd(runs, run, id, extra).spawn().unwrap())
}

#[test]
fn learner_and_two_actors_learn_stop_and_resume() {
    let runs = scratch("mp-basic");
    let run = format!("basic{}", std::process::id());
    let dir = runs.join(&run);
    let mut l = learner(&runs, &run, &["--minutes", "5"]);
    let mut a0 = actor(&runs, &run, 0, &[]);
    let mut a1 = actor(&runs, &run, 1, &[]);
    let dump = || format!("learner.log:\n{}", read(&dir.join("learner.log")));
    // Transitions from both actors: both report episodes, and the policy that flies
    // them gets newer as the learner publishes.
    wait_for(
        60.0,
        "episodes from both actors with advancing weights",
        dump,
        || {
            let rows = episode_rows(&dir);
            let from = |k| rows.iter().filter(|r| r.0 == k).count();
            let newest = rows.iter().map(|r| r.1).max().unwrap_or(0);
            from(0) >= 3 && from(1) >= 3 && newest >= 3
        },
    );
    wait_for(30.0, "a checkpoint", dump, || {
        dir.join("checkpoints")
            .read_dir()
            .is_ok_and(|mut d| d.next().is_some())
    });
    let log = read(&dir.join("learner.log"));
    assert!(
        log.contains("actor 0 joined") && log.contains("actor 1 joined"),
        "{log}"
    );
    // Stop: SIGTERM to the learner gives a final checkpoint and stops the actors.
    sigterm(l.id());
    assert_eq!(wait_exit(&mut l, 30), 0, "{}", dump());
    assert_eq!(wait_exit(&mut a0, 30), 0);
    assert_eq!(wait_exit(&mut a1, 30), 0);
    let log = read(&dir.join("learner.log"));
    let last = log
        .lines()
        .rev()
        .find(|l| l.starts_with("stopped:"))
        .unwrap_or_else(|| panic!("{log}"))
        .to_string();
    let steps_at_stop: u64 = last.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(steps_at_stop > 0);
    // Resume continues the counters.
    let mut l = learner(&runs, &run, &["--resume", "--minutes", "5"]);
    let mut a0 = actor(&runs, &run, 0, &[]);
    let before = episode_rows(&dir).len();
    wait_for(60.0, "episodes after the resume", dump, || {
        episode_rows(&dir).len() >= before + 3
    });
    sigterm(l.id());
    assert_eq!(wait_exit(&mut l, 30), 0);
    assert_eq!(wait_exit(&mut a0, 30), 0);
    let log = read(&dir.join("learner.log"));
    assert!(
        log.contains(&format!("(env steps {steps_at_stop},")),
        "resumed from the final checkpoint: {log}"
    );
    let rows = episode_rows(&dir);
    let tail = rows.last().unwrap();
    assert!(
        tail.2 > steps_at_stop,
        "env steps continue past {steps_at_stop}: {tail:?}"
    );
}

/// Dueling heads, 3-step returns and prioritised replay with actor-computed initial
/// priorities, through real processes: the actor flies the folded dueling network it
/// receives, its n-step transitions and priorities reach the learner's replay.
#[test]
fn every_lever_travels_from_the_actor_to_the_learner() {
    use airsep::checkpoint::CheckpointDir;
    use airsep::training::TrainState;
    let runs = scratch("mp-levers");
    let run = format!("levers{}", std::process::id());
    let dir = runs.join(&run);
    let levers = [
        "--set",
        "dqn.dueling=true",
        "--set",
        "dqn.n_step=3",
        "--set",
        "dqn.prioritized=true",
        "--set",
        "dqn.double_dqn=true",
    ];
    let mut extra = vec!["--minutes", "5"];
    extra.extend_from_slice(&levers);
    let mut l = learner(&runs, &run, &extra);
    let mut a0 = actor(&runs, &run, 0, &[]);
    let dump = || format!("learner.log:\n{}", read(&dir.join("learner.log")));
    wait_for(60.0, "episodes flown with published weights", dump, || {
        episode_rows(&dir).iter().filter(|r| r.1 >= 3).count() >= 3
    });
    sigterm(l.id());
    assert_eq!(wait_exit(&mut l, 30), 0, "{}", dump());
    assert_eq!(wait_exit(&mut a0, 30), 0);
    let log = read(&dir.join("learner.log"));
    let last = log
        .lines()
        .rev()
        .find(|l| l.starts_with("stopped:"))
        .unwrap_or_else(|| panic!("{log}"));
    // "... N transitions received (M with actor priorities) ..."
    let words: Vec<&str> = last.split_whitespace().collect();
    let at = words.iter().position(|w| *w == "received").unwrap();
    let received: u64 = words[at - 2].parse().unwrap();
    let with_priority: u64 = words[at + 1].trim_start_matches('(').parse().unwrap();
    assert!(received > 1000, "{last}");
    assert_eq!(
        with_priority, received,
        "every transition carried its actor's priority"
    );
    let (newest, warnings) = CheckpointDir::new(dir.join("checkpoints"), 3).newest_valid();
    assert!(warnings.is_empty(), "{warnings:?}");
    let (_, state): (_, TrainState) = newest.unwrap();
    assert!(state.config.dqn.dueling && state.replay.is_prioritized());
    let horizons: Vec<u8> = (0..state.replay.len())
        .map(|i| state.replay.get(i).unwrap().horizon)
        .collect();
    assert!(horizons.contains(&3) && horizons.iter().any(|&h| h < 3));
    assert!(horizons.iter().all(|&h| (1..=3).contains(&h)));
    let distinct: std::collections::HashSet<u64> = (0..state.replay.len())
        .map(|i| state.replay.priority(i).unwrap().to_bits())
        .collect();
    assert!(
        distinct.len() > state.replay.len() / 2,
        "per-transition priorities"
    );
}

/// The dense-traffic configuration over real processes: a knn8 observation (99 floats,
/// more than the thesis' 40) with the deepsets encoder and the residual/LoS-shield levers
/// in realistic traffic travels whole from an actor into the learner's replay.
#[test]
fn a_knn_residual_run_trains_with_an_actor() {
    use airsep::checkpoint::CheckpointDir;
    use airsep::training::TrainState;
    let runs = scratch("mp-knn");
    let run = format!("knn{}", std::process::id());
    let dir = runs.join(&run);
    let mut l = learner(
        &runs,
        &run,
        &[
            "--minutes",
            "5",
            "--preset",
            "realistic-10",
            "--set",
            "sim.duration_min=5",
            "--set",
            "sim.obs_layout=\"knn8\"",
            "--set",
            "dqn.encoder=\"deepsets\"",
            "--set",
            "dqn.encoder_sizes=[16]",
            "--set",
            "dqn.hidden_sizes=[32]",
            "--set",
            "train.residual=mvp",
            "--set",
            "train.shield=los",
        ],
    );
    let mut a0 = actor(&runs, &run, 0, &[]);
    let dump = || format!("learner.log:\n{}", read(&dir.join("learner.log")));
    wait_for(90.0, "an episode and a checkpoint after it", dump, || {
        !episode_rows(&dir).is_empty()
            && CheckpointDir::new(dir.join("checkpoints"), 3)
                .newest_valid()
                .0
                .is_some_and(|(_, s): (_, TrainState)| s.replay.len() > 500)
    });
    sigterm(l.id());
    assert_eq!(wait_exit(&mut l, 30), 0, "{}", dump());
    assert_eq!(wait_exit(&mut a0, 30), 0);
    let (newest, _) = CheckpointDir::new(dir.join("checkpoints"), 3).newest_valid();
    let (_, state): (_, TrainState) = newest.unwrap();
    assert_eq!(state.layout, "knn8");
    let t = state.replay.get(state.replay.len() - 1).unwrap();
    assert_eq!(t.obs.len(), 99);
    // Floats past the old 40-float record arrived (a record cut at 40 leaves zeros).
    let far_floats_seen = (0..state.replay.len()).any(|i| {
        let o = state.replay.get(i).unwrap().obs;
        o[40..].iter().any(|&x| x != 0.0)
    });
    assert!(far_floats_seen, "no float past index 40 in replay");
}

#[test]
fn a_mismatched_actor_is_refused_in_both_logs() {
    let runs = scratch("mp-mismatch");
    let run = format!("mism{}", std::process::id());
    let dir = runs.join(&run);
    let mut l = learner(&runs, &run, &["--minutes", "5"]);
    let out = actor_cmd(
        &runs,
        &run,
        0,
        &[
            "--set",
            "dqn.hidden_sizes=[32, 32]",
            "--connect-timeout-s",
            "30",
        ],
    )
    .stderr(Stdio::piped())
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("refused") && err.contains("layers"),
        "actor log: {err}"
    );
    wait_for(
        10.0,
        "the refusal in the learner log",
        || read(&dir.join("learner.log")),
        || read(&dir.join("learner.log")).contains("refused actor 0"),
    );
    sigterm(l.id());
    assert_eq!(wait_exit(&mut l, 30), 0);
}

#[test]
fn an_actor_exits_on_its_own_when_the_learner_is_gone() {
    let runs = scratch("mp-orphan");
    let run = format!("orph{}", std::process::id());
    let dir = runs.join(&run);
    let mut l = learner(
        &runs,
        &run,
        &["--minutes", "5", "--set", "train.learner_timeout_s=2"],
    );
    let mut a = actor(&runs, &run, 0, &[]);
    wait_for(
        60.0,
        "the actor joined",
        || read(&dir.join("learner.log")),
        || read(&dir.join("learner.log")).contains("actor 0 joined"),
    );
    sigkill(l.id());
    let _ = l.wait();
    let t = Instant::now();
    // Exit code 3: the learner is gone (not a crash, not a stop).
    assert_eq!(wait_exit(&mut a, 30), 3);
    // Liveness is last confirmed up to a send timeout before the kill.
    assert!(
        t.elapsed() >= Duration::from_secs(1),
        "it waited about the configured 2 s"
    );
}

/// The iceoryx2 service hashes of run `run`, read from the static service files that
/// name it (`/tmp/iceoryx2/services/iox2_<hash>.service`).
fn service_hashes(run: &str) -> Vec<String> {
    let needle = format!("service_name = \"airsep/{run}/");
    std::fs::read_dir("/tmp/iceoryx2/services")
        .map(|d| {
            d.flatten()
                .filter(|e| read(&e.path()).contains(&needle))
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    Some(
                        name.strip_prefix("iox2_")?
                            .strip_suffix(".service")?
                            .to_owned(),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Files of those services left in /dev/shm (their segments, named by the hash) and
/// in /tmp/iceoryx2/services. Only this run's count: other tests' runs come and go.
fn shm_entries_of(hashes: &[String]) -> Vec<String> {
    ["/dev/shm", "/tmp/iceoryx2/services"]
        .iter()
        .flat_map(|dir| std::fs::read_dir(dir).into_iter().flatten().flatten())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| hashes.iter().any(|h| name.contains(h.as_str())))
        .collect()
}

#[test]
fn supervision_restarts_killed_actors_resumes_a_killed_learner_and_leaks_no_shm() {
    let runs = scratch("mp-super");
    let run = format!("sup{}", std::process::id());
    let dir = runs.join(&run);
    let mut train = Guard(
        Command::new("bash")
            .arg(workspace().join("scripts/train.sh"))
            .args(["--run", &run, "--actors", "2", "--runs-dir"])
            .arg(&runs)
            .args([
                "--",
                "--minutes",
                "5",
                "--set",
                "train.checkpoint_every_s=1",
            ])
            .env("AIRSEP_NO_BUILD", "1")
            .current_dir(workspace())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let dump = || {
        format!(
            "train.log:\n{}\nlearner.log:\n{}",
            read(&dir.join("train.log")),
            read(&dir.join("learner.log"))
        )
    };
    wait_for(60.0, "both actors joined", dump, || {
        let l = read(&dir.join("learner.log"));
        l.contains("actor 0 joined") && l.contains("actor 1 joined")
    });
    let hashes = service_hashes(&run);
    assert!(hashes.len() >= 3, "the run's services: {hashes:?}");
    // Twenty SIGKILLs of actors: each is restarted and rejoins; the learner keeps
    // learning; the dead nodes' shared memory is reclaimed.
    for cycle in 0..20 {
        let k = cycle % 2;
        let pid = actor_pid(&dir, k);
        sigkill(pid);
        wait_for(
            30.0,
            &format!("actor {k} restarted after kill {cycle}"),
            dump,
            || actor_pid_opt(&dir, k).is_some_and(|p| p != pid),
        );
    }
    wait_for(30.0, "restarts in the supervisor log", dump, || {
        read(&dir.join("train.log"))
            .matches("restarting it")
            .count()
            >= 20
    });
    let rows = episode_rows(&dir).len();
    wait_for(60.0, "learning goes on after the kills", dump, || {
        episode_rows(&dir).len() > rows + 3
    });
    // SIGKILL the learner: the supervisor resumes it from its newest checkpoint.
    wait_for(30.0, "a checkpoint", dump, || {
        dir.join("checkpoints")
            .read_dir()
            .is_ok_and(|mut d| d.next().is_some())
    });
    let lpid: u32 = read(&dir.join("learner.pid")).trim().parse().unwrap();
    sigkill(lpid);
    wait_for(60.0, "the learner resumed", dump, || {
        read(&dir.join("learner.log")).contains("resuming")
    });
    let rows = episode_rows(&dir).len();
    wait_for(
        60.0,
        "learning goes on after the learner restart",
        dump,
        || episode_rows(&dir).len() > rows + 3,
    );
    // Graceful stop through stop.sh.
    let st = Command::new("bash")
        .arg(workspace().join("scripts/stop.sh"))
        .args(["--run", &run, "--runs-dir"])
        .arg(&runs)
        .current_dir(workspace())
        .status()
        .unwrap();
    assert!(st.success(), "{}", dump());
    assert_eq!(wait_exit(&mut train, 60), 0, "{}", dump());
    assert!(
        read(&dir.join("learner.log"))
            .lines()
            .any(|l| l.starts_with("stopped:")),
        "{}",
        dump()
    );
    // Nothing of the run's services left behind by 21 killed processes.
    let left = shm_entries_of(&hashes);
    assert!(left.is_empty(), "left behind: {left:?}");
}

fn actor_pid_opt(dir: &Path, k: u32) -> Option<u32> {
    // The actor's node is listed by pgrep with its arguments.
    let out = Command::new("pgrep")
        .args([
            "-f",
            &format!(
                "airsep-actor --run {} --id {k} ",
                dir.file_name()?.to_str()?
            ),
        ])
        .output()
        .ok()?;
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()?
        .trim()
        .parse()
        .ok()
}

fn actor_pid(dir: &Path, k: u32) -> u32 {
    let mut pid = None;
    wait_for(30.0, &format!("actor {k} running"), String::new, || {
        pid = actor_pid_opt(dir, k);
        pid.is_some()
    });
    pid.unwrap()
}
