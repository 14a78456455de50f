//! End-to-end tests of the ipc module over real shared memory. Every test uses its own
//! run name (test name + pid) so parallel tests and parallel `cargo test` invocations
//! never share a service.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use super::*;

const LAYERS: [u32; 5] = [35, 64, 64, 64, 10];
const CHILD_ENV: &str = "AIRSEP_IPC_TEST_CHILD";

fn run(test: &str) -> RunName {
    RunName::new(&format!("t{}_{test}", std::process::id())).expect("valid test run name")
}

fn small_limits() -> IpcLimits {
    IpcLimits {
        max_actors: 4,
        transition_buffer: 4,
        max_slice_len: 64,
        episode_buffer: 8,
        send_timeout: Duration::from_millis(2),
    }
}

fn learner_hello() -> Hello {
    Hello::new(0, "thesis35", 35, 10, &LAYERS).expect("valid hello")
}

fn record(i: usize) -> TransitionRecord {
    let obs: Vec<f32> = (0..35).map(|k| (i * 100 + k) as f32).collect();
    TransitionRecord::new(
        &obs,
        (i % 10) as u8,
        -(i as f32),
        &obs,
        i.is_multiple_of(7),
        i as u32,
    )
}

/// Polls `f` until it returns Some or `limit` passes.
fn wait_for<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if start.elapsed() > limit {
            return None;
        }
        thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn transitions_arrive_with_their_headers() {
    let run = run("flow");
    let limits = small_limits();
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut actor = ActorEndpoint::connect(&run, 3, limits).expect("actor");

    let first: Vec<_> = (0..10).map(record).collect();
    assert_eq!(actor.send_transitions(7, &first).expect("send"), 10);
    // 100 records with max_slice_len 64: split into 64 + 36.
    assert_eq!(
        actor
            .send_transitions_with(8, 100, |i| record(1000 + i))
            .expect("send"),
        100
    );

    let incarnation = actor.incarnation();
    let mut got = Vec::new();
    let mut n = 0;
    // One pass takes at most the borrow limit (2 slices) from one actor.
    loop {
        let k = learner
            .recv_transitions(16, |h, recs| got.push((*h, recs.to_vec())))
            .expect("recv");
        if k == 0 {
            break;
        }
        n += k;
    }
    assert_eq!(n, 110);
    let headers: Vec<_> = got.iter().map(|(h, _)| *h).collect();
    assert_eq!(
        headers,
        [
            TransitionHeader {
                actor_id: 3,
                count: 10,
                policy_version: 7,
                sequence: 0,
                incarnation,
            },
            TransitionHeader {
                actor_id: 3,
                count: 64,
                policy_version: 8,
                sequence: 1,
                incarnation,
            },
            TransitionHeader {
                actor_id: 3,
                count: 36,
                policy_version: 8,
                sequence: 2,
                incarnation,
            },
        ]
    );
    assert_eq!(got[0].1, first);
    assert_eq!(got[1].1[5], record(1005));
    assert_eq!(got[2].1[35], record(1099));
    assert_eq!(
        learner.stats(),
        LearnerStats {
            batches: 3,
            transitions: 110,
            missed_batches: 0,
            episodes: 0
        }
    );
    assert_eq!(actor.stats().sent_transitions, 110);
    assert_eq!(actor.dropped_transitions(), 0);
}

#[test]
fn episodes_arrive_intact() {
    let run = run("episodes");
    let mut learner = LearnerEndpoint::create(&run, small_limits()).expect("learner");
    let mut actor = ActorEndpoint::connect(&run, 1, small_limits()).expect("actor");
    // Every metric crosses as it is, the step and action counts too.
    let report = EpisodeReport {
        actor_id: 1,
        episode: 42,
        env_steps: 12_345,
        policy_version: 9,
        incarnation: actor.incarnation(),
        epsilon: 0.25,
        metrics: crate::metrics::EpisodeMetrics {
            reward: -3.5,
            simultaneous_conflicts: 4,
            aircraft_conflicts: 2,
            min_separation_nm: 4.2,
            turns: 17,
            distance_left_nm: 1.5,
            extra_distance_nm: 8.25,
            arrived: 8,
            exited: 1,
            unfinished: 1,
            steps: 150,
            action_counts: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10],
            ..Default::default()
        },
    };
    assert!(actor.send_episode(&report).expect("send"));
    let mut got = Vec::new();
    assert_eq!(learner.recv_episodes(|r| got.push(*r)).expect("recv"), 1);
    assert_eq!(got, [report]);
}

