//! Ring replay buffer of (s, a, r, s', done) transitions in flat `f32`
//! storage, optionally prioritised, and the preallocated minibatch it samples into.
//!
//! Observations are stored back to back (`obs_dim` floats each), which is also
//! the column-major `obs_dim x n` layout the network consumes, so a sampled
//! batch is fed to [`crate::nn::Mlp::forward`] without reshaping.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::DqnError;
use super::priority::SumTree;

/// Proportional prioritisation (Schaul et al. 2016): slot i is drawn with
/// probability p_i / sum p, p_i = (|TD error| + eps)^alpha, and weighted by
/// (N P(i))^-beta, normalised by the batch's largest weight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prioritization {
    /// Skew of sampling towards large TD errors (0: uniform).
    pub alpha: f64,
    /// Importance-sampling correction exponent (1: unbiased).
    pub beta: f64,
    /// Added to every |TD error| so that no transition is never drawn.
    pub eps: f64,
}

impl Prioritization {
    /// The priority of a transition with TD error `td`.
    pub fn priority(&self, td: f32) -> f64 {
        (f64::from(td.abs()) + self.eps).powf(self.alpha)
    }
}

/// The priorities of a prioritised buffer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Priorities {
    settings: Prioritization,
    tree: SumTree,
}

/// Declares [`ReplayBuffer`] and its unchecked wire form `ReplayData` from one field
/// list, so that the checkpointed fields and the validated ones cannot drift apart. The
/// field order is the bincode layout of checkpoints: do not reorder.
macro_rules! replay_buffer_fields {
    ($($(#[doc = $doc:literal])* $field:ident: $ty:ty,)*) => {
        /// Fixed-capacity FIFO of transitions; once full, each push overwrites the oldest.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(try_from = "ReplayData")]
        pub struct ReplayBuffer {
            $($(#[doc = $doc])* $field: $ty,)*
        }

        /// Unchecked wire form of [`ReplayBuffer`], validated on deserialisation.
        #[derive(Deserialize)]
        struct ReplayData {
            $($field: $ty,)*
        }

        impl ReplayData {
            /// The buffer these fields make, once they have been checked.
            fn into_buffer(self) -> ReplayBuffer {
                ReplayBuffer {
                    $($field: self.$field,)*
                }
            }
        }
    };
}

replay_buffer_fields! {
    obs_dim: usize,
    capacity: usize,
    /// Slot the next push writes (the oldest transition once full).
    next: usize,
    /// Transitions pushed since creation, overwritten ones included.
    pushed: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    /// Rewards summed into each transition (n-step returns; 1 for one-step).
    horizons: Vec<u8>,
    /// Present when sampling is prioritised.
    priorities: Option<Priorities>,
}

impl TryFrom<ReplayData> for ReplayBuffer {
    type Error = DqnError;

    fn try_from(d: ReplayData) -> Result<Self, DqnError> {
        let len = d.actions.len();
        let consistent = d.obs_dim > 0
            && d.capacity > 0
            && len <= d.capacity
            && d.next < d.capacity
            && (len == d.capacity || d.next == len)
            && d.obs.len() == len * d.obs_dim
            && d.next_obs.len() == len * d.obs_dim
            && d.rewards.len() == len
            && d.dones.len() == len
            && d.horizons.len() == len
            && d.horizons.iter().all(|&h| h >= 1)
            && d.priorities.as_ref().is_none_or(|p| {
                p.tree.capacity() == d.capacity
                    && (0..d.capacity).all(|i| (i < len) == (p.tree.get(i) > 0.0))
            })
            && d.pushed >= len as u64;
        if !consistent {
            return Err(DqnError::Corrupt(format!(
                "replay buffer: obs_dim {}, capacity {}, next {}, {} actions, {} obs floats",
                d.obs_dim,
                d.capacity,
                d.next,
                len,
                d.obs.len()
            )));
        }
        let mut b = d.into_buffer();
        b.reserve_full();
        Ok(b)
    }
}

/// One stored transition, borrowed from the buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// Observation s.
    pub obs: &'a [f32],
    /// Action taken in s.
    pub action: u8,
    /// Reward received.
    pub reward: f32,
    /// Observation s' after the step.
    pub next_obs: &'a [f32],
    /// Whether s' is terminal (no bootstrapping from it).
    pub done: bool,
    /// Rewards summed into `reward`: s' is this many steps after s.
    pub horizon: u8,
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), DqnError> {
    if expected == got {
        Ok(())
    } else {
        Err(DqnError::Length {
            what,
            expected,
            got,
        })
    }
}

fn check_finite(what: &'static str, v: &[f32]) -> Result<(), DqnError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DqnError::NonFinite { what })
    }
}

impl ReplayBuffer {
    /// An empty buffer for observations of `obs_dim` floats, with all
    /// `capacity` slots allocated up front so pushes never reallocate.
    pub fn new(obs_dim: usize, capacity: usize) -> Result<Self, DqnError> {
        if obs_dim == 0 || capacity == 0 {
            return Err(DqnError::Config(format!(
                "replay buffer needs obs_dim ({obs_dim}) and capacity ({capacity}) > 0"
            )));
        }
        let mut b = Self {
            obs_dim,
            capacity,
            next: 0,
            pushed: 0,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            horizons: Vec::new(),
            priorities: None,
        };
        b.reserve_full();
        Ok(b)
    }

    /// An empty buffer that samples in proportion to priority (see [`Prioritization`]).
    pub fn prioritized(
        obs_dim: usize,
        capacity: usize,
        settings: Prioritization,
    ) -> Result<Self, DqnError> {
        let ok = |v: f64, lo: f64| v.is_finite() && v >= lo;
        let valid = ok(settings.alpha, 0.0)
            && ok(settings.eps, f64::MIN_POSITIVE)
            && (0.0..=1.0).contains(&settings.beta);
        if !valid {
            return Err(DqnError::Config(format!(
                "prioritisation {settings:?}: alpha >= 0, beta in [0, 1] and eps > 0 expected"
            )));
        }
        let mut b = Self::new(obs_dim, capacity)?;
        b.priorities = Some(Priorities {
            settings,
            tree: SumTree::new(capacity)?,
        });
        Ok(b)
    }

    /// Whether sampling is prioritised.
    pub fn is_prioritized(&self) -> bool {
        self.priorities.is_some()
    }

    fn reserve_full(&mut self) {
        let free = self.capacity - self.actions.len();
        self.obs.reserve_exact(free * self.obs_dim);
        self.next_obs.reserve_exact(free * self.obs_dim);
        self.actions.reserve_exact(free);
        self.rewards.reserve_exact(free);
        self.dones.reserve_exact(free);
        self.horizons.reserve_exact(free);
    }

    /// Stores a one-step transition, overwriting the oldest when full.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: u8,
        reward: f32,
        next_obs: &[f32],
        done: bool,
    ) -> Result<(), DqnError> {
        self.push_transition(
            &Transition {
                obs,
                action,
                reward,
                next_obs,
                done,
                horizon: 1,
            },
            None,
        )
    }

    /// Stores a transition, overwriting the oldest when full. Rejects wrong-length
    /// or non-finite data, which would poison every later batch, and a zero horizon.
    ///
    /// In a prioritised buffer, `td_error` (an actor's estimate) sets its priority;
    /// without one (or with a non-finite one) it gets the largest priority stored, so
    /// that it is drawn soon.
    pub fn push_transition(
        &mut self,
        t: &Transition<'_>,
        td_error: Option<f32>,
    ) -> Result<(), DqnError> {
        check_len("obs", self.obs_dim, t.obs.len())?;
        check_len("next_obs", self.obs_dim, t.next_obs.len())?;
        check_finite("obs", t.obs)?;
        check_finite("next_obs", t.next_obs)?;
        check_finite("reward", &[t.reward])?;
        if t.horizon == 0 {
            return Err(DqnError::Config(
                "a transition's horizon must be >= 1".into(),
            ));
        }
        let d = self.obs_dim;
        let slot = self.next;
        if let Some(p) = &mut self.priorities {
            let value = match td_error.filter(|e| e.is_finite()) {
                Some(e) => p.settings.priority(e),
                None if p.tree.total() > 0.0 => p.tree.max(),
                None => 1.0,
            };
            p.tree.set(slot, value)?;
        }
        if self.actions.len() < self.capacity {
            self.obs.extend_from_slice(t.obs);
            self.next_obs.extend_from_slice(t.next_obs);
            self.actions.push(t.action);
            self.rewards.push(t.reward);
            self.dones.push(t.done);
            self.horizons.push(t.horizon);
        } else {
            let i = self.next;
            self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
            self.actions[i] = t.action;
            self.rewards[i] = t.reward;
            self.dones[i] = t.done;
            self.horizons[i] = t.horizon;
        }
        self.next = (self.next + 1) % self.capacity;
        self.pushed += 1;
        Ok(())
    }

    /// Number of transitions stored.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether no transition is stored.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Maximum number of transitions kept.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Transitions pushed since creation, including overwritten ones.
    pub fn total_pushed(&self) -> u64 {
        self.pushed
    }

    /// Bytes of storage one transition occupies (two observations, action,
    /// reward, done flag, horizon).
    pub fn bytes_per_transition(&self) -> usize {
        2 * self.obs_dim * size_of::<f32>()
            + 2 * size_of::<u8>()
            + size_of::<f32>()
            + size_of::<bool>()
    }

    /// Transition number `i` counted from the oldest stored one.
    pub fn get(&self, i: usize) -> Option<Transition<'_>> {
        if i >= self.len() {
            return None;
        }
        let slot = if self.len() == self.capacity {
            (self.next + i) % self.capacity
        } else {
            i
        };
        Some(self.slot(slot))
    }

    fn slot(&self, s: usize) -> Transition<'_> {
        let d = self.obs_dim;
        Transition {
            obs: &self.obs[s * d..(s + 1) * d],
            action: self.actions[s],
            reward: self.rewards[s],
            next_obs: &self.next_obs[s * d..(s + 1) * d],
            done: self.dones[s],
            horizon: self.horizons[s],
        }
    }

    /// Fills `out` with `batch_size` transitions drawn with replacement: uniformly,
    /// or in proportion to priority (stratified, with importance weights) when
    /// prioritised. The draw depends only on the rng state and the buffer contents.
    /// `out` is resized only if its shape differs, so a reused batch never allocates.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        batch_size: usize,
        out: &mut Batch,
    ) -> Result<(), DqnError> {
        if self.is_empty() {
            return Err(DqnError::EmptyReplay);
        }
        out.reshape(self.obs_dim, batch_size);
        match &self.priorities {
            None => {
                for s in &mut out.slots {
                    *s = rng.random_range(0..self.len());
                }
                out.weights.fill(1.0);
            }
            Some(p) => {
                p.tree.sample_stratified(rng, batch_size, &mut out.slots)?;
                p.tree
                    .importance_weights(&out.slots, p.settings.beta, &mut out.weights)?;
            }
        }
        let d = self.obs_dim;
        // The draws scatter over a buffer larger than L2: ask for every line of the
        // batch first, so the misses overlap instead of each copy waiting on its own.
        for &s in &out.slots {
            prefetch(&self.obs[s * d..(s + 1) * d]);
            prefetch(&self.next_obs[s * d..(s + 1) * d]);
            prefetch(&self.actions[s..=s]);
            prefetch(&self.rewards[s..=s]);
            prefetch(&self.dones[s..=s]);
            prefetch(&self.horizons[s..=s]);
        }
        for (j, &s) in out.slots.iter().enumerate() {
            out.obs[j * d..(j + 1) * d].copy_from_slice(&self.obs[s * d..(s + 1) * d]);
            out.next_obs[j * d..(j + 1) * d].copy_from_slice(&self.next_obs[s * d..(s + 1) * d]);
            out.actions[j] = self.actions[s];
            out.rewards[j] = self.rewards[s];
            out.dones[j] = if self.dones[s] { 1.0 } else { 0.0 };
            out.horizons[j] = self.horizons[s];
        }
        Ok(())
    }

    /// Sets the priorities of the slots a batch was drawn from to their new TD
    /// errors (a no-op for a uniform buffer).
    pub fn update_priorities(
        &mut self,
        slots: &[usize],
        td_errors: &[f32],
    ) -> Result<(), DqnError> {
        check_len("td_errors", slots.len(), td_errors.len())?;
        let Some(p) = &mut self.priorities else {
            return Ok(());
        };
        for (&s, &e) in slots.iter().zip(td_errors) {
            if s >= self.actions.len() {
                return Err(DqnError::IndexOutOfRange {
                    index: s,
                    len: self.actions.len(),
                });
            }
            check_finite("td_errors", &[e])?;
            p.tree.set(s, p.settings.priority(e))?;
        }
        Ok(())
    }

    /// Priority of the transition in slot `slot` (None for a uniform buffer).
    pub fn priority(&self, slot: usize) -> Option<f64> {
        let p = self.priorities.as_ref()?;
        (slot < self.len()).then(|| p.tree.get(slot))
    }
}

