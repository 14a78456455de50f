//! The supervisor scripts with real processes: stop.sh signals only a process of the
//! run, one train.sh owns a run (a second start, or one beside the learner a killed
//! train.sh left behind, is refused and changes nothing), learner crashes are counted
//! within a window, an error the learner stops on is shown and not retried, a run that
//! ends restarts no actor, scripts/chaos.sh survives a few SIGKILLs, and `--pin` places
//! the learner and the actors on distinct CPUs (or leaves them be when none is left).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use airsep_tests::{bin_dir, read, scratch, sigkill, wait_exit, wait_for, workspace};

/// Every process whose command line names `--run NAME`, by id.
fn run_pids(name: &str) -> Vec<u32> {
    let out = Command::new("pgrep")
        .args(["-f", "--", &format!("--run {name} ")])
        .output()
        .expect("pgrep");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect()
}

/// Learner processes of run `name`.
fn learners(name: &str) -> usize {
    let out = Command::new("pgrep")
        .args(["-f", &format!("airsep-learner train --run {name} ")])
        .output()
        .expect("pgrep");
    String::from_utf8_lossy(&out.stdout).lines().count()
}

/// A scratch runs directory and a unique run name; when the test ends, passed or not,
/// every process naming the run is killed, so a failure leaves nothing running.
struct Run {
    runs: PathBuf,
    name: String,
    children: Vec<Child>,
}

impl Run {
    fn new(tag: &str) -> Self {
        Run {
            runs: scratch(&format!("scripts-{tag}")),
            name: format!("{tag}{}", std::process::id()),
            children: Vec::new(),
        }
    }

    fn dir(&self) -> PathBuf {
        self.runs.join(&self.name)
    }

    fn file(&self, name: &str) -> String {
        read(&self.dir().join(name))
    }

    fn dump(&self) -> String {
        dump(&self.dir())
    }

    /// `scripts/NAME.sh` for this run, its stderr into `<scratch>/<out>.err`.
    fn script(&self, name: &str, out: &str, args: &[&str]) -> Command {
        let mut c = Command::new("bash");
        c.arg(workspace().join(format!("scripts/{name}.sh")))
            .args(["--run", &self.name, "--runs-dir"])
            .arg(&self.runs)
            .args(args)
            .env("AIRSEP_NO_BUILD", "1")
            .env("AIRSEP_BIN_DIR", bin_dir())
            .current_dir(workspace())
            .stdout(Stdio::null())
            .stderr(File::create(self.runs.join(format!("{out}.err"))).unwrap());
        c
    }

    /// Starts train.sh; returns its index in `children`.
    fn spawn_train(&mut self, out: &str, args: &[&str]) -> usize {
        let child = self.script("train", out, args).spawn().unwrap();
        self.children.push(child);
        self.children.len() - 1
    }

    /// Runs a script to completion (bounded), returning its exit code and stderr.
    fn run_script(&self, name: &str, out: &str, args: &[&str]) -> (i32, String) {
        let mut child = self.script(name, out, args).spawn().unwrap();
        let code = wait_exit(&mut child, 120);
        (code, read(&self.runs.join(format!("{out}.err"))))
    }

    fn pid_file(&self, name: &str) -> Option<u32> {
        self.file(name).trim().parse().ok()
    }

    /// Waits until learner.pid names a live learner other than `old`; returns it.
    fn next_learner(&self, old: Option<u32>) -> u32 {
        let mut pid = None;
        wait_for(
            60.0,
            "a (new) learner",
            || self.dump(),
            || {
                pid = self.pid_file("learner.pid").filter(|p| {
                    Some(*p) != old
                        && read(Path::new(&format!("/proc/{p}/cmdline"))).contains("airsep-learner")
                });
                pid.is_some()
            },
        );
        pid.unwrap()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        for pid in run_pids(&self.name) {
            sigkill(pid);
        }
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The supervisor's and the learner's logs of run directory `dir`, for failure messages.
fn dump(dir: &Path) -> String {
    format!(
        "train.log:\n{}\nlearner.log:\n{}\nlearner-stderr.log:\n{}",
        read(&dir.join("train.log")),
        read(&dir.join("learner.log")),
        read(&dir.join("learner-stderr.log"))
    )
}

/// Learner flags that keep checkpoints small and frequent.
const QUICK: [&str; 4] = [
    "--set",
    "train.checkpoint_every_s=1",
    "--set",
    "dqn.replay_capacity=20000",
];

fn train_args<'a>(extra: &[&'a str], learner: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["--actors", "1"];
    v.extend_from_slice(extra);
    v.push("--");
    v.extend_from_slice(&QUICK);
    v.extend_from_slice(learner);
    v
}

