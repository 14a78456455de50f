//! Ring replay buffer of (s, a, r, s', done) transitions in flat `f32`
//! storage, and the preallocated minibatch it samples into.
//!
//! Observations are stored back to back (`obs_dim` floats each), which is also
//! the column-major `obs_dim x n` layout the network consumes, so a sampled
//! batch is fed to [`crate::nn::Mlp::forward`] without reshaping.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::DqnError;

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
        };
        b.reserve_full();
        Ok(b)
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
        self.push_transition(&Transition {
            obs,
            action,
            reward,
            next_obs,
            done,
            horizon: 1,
        })
    }

    /// Stores a transition, overwriting the oldest when full. Rejects wrong-length
    /// or non-finite data, which would poison every later batch, and a zero horizon.
    pub fn push_transition(&mut self, t: &Transition<'_>) -> Result<(), DqnError> {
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

    /// Fills `out` with `batch_size` transitions drawn uniformly with
    /// replacement; the draw depends only on the rng state and the buffer
    /// contents. `out` is resized only if its shape differs, so a reused batch
    /// never allocates.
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
        let d = self.obs_dim;
        for j in 0..batch_size {
            let s = rng.random_range(0..self.len());
            out.obs[j * d..(j + 1) * d].copy_from_slice(&self.obs[s * d..(s + 1) * d]);
            out.next_obs[j * d..(j + 1) * d].copy_from_slice(&self.next_obs[s * d..(s + 1) * d]);
            out.actions[j] = self.actions[s];
            out.rewards[j] = self.rewards[s];
            out.dones[j] = if self.dones[s] { 1.0 } else { 0.0 };
            out.horizons[j] = self.horizons[s];
        }
        Ok(())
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
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&b, cfg).unwrap();
        let (mut back, _): (ReplayBuffer, _) =
            bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, b);
        // The restored ring keeps overwriting in the same order.
        let mut b = b;
        b.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
        back.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
        assert_eq!(back, b);
        let (mut s1, mut s2) = (Batch::default(), Batch::default());
        b.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s1)
            .unwrap();
        back.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s2)
            .unwrap();
        assert_eq!(s1, s2);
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
}
