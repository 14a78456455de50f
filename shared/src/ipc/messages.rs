//! Plain fixed-layout messages exchanged between actors and the learner.
//!
//! Every type is `#[repr(C)]` without implicit padding, so the bytes in shared memory
//! are the same in every process (and could cross a Zenoh gateway unchanged). The
//! iceoryx2 type names carry a version: a process built with a different layout
//! fails to open the service instead of reading garbage.

use std::fmt;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::metrics::EpisodeMetrics;

/// Room for one observation in a [`TransitionRecord`]: thesis35 uses 35, boundary40 40,
/// knn8 99 and knn16 187 (the record is fixed-size, so every run pays for the largest
/// layout: 1.5 KB a transition, which shared memory carries without a copy).
pub const MAX_OBS_DIM: usize = 188;

/// Version of the message formats in this module; part of the [`Hello`] handshake.
/// Version 4: `EpisodeReport` carries the `EpisodeMetrics` record and the sender's incarnation.
/// Version 5: `TransitionRecord` holds 188 floats per observation (the knn layouts).
pub const IPC_FORMAT_VERSION: u32 = 5;

/// Longest observation layout name a [`Hello`] can carry, in bytes.
pub const MAX_LAYOUT_NAME: usize = 16;

/// Most network layers (input and output included) a [`Hello`] can describe.
pub const MAX_LAYERS: usize = 8;

/// Longest refusal reason a [`HelloAnswer`] can carry, in bytes.
pub const MAX_REASON: usize = 128;

/// One (s, a, r, s', done) transition of one flight, with its n-step horizon and the
/// replay priority the actor computed for it.
///
/// Only the first `obs_dim` floats of `obs` and `next_obs` are meaningful (`obs_dim` is
/// agreed in the [`Hello`] handshake); the rest are zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("airsep::TransitionRecord/v3")]
pub struct TransitionRecord {
    /// Observation before the action.
    pub obs: [f32; MAX_OBS_DIM],
    /// Observation after the action.
    pub next_obs: [f32; MAX_OBS_DIM],
    /// Reward of the step.
    pub reward: f32,
    /// Action index taken.
    pub action: u8,
    /// 1 when the flight's episode ended within the horizon (terminal), else 0.
    pub done: u8,
    /// Steps between `obs` and `next_obs` (n-step returns; 1 for one-step).
    pub horizon: u8,
    /// Explicit padding so the layout has no hidden bytes.
    pub _pad: u8,
    /// Policy version that chose the action (low 32 bits of the weights version).
    pub policy_version: u32,
    /// Initial replay priority (|TD error| by the actor's network); 0 when the run does
    /// not prioritise, and the learner then uses its largest priority.
    pub priority: f32,
}

impl Default for TransitionRecord {
    fn default() -> Self {
        Self {
            obs: [0.0; MAX_OBS_DIM],
            next_obs: [0.0; MAX_OBS_DIM],
            reward: 0.0,
            action: 0,
            done: 0,
            horizon: 1,
            _pad: 0,
            policy_version: 0,
            priority: 0.0,
        }
    }
}

impl TransitionRecord {
    /// Builds a record from observation slices (each at most [`MAX_OBS_DIM`] long; longer
    /// slices are cut, which [`Hello`] negotiation prevents in practice).
    pub fn new(
        obs: &[f32],
        action: u8,
        reward: f32,
        next_obs: &[f32],
        done: bool,
        policy_version: u32,
    ) -> Self {
        let mut r = Self {
            reward,
            action,
            done: u8::from(done),
            policy_version,
            ..Self::default()
        };
        let n = obs.len().min(MAX_OBS_DIM);
        r.obs[..n].copy_from_slice(&obs[..n]);
        let n = next_obs.len().min(MAX_OBS_DIM);
        r.next_obs[..n].copy_from_slice(&next_obs[..n]);
        r
    }