#[test]
fn late_joiner_gets_the_newest_weights_at_once() {
    let run = run("weights");
    let limits = small_limits();
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    for v in 1..=3u64 {
        let w: Vec<f32> = (0..1000).map(|i| (v * 10_000 + i) as f32).collect();
        learner.publish_weights(v, &w).expect("publish");
    }

    let mut actor = ActorEndpoint::connect(&run, 0, limits).expect("actor");
    let mut buf = Vec::new();
    // History reaches a new subscriber only through the publisher's update_connections.
    learner.heartbeat().expect("heartbeat");
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), Some(3));
    assert_eq!(buf.len(), 1000);
    assert_eq!(buf[0], 30_000.0);
    assert_eq!(buf[999], 30_999.0);
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), None);

    // Only the newest of several updates is kept.
    learner.publish_weights(4, &[4.0; 1000]).expect("publish");
    learner.publish_weights(5, &[5.0; 1000]).expect("publish");
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), Some(5));
    assert_eq!(buf, vec![5.0; 1000]);
    // A larger network grows the segment (PowerOfTwo) instead of failing.
    learner
        .publish_weights(6, &[6.0; 3000])
        .expect("publish larger");
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), Some(6));
    assert_eq!(buf.len(), 3000);
    assert_eq!(actor.weights_version(), Some(6));
}

#[test]
fn weights_of_a_replacement_learner_are_taken_even_with_lower_versions() {
    let run = run("relearner");
    let limits = small_limits();
    let mut first = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut actor = ActorEndpoint::connect(&run, 0, limits).expect("actor");
    first.publish_weights(50, &[1.0; 8]).expect("publish");
    let mut buf = Vec::new();
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), Some(50));
    drop(first);

    let mut second = LearnerEndpoint::create(&run, limits).expect("replacement learner");
    second.publish_weights(1, &[2.0; 8]).expect("publish");
    assert_eq!(actor.latest_weights(&mut buf).expect("weights"), Some(1));
    assert_eq!(buf, vec![2.0; 8]);
}

/// Runs a learner on its own thread (ports are not Send) that answers hellos and
/// heartbeats until told to stop; returns the outcomes it saw.
fn spawn_learner(
    run: RunName,
    limits: IpcLimits,
    weights: Option<(u64, Vec<f32>)>,
) -> (
    mpsc::Sender<()>,
    mpsc::Receiver<()>,
    thread::JoinHandle<Vec<HelloOutcome>>,
) {
    let (stop_tx, stop_rx) = mpsc::channel();
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = thread::spawn(move || {
        let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
        if let Some((v, w)) = weights {
            learner.publish_weights(v, &w).expect("publish");
        }
        ready_tx.send(()).expect("ready");
        let own = learner_hello();
        let mut outcomes = Vec::new();
        let start = Instant::now();
        while stop_rx.try_recv().is_err() && start.elapsed() < Duration::from_secs(30) {
            outcomes.extend(learner.answer_hellos(&own).expect("answer"));
            thread::sleep(Duration::from_millis(1));
        }
        outcomes
    });
    (stop_tx, ready_rx, handle)
}

#[test]
fn handshake_accepts_a_match_and_refuses_a_mismatch_with_the_reason() {
    let run = run("hello");
    let limits = small_limits();
    let (stop, ready, learner) = spawn_learner(run.clone(), limits, Some((11, vec![1.5; 200])));
    ready.recv().expect("learner up");

    let mut good = ActorEndpoint::connect(&run, 1, limits).expect("actor");
    let answer = good
        .handshake(&learner_hello(), Duration::from_secs(10))
        .expect("accepted");
    assert!(answer.is_accepted());
    assert_eq!(answer.weights_version, 11);
    assert_eq!(answer.learner.layers(), &LAYERS);
    // The learner delivered history before answering: the weights are already here.
    let mut buf = Vec::new();
    assert_eq!(good.latest_weights(&mut buf).expect("weights"), Some(11));
    assert_eq!(buf, vec![1.5; 200]);

    let mut bad = ActorEndpoint::connect(&run, 2, limits).expect("actor");
    let wrong = Hello::new(2, "thesis35", 40, 10, &[40, 64, 64, 64, 10]).expect("hello");
    let err = bad
        .handshake(&wrong, Duration::from_secs(10))
        .expect_err("refused");
    let msg = err.to_string();
    assert!(
        matches!(&err, IpcError::Refused { actor_id: 2, .. }),
        "{msg}"
    );
    assert!(msg.contains("airsep/"), "{msg}");
    assert!(msg.contains("obs_dim expected 35, found 40"), "{msg}");
    assert!(
        msg.contains("layers expected [35, 64, 64, 64, 10]"),
        "{msg}"
    );

    stop.send(()).expect("stop");
    let outcomes = learner.join().expect("learner thread");
    let verdicts: Vec<_> = outcomes
        .iter()
        .map(|o| (o.hello.actor_id, o.accepted))
        .collect();
    assert_eq!(verdicts, [(1, true), (2, false)]);
}