/// A minibatch of transitions in the layout the learn step consumes:
/// observations back to back (`obs_dim x len`, column-major) and the done
/// flags as 0/1 floats ready for the `(1 - done)` factor of the TD target.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    obs_dim: usize,
    obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    dones: Vec<f32>,
    horizons: Vec<u8>,
    /// Importance-sampling weights (1 for uniform sampling).
    weights: Vec<f32>,
    /// Replay slots the samples came from, for priority updates.
    slots: Vec<usize>,
}

impl Batch {
    /// A zero-filled batch of `len` transitions of `obs_dim`-float observations.
    pub fn new(obs_dim: usize, len: usize) -> Self {
        let mut b = Self::default();
        b.reshape(obs_dim, len);
        b
    }

    fn reshape(&mut self, obs_dim: usize, len: usize) {
        self.obs_dim = obs_dim;
        self.obs.resize(obs_dim * len, 0.0);
        self.next_obs.resize(obs_dim * len, 0.0);
        self.actions.resize(len, 0);
        self.rewards.resize(len, 0.0);
        self.dones.resize(len, 0.0);
        self.horizons.resize(len, 1);
        self.weights.resize(len, 1.0);
        self.slots.resize(len, 0);
    }

    /// Copies samples `range` of this batch (weights and slots included) into `out`,
    /// e.g. one thread's share of a learn step.
    pub fn copy_range_into(&self, range: std::ops::Range<usize>, out: &mut Batch) {
        let d = self.obs_dim;
        out.reshape(d, range.len());
        out.obs
            .copy_from_slice(&self.obs[range.start * d..range.end * d]);
        out.next_obs
            .copy_from_slice(&self.next_obs[range.start * d..range.end * d]);
        out.actions.copy_from_slice(&self.actions[range.clone()]);
        out.rewards.copy_from_slice(&self.rewards[range.clone()]);
        out.dones.copy_from_slice(&self.dones[range.clone()]);
        out.horizons.copy_from_slice(&self.horizons[range.clone()]);
        out.weights.copy_from_slice(&self.weights[range.clone()]);
        out.slots.copy_from_slice(&self.slots[range]);
    }

