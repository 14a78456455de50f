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
use airsep::nn::{Kernel, use_kernel};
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
fn measure(step: impl FnMut()) -> Rate {
    measure_for(MEASURE, step)
}

/// [`measure`] for about `total`.
fn measure_for(total: Duration, mut step: impl FnMut()) -> Rate {
    for _ in 0..100 {
        step();
    }
    let allocs0 = ALLOCATIONS.load(Ordering::Relaxed);
    let cpu0 = thread_cpu_ns();
    let start = Instant::now();
    let (mut calls, mut rates) = (0u64, Vec::new());
    while start.elapsed() < total {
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
    println!(
        "sample_and_learn_steps_per_s_median: {:.0} steps/s",
        r.median
    );
    println!(
        "sample_and_learn_steps_per_cpu_second: {:.0} steps/s",
        r.per_cpu_s
    );
    let sample_learn_cpu = r.per_cpu_s;

    // Each kernel on the same learn step (issue 10: the hand-written kernels against
    // nalgebra / matrixmultiply, which is what `portable` runs).
    let mut kernel_rates = Vec::new();
    for kernel in Kernel::available_kernels() {
        use_kernel(kernel).expect("available kernel");
        let mut agent = Agent::new(thesis.clone(), OBS_DIM, N_ACTIONS, &mut rng).expect("agent");
        let r = measure(|| {
            black_box(agent.learn(black_box(&batch)).expect("learn"));
        });
        let name = kernel.name();
        println!("learn_steps_per_s_kernel_{name}: {:.0} steps/s", r.median);
        println!(
            "learn_steps_per_cpu_second_kernel_{name}: {:.0} steps/s",
            r.per_cpu_s
        );
        kernel_rates.push((kernel, r.per_cpu_s));
    }
    use_kernel(Kernel::Auto).expect("auto");
    let rate_of = |k: Kernel| kernel_rates.iter().find(|(x, _)| *x == k).map(|r| r.1);
    if let Some(portable) = rate_of(Kernel::Portable) {
        for k in [Kernel::Avx512, Kernel::Avx2] {
            if let Some(rate) = rate_of(k) {
                println!(
                    "ratio_kernel_{}_vs_nalgebra: {:.2} x",
                    k.name(),
                    rate / portable
                );
            }
        }
    }

    // Arithmetic rate against the core's peak.
    let flops = learn_flops(&thesis.layer_sizes(OBS_DIM, N_ACTIONS), BATCH);
    println!("learn_step_flops: {flops:.0} flop");
    let gflops = sample_learn_cpu * flops * 1e-9;
    println!("sample_and_learn_gflops_per_cpu_second: {gflops:.1} GFLOP/s");
    let measured = core_rates();
    let peak = Peak::of_this_cpu(measured.as_ref());
    println!("{}", peak.derivation);
    if peak.gflops > 0.0 {
        println!(
            "sample_and_learn_fraction_of_peak: {:.1} %",
            100.0 * gflops / peak.gflops
        );
    }
    if let Some(r) = &measured {
        println!(
            "core_fma_rate_measured: {:.1} GFLOP/s per cpu second",
            r.fma_gflops
        );
        println!("core_clock_measured: {:.2} GHz", r.clock_ghz);
    }

    // train.learner_threads at larger batches: samples learned per second is the
    // unit that compares batch sizes.
    for threads in [1usize, 2] {
        for batch_size in [64usize, 256, 1024] {
            let config = DqnConfig {
                batch_size,
                ..thesis.clone()
            };
            let mut agent = Agent::new(config, OBS_DIM, N_ACTIONS, &mut rng).expect("agent");
            agent.set_learner_threads(threads).expect("threads");
            let mut b = Batch::default();
            let r = measure_for(Duration::from_secs(2), || {
                replay
                    .sample(&mut sample_rng, batch_size, &mut b)
                    .expect("sample");
                black_box(agent.learn(&b).expect("learn"));
            });
            println!(
                "sample_and_learn_steps_per_s_threads_{threads}_batch_{batch_size}: {:.0} steps/s",
                r.median
            );
            println!(
                "samples_learned_per_s_threads_{threads}_batch_{batch_size}: {:.0} samples/s",
                r.median * batch_size as f64
            );
        }
    }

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

/// Floating-point operations of one plain learn step (multiply and add counted
/// apart): the target and online forward passes, the weight gradients, and the
/// input gradients of every layer but the first.
fn learn_flops(sizes: &[usize], batch: usize) -> f64 {
    let macs: Vec<f64> = sizes.windows(2).map(|w| (w[0] * w[1]) as f64).collect();
    let forward: f64 = macs.iter().sum();
    let input_grads: f64 = macs[1..].iter().sum();
    2.0 * batch as f64 * (2.0 * forward + forward + input_grads)
}

/// The core's peak single-precision rate and how it was derived.
struct Peak {
    gflops: f64,
    derivation: String,
}

/// What the bench measured of the core itself, per CPU second of this thread.
struct CoreRates {
    /// Vector FMA throughput with enough independent chains to fill every unit.
    fma_gflops: f64,
    /// f32 lanes of the vectors that FMA loop used.
    lanes: f64,
    /// Core clock while running: a chain of dependent 1-cycle integer adds.
    clock_ghz: f64,
}

impl Peak {
    /// FMA units x lanes x 2 flops x clock. Lanes from the widest vector FMA the CPU
    /// has (AVX-512F: 16, AVX2+FMA: 8); the clock measured (a VM's "cpu MHz" is the
    /// nominal TSC rate, not what a boosting core runs at), else the model name's
    /// "@ x GHz", else "cpu MHz"; the number of FMA units is in no flag (Ice Lake
    /// server parts have one or two 512-bit units by SKU, Zen 3 two 256-bit pipes,
    /// and a VM hides the part), so it is the measured FMA rate divided by
    /// lanes x 2 x clock, rounded (two when nothing was measured).
    fn of_this_cpu(measured: Option<&CoreRates>) -> Self {
        let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            info.lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
                .unwrap_or_default()
        };
        let model = field("model name");
        let flags = field("flags");
        let has = |f: &str| flags.split_whitespace().any(|x| x == f);
        let nominal_ghz = model
            .rsplit('@')
            .next()
            .and_then(|s| s.trim().strip_suffix("GHz"))
            .and_then(|s| s.trim().parse::<f64>().ok());
        let mhz_ghz = field("cpu MHz").parse::<f64>().ok().map(|m| m / 1000.0);
        let listed_ghz = nominal_ghz.or(mhz_ghz).unwrap_or(0.0);
        let (ghz, clock_how) = match measured {
            Some(r) if r.clock_ghz > 0.0 => (
                r.clock_ghz,
                format!(
                    "clock {:.2} GHz measured (cpuinfo says {listed_ghz:.2})",
                    r.clock_ghz
                ),
            ),
            _ => (
                listed_ghz,
                format!("clock {listed_ghz:.2} GHz from cpuinfo"),
            ),
        };
        let (lanes, why) = if has("avx512f") {
            (16.0, "flag avx512f: 16 f32 lanes")
        } else if has("avx2") && has("fma") {
            (8.0, "flags avx2+fma: 8 f32 lanes")
        } else {
            (4.0, "sse only: 4 f32 lanes")
        };
        let (units, how) = match measured {
            Some(r) if ghz > 0.0 && r.lanes == lanes => {
                let exact = r.fma_gflops / (lanes * 2.0 * ghz);
                (
                    exact.round().max(1.0),
                    format!(
                        "{:.1} GFLOP/s measured / ({lanes} x 2 x {ghz:.2} GHz) = {exact:.2}, rounded",
                        r.fma_gflops
                    ),
                )
            }
            _ => (2.0, "assumed".to_string()),
        };
        let gflops = units * lanes * 2.0 * ghz;
        let derivation = format!(
            "core_peak_derivation: {model}; {why}; {clock_how}; FMA units: {how}; \
             {units} x {lanes} lanes x 2 flops x {ghz:.2} GHz = {gflops:.1} GFLOP/s\n\
             core_peak: {gflops:.1} GFLOP/s"
        );
        Self { gflops, derivation }
    }
}

/// The core's FMA rate and clock, measured on this thread (x86-64 with AVX2+FMA or
/// AVX-512F; `None` elsewhere).
fn core_rates() -> Option<CoreRates> {
    #[cfg(target_arch = "x86_64")]
    {
        let iters = 20_000_000u64;
        // 24 zmm chains, or 12 ymm chains so that none spills from the 16 ymm
        // registers: either covers FMA latency (4-5 cycles) x 2 units.
        type Loop = unsafe fn(u64) -> f32;
        let (lanes, chains, run): (f64, u64, Loop) =
            if std::arch::is_x86_feature_detected!("avx512f") {
                (16.0, 24, fma_loop_avx512)
            } else if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                (8.0, 12, fma_loop_avx2)
            } else {
                return None;
            };
        // Best of three: a descheduled slice only ever lowers a rate.
        let mut fma_gflops = 0.0f64;
        let mut clock_ghz = 0.0f64;
        for _ in 0..3 {
            let cpu0 = thread_cpu_ns()?;
            // SAFETY: the features `run` needs were detected just above.
            black_box(unsafe { run(iters) });
            let cpu_s = (thread_cpu_ns()? - cpu0) as f64 * 1e-9;
            fma_gflops = fma_gflops.max((iters * chains) as f64 * lanes * 2.0 / cpu_s * 1e-9);
            let cpu0 = thread_cpu_ns()?;
            let adds = add_chain(iters);
            let cpu_s = (thread_cpu_ns()? - cpu0) as f64 * 1e-9;
            clock_ghz = clock_ghz.max(adds as f64 / cpu_s * 1e-9);
        }
        Some(CoreRates {
            fma_gflops,
            lanes,
            clock_ghz,
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

/// Runs `16 * iters` dependent integer adds (one cycle each on every x86-64 core
/// since the Pentium 4; the loop's own counter runs beside them on another ALU) and
/// returns their number.
#[cfg(target_arch = "x86_64")]
fn add_chain(iters: u64) -> u64 {
    let mut x = 0u64;
    for _ in 0..iters {
        // SAFETY: register arithmetic only.
        unsafe {
            std::arch::asm!(
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                x = inout(reg) x,
                options(nomem, nostack),
            );
        }
    }
    black_box(x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop_avx512(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let mut acc = [_mm512_set1_ps(0.0); 24];
    let a = _mm512_set1_ps(0.999_999);
    let b = _mm512_set1_ps(1e-7);
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    acc.iter().map(|v| _mm512_reduce_add_ps(*v)).sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_set1_ps(0.0); 12];
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1e-7);
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut lanes = [0.0f32; 8];
    let sum = acc
        .iter()
        .fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
    // SAFETY: `lanes` holds 8 floats.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), sum) };
    lanes.iter().sum()
}