#[test]
fn handshake_without_learner_times_out() {
    let run = run("nolearner");
    let mut actor = ActorEndpoint::connect(&run, 0, small_limits()).expect("actor");
    let start = Instant::now();
    let err = actor
        .handshake(&learner_hello(), Duration::from_millis(150))
        .expect_err("no learner");
    assert!(matches!(err, IpcError::Timeout { .. }), "{err}");
    assert!(start.elapsed() < Duration::from_secs(2));
}

#[test]
fn runs_never_see_each_other() {
    let a = run("iso_a");
    let b = run("iso_b");
    let limits = small_limits();
    let mut learner_a = LearnerEndpoint::create(&a, limits).expect("learner a");
    let mut learner_b = LearnerEndpoint::create(&b, limits).expect("learner b");
    let mut actor_a = ActorEndpoint::connect(&a, 0, limits).expect("actor a");
    let mut actor_b = ActorEndpoint::connect(&b, 0, limits).expect("actor b");

    learner_a.publish_weights(1, &[1.0; 10]).expect("weights a");
    learner_a.send_stop().expect("stop a");
    actor_a
        .send_transitions(1, &[record(1); 5])
        .expect("send a");
    actor_a
        .send_episode(&EpisodeReport::default())
        .expect("episode a");

    let mut buf = Vec::new();
    assert_eq!(
        learner_b.recv_transitions(100, |_, _| ()).expect("recv b"),
        0
    );
    assert_eq!(learner_b.recv_episodes(|_| ()).expect("recv b"), 0);
    assert_eq!(actor_b.latest_weights(&mut buf).expect("weights b"), None);
    assert!(!actor_b.stop_requested().expect("stop b"));

    assert_eq!(
        learner_a.recv_transitions(100, |_, _| ()).expect("recv a"),
        5
    );
    assert_eq!(learner_a.recv_episodes(|_| ()).expect("recv a"), 1);
    assert_eq!(
        actor_a.latest_weights(&mut buf).expect("weights a"),
        Some(1)
    );
    assert!(actor_a.stop_requested().expect("stop a"));
}

#[test]
fn full_queue_drops_and_counts_without_hanging() {
    let run = run("drops");
    let limits = IpcLimits {
        transition_buffer: 2,
        send_timeout: Duration::from_millis(3),
        ..small_limits()
    };
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut actor = ActorEndpoint::connect(&run, 5, limits).expect("actor");
    let batch: Vec<_> = (0..20).map(record).collect();

    // The learner does not read: two slices fit its queue, the other eight wait for
    // the timeout and are dropped.
    let start = Instant::now();
    let delivered: usize = (0..10)
        .map(|_| actor.send_transitions(1, &batch).expect("send"))
        .sum();
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
    assert_eq!(delivered, 40);
    let stats = actor.stats();
    assert_eq!((stats.sent_batches, stats.dropped_batches), (2, 8));
    assert_eq!(stats.dropped_transitions, 160);

    assert_eq!(learner.recv_transitions(100, |_, _| ()).expect("recv"), 40);
    // After the learner catches up the next slice arrives, and the gap in sequence
    // numbers tells the learner how many slices it missed.
    assert_eq!(actor.send_transitions(1, &batch).expect("send"), 20);
    assert_eq!(learner.recv_transitions(100, |_, _| ()).expect("recv"), 20);
    assert_eq!(learner.stats().missed_batches, 8);
    assert_eq!(learner.stats().batches, 3);
}

#[test]
fn sends_without_a_learner_are_counted_as_dropped() {
    let run = run("nolearner_drop");
    let mut actor = ActorEndpoint::connect(&run, 0, small_limits()).expect("actor");
    assert_eq!(actor.send_transitions(0, &[record(0); 3]).expect("send"), 0);
    assert!(!actor.send_episode(&EpisodeReport::default()).expect("send"));
    let stats = actor.stats();
    assert_eq!((stats.dropped_transitions, stats.dropped_episodes), (3, 1));
    assert!(!actor.learner_alive().expect("alive"));
    assert_eq!(actor.learner_heartbeat_age().expect("age"), None);
}

