//! n-step returns: each flight's stream of one-step transitions becomes a stream of
//! `(s_t, a_t, r_t + g r_{t+1} + ... + g^(k-1) r_{t+k-1}, s_{t+k}, done, k)` with
//! `k = n`, or fewer where the flight's episode ended first.
//!
//! Reward that arrives many steps after the action that earned it (an arrival, an
//! exit) then reaches that action's value in one update instead of `n`; the learn
//! step bootstraps with `g^k` ([`crate::dqn::Agent`] reads `k` from the batch).
//! With `n = 1` every transition passes through unchanged, in the same order.

use super::DqnError;
use super::replay::Transition;

/// n, the observation length and gamma: what every queue operation needs.
#[derive(Debug, Clone, Copy)]
struct Shape {
    n: usize,
    d: usize,
    gamma: f32,
}

/// The last up-to-n steps of one flight, oldest first from `start`.
#[derive(Debug, Clone, Default)]
struct Queue {
    obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    start: usize,
    len: usize,
    /// s' of the newest step: the bootstrap point when an episode is cut off.
    last_next: Vec<f32>,
}

/// Per-flight n-step accumulators for one simulator. Each emitted transition is
/// `(flight, transition)`: its reward the discounted sum of `horizon` rewards, its
/// `next_obs` the observation `horizon` steps later (zeros when terminal).
#[derive(Debug, Clone)]
pub struct NStep {
    shape: Shape,
    queues: Vec<Queue>,
}

impl NStep {
    /// Accumulators for `n`-step returns with discount `gamma` over observations of
    /// `obs_dim` floats.
    pub fn new(n: usize, gamma: f32, obs_dim: usize) -> Result<Self, DqnError> {
        if !(1..=usize::from(u8::MAX)).contains(&n) {
            return Err(DqnError::Config(format!(
                "n_step {n} must be between 1 and 255"
            )));
        }
        if obs_dim == 0 || !(0.0..=1.0).contains(&gamma) {
            return Err(DqnError::Config(format!(
                "n-step needs obs_dim > 0 ({obs_dim}) and gamma in [0, 1] ({gamma})"
            )));
        }
        Ok(Self {
            shape: Shape {
                n,
                d: obs_dim,
                gamma,
            },
            queues: Vec::new(),
        })
    }

    /// Forgets every partial sequence (a new episode starts).
    pub fn clear(&mut self) {
        for q in &mut self.queues {
            q.start = 0;
            q.len = 0;
        }
    }

    /// Takes flight `flight`'s one-step transition; `emit` receives every n-step
    /// transition it completes (one once n steps are queued, all queued ones when
    /// `done`).
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        flight: usize,
        obs: &[f32],
        action: u8,
        reward: f32,
        next_obs: &[f32],
        done: bool,
        mut emit: impl FnMut(usize, Transition<'_>),
    ) {
        let shape = self.shape;
        let (n, d) = (shape.n, shape.d);
        if self.queues.len() <= flight {
            self.queues.resize_with(flight + 1, Queue::default);
        }
        let q = &mut self.queues[flight];
        if q.actions.len() != n {
            q.obs.resize(n * d, 0.0);
            q.actions.resize(n, 0);
            q.rewards.resize(n, 0.0);
            q.last_next.resize(d, 0.0);
        }
        let slot = (q.start + q.len) % n;
        q.obs[slot * d..(slot + 1) * d].copy_from_slice(obs);
        q.actions[slot] = action;
        q.rewards[slot] = reward;
        q.len += 1;
        q.last_next.copy_from_slice(next_obs);
        if done {
            q.drain(flight, shape, true, &mut emit);
        } else if q.len == n {
            q.emit_front(flight, shape, false, &mut emit);
        }
    }

