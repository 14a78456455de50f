//! How much a run's services hold: actors, queue depths, slice lengths, and the shared
//! memory that reserves.

use std::fmt;
use std::time::Duration;

use crate::ipc::error::IpcError;
use crate::ipc::messages::{
    EpisodeReport, LearnerStatus, TransitionHeader, TransitionRecord, WeightsHeader,
};

/// Ports beyond the actors and the learner that each service admits, for tools that
/// watch a run (a metrics tap, a weights dumper) and for a restarted learner whose dead
/// predecessor has not been reclaimed yet.
pub const SPARE_PORTS: usize = 2;

/// Transitions have exactly one reader: a second learner for the same run is refused.
pub(super) const TRANSITION_SUBSCRIBERS: usize = 1;
/// The learner holds the slices of one read pass until the pass ends; the borrow limit
/// per publisher is what makes a pass take turns between actors (see
/// `LearnerEndpoint::recv_transitions`).
pub(super) const SUBSCRIBER_BORROWED: usize = 2;
/// Weights and status are copied out and released at once: every borrowed slot costs
/// a preallocated sample per reader, and there are `max_actors` readers.
pub(super) const LATEST_BORROWED: usize = 1;
/// One sample is loaned at a time; the second covers a fill that is abandoned mid-way.
pub(crate) const PUBLISHER_LOANED: usize = 2;

/// Capacity of a run's services. Both sides must use the same values (an actor with
/// larger limits than the learner that created the services cannot open them).
///
/// The shared-memory bill is dominated by the transitions: every actor's publisher
/// preallocates, for the single learner subscriber, `transition_buffer + 2` queued or
/// borrowed slices plus 2 loans, each `max_slice_len` records of 1,520 bytes (room for
/// the largest observation layout, knn16). With the defaults (buffer 16, 256 records)
/// that is about 7.8 MB per actor, so 64 actors reserve about 500 MB of `/dev/shm`
/// (tmpfs pages are only committed when first written). See
/// [`IpcLimits::memory_bill`].
///
/// 256-record slices already amortise the per-slice cost (`cargo bench -p airsep
/// --bench ipc` moves millions of transitions per second at every length from 256 to
/// 1024), so the default keeps the bill small and the backpressure fine-grained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IpcLimits {
    /// Most actors connected at once (publishers of transitions and episodes,
    /// subscribers of weights and control, handshake clients).
    pub max_actors: usize,
    /// Transition slices the learner's subscriber queues per actor before the actor
    /// has to wait (see `send_timeout`) and then drop.
    pub transition_buffer: usize,
    /// Most records per transition slice; longer batches are split, so this bounds the
    /// memory bill exactly.
    pub max_slice_len: usize,
    /// Episode reports the learner queues per actor before reports are dropped.
    pub episode_buffer: usize,
    /// Longest time an actor waits for room in the learner's transition queue before it
    /// drops the slice and counts it; zero drops at once. Capped at one second because
    /// nothing in this module may block for long.
    pub send_timeout: Duration,
}

impl Default for IpcLimits {
    fn default() -> Self {
        Self {
            max_actors: 64,
            transition_buffer: 16,
            max_slice_len: 256,
            episode_buffer: 256,
            send_timeout: Duration::from_millis(5),
        }
    }
}

/// Shared memory a run reserves, in bytes, from [`IpcLimits::memory_bill`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryBill {
    /// Transition data segment of one actor's publisher.
    pub transitions_per_actor: usize,
    /// Episode data segment of one actor's publisher.
    pub episodes_per_actor: usize,
    /// The learner's weights data segment.
    pub weights: usize,
    /// The learner's status data segment.
    pub control: usize,
    /// Everything with `max_actors` actors connected.
    pub total: usize,
}

impl fmt::Display for MemoryBill {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mb = |b: usize| b as f64 / (1024.0 * 1024.0);
        write!(
            f,
            "transitions {:.1} MB/actor, episodes {:.2} MB/actor, weights {:.1} MB, control {:.3} MB, total {:.1} MB",
            mb(self.transitions_per_actor),
            mb(self.episodes_per_actor),
            mb(self.weights),
            mb(self.control),
            mb(self.total)
        )
    }
}