fn has_checkpoint(dir: &Path) -> bool {
    dir.join("checkpoints").read_dir().is_ok_and(|d| {
        d.flatten()
            .any(|e| e.file_name().to_string_lossy().ends_with(".bin"))
    })
}

#[test]
fn stop_leaves_alone_a_process_a_stale_pid_file_names() {
    let run = Run::new("stale");
    std::fs::create_dir_all(run.dir()).unwrap();
    let mut bystander = Command::new("sleep").arg("60").spawn().unwrap();
    let pid = bystander.id().to_string();
    std::fs::write(run.dir().join("train.pid"), &pid).unwrap();
    std::fs::write(run.dir().join("learner.pid"), &pid).unwrap();
    let (code, err) = run.run_script("stop", "stop", &[]);
    let alive = bystander.try_wait().unwrap().is_none();
    let _ = bystander.kill();
    let _ = bystander.wait();
    assert!(alive, "stop.sh killed an unrelated process: {err}");
    assert_ne!(code, 0, "{err}");
    assert!(
        err.contains(&format!("pid {pid}")) && err.contains("not a process of run"),
        "{err}"
    );
    assert!(err.contains("is not running"), "{err}");
}

#[test]
fn one_supervisor_owns_a_run_and_a_refused_start_changes_nothing() {
    let mut run = Run::new("owner");
    let learner = ["--minutes", "5"];
    // Two starts at once: one runs, the other is refused.
    let a = run.spawn_train("first", &train_args(&[], &learner));
    let b = run.spawn_train("second", &train_args(&[], &learner));
    let mut loser = None;
    let dir = run.dir();
    wait_for(
        60.0,
        "one of two simultaneous starts refused",
        || dump(&dir),
        || {
            for k in [a, b] {
                if let Some(st) = run.children[k].try_wait().unwrap() {
                    loser = Some((k, st.code()));
                    return true;
                }
            }
            false
        },
    );
    let (lost, code) = loser.unwrap();
    let won = if lost == a { b } else { a };
    let lost_err = read(
        &run.runs
            .join(if lost == a { "first.err" } else { "second.err" }),
    );
    assert_eq!(code, Some(75), "{lost_err}\n{}", run.dump());
    assert!(lost_err.contains("is in use"), "{lost_err}");
    let supervisor = run.children[won].id();
    wait_for(
        60.0,
        "the actor joined",
        || run.dump(),
        || run.file("learner.log").contains("actor 0 joined"),
    );
    assert_eq!(run.pid_file("train.pid"), Some(supervisor));
    let learner_pid = run.next_learner(None);

    // A second start (resuming) while it runs: refused, pid files untouched.
    let (code, err) = run.run_script("train", "third", &train_args(&["--resume"], &learner));
    assert_eq!(code, 75, "{err}");
    assert!(
        err.contains(&format!("pid {supervisor}")),
        "names the holder: {err}"
    );
    assert_eq!(run.pid_file("train.pid"), Some(supervisor), "{err}");
    assert_eq!(run.pid_file("learner.pid"), Some(learner_pid), "{err}");
    assert_eq!(learners(&run.name), 1);

    // train.sh SIGKILLed: its learner and actor live on and keep the run; a resume
    // is refused with them named instead of starting a second learner.
    sigkill(supervisor);
    wait_exit(&mut run.children[won], 30);
    let (code, err) = run.run_script("train", "fourth", &train_args(&["--resume"], &learner));
    assert_eq!(code, 75, "{err}");
    assert!(
        err.contains(&format!("pid {learner_pid}")) && err.contains("outlived"),
        "{err}"
    );
    assert_eq!(learners(&run.name), 1, "{err}");

    // stop.sh finds the orphaned learner through the lock and stops the run.
    let (code, err) = run.run_script("stop", "stop", &[]);
    assert_eq!(code, 0, "{err}\n{}", run.dump());
    assert!(run_pids(&run.name).is_empty(), "{:?}", run_pids(&run.name));
    assert!(
        run.file("learner.log")
            .lines()
            .any(|l| l.starts_with("stopped:")),
        "a final checkpoint: {}",
        run.dump()
    );
}

