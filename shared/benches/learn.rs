//! Throughput of the DQN learner core on one thread: learn steps per second
//! at batch 64 with the thesis network (35-64-64-64-10), batched greedy
//! action selection, heap allocations per learn step, and replay memory per
//! transition. Prints `name: value unit` lines.
//!
//! Run with `cargo bench -p airsep --bench learn`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use airsep::dqn::{Agent, Batch, DqnConfig, Prioritization, ReplayBuffer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Counts heap allocations so the bench can show the learn loop's own code allocates nothing.
struct CountingAlloc;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

const OBS_DIM: usize = 35;
const N_ACTIONS: usize = 10;
const BATCH: usize = 64;
const MEASURE: Duration = Duration::from_secs(3);
const WINDOW: Duration = Duration::from_millis(100);

fn filled_replay(rng: &mut ChaCha8Rng, capacity: usize) -> ReplayBuffer {
    let mut replay = ReplayBuffer::new(OBS_DIM, capacity).expect("replay");
    let mut o = [0.0f32; OBS_DIM];
    let mut o2 = [0.0f32; OBS_DIM];
    for _ in 0..capacity {
        o.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        o2.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        let a = rng.random_range(0..N_ACTIONS) as u8;
        replay
            .push(
                &o,
                a,
                rng.random_range(-1.0..1.0),
                &o2,
                rng.random_bool(0.05),
            )
            .expect("push");
    }
    replay
}

/// Rates measured over short windows; the best window is the figure least
/// disturbed by other processes on a shared machine.
struct Rate {
    best: f64,
    median: f64,
    /// Calls per second of this thread's own CPU time, which other processes
    /// competing for the cores do not dilute (Linux only; 0 elsewhere).
    per_cpu_s: f64,
    allocs_per_call: f64,
}

/// Nanoseconds this thread has run on a CPU, from the Linux scheduler statistics.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Runs `step` repeatedly in windows of about `WINDOW` for about `MEASURE`
/// after a warm-up.
fn measure(mut step: impl FnMut()) -> Rate {
    for _ in 0..500 {
        step();
    }
    let allocs0 = ALLOCATIONS.load(Ordering::Relaxed);
    let cpu0 = thread_cpu_ns();
    let start = Instant::now();
    let (mut calls, mut rates) = (0u64, Vec::new());
    while start.elapsed() < MEASURE {
        let w = Instant::now();
        let mut n = 0u64;
        while w.elapsed() < WINDOW {
            for _ in 0..20 {
                step();
            }
            n += 20;
        }
        rates.push(n as f64 / w.elapsed().as_secs_f64());
        calls += n;
    }
    let allocs = ALLOCATIONS.load(Ordering::Relaxed) - allocs0;
    let per_cpu_s = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => calls as f64 / ((b - a) as f64 * 1e-9),
        _ => 0.0,
    };
    rates.sort_by(f64::total_cmp);
    Rate {
        best: rates[rates.len() - 1],
        median: rates[rates.len() / 2],
        per_cpu_s,
        allocs_per_call: allocs as f64 / calls as f64,
    }
}

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let thesis = DqnConfig::thesis();
    let replay = filled_replay(&mut rng, thesis.replay_capacity);
    let mut batch = Batch::default();
    replay.sample(&mut rng, BATCH, &mut batch).expect("sample");

    for (name, double_dqn, dueling) in [
        ("learn_steps_per_s", false, false),
        ("learn_steps_per_s_double_dqn", true, false),
        ("learn_steps_per_s_dueling", false, true),
    ] {
        let config = DqnConfig {
            double_dqn,
            dueling,
            ..thesis.clone()
        };
        let mut agent = Agent::new(config, OBS_DIM, N_ACTIONS, &mut rng).expect("agent");
        let r = measure(|| {
            black_box(agent.learn(black_box(&batch)).expect("learn"));
        });
        println!("{name}: {:.0} steps/s", r.best);
        println!("{name}_median: {:.0} steps/s", r.median);
        println!("{name}_per_cpu_second: {:.0} steps/s", r.per_cpu_s);
        println!(
            "{name}_allocations_per_step: {:.2} allocs",
            r.allocs_per_call
        );
    }

    let mut agent = Agent::new(thesis.clone(), OBS_DIM, N_ACTIONS, &mut rng).expect("agent");
    let mut sample_rng = ChaCha8Rng::seed_from_u64(1);
    let r = measure(|| {
        replay
            .sample(&mut sample_rng, BATCH, &mut batch)
            .expect("sample");
        black_box(agent.learn(&batch).expect("learn"));
    });
    println!("sample_and_learn_steps_per_s: {:.0} steps/s", r.best);

    // Prioritised replay: stratified sum-tree draws, importance weights, and the
    // priority refresh after every learn step.
    let mut per = ReplayBuffer::prioritized(
        OBS_DIM,
        thesis.replay_capacity,
        Prioritization {
            alpha: 0.6,
            beta: 0.4,
            eps: 1e-3,
        },
    )
    .expect("replay");
    for i in 0..replay.len() {
        let t = replay.get(i).expect("stored");
        per.push_transition(&t, Some(rng.random_range(0.0..2.0)))
            .expect("push");
    }
    let r = measure(|| {
        per.sample(&mut sample_rng, BATCH, &mut batch)
            .expect("sample");
        black_box(agent.learn(&batch).expect("learn"));
        per.update_priorities(batch.slots(), agent.last_td_errors())
            .expect("priorities");
    });
    println!(
        "prioritized_sample_learn_update_steps_per_s: {:.0} steps/s",
        r.best
    );
    println!(
        "prioritized_sample_learn_update_steps_per_s_median: {:.0} steps/s",
        r.median
    );

    let flights = 10;
    let obs: Vec<f32> = (0..OBS_DIM * flights)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut actions = vec![0u8; flights];
    let r = measure(|| {
        agent
            .greedy_actions(black_box(&obs), flights, &mut actions)
            .expect("greedy");
    });
    println!("greedy_actions_10_flights_per_s: {:.0} calls/s", r.best);

    println!(
        "replay_bytes_per_transition: {} bytes",
        replay.bytes_per_transition()
    );
    println!("network_params: {} floats", agent.online().num_params());
}