    /// Empties the batch, ready for [`Batch::push`].
    pub fn clear(&mut self, obs_dim: usize) {
        self.reshape(obs_dim, 0);
    }

    /// Appends a transition (weight 1).
    pub fn push(&mut self, t: &Transition<'_>) -> Result<(), DqnError> {
        check_len("obs", self.obs_dim, t.obs.len())?;
        check_len("next_obs", self.obs_dim, t.next_obs.len())?;
        self.obs.extend_from_slice(t.obs);
        self.next_obs.extend_from_slice(t.next_obs);
        self.actions.push(t.action);
        self.rewards.push(t.reward);
        self.dones.push(if t.done { 1.0 } else { 0.0 });
        self.horizons.push(t.horizon.max(1));
        self.weights.push(1.0);
        self.slots.push(0);
        Ok(())
    }

    /// Overwrites transition `i` (for hand-built batches).
    pub fn set(
        &mut self,
        i: usize,
        obs: &[f32],
        action: u8,
        reward: f32,
        next_obs: &[f32],
        done: bool,
    ) -> Result<(), DqnError> {
        if i >= self.len() {
            return Err(DqnError::IndexOutOfRange {
                index: i,
                len: self.len(),
            });
        }
        check_len("obs", self.obs_dim, obs.len())?;
        check_len("next_obs", self.obs_dim, next_obs.len())?;
        let d = self.obs_dim;
        self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(next_obs);
        self.actions[i] = action;
        self.rewards[i] = reward;
        self.dones[i] = if done { 1.0 } else { 0.0 };
        self.horizons[i] = 1;
        Ok(())
    }