    /// A record of an n-step transition with its initial replay priority.
    pub fn from_transition(
        t: &crate::dqn::Transition<'_>,
        priority: f32,
        policy_version: u32,
    ) -> Self {
        let mut r = Self::new(
            t.obs,
            t.action,
            t.reward,
            t.next_obs,
            t.done,
            policy_version,
        );
        r.horizon = t.horizon;
        r.priority = priority;
        r
    }

    /// The transition, borrowed, with observations cut to `obs_dim` floats.
    pub fn transition(&self, obs_dim: usize) -> crate::dqn::Transition<'_> {
        let d = obs_dim.min(MAX_OBS_DIM);
        crate::dqn::Transition {
            obs: &self.obs[..d],
            action: self.action,
            reward: self.reward,
            next_obs: &self.next_obs[..d],
            done: self.is_done(),
            horizon: self.horizon,
        }
    }

    /// True when the transition is terminal.
    pub fn is_done(&self) -> bool {
        self.done != 0
    }
}

/// User header of one slice of transitions.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("airsep::TransitionHeader/v2")]
pub struct TransitionHeader {
    /// Actor that flew the transitions.
    pub actor_id: u32,
    /// Number of records in the slice.
    pub count: u32,
    /// Weights version of the policy that produced them.
    pub policy_version: u64,
    /// Per-actor batch counter, incremented for every batch the actor tried to send
    /// (dropped ones included), so the learner sees gaps.
    pub sequence: u64,
    /// The sending actor process's incarnation (see [`Hello::incarnation`]).
    pub incarnation: u64,
}

/// User header of the latest weights slice.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("airsep::WeightsHeader/v1")]
pub struct WeightsHeader {
    /// Monotonic weights version (the policy version actors report back).
    pub version: u64,
    /// Number of f32 parameters in the slice.
    pub num_params: u32,
    /// Explicit padding so the layout has no hidden bytes.
    pub _pad: u32,
}

/// One finished episode, from an actor to the learner: who flew it, when, and its
/// [`EpisodeMetrics`] exactly as the simulator recorded them.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("airsep::EpisodeReport/v3")]
pub struct EpisodeReport {
    /// Episode counter of the actor.
    pub episode: u64,
    /// Environment steps the actor has taken so far.
    pub env_steps: u64,
    /// Weights version that flew the episode.
    pub policy_version: u64,
    /// The sending actor process's incarnation (see [`Hello::incarnation`]): the
    /// learner credits `env_steps` per (actor id, incarnation), so two processes (or
    /// two lives) of one id never have their running totals mixed.
    pub incarnation: u64,
    /// Actor that flew the episode.
    pub actor_id: u32,
    /// Exploration rate at the end of the episode.
    pub epsilon: f32,
    /// What the episode measured.
    pub metrics: EpisodeMetrics,
}

/// Learner status broadcast to actors: heartbeat and the latched stop request.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("airsep::LearnerStatus/v1")]
pub struct LearnerStatus {
    /// Counter of status messages sent by this learner.
    pub sequence: u64,
    /// Sender's wall clock in ms since the Unix epoch (same machine, same clock).
    pub unix_time_ms: u64,
    /// Newest weights version published.
    pub weights_version: u64,
    /// 1 once the learner asked every actor to stop; never goes back to 0.
    pub stop: u32,
    /// Explicit padding so the layout has no hidden bytes.
    pub _pad: u32,
}

