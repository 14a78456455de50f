//! A small persistent thread pool for the learn step (`train.learner_threads`).
//!
//! A learn step of the default network takes tens of microseconds, so threads
//! spawned per step (tens of microseconds each) would cost more than they save:
//! the workers live as long as the agent, spin briefly for the next job (steps
//! come back to back) and then sleep on a condition variable. One call runs a job's
//! shares on whichever threads claim them, the caller included, and returns when
//! all are done, so a job may borrow the caller's data.

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A job: `job(share)` for each share.
type Job = dyn Fn(usize) + Sync;

/// How long a worker (or the caller) spins before sleeping.
const SPIN: Duration = Duration::from_micros(100);

/// A job pointer with its lifetime erased; [`LearnPool::run`] keeps it valid.
#[derive(Clone, Copy)]
struct JobPtr(*const Job);

// SAFETY: the pointee is `Sync`, and `run` does not return (so the job stays
// alive) until every worker has finished with it.
unsafe impl Send for JobPtr {}

struct State {
    job: Option<JobPtr>,
    stop: bool,
    panicked: bool,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    done: Condvar,
    /// Bumped (under `state`'s lock) for every job; read lock-free while spinning.
    generation: AtomicU64,
    /// Workers that took the current job and have not finished (changed under the lock).
    active: AtomicUsize,
    /// Shares of the current job, and the next one to claim.
    shares: AtomicUsize,
    next_share: AtomicUsize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A job's panic is caught before the lock is taken, so poisoning is impossible;
        // tolerate it anyway rather than turn one failure into two.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// `threads - 1` workers plus the calling thread.
pub(crate) struct LearnPool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// One job at a time, whoever calls.
    dispatch: Mutex<()>,
}

impl std::fmt::Debug for LearnPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LearnPool({} threads)", self.threads())
    }
}

impl LearnPool {
    /// A pool of `threads` threads (the caller counts as one).
    pub(crate) fn new(threads: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                job: None,
                stop: false,
                panicked: false,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
            generation: AtomicU64::new(0),
            active: AtomicUsize::new(0),
            shares: AtomicUsize::new(0),
            next_share: AtomicUsize::new(0),
        });
        let mut pool = Self {
            shared,
            workers: Vec::new(),
            dispatch: Mutex::new(()),
        };
        for index in 1..threads.max(1) {
            let shared = Arc::clone(&pool.shared);
            let handle = std::thread::Builder::new()
                .name(format!("airsep-learn-{index}"))
                .spawn(move || worker(&shared))?;
            pool.workers.push(handle);
        }
        Ok(pool)
    }

    /// Threads a job runs on, the caller included.
    pub(crate) fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `job(share)` once for every share `0..shares` and returns when all have
    /// finished; a panic in any of them is raised here after all have finished.
    ///
    /// Threads claim shares one at a time, the caller included, so a worker the
    /// scheduler has not run yet costs nothing: the caller then takes its shares.
    /// Which thread ran a share never changes what it computes.
    pub(crate) fn run(&self, shares: usize, job: &(dyn Fn(usize) + Sync)) {
        let _one_at_a_time = self.dispatch.lock().unwrap_or_else(PoisonError::into_inner);
        let shared = &*self.shared;
        let raw: *const (dyn Fn(usize) + Sync + '_) = job;
        // SAFETY: only the lifetime is erased; the job is withdrawn and every worker
        // that took it has finished (below) before this function returns or unwinds.
        let ptr = JobPtr(unsafe {
            std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const Job>(raw)
        });
        shared.next_share.store(0, Ordering::Release);
        shared.shares.store(shares, Ordering::Release);
        if !self.workers.is_empty() && shares > 1 {
            let mut st = shared.lock();
            st.job = Some(ptr);
            shared.generation.fetch_add(1, Ordering::AcqRel);
            drop(st);
            shared.wake.notify_all();
        }
        let mine = catch_unwind(AssertUnwindSafe(|| claim_and_run(shared, job)));
        let mut st = shared.lock();
        st.job = None;
        drop(st);
        let start = Instant::now();
        while shared.active.load(Ordering::Acquire) != 0 && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let mut st = shared.lock();
        while shared.active.load(Ordering::Acquire) != 0 {
            st = shared.done.wait(st).unwrap_or_else(PoisonError::into_inner);
        }
        let theirs = std::mem::take(&mut st.panicked);
        drop(st);
        if let Err(payload) = mine {
            resume_unwind(payload);
        }
        assert!(!theirs, "a learner thread panicked");
    }
}

/// Claims shares of the current job until none is left, running each.
fn claim_and_run(shared: &Shared, job: &(dyn Fn(usize) + Sync)) {
    let shares = shared.shares.load(Ordering::Acquire);
    loop {
        let share = shared.next_share.fetch_add(1, Ordering::AcqRel);
        if share >= shares {
            return;
        }
        job(share);
    }
}

impl Drop for LearnPool {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.wake.notify_all();
        for w in self.workers.drain(..) {
            // A worker never panics outside a caught job.
            let _ = w.join();
        }
    }
}

fn worker(shared: &Shared) {
    let mut seen = 0u64;
    loop {
        let start = Instant::now();
        while shared.generation.load(Ordering::Acquire) == seen && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let job = {
            let mut st = shared.lock();
            while shared.generation.load(Ordering::Acquire) == seen && !st.stop {
                st = shared.wake.wait(st).unwrap_or_else(PoisonError::into_inner);
            }
            if st.stop {
                return;
            }
            seen = shared.generation.load(Ordering::Acquire);
            // Taken under the lock: once `run` has withdrawn the job, no worker can
            // start on it, and `run` waits for those that did.
            if st.job.is_some() {
                shared.active.fetch_add(1, Ordering::AcqRel);
            }
            st.job
        };
        let Some(job) = job else { continue };
        // SAFETY: `run` keeps the job alive until `active` is back to zero.
        let ok = catch_unwind(AssertUnwindSafe(|| {
            claim_and_run(shared, unsafe { &*job.0 })
        }))
        .is_ok();
        let mut st = shared.lock();
        st.panicked |= !ok;
        if shared.active.fetch_sub(1, Ordering::AcqRel) == 1 {
            shared.done.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn every_share_runs_once_per_call_and_borrows_are_honoured() {
        for threads in [1, 2, 3] {
            let pool = LearnPool::new(threads).unwrap();
            assert_eq!(pool.threads(), threads);
            let hits: Vec<AtomicU32> = (0..threads).map(|_| AtomicU32::new(0)).collect();
            for _ in 0..200 {
                pool.run(threads, &|i| {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 200));
        }
    }

    #[test]
    fn a_share_panic_reaches_the_caller_and_the_pool_still_works() {
        let pool = LearnPool::new(2).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(2, &|i| assert!(i != 1, "share fails on purpose"));
        }));
        assert!(r.is_err());
        let count = AtomicU32::new(0);
        pool.run(5, &|_| {
            count.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(count.load(Ordering::Relaxed), 5);
    }
}
