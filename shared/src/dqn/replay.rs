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

/// Fixed-capacity FIFO of transitions; once full, each push overwrites the oldest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ReplayData")]
pub struct ReplayBuffer {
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

/// Unchecked wire form of [`ReplayBuffer`], validated on deserialisation.
#[derive(Deserialize)]
struct ReplayData {
    obs_dim: usize,
    capacity: usize,
    next: usize,
    pushed: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    horizons: Vec<u8>,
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
        let mut b = ReplayBuffer {
            obs_dim: d.obs_dim,
            capacity: d.capacity,
            next: d.next,
            pushed: d.pushed,
            obs: d.obs,
            next_obs: d.next_obs,
            actions: d.actions,
            rewards: d.rewards,
            dones: d.dones,
            horizons: d.horizons,
            priorities: d.priorities,
        };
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
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn filled(cap: usize, count: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::new(3, cap).unwrap();
        for k in 0..count {
            let v = k as f32;
            b.push(
                &[v, v + 0.5, -v],
                (k % 10) as u8,
                v * 0.1,
                &[v + 1.0, 0.0, 1.0],
                k % 4 == 3,
            )
            .unwrap();
        }
        b
    }

    #[test]
    fn ring_overwrites_oldest() {
        let b = filled(4, 6);
        assert_eq!((b.len(), b.capacity(), b.total_pushed()), (4, 4, 6));
        // Transitions 0 and 1 are gone; the oldest kept is 2.
        let firsts: Vec<f32> = (0..4).map(|i| b.get(i).unwrap().obs[0]).collect();
        assert_eq!(firsts, [2.0, 3.0, 4.0, 5.0]);
        let t = b.get(1).unwrap();
        assert_eq!(
            (t.action, t.reward, t.done, t.next_obs),
            (3, 0.3f32 * 1.0, true, &[4.0f32, 0.0, 1.0][..])
        );
        assert!(b.get(4).is_none());
        let partial = filled(4, 2);
        assert_eq!(partial.len(), 2);
        assert_eq!(partial.get(0).unwrap().obs[0], 0.0);
    }