/// Description of one side of the actor/learner handshake.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("airsep::Hello/v2")]
pub struct Hello {
    /// [`IPC_FORMAT_VERSION`] of the sender.
    pub format_version: u32,
    /// Actor id (the learner sends 0 in its own description).
    pub actor_id: u32,
    /// Observation layout name, UTF-8, zero padded (e.g. `thesis35`).
    pub obs_layout: [u8; MAX_LAYOUT_NAME],
    /// Observation length in floats.
    pub obs_dim: u32,
    /// Number of discrete actions.
    pub num_actions: u32,
    /// Number of valid entries in `layers`.
    pub layer_count: u32,
    /// Network layer sizes, input first, output last.
    pub layers: [u32; MAX_LAYERS],
    /// Process id of the sender (0: unknown), so the learner can tell this actor from
    /// another live process of the same id.
    pub pid: u32,
    /// The actor process's incarnation: chosen at connection, different for every
    /// process and every restart; stamped on all it sends.
    pub incarnation: u64,
    /// [`crate::run_config::RunConfig::digest`] of the sender's effective `[sim]`,
    /// `[dqn]` and seed (0 when not from a run configuration).
    pub config_digest: u64,
}

/// Why a [`Hello`] could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HelloError {
    /// The layout name does not fit the fixed field.
    #[error("observation layout name `{0}` is longer than {MAX_LAYOUT_NAME} bytes")]
    LayoutNameTooLong(String),
    /// Too many layers for the fixed field.
    #[error("network has {0} layers, at most {MAX_LAYERS} fit the handshake")]
    TooManyLayers(usize),
    /// The observation does not fit a [`TransitionRecord`].
    #[error("obs_dim {0} exceeds MAX_OBS_DIM {MAX_OBS_DIM}")]
    ObsTooLarge(u32),
    /// Actions are sent as u8.
    #[error("num_actions {0} does not fit the u8 action field")]
    TooManyActions(u32),
}

impl Hello {
    /// Describes a process with the current [`IPC_FORMAT_VERSION`].
    pub fn new(
        actor_id: u32,
        obs_layout: &str,
        obs_dim: u32,
        num_actions: u32,
        layers: &[u32],
    ) -> Result<Self, HelloError> {
        let name = obs_layout.as_bytes();
        if name.len() > MAX_LAYOUT_NAME {
            return Err(HelloError::LayoutNameTooLong(obs_layout.to_owned()));
        }
        if layers.len() > MAX_LAYERS {
            return Err(HelloError::TooManyLayers(layers.len()));
        }
        if obs_dim as usize > MAX_OBS_DIM {
            return Err(HelloError::ObsTooLarge(obs_dim));
        }
        if num_actions > u32::from(u8::MAX) + 1 {
            return Err(HelloError::TooManyActions(num_actions));
        }
        let mut h = Self {
            format_version: IPC_FORMAT_VERSION,
            actor_id,
            obs_dim,
            num_actions,
            layer_count: layers.len() as u32,
            ..Self::default()
        };
        h.obs_layout[..name.len()].copy_from_slice(name);
        h.layers[..layers.len()].copy_from_slice(layers);
        Ok(h)
    }

    /// The layout name as text (invalid UTF-8 is replaced, trailing zeros removed).
    pub fn layout_name(&self) -> String {
        let end = self
            .obs_layout
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(MAX_LAYOUT_NAME);
        String::from_utf8_lossy(&self.obs_layout[..end]).into_owned()
    }

    /// The valid layer sizes.
    pub fn layers(&self) -> &[u32] {
        let n = (self.layer_count as usize).min(MAX_LAYERS);
        &self.layers[..n]
    }
}

/// One field that differs between two [`Hello`]s.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// Field name as in [`Hello`].
    pub field: &'static str,
    /// Value on the expecting side (usually the learner).
    pub expected: String,
    /// Value on the other side (usually the actor).
    pub found: String,
}

/// The [`Hello`]s of two processes disagree; Display names every differing field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Every field that differs, in declaration order.
    pub differences: Vec<Difference>,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("incompatible peer: ")?;
        for (i, d) in self.differences.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{} expected {}, found {}", d.field, d.expected, d.found)?;
        }
        Ok(())
    }
}

impl std::error::Error for Mismatch {}