    /// The episode was cut off (step limit): every flight still queued emits its
    /// partial returns, bootstrapping from its last observation.
    pub fn end_episode(&mut self, mut emit: impl FnMut(usize, Transition<'_>)) {
        for (flight, q) in self.queues.iter_mut().enumerate() {
            q.drain(flight, self.shape, false, &mut emit);
        }
    }
}

impl Queue {
    /// Emits the oldest queued step with the return of everything queued after it.
    fn emit_front(
        &mut self,
        flight: usize,
        Shape { n, d, gamma }: Shape,
        done: bool,
        emit: &mut impl FnMut(usize, Transition<'_>),
    ) {
        let mut ret = 0.0f32;
        let mut g = 1.0f32;
        for i in 0..self.len {
            ret += g * self.rewards[(self.start + i) % n];
            g *= gamma;
        }
        let s = self.start;
        let t = Transition {
            obs: &self.obs[s * d..(s + 1) * d],
            action: self.actions[s],
            reward: ret,
            next_obs: &self.last_next,
            done,
            // len <= n <= 255, checked in NStep::new.
            horizon: self.len as u8,
        };
        emit(flight, t);
        self.start = (self.start + 1) % n;
        self.len -= 1;
    }

    fn drain(
        &mut self,
        flight: usize,
        shape: Shape,
        done: bool,
        emit: &mut impl FnMut(usize, Transition<'_>),
    ) {
        while self.len > 0 {
            self.emit_front(flight, shape, done, emit);
        }
        self.start = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Out = (usize, f32, u8, f32, f32, bool, u8);

    /// Feeds one flight obs = [t], reward = r_t; collects (flight, s, a, R, s', done, k).
    fn run(n: usize, steps: &[(f32, bool)], cut: bool) -> Vec<Out> {
        let mut acc = NStep::new(n, 0.5, 1).unwrap();
        let mut out = Vec::new();
        let mut take = |flight: usize, t: Transition<'_>| {
            out.push((
                flight,
                t.obs[0],
                t.action,
                t.reward,
                t.next_obs[0],
                t.done,
                t.horizon,
            ))
        };
        for (i, &(r, done)) in steps.iter().enumerate() {
            let s = i as f32;
            let next = if done { 0.0 } else { s + 1.0 };
            acc.push(3, &[s], i as u8, r, &[next], done, &mut take);
        }
        if cut {
            acc.end_episode(&mut take);
        }
        out
    }

    #[test]
    fn one_step_passes_transitions_through() {
        let out = run(1, &[(1.0, false), (2.0, false), (4.0, true)], false);
        assert_eq!(
            out,
            [
                (3, 0.0, 0, 1.0, 1.0, false, 1),
                (3, 1.0, 1, 2.0, 2.0, false, 1),
                (3, 2.0, 2, 4.0, 0.0, true, 1)
            ]
        );
    }

    #[test]
    fn three_step_returns_by_hand() {
        // gamma 0.5, rewards 1, 2, 4, 8 then terminal.
        let steps = [(1.0, false), (2.0, false), (4.0, false), (8.0, true)];
        let out = run(3, &steps, false);
        assert_eq!(
            out,
            [
                // 1 + 0.5*2 + 0.25*4 = 3, bootstrap from s_3.
                (3, 0.0, 0, 3.0, 3.0, false, 3),
                // The terminal step flushes: 2 + 2 + 2 = 6; 4 + 4 = 8; 8.
                (3, 1.0, 1, 6.0, 0.0, true, 3),
                (3, 2.0, 2, 8.0, 0.0, true, 2),
                (3, 3.0, 3, 8.0, 0.0, true, 1),
            ]
        );
    }

    #[test]
    fn a_cut_off_episode_bootstraps_from_the_last_observation() {
        let out = run(3, &[(1.0, false), (2.0, false)], true);
        assert_eq!(
            out,
            [
                (3, 0.0, 0, 2.0, 2.0, false, 2),
                (3, 1.0, 1, 2.0, 2.0, false, 1)
            ]
        );
        assert!(run(3, &[(1.0, false), (2.0, false)], false).is_empty());
    }

    #[test]
    fn flights_are_independent_and_every_step_is_emitted_once() {
        let mut acc = NStep::new(4, 0.9, 2).unwrap();
        let mut seen = vec![Vec::new(); 3];
        for t in 0..20u8 {
            for f in 0..3 {
                // Flight f ends at step 5 + 8 f (flight 2 is cut off at 20).
                let end = 5 + 8 * f as u8;
                if t > end {
                    continue;
                }
                let o = [f as f32, f32::from(t)];
                acc.push(f, &o, t, 1.0, &o, t == end, |flight, x| {
                    assert_eq!(x.obs[0], flight as f32, "flights do not mix");
                    seen[flight].push(x.action);
                });
            }
        }
        acc.end_episode(|flight, x| seen[flight].push(x.action));
        for (f, s) in seen.iter().enumerate() {
            let end = (5 + 8 * f as u8).min(19);
            assert_eq!(*s, (0..=end).collect::<Vec<_>>(), "flight {f}");
        }
    }

    #[test]
    fn bad_settings_are_refused() {
        assert!(NStep::new(0, 0.9, 3).is_err());
        assert!(NStep::new(256, 0.9, 3).is_err());
        assert!(NStep::new(3, 1.5, 3).is_err());
        assert!(NStep::new(3, 0.9, 0).is_err());
    }
}