    #[test]
    fn sampling_is_deterministic_for_a_seed_and_draws_stored_transitions() {
        let b = filled(50, 80);
        let (mut x, mut y) = (Batch::default(), Batch::new(3, 16));
        b.sample(&mut ChaCha8Rng::seed_from_u64(9), 16, &mut x)
            .unwrap();
        b.sample(&mut ChaCha8Rng::seed_from_u64(9), 16, &mut y)
            .unwrap();
        assert_eq!(x, y);
        let mut z = Batch::default();
        b.sample(&mut ChaCha8Rng::seed_from_u64(10), 16, &mut z)
            .unwrap();
        assert_ne!(x, z);
        for j in 0..16 {
            let k = x.obs()[j * 3];
            assert!(
                (30.0..80.0).contains(&k),
                "sampled an overwritten transition {k}"
            );
            let k = k as usize;
            assert_eq!(x.actions()[j], (k % 10) as u8);
            assert_eq!(x.rewards()[j], k as f32 * 0.1);
            assert_eq!(x.next_obs()[j * 3], k as f32 + 1.0);
            assert_eq!(x.dones()[j], if k % 4 == 3 { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn serde_round_trip_is_exact() {
        let b = filled(8, 13);
        let mut back = round_trip(&b);
        // The restored ring keeps overwriting in the same order.
        let mut b = b;
        b.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
        back.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
        assert_eq!(back, b);
        round_trip(&b);
    }

    /// Encodes and decodes `b`, checks the copy is equal and samples the same batch.
    fn round_trip(b: &ReplayBuffer) -> ReplayBuffer {
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(b, cfg).unwrap();
        let (back, _): (ReplayBuffer, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(&back, b);
        let (mut s1, mut s2) = (Batch::default(), Batch::default());
        b.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s1)
            .unwrap();
        back.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s2)
            .unwrap();
        assert_eq!(s1, s2);
        back
    }

    #[test]
    fn corrupt_serialised_buffer_is_rejected() {
        let mut b = filled(8, 3);
        b.next = 5;
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&b, cfg).unwrap();
        assert!(bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err());
    }

    #[test]
    fn bad_pushes_and_empty_sampling_are_errors() {
        let mut b = ReplayBuffer::new(3, 4).unwrap();
        let mut out = Batch::default();
        assert_eq!(
            b.sample(&mut ChaCha8Rng::seed_from_u64(0), 4, &mut out),
            Err(DqnError::EmptyReplay)
        );
        assert!(matches!(
            b.push(&[0.0; 2], 0, 0.0, &[0.0; 3], false),
            Err(DqnError::Length { .. })
        ));
        assert!(matches!(
            b.push(&[0.0; 3], 0, f32::NAN, &[0.0; 3], false),
            Err(DqnError::NonFinite { .. })
        ));
        assert!(matches!(
            b.push(&[0.0; 3], 0, 0.0, &[f32::INFINITY, 0.0, 0.0], false),
            Err(DqnError::NonFinite { .. })
        ));
        assert!(b.is_empty());
        assert!(ReplayBuffer::new(0, 4).is_err());
        assert!(ReplayBuffer::new(3, 0).is_err());
        let mut batch = Batch::new(3, 2);
        assert_eq!(
            batch.set(2, &[0.0; 3], 0, 0.0, &[0.0; 3], false),
            Err(DqnError::IndexOutOfRange { index: 2, len: 2 })
        );
        assert!(batch.set(1, &[0.0; 4], 0, 0.0, &[0.0; 3], false).is_err());
    }

    #[test]
    fn memory_per_transition_counts_both_observations() {
        let b = ReplayBuffer::new(35, 10).unwrap();
        assert_eq!(b.bytes_per_transition(), 2 * 35 * 4 + 1 + 1 + 4 + 1);
    }

    fn prioritized(cap: usize) -> ReplayBuffer {
        let p = Prioritization {
            alpha: 1.0,
            beta: 1.0,
            eps: 1e-3,
        };
        ReplayBuffer::prioritized(3, cap, p).unwrap()
    }

    #[test]
    fn prioritized_sampling_follows_td_errors_and_updates() {
        let mut b = prioritized(4);
        let t = |v: f32| Transition {
            obs: &[0.0; 3],
            action: v as u8,
            reward: v,
            next_obs: &[0.0; 3],
            done: false,
            horizon: 2,
        };
        // An actor's estimate sets the priority; none gives the largest so far.
        b.push_transition(&t(0.0), Some(1.0)).unwrap();
        b.push_transition(&t(1.0), Some(3.0)).unwrap();
        b.push_transition(&t(2.0), None).unwrap();
        assert!((b.priority(0).unwrap() - 1.001).abs() < 1e-12);
        assert_eq!(b.priority(2), b.priority(1));
        let mut r = ChaCha8Rng::seed_from_u64(4);
        let mut batch = Batch::default();
        let mut count = [0usize; 3];
        for _ in 0..2000 {
            b.sample(&mut r, 7, &mut batch).unwrap();
            for (j, &s) in batch.slots().iter().enumerate() {
                count[s] += 1;
                assert_eq!(batch.actions()[j], s as u8);
                assert_eq!(batch.horizons()[j], 2);
            }
        }
        // Priorities 1 : 3 : 3 of 7.
        let share = |k: usize| count[k] as f64 / 14_000.0;
        assert!((share(0) - 1.0 / 7.0).abs() < 0.02, "{count:?}");
        assert!((share(1) - 3.0 / 7.0).abs() < 0.02, "{count:?}");
        // Rare samples weigh more: with beta 1, weights are p_min / p_i in the batch.
        while !batch.slots().contains(&0) || !batch.slots().contains(&1) {
            b.sample(&mut r, 7, &mut batch).unwrap();
        }
        for (&s, &w) in batch.slots().iter().zip(batch.weights()) {
            let want = if s == 0 { 1.0 } else { 1.001 / 3.001 };
            assert!((f64::from(w) - want).abs() < 1e-6, "slot {s} weight {w}");
        }
        b.update_priorities(&[0, 1], &[9.0, 0.0]).unwrap();
        assert!((b.priority(0).unwrap() - 9.001).abs() < 1e-9);
        assert!((b.priority(1).unwrap() - 0.001).abs() < 1e-12);
        assert!(b.update_priorities(&[3], &[1.0]).is_err(), "empty slot");
        assert!(b.update_priorities(&[0], &[f32::NAN]).is_err());
        // A uniform buffer reports no priorities and ignores updates.
        let mut u = filled(4, 4);
        assert_eq!(u.priority(0), None);
        u.update_priorities(&[0], &[1.0]).unwrap();
    }

    #[test]
    fn prioritized_buffers_round_trip_and_refuse_a_mismatched_tree() {
        let mut b = prioritized(5);
        for k in 0..7 {
            let v = k as f32;
            b.push_transition(
                &Transition {
                    obs: &[v; 3],
                    action: 1,
                    reward: v,
                    next_obs: &[v; 3],
                    done: k == 3,
                    horizon: 1 + (k % 3) as u8,
                },
                Some(v),
            )
            .unwrap();
        }
        round_trip(&b);
        let cfg = bincode::config::standard();
        let mut partial = prioritized(5);
        partial
            .push_transition(&b.get(0).unwrap(), Some(1.0))
            .unwrap();
        let mut bad = partial.clone();
        bad.priorities.as_mut().unwrap().tree = SumTree::new(4).unwrap();
        let bytes = bincode::serde::encode_to_vec(&bad, cfg).unwrap();
        assert!(bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err());
        let mut bad = partial;
        bad.priorities.as_mut().unwrap().tree.set(3, 1.0).unwrap();
        let bytes = bincode::serde::encode_to_vec(&bad, cfg).unwrap();
        assert!(
            bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err(),
            "a priority on an empty slot"
        );
        let bad = Prioritization {
            alpha: 0.6,
            beta: 2.0,
            eps: 1e-3,
        };
        assert!(ReplayBuffer::prioritized(3, 4, bad).is_err());
    }
}