/// Checks that `found` can talk to `expected`: same format version, observation layout
/// and size, action count and network shape. Actor ids are not compared.
pub fn check_compat(expected: &Hello, found: &Hello) -> Result<(), Mismatch> {
    let mut differences = Vec::new();
    let mut cmp = |field: &'static str, a: String, b: String| {
        if a != b {
            differences.push(Difference {
                field,
                expected: a,
                found: b,
            });
        }
    };
    cmp(
        "format_version",
        expected.format_version.to_string(),
        found.format_version.to_string(),
    );
    cmp(
        "obs_layout",
        format!("{:?}", expected.layout_name()),
        format!("{:?}", found.layout_name()),
    );
    cmp(
        "obs_dim",
        expected.obs_dim.to_string(),
        found.obs_dim.to_string(),
    );
    cmp(
        "num_actions",
        expected.num_actions.to_string(),
        found.num_actions.to_string(),
    );
    cmp(
        "layers",
        format!("{:?}", expected.layers()),
        format!("{:?}", found.layers()),
    );
    cmp(
        "config_digest (of [sim], [dqn] and seed: the actor's configuration differs from the run's config.toml)",
        format!("{:016x}", expected.config_digest),
        format!("{:016x}", found.config_digest),
    );
    if differences.is_empty() {
        Ok(())
    } else {
        Err(Mismatch { differences })
    }
}

/// The learner's answer to a [`Hello`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("airsep::HelloAnswer/v2")]
pub struct HelloAnswer {
    /// Newest weights version the learner has published (0: none yet).
    pub weights_version: u64,
    /// 1 when the actor may proceed.
    pub accepted: u32,
    /// Valid bytes in `reason`.
    pub reason_len: u32,
    /// The learner's own description.
    pub learner: Hello,
    /// Refusal reason, UTF-8 (cut at a character boundary when too long).
    pub reason: [u8; MAX_REASON],
    /// Explicit padding so the layout has no hidden bytes.
    pub _pad: [u8; 8],
}

impl HelloAnswer {
    /// An acceptance carrying the learner's description.
    pub fn accept(learner: Hello, weights_version: u64) -> Self {
        Self {
            weights_version,
            accepted: 1,
            reason_len: 0,
            learner,
            reason: [0; MAX_REASON],
            _pad: [0; 8],
        }
    }

    /// A refusal with a reason (cut to [`MAX_REASON`] bytes).
    pub fn refuse(learner: Hello, weights_version: u64, reason: &str) -> Self {
        let mut end = reason.len().min(MAX_REASON);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        let mut a = Self::accept(learner, weights_version);
        a.accepted = 0;
        a.reason[..end].copy_from_slice(&reason.as_bytes()[..end]);
        a.reason_len = end as u32;
        a
    }