    /// Sets transition `i`'s importance weight (for hand-built batches).
    pub fn set_weight(&mut self, i: usize, weight: f32) -> Result<(), DqnError> {
        let len = self.len();
        let w = self
            .weights
            .get_mut(i)
            .ok_or(DqnError::IndexOutOfRange { index: i, len })?;
        check_finite("weight", &[weight])?;
        *w = weight;
        Ok(())
    }

    /// Sets transition `i`'s horizon (for hand-built n-step batches).
    pub fn set_horizon(&mut self, i: usize, horizon: u8) -> Result<(), DqnError> {
        let len = self.len();
        match self.horizons.get_mut(i) {
            Some(h) if horizon >= 1 => {
                *h = horizon;
                Ok(())
            }
            Some(_) => Err(DqnError::Config(
                "a transition's horizon must be >= 1".into(),
            )),
            None => Err(DqnError::IndexOutOfRange { index: i, len }),
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Transition `i`, borrowed.
    pub fn get(&self, i: usize) -> Option<Transition<'_>> {
        let d = self.obs_dim;
        (i < self.len()).then(|| Transition {
            obs: &self.obs[i * d..(i + 1) * d],
            action: self.actions[i],
            reward: self.rewards[i],
            next_obs: &self.next_obs[i * d..(i + 1) * d],
            done: self.dones[i] != 0.0,
            horizon: self.horizons[i],
        })
    }

    /// Whether the batch holds no transition.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Observations s, back to back.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Actions taken.
    pub fn actions(&self) -> &[u8] {
        &self.actions
    }

    /// Rewards received.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Observations s', back to back.
    pub fn next_obs(&self) -> &[f32] {
        &self.next_obs
    }

    /// 1.0 where s' is terminal, else 0.0.
    pub fn dones(&self) -> &[f32] {
        &self.dones
    }

    /// Steps between s and s' (the TD target discounts by gamma to this power).
    pub fn horizons(&self) -> &[u8] {
        &self.horizons
    }

    /// Importance-sampling weight of each sample's loss.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// Replay slot each sample was drawn from.
    pub fn slots(&self) -> &[usize] {
        &self.slots
    }
}

#[cfg(test)]
#[path = "replay_tests.rs"]
mod tests;

/// Asks the CPU to bring every cache line of `data` towards L1 (a hint: no effect on
/// results, and nothing at all off x86-64).
#[inline(always)]
fn prefetch<T>(data: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        const LINE: usize = 64;
        let bytes = std::mem::size_of_val(data);
        let start = data.as_ptr().cast::<i8>();
        for off in (0..bytes)
            .step_by(LINE)
            .chain((bytes > 0).then(|| bytes - 1))
        {
            // SAFETY: a prefetch never faults, and the address is inside `data`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(off)) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}