#[test]
fn stop_is_latched_and_reaches_late_joiners() {
    let run = run("stop");
    let limits = small_limits();
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut early = ActorEndpoint::connect(&run, 0, limits).expect("actor");
    learner.heartbeat().expect("heartbeat");
    assert!(!early.stop_requested().expect("stop"));
    let age = early
        .learner_heartbeat_age()
        .expect("age")
        .expect("heartbeat seen");
    assert!(age < Duration::from_secs(5));
    assert!(early.learner_alive().expect("alive"));

    learner.send_stop().expect("stop");
    assert!(early.stop_requested().expect("stop"));
    learner.heartbeat().expect("heartbeat");
    assert!(early.stop_requested().expect("stays stopped"));

    let mut late = ActorEndpoint::connect(&run, 1, limits).expect("actor");
    learner.heartbeat().expect("heartbeat");
    assert!(late.stop_requested().expect("late sees stop"));

    drop(learner);
    assert!(!late.learner_alive().expect("alive"));
}

#[test]
fn a_second_learner_for_the_same_run_is_refused() {
    let run = run("twolearners");
    let _first = LearnerEndpoint::create(&run, small_limits()).expect("learner");
    let err = LearnerEndpoint::create(&run, small_limits())
        .err()
        .expect("second learner refused");
    assert!(
        matches!(err, IpcError::LearnerAlreadyRunning { .. }),
        "{err}"
    );
    assert!(err.to_string().contains(run.as_str()), "{err}");
}

#[test]
fn an_actor_with_larger_limits_than_the_learner_is_refused_with_the_service_name() {
    let run = run("limits");
    let _learner = LearnerEndpoint::create(&run, small_limits()).expect("learner");
    let bigger = IpcLimits {
        max_actors: 8,
        ..small_limits()
    };
    let err = ActorEndpoint::connect(&run, 0, bigger)
        .err()
        .expect("incompatible");
    let msg = err.to_string();
    assert!(msg.contains(&format!("airsep/{run}/transitions")), "{msg}");
}