    /// True when the actor was accepted.
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    /// The refusal reason as text (empty when accepted).
    pub fn reason_text(&self) -> String {
        let n = (self.reason_len as usize).min(MAX_REASON);
        String::from_utf8_lossy(&self.reason[..n]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hello(layers: &[u32]) -> Hello {
        Hello::new(3, "thesis35", 35, 10, layers).expect("valid hello")
    }

    #[test]
    fn layouts_have_no_hidden_padding() {
        // A hidden padding byte would carry garbage and break byte-wise equality across
        // processes; the explicit `_pad` fields make the sizes add up exactly.
        assert_eq!(
            std::mem::size_of::<TransitionRecord>(),
            2 * 4 * MAX_OBS_DIM + 16
        );
        assert_eq!(std::mem::size_of::<TransitionHeader>(), 32);
        assert_eq!(std::mem::size_of::<WeightsHeader>(), 16);
        // The record carried as it is: 6 f64, NUM_ACTIONS u64, 12 u32 (padding included).
        assert_eq!(
            std::mem::size_of::<EpisodeMetrics>(),
            6 * 8 + 8 * crate::sim::NUM_ACTIONS + 12 * 4
        );
        assert_eq!(
            std::mem::size_of::<EpisodeReport>(),
            4 * 8 + 2 * 4 + std::mem::size_of::<EpisodeMetrics>()
        );
        assert_eq!(std::mem::size_of::<LearnerStatus>(), 32);
        assert_eq!(
            std::mem::size_of::<Hello>(),
            4 * 6 + MAX_LAYOUT_NAME + 4 * MAX_LAYERS + 2 * 8
        );
        assert_eq!(
            std::mem::size_of::<HelloAnswer>(),
            16 + std::mem::size_of::<Hello>() + MAX_REASON + 8
        );
    }

    #[test]
    fn compatible_hellos_pass_and_ignore_actor_id() {
        let a = hello(&[35, 64, 64, 64, 10]);
        let mut b = a;
        b.actor_id = 9;
        assert_eq!(check_compat(&a, &b), Ok(()));
        assert_eq!(a.layout_name(), "thesis35");
        assert_eq!(a.layers(), &[35, 64, 64, 64, 10]);
    }

    #[test]
    fn mismatch_names_every_differing_field() {
        let learner = hello(&[35, 64, 64, 64, 10]);
        let mut actor = Hello::new(1, "wide40", 40, 10, &[40, 128, 10]).expect("valid hello");
        actor.format_version = IPC_FORMAT_VERSION + 1;
        let err = check_compat(&learner, &actor).expect_err("must differ");
        let fields: Vec<_> = err.differences.iter().map(|d| d.field).collect();
        assert_eq!(
            fields,
            ["format_version", "obs_layout", "obs_dim", "layers"]
        );
        let msg = err.to_string();
        assert!(msg.contains("obs_dim expected 35, found 40"), "{msg}");
        assert!(
            msg.contains("obs_layout expected \"thesis35\", found \"wide40\""),
            "{msg}"
        );
        assert!(
            msg.contains("layers expected [35, 64, 64, 64, 10], found [40, 128, 10]"),
            "{msg}"
        );
        let want = format!(
            "format_version expected {IPC_FORMAT_VERSION}, found {}",
            IPC_FORMAT_VERSION + 1
        );
        assert!(msg.contains(&want), "{msg}");
        assert!(!msg.contains("num_actions"), "{msg}");
    }

    #[test]
    fn hello_rejects_oversized_fields() {
        assert!(matches!(
            Hello::new(0, "a-name-longer-than-16", 35, 10, &[35, 10]),
            Err(HelloError::LayoutNameTooLong(_))
        ));
        assert_eq!(
            Hello::new(0, "x", 35, 10, &[1; 9]),
            Err(HelloError::TooManyLayers(9))
        );
        let over = MAX_OBS_DIM as u32 + 1;
        assert_eq!(
            Hello::new(0, "x", over, 10, &[over, 10]),
            Err(HelloError::ObsTooLarge(over))
        );
    }

    #[test]
    fn refusal_reason_is_cut_at_a_char_boundary() {
        let long = "é".repeat(100);
        let a = HelloAnswer::refuse(Hello::default(), 0, &long);
        assert!(!a.is_accepted());
        assert!(a.reason_len as usize <= MAX_REASON);
        assert_eq!(a.reason_text(), "é".repeat(64));
    }

    #[test]
    fn record_constructor_pads_with_zeros() {
        let r = TransitionRecord::new(&[1.0; 35], 4, -0.5, &[2.0; 35], true, 7);
        assert_eq!(r.obs[34], 1.0);
        assert_eq!(r.obs[35], 0.0);
        assert_eq!(r.next_obs[34], 2.0);
        assert!(r.is_done());
        assert_eq!((r.action, r.policy_version, r.horizon), (4, 7, 1));
        let t = crate::dqn::Transition {
            horizon: 3,
            ..r.transition(35)
        };
        let back = TransitionRecord::from_transition(&t, 0.25, 9);
        assert_eq!(
            (back.horizon, back.priority, back.policy_version),
            (3, 0.25, 9)
        );
        assert_eq!(back.transition(35), t);
    }
}