#[test]
fn learner_crashes_far_apart_are_resumed_however_many() {
    let mut run = Run::new("window");
    let t = run.spawn_train(
        "train",
        &train_args(&["--failure-window-s", "2"], &["--minutes", "5"]),
    );
    let mut pid = run.next_learner(None);
    wait_for(
        60.0,
        "a checkpoint",
        || run.dump(),
        || has_checkpoint(&run.dir()),
    );
    // Seven crashes, more than the six the supervisor allows within its window, each
    // after the resumed learner has run a while (2 s apart at least).
    for kill in 1..=7 {
        sigkill(pid);
        pid = run.next_learner(Some(pid));
        wait_for(
            60.0,
            &format!("resume {kill}"),
            || run.dump(),
            || run.file("learner.log").matches("resuming").count() >= kill,
        );
        std::thread::sleep(Duration::from_millis(2100));
        assert!(
            run.children[t].try_wait().unwrap().is_none(),
            "train.sh gave up after {kill} crashes: {}",
            run.dump()
        );
    }
    let (code, err) = run.run_script("stop", "stop", &[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(wait_exit(&mut run.children[t], 60), 0, "{}", run.dump());
    let log = run.file("train.log");
    assert_eq!(log.matches("resuming it").count(), 7, "{log}");
    assert!(!log.contains("giving up"), "{log}");
    let after_stop = &log[log.find("stopping").unwrap()..];
    assert!(!after_stop.contains("; restarting it"), "{log}");
}

#[test]
fn learner_crashes_in_quick_succession_make_the_supervisor_give_up() {
    let mut run = Run::new("giveup");
    let t = run.spawn_train("train", &train_args(&[], &["--minutes", "5"]));
    let mut pid = run.next_learner(None);
    for kill in 1..=6 {
        sigkill(pid);
        if kill < 6 {
            pid = run.next_learner(Some(pid));
        }
    }
    assert_eq!(wait_exit(&mut run.children[t], 60), 1, "{}", run.dump());
    let log = run.file("train.log");
    assert!(log.contains("crashed 6 times within 600 s"), "{log}");
    assert!(run_pids(&run.name).is_empty(), "{:?}", run_pids(&run.name));
}

#[test]
fn an_error_the_learner_stops_on_is_shown_and_not_retried() {
    // A configuration refused at start, and memory a configuration cannot have.
    for (tag, set) in [
        ("badcfg", "dqn.lr=oops"),
        ("nomem", "dqn.replay_capacity=4000000000"),
    ] {
        let run = Run::new(tag);
        let (code, err) = run.run_script(
            "train",
            "train",
            &train_args(&[], &["--minutes", "5", "--set", set]),
        );
        let log = run.file("train.log");
        assert_ne!(code, 0, "{err}");
        assert!(log.contains("not restarting it"), "{log}");
        assert!(!log.contains("resuming it"), "retried: {log}");
        let field = set.split('=').next().unwrap();
        assert!(
            log.contains(field) || log.contains("memory"),
            "the learner's message in train.log: {log}"
        );
    }
    // An I/O error in the middle of training (a full disk, here a checkpoint directory
    // that became a file): the learner's message reaches train.log.
    let mut run = Run::new("ioerr");
    let t = run.spawn_train("train", &train_args(&[], &["--minutes", "5"]));
    wait_for(
        60.0,
        "a checkpoint",
        || run.dump(),
        || has_checkpoint(&run.dir()),
    );
    let ckpts = run.dir().join("checkpoints");
    std::fs::remove_dir_all(&ckpts).unwrap();
    std::fs::write(&ckpts, b"").unwrap();
    assert_eq!(wait_exit(&mut run.children[t], 60), 1, "{}", run.dump());
    let log = run.file("train.log");
    assert!(log.contains("not restarting it"), "{log}");
    assert!(
        log.lines()
            .any(|l| l.contains("| error:") && l.contains("checkpoints")),
        "the learner's error in train.log: {log}"
    );
    assert!(run.file("learner-stderr.log").contains("error:"));
    assert!(run_pids(&run.name).is_empty(), "{:?}", run_pids(&run.name));
}

#[test]
fn a_run_that_ends_restarts_no_actor() {
    let run = Run::new("ends");
    let (code, err) = run.run_script(
        "train",
        "train",
        &["--actors", "2", "--", "--minutes", "0.1"],
    );
    let log = run.file("train.log");
    assert_eq!(code, 0, "{err}\n{}", run.dump());
    assert!(!log.contains("; restarting it"), "{log}");
    assert!(
        run.file("learner.log").contains("budget spent"),
        "{}",
        run.dump()
    );
    assert!(run_pids(&run.name).is_empty(), "{:?}", run_pids(&run.name));
}

/// The fault-injection script at a small budget: three learner and three actor
/// SIGKILLs under train.sh, every check of scripts/chaos.sh passing.
#[test]
fn chaos_with_three_learner_and_three_actor_kills_passes_every_check() {
    let runs = scratch("scripts-chaos");
    let out = Command::new("bash")
        .arg(workspace().join("scripts/chaos.sh"))
        .args([
            "--kills-learner",
            "3",
            "--kills-actor",
            "3",
            "--seconds",
            "90",
            "--seed",
            "7",
            "--runs-dir",
        ])
        .arg(&runs)
        .env("AIRSEP_NO_BUILD", "1")
        .env("AIRSEP_BIN_DIR", bin_dir())
        .current_dir(workspace())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let all = format!("{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let figure = |name: &str| -> i64 {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(&format!("{name}: ")))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("no `{name}` line: {all}"))
    };
    assert_eq!(figure("kills_learner"), 3, "{all}");
    assert_eq!(figure("kills_actor"), 3, "{all}");
    assert_eq!(figure("resumed_valid"), 3, "{all}");
    assert_eq!(figure("actor_restarts"), 3, "{all}");
    assert_eq!(figure("learners_at_once_max"), 1, "{all}");
    assert_eq!(figure("torn_rows"), 0, "{all}");
    assert_eq!(figure("shm_left"), 0, "{all}");
    assert_eq!(figure("final_checkpoint_valid"), 1, "{all}");
    assert!(
        figure("env_steps_counted") <= figure("env_steps_flyable_max"),
        "{all}"
    );
    assert_eq!(figure("ckpt_tmp_left"), 0, "{all}");
    assert!(stdout.contains("result: PASS"), "{all}");
    assert_eq!(out.status.code(), Some(0), "{all}");
}

/// The CPUs `status` (a /proc/PID/status text) allows, from its `Cpus_allowed_list`
/// (`0-3,6` style).
fn allowed_cpus(status: &str) -> Vec<u32> {
    let list = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or("")
        .trim();
    let mut cpus = Vec::new();
    for part in list.split(',').filter(|p| !p.is_empty()) {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        cpus.extend(a.parse::<u32>().unwrap()..=b.parse::<u32>().unwrap());
    }
    cpus
}

/// The CPUs the live process `pid` may run on.
fn cpus_of(pid: u32) -> Vec<u32> {
    allowed_cpus(&read(Path::new(&format!("/proc/{pid}/status"))))
}

/// The actor process of run `name`, once it is up.
fn actor_pid(run: &Run) -> u32 {
    let mut pid = None;
    wait_for(
        60.0,
        "the actor",
        || run.dump(),
        || {
            let out = Command::new("pgrep")
                .args(["-f", &format!("airsep-actor --run {} ", run.name)])
                .output()
                .expect("pgrep");
            pid = String::from_utf8_lossy(&out.stdout)
                .lines()
                .find_map(|l| l.trim().parse().ok());
            pid.is_some()
        },
    );
    pid.unwrap()
}

#[test]
fn allowed_cpus_reads_ranges_and_lists() {
    let status = "Name:\tx\nCpus_allowed:\tff\nCpus_allowed_list:\t0-2,5,7-8\n";
    assert_eq!(allowed_cpus(status), vec![0, 1, 2, 5, 7, 8]);
    assert_eq!(allowed_cpus("Cpus_allowed_list:\t3\n"), vec![3]);
}

#[test]
fn pin_puts_the_learner_and_the_actor_on_distinct_cpus() {
    let mine = allowed_cpus(&read(Path::new("/proc/self/status")));
    let mut run = Run::new("pin");
    run.spawn_train("train", &train_args(&["--pin"], &["--minutes", "0.2"]));
    let learner = run.next_learner(None);
    let actor = actor_pid(&run);
    let (l, a) = (cpus_of(learner), cpus_of(actor));
    let log = run.file("train.log");
    if mine.len() >= 2 {
        assert_eq!(l, vec![mine[0]], "learner on {l:?}, {log}");
        assert_eq!(a, vec![mine[1]], "actor on {a:?}, {log}");
        assert!(log.contains("pinned: the learner (1 thread(s))"), "{log}");
    } else {
        assert_eq!((l, a), (mine.clone(), mine), "{log}");
        assert!(log.contains("not pinning"), "{log}");
    }
}

#[test]
fn pin_leaves_placement_alone_when_the_learner_threads_take_every_cpu() {
    let mine = allowed_cpus(&read(Path::new("/proc/self/status")));
    let threads = format!("train.learner_threads={}", mine.len());
    let mut run = Run::new("nopin");
    run.spawn_train(
        "train",
        &train_args(&["--pin"], &["--minutes", "0.2", "--set", &threads]),
    );
    let learner = run.next_learner(None);
    let actor = actor_pid(&run);
    let log = run.file("train.log");
    assert_eq!(cpus_of(learner), mine, "{log}");
    assert_eq!(cpus_of(actor), mine, "{log}");
    assert!(
        log.contains(&format!(
            "not pinning: the learner's {} thread(s) leave none",
            mine.len()
        )),
        "{log}"
    );
}