/// Starts this test binary again as a helper process that opens the given role in
/// `run` and then waits to be killed; returns once the helper's ports exist.
fn spawn_child(run: &RunName, role: &str) -> Child {
    let exe = std::env::current_exe().expect("test binary path");
    let mut child = Command::new(exe)
        .args(["ipc::tests::child_process", "--exact", "--nocapture"])
        .env(CHILD_ENV, format!("{role}:{run}"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn helper");
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            match line {
                Ok(l) if l.trim() == "IPC_CHILD_READY" => {
                    let _ = tx.send(());
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    });
    if rx.recv_timeout(Duration::from_secs(60)).is_err() {
        let _ = child.kill();
        panic!("helper process did not get ready");
    }
    child
}

/// Helper body run by [`spawn_child`]; without the environment variable it does
/// nothing, so it passes as an ordinary test.
#[test]
fn child_process() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let (role, run) = spec.split_once(':').expect("role:run");
    let run = RunName::new(run).expect("run");
    let limits = IpcLimits {
        max_actors: 1,
        ..small_limits()
    };
    let mut _learner = None;
    let mut actor = None;
    match role {
        "actor" => {
            let mut a = ActorEndpoint::connect(&run, 9, limits).expect("child actor");
            // An unread slice keeps a sample of the child's segment in use.
            a.send_transitions(0, &[record(0)]).expect("child send");
            actor = Some(a);
        }
        "learner" => _learner = Some(LearnerEndpoint::create(&run, limits).expect("child learner")),
        other => panic!("unknown role {other}"),
    }
    println!("IPC_CHILD_READY");
    // Waits to be killed; the bound keeps an orphan from living forever.
    thread::sleep(Duration::from_secs(120));
    drop(actor);
}

#[test]
fn dead_actor_is_noticed_and_its_resources_are_reclaimed() {
    let run = run("sigkill");
    // max_actors 1: the dead actor's publisher occupies the only slot until reclaimed.
    let limits = IpcLimits {
        max_actors: 1,
        ..small_limits()
    };
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut child = spawn_child(&run, "actor");
    let pid = child.id() as i32;

    let actors = learner.actors().expect("list");
    assert!(
        actors
            .iter()
            .any(|n| n.pid == Some(pid) && n.alive && n.role() == Some(NodeRole::Actor(9))),
        "{actors:?}"
    );
    assert_eq!(learner.recv_transitions(10, |_, _| ()).expect("recv"), 1);

    child.kill().expect("SIGKILL");
    child.wait().expect("reap child process");

    // The kernel released the child's lock, so the node reads dead at once (unless a
    // node created elsewhere in this test binary reclaimed it already).
    let after_kill = learner.actors().expect("list");
    assert!(
        after_kill.iter().all(|n| n.pid != Some(pid) || !n.alive),
        "{after_kill:?}"
    );
    let reaped = learner.reap_dead_actors().expect("reap");
    assert!(reaped.iter().all(|&id| id == 9), "{reaped:?}");
    assert!(
        list_run_nodes(&run)
            .expect("list")
            .iter()
            .all(|n| n.pid != Some(pid)),
        "dead node still listed"
    );
    // The reclaimed slot is free for a replacement actor.
    let mut replacement = ActorEndpoint::connect(&run, 9, limits).expect("replacement actor");
    assert_eq!(
        replacement.send_transitions(0, &[record(1)]).expect("send"),
        1
    );
    assert_eq!(learner.recv_transitions(10, |_, _| ()).expect("recv"), 1);
}

#[test]
fn killed_learner_reads_as_not_alive_and_cleanup_reports_it() {
    let run = run("sigkill_learner");
    let limits = IpcLimits {
        max_actors: 1,
        ..small_limits()
    };
    let mut child = spawn_child(&run, "learner");
    let pid = child.id() as i32;
    let actor = ActorEndpoint::connect(&run, 0, limits).expect("actor");
    assert!(actor.learner_alive().expect("alive"));

    child.kill().expect("SIGKILL");
    child.wait().expect("reap child process");
    let dead = wait_for(Duration::from_secs(5), || {
        (!actor.learner_alive().expect("alive")).then_some(())
    });
    assert!(dead.is_some(), "learner still reads alive after SIGKILL");

    let report = cleanup_dead_nodes_in_run(&run).expect("cleanup");
    assert!(report.failed.is_empty(), "{report:?}");
    assert!(
        report
            .removed
            .iter()
            .all(|n| n.role() == Some(NodeRole::Learner)),
        "{report:?}"
    );
    assert!(
        list_run_nodes(&run)
            .expect("list")
            .iter()
            .all(|n| n.pid != Some(pid))
    );
    // A new learner can take the run over.
    let _learner = LearnerEndpoint::create(&run, limits).expect("new learner");
}

#[test]
fn a_read_pass_takes_turns_between_actors() {
    let run = run("fair");
    let limits = small_limits();
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut a = ActorEndpoint::connect(&run, 1, limits).expect("actor 1");
    let mut b = ActorEndpoint::connect(&run, 2, limits).expect("actor 2");
    // Actor 1 fills its queue first; without turns it would be served alone.
    for k in 0..4 {
        assert_eq!(a.send_transitions(1, &[record(k)]).expect("send a"), 1);
    }
    for k in 0..4 {
        assert_eq!(
            b.send_transitions(1, &[record(100 + k)]).expect("send b"),
            1
        );
    }
    let mut from = Vec::new();
    learner
        .recv_transitions(4, |h, _| from.push(h.actor_id))
        .expect("recv");
    from.sort();
    assert_eq!(from, [1, 1, 2, 2], "one pass serves both actors");
}

#[test]
fn batches_filled_in_place_arrive_whole_and_partial_ones_are_counted() {
    let run = run("batch");
    let limits = small_limits();
    let mut learner = LearnerEndpoint::create(&run, limits).expect("learner");
    let mut actor = ActorEndpoint::connect(&run, 5, limits).expect("actor");
    let mut batch = actor.begin_batch().expect("loan");
    assert!(batch.is_empty());
    let mut k = 0;
    while batch.push(record(k)) {
        k += 1;
    }
    assert_eq!(k, limits.max_slice_len, "a batch holds one slice");
    assert!(batch.is_full());
    assert_eq!(
        actor.send_batch(3, batch).expect("send"),
        limits.max_slice_len
    );
    let mut got = Vec::new();
    learner
        .recv_transitions(4, |h, recs| {
            assert_eq!((h.actor_id, h.policy_version), (5, 3));
            got.extend_from_slice(recs);
        })
        .expect("recv");
    assert_eq!(got.len(), limits.max_slice_len);
    for (i, r) in got.iter().enumerate() {
        assert_eq!(*r, record(i), "record {i} intact and in order");
    }
    // A batch that is not full holds uninitialised slots: it is never sent.
    let mut part = actor.begin_batch().expect("loan");
    assert!(part.push(record(0)));
    assert_eq!(actor.send_batch(4, part).expect("send"), 0);
    assert_eq!(actor.dropped_transitions(), 1);
    assert_eq!(learner.recv_transitions(4, |_, _| ()).expect("recv"), 0);
}