impl IpcLimits {
    /// The limits every process of a training run opens its services with: the learner
    /// and its actors must agree, so both take them from here.
    pub fn for_run() -> Self {
        Self {
            send_timeout: Duration::from_millis(200),
            ..Self::default()
        }
    }

    /// Checks the ranges: 1..=1024 actors, buffers 1..=4096, slices 1..=65536, timeout at
    /// most 1 s.
    pub fn validate(&self) -> Result<(), IpcError> {
        let counts = [
            ("max_actors", self.max_actors, 1024),
            ("transition_buffer", self.transition_buffer, 4096),
            ("max_slice_len", self.max_slice_len, 65536),
            ("episode_buffer", self.episode_buffer, 4096),
        ];
        for (name, value, most) in counts {
            if !(1..=most).contains(&value) {
                return Err(IpcError::Limits(format!(
                    "{name} {value} not in 1..={most}"
                )));
            }
        }
        if self.send_timeout > Duration::from_secs(1) {
            return Err(IpcError::Limits(format!(
                "send_timeout {:?} exceeds 1 s",
                self.send_timeout
            )));
        }
        Ok(())
    }

    /// Nodes each service admits: every actor, the learner and the spares.
    pub fn max_nodes(&self) -> usize {
        self.max_actors + 1 + SPARE_PORTS
    }

    /// Readers of weights and control: every actor plus the spares.
    pub(super) fn broadcast_subscribers(&self) -> usize {
        self.max_actors + SPARE_PORTS
    }

    /// Shared memory reserved with `max_actors` actors and a network of `num_params`
    /// weights, following iceoryx2's preallocation rule (per publisher:
    /// `max_subscribers * (buffer + borrowed) + history + loaned` samples).
    pub fn memory_bill(&self, num_params: usize) -> MemoryBill {
        let header = std::mem::size_of::<iceoryx2::service::header::publish_subscribe::Header>();
        let sample = |user_header: usize, payload: usize| header + user_header + payload;
        let transitions_per_actor = (TRANSITION_SUBSCRIBERS
            * (self.transition_buffer + SUBSCRIBER_BORROWED)
            + PUBLISHER_LOANED)
            * sample(
                std::mem::size_of::<TransitionHeader>(),
                self.max_slice_len * std::mem::size_of::<TransitionRecord>(),
            );
        let episodes_per_actor = ((1 + SPARE_PORTS) * (self.episode_buffer + SUBSCRIBER_BORROWED)
            + PUBLISHER_LOANED)
            * sample(0, std::mem::size_of::<EpisodeReport>());
        let latest_samples =
            self.broadcast_subscribers() * (1 + LATEST_BORROWED) + 1 + PUBLISHER_LOANED;
        let weights = latest_samples
            * sample(
                std::mem::size_of::<WeightsHeader>(),
                num_params * std::mem::size_of::<f32>(),
            );
        let control = latest_samples * sample(0, std::mem::size_of::<LearnerStatus>());
        MemoryBill {
            transitions_per_actor,
            episodes_per_actor,
            weights,
            control,
            total: self.max_actors * (transitions_per_actor + episodes_per_actor)
                + weights
                + control,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_checked_and_billed() {
        assert!(IpcLimits::default().validate().is_ok());
        let bad = IpcLimits {
            max_actors: 0,
            ..IpcLimits::default()
        };
        assert!(bad.validate().is_err());
        let slow = IpcLimits {
            send_timeout: Duration::from_secs(5),
            ..IpcLimits::default()
        };
        assert!(slow.validate().is_err());
        let bill = IpcLimits::default().memory_bill(11_274);
        // (16 queued + 2 borrowed) * 1 subscriber + 2 loaned = 20 slices of 256 records,
        // plus headers.
        let record = std::mem::size_of::<crate::ipc::TransitionRecord>();
        assert!(bill.transitions_per_actor > 20 * 256 * record);
        assert!(bill.transitions_per_actor < 20 * 256 * record + 20 * 4096);
        assert_eq!(
            bill.total,
            64 * (bill.transitions_per_actor + bill.episodes_per_actor)
                + bill.weights
                + bill.control
        );
        assert!(bill.to_string().contains("MB/actor"));
    }
}
