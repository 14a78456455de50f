//! Shared-memory throughput: `ipc_transitions_per_s` from one actor (a thread with its
//! own iceoryx2 node) to the learner through the real `airsep/RUN/transitions`
//! service, for slices of 256, 512 and 1024 records (the headline figure uses the
//! default slice length). The learner copies every record into a replay-sized ring, as
//! the real learner does. Prints `name: value unit` lines;
//! medians (and the best) of repeated runs. Not a test: nothing is asserted.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use airsep::ipc::{
    ActorEndpoint, IpcLimits, LearnerEndpoint, MAX_OBS_DIM, RunName, TransitionRecord,
};

const RING: usize = 10_000;
const RUN_TIME: Duration = Duration::from_millis(1000);
const REPEATS: usize = 5;

struct Outcome {
    per_s: f64,
    dropped: u64,
    sent: u64,
}

fn record(i: usize) -> TransitionRecord {
    let mut r = TransitionRecord {
        reward: -(i as f32) * 1e-3,
        action: (i % 10) as u8,
        done: u8::from(i.is_multiple_of(350)),
        ..TransitionRecord::default()
    };
    for k in 0..MAX_OBS_DIM {
        r.obs[k] = (i + k) as f32;
        r.next_obs[k] = (i + k + 1) as f32;
    }
    r
}

fn run_once(run: &RunName, slice: usize) -> Outcome {
    let limits = IpcLimits {
        max_actors: 2,
        max_slice_len: slice,
        ..IpcLimits::default()
    };
    let mut learner = LearnerEndpoint::create(run, limits).expect("learner endpoint");
    let stop = Arc::new(AtomicBool::new(false));
    let actor_stop = Arc::clone(&stop);
    let actor_run = run.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    // The actor's ports are not Send: the thread creates its own endpoint.
    let actor = thread::spawn(move || {
        let mut actor = ActorEndpoint::connect(&actor_run, 0, limits).expect("actor endpoint");
        let batch: Vec<TransitionRecord> = (0..slice).map(record).collect();
        ready_tx.send(()).expect("ready");
        let mut version = 0;
        while !actor_stop.load(Ordering::Relaxed) {
            actor
                .send_transitions(version, &batch)
                .expect("send transitions");
            version += 1;
        }
        actor.stats()
    });
    ready_rx.recv().expect("actor ready");

    let mut ring = vec![TransitionRecord::default(); RING];
    let mut pos = 0;
    let mut received = 0u64;
    let start = Instant::now();
    while start.elapsed() < RUN_TIME {
        let n = learner
            .recv_transitions(64, |_, recs| {
                for r in recs {
                    ring[pos] = *r;
                    pos = (pos + 1) % RING;
                }
            })
            .expect("receive transitions");
        received += n as u64;
        if n == 0 {
            thread::yield_now();
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    // Keep reading until the actor has stopped, so its last sends do not time out
    // against a queue nobody empties and show up as drops.
    while !actor.is_finished() {
        learner
            .recv_transitions(64, |_, _| ())
            .expect("receive transitions");
    }
    let stats = actor.join().expect("actor thread");
    std::hint::black_box(&ring);
    Outcome {
        per_s: received as f64 / elapsed,
        dropped: stats.dropped_transitions,
        sent: stats.sent_transitions + stats.dropped_transitions,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let run = RunName::new(&format!("bench_ipc_{}", std::process::id())).expect("run name");
    let mut headline = None;
    for slice in [256, 512, 1024] {
        let outcomes: Vec<Outcome> = (0..REPEATS).map(|_| run_once(&run, slice)).collect();
        let rates: Vec<f64> = outcomes.iter().map(|o| o.per_s).collect();
        let best = rates.iter().copied().fold(0.0, f64::max);
        let rate = median(rates);
        let dropped: u64 = outcomes.iter().map(|o| o.dropped).sum();
        let sent: u64 = outcomes.iter().map(|o| o.sent).sum();
        println!("ipc_transitions_per_s_slice{slice}: {rate:.0} transitions/s");
        // On a shared 2-core machine other processes preempt one of the two threads;
        // the best run shows what the channel itself sustains.
        println!("ipc_transitions_per_s_slice{slice}_best: {best:.0} transitions/s");
        println!(
            "ipc_dropped_pct_slice{slice}: {:.3} %",
            100.0 * dropped as f64 / sent.max(1) as f64
        );
        if slice == IpcLimits::default().max_slice_len {
            headline = Some(rate);
        }
    }
    if let Some(rate) = headline {
        println!("ipc_transitions_per_s: {rate:.0} transitions/s");
    }
    let bytes = std::mem::size_of::<TransitionRecord>();
    println!("ipc_transition_record_size: {bytes} bytes");
    // 11,274 parameters: the default 35-64-64-64-10 network.
    let bill = IpcLimits::default().memory_bill(11_274);
    println!(
        "ipc_shm_per_actor_default: {:.1} MB",
        (bill.transitions_per_actor + bill.episodes_per_actor) as f64 / (1024.0 * 1024.0)
    );
}
