//! Service names, capacity limits and the one place where every service's
//! iceoryx2 settings are chosen, so that both sides always open identical services.

use std::fmt;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{publish_subscribe, request_response};

use super::error::IpcError;
use super::messages::{
    EpisodeReport, Hello, HelloAnswer, LearnerStatus, TransitionHeader, TransitionRecord,
    WeightsHeader,
};
use super::run_name::RunName;

/// The iceoryx2 service flavour used everywhere: inter-process, POSIX shared memory.
pub type Ipc = ipc::Service;

pub(crate) type TransitionsFactory =
    publish_subscribe::PortFactory<Ipc, [TransitionRecord], TransitionHeader>;
pub(crate) type WeightsFactory = publish_subscribe::PortFactory<Ipc, [f32], WeightsHeader>;
pub(crate) type EpisodesFactory = publish_subscribe::PortFactory<Ipc, EpisodeReport, ()>;
pub(crate) type ControlFactory = publish_subscribe::PortFactory<Ipc, LearnerStatus, ()>;
pub(crate) type HelloFactory = request_response::PortFactory<Ipc, Hello, (), HelloAnswer, ()>;

/// Prefix of every service and node name of this project.
pub const NAME_PREFIX: &str = "airsep";

/// Ports beyond the actors and the learner that each service admits, for tools that
/// watch a run (a metrics tap, a weights dumper) and for a restarted learner whose dead
/// predecessor has not been reclaimed yet.
pub const SPARE_PORTS: usize = 2;

/// Transitions have exactly one reader: a second learner for the same run is refused.
const TRANSITION_SUBSCRIBERS: usize = 1;
/// The learner holds the slices of one read pass until the pass ends; the borrow limit
/// per publisher is what makes a pass take turns between actors (see
/// `LearnerEndpoint::recv_transitions`).
const SUBSCRIBER_BORROWED: usize = 2;
/// Weights and status are copied out and released at once: every borrowed slot costs
/// a preallocated sample per reader, and there are `max_actors` readers.
const LATEST_BORROWED: usize = 1;
/// One sample is loaned at a time; the second covers a fill that is abandoned mid-way.
pub(crate) const PUBLISHER_LOANED: usize = 2;

/// The services of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// Actors to learner: slices of [`TransitionRecord`].
    Transitions,
    /// Learner to actors: the newest weights.
    Weights,
    /// Actors to learner: one [`EpisodeReport`] per finished episode.
    Episodes,
    /// Learner to actors: [`LearnerStatus`] heartbeat and stop request.
    Control,
    /// Actor to learner request, learner answer: the [`Hello`] handshake.
    Hello,
}

impl ServiceKind {
    /// Every service of a run.
    pub const ALL: [ServiceKind; 5] = [
        Self::Transitions,
        Self::Weights,
        Self::Episodes,
        Self::Control,
        Self::Hello,
    ];

    /// Last component of the service name.
    pub fn suffix(self) -> &'static str {
        match self {
            Self::Transitions => "transitions",
            Self::Weights => "weights",
            Self::Episodes => "episodes",
            Self::Control => "control",
            Self::Hello => "hello",
        }
    }
}

/// Full service name, `airsep/RUN/KIND`.
pub fn service_name(run: &RunName, kind: ServiceKind) -> String {
    format!("{NAME_PREFIX}/{run}/{}", kind.suffix())
}

/// Node name of the learner of a run, `airsep/RUN/learner`.
pub fn learner_node_name(run: &RunName) -> String {
    format!("{NAME_PREFIX}/{run}/learner")
}

/// Node name of an actor, `airsep/RUN/actor/ID`.
pub fn actor_node_name(run: &RunName, actor_id: u32) -> String {
    format!("{NAME_PREFIX}/{run}/actor/{actor_id}")
}

/// The part a node plays in a run, as read back from its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeRole {
    /// The learner.
    Learner,
    /// An actor with its id.
    Actor(u32),
    /// Any other `airsep/RUN/...` node (a tool).
    Other,
}

/// Splits a node name made by this module into run and role; None for foreign nodes.
pub fn parse_node_name(name: &str) -> Option<(RunName, NodeRole)> {
    let rest = name.strip_prefix(NAME_PREFIX)?.strip_prefix('/')?;
    let (run, role) = rest.split_once('/')?;
    let run = RunName::new(run).ok()?;
    let role = match role.split_once('/') {
        None if role == "learner" => NodeRole::Learner,
        Some(("actor", id)) => id.parse().map(NodeRole::Actor).unwrap_or(NodeRole::Other),
        _ => NodeRole::Other,
    };
    Some((run, role))
}

/// The full names of a run's services, kept for error messages.
#[derive(Debug, Clone)]
pub(crate) struct ServiceNames {
    pub transitions: String,
    pub weights: String,
    pub episodes: String,
    pub control: String,
    pub hello: String,
}

impl ServiceNames {
    pub fn new(run: &RunName) -> Self {
        Self {
            transitions: service_name(run, ServiceKind::Transitions),
            weights: service_name(run, ServiceKind::Weights),
            episodes: service_name(run, ServiceKind::Episodes),
            control: service_name(run, ServiceKind::Control),
            hello: service_name(run, ServiceKind::Hello),
        }
    }
}

/// Capacity of a run's services. Both sides must use the same values (an actor with
/// larger limits than the learner that created the services cannot open them).
///
/// The shared-memory bill is dominated by the transitions: every actor's publisher
/// preallocates, for the single learner subscriber, `transition_buffer + 2` queued or
/// borrowed slices plus 2 loans, each `max_slice_len` records of 336 bytes. With the
/// defaults (buffer 16, 256 records) that is about 1.7 MB per actor, so 64 actors
/// reserve about 110 MB of `/dev/shm` (tmpfs pages are only committed when first written). See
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
        let check = |ok: bool, msg: String| {
            if ok {
                Ok(())
            } else {
                Err(IpcError::Limits(msg))
            }
        };
        check(
            (1..=1024).contains(&self.max_actors),
            format!("max_actors {} not in 1..=1024", self.max_actors),
        )?;
        check(
            (1..=4096).contains(&self.transition_buffer),
            format!(
                "transition_buffer {} not in 1..=4096",
                self.transition_buffer
            ),
        )?;
        check(
            (1..=65536).contains(&self.max_slice_len),
            format!("max_slice_len {} not in 1..=65536", self.max_slice_len),
        )?;
        check(
            (1..=4096).contains(&self.episode_buffer),
            format!("episode_buffer {} not in 1..=4096", self.episode_buffer),
        )?;
        check(
            self.send_timeout <= Duration::from_secs(1),
            format!("send_timeout {:?} exceeds 1 s", self.send_timeout),
        )
    }

    /// Nodes each service admits: every actor, the learner and the spares.
    pub fn max_nodes(&self) -> usize {
        self.max_actors + 1 + SPARE_PORTS
    }

    /// Readers of weights and control: every actor plus the spares.
    fn broadcast_subscribers(&self) -> usize {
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

fn iox_service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::service(name, "building the service name", e))
}

/// Creates a node that leaves SIGINT/SIGTERM alone: the binaries own signal handling
/// (graceful stop with a final checkpoint), and iceoryx2's default handler would
/// swallow those signals silently.
pub(crate) fn create_node(name: &str) -> Result<Node<Ipc>, IpcError> {
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::node(name, "building the node name", e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| IpcError::node(name, "creating the node", e))
}

/// Transitions: safe overflow off, so a full learner queue makes the actor wait up to
/// `send_timeout` and then drop (and count) instead of silently replacing old slices.
pub(crate) fn open_transitions(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<TransitionsFactory, IpcError> {
    node.service_builder(&iox_service_name(name)?)
        .publish_subscribe::<[TransitionRecord]>()
        .user_header::<TransitionHeader>()
        .enable_safe_overflow(false)
        .history_size(0)
        .subscriber_max_buffer_size(limits.transition_buffer)
        .subscriber_max_borrowed_samples(SUBSCRIBER_BORROWED)
        .max_publishers(limits.max_actors)
        .max_subscribers(TRANSITION_SUBSCRIBERS)
        .max_nodes(limits.max_nodes())
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

/// Latest weights: history 1 and a one-slot overflowing queue, so a reader always
/// holds the newest version and a late joiner gets it on the next update_connections.
pub(crate) fn open_weights(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<WeightsFactory, IpcError> {
    node.service_builder(&iox_service_name(name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(LATEST_BORROWED)
        .max_publishers(1 + SPARE_PORTS)
        .max_subscribers(limits.broadcast_subscribers())
        .max_nodes(limits.max_nodes())
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

/// Episode reports: no overflow, so a report that finds the queue full is counted as
/// dropped by the actor rather than overwriting an older one unnoticed.
pub(crate) fn open_episodes(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<EpisodesFactory, IpcError> {
    node.service_builder(&iox_service_name(name)?)
        .publish_subscribe::<EpisodeReport>()
        .enable_safe_overflow(false)
        .history_size(0)
        .subscriber_max_buffer_size(limits.episode_buffer)
        .subscriber_max_borrowed_samples(SUBSCRIBER_BORROWED)
        .max_publishers(limits.max_actors)
        .max_subscribers(1 + SPARE_PORTS)
        .max_nodes(limits.max_nodes())
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

/// Learner status: latest value wins, like the weights.
pub(crate) fn open_control(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<ControlFactory, IpcError> {
    node.service_builder(&iox_service_name(name)?)
        .publish_subscribe::<LearnerStatus>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(LATEST_BORROWED)
        .max_publishers(1 + SPARE_PORTS)
        .max_subscribers(limits.broadcast_subscribers())
        .max_nodes(limits.max_nodes())
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

/// Handshake: request-response so each answer reaches only the actor that asked.
pub(crate) fn open_hello(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<HelloFactory, IpcError> {
    node.service_builder(&iox_service_name(name)?)
        .request_response::<Hello, HelloAnswer>()
        .max_clients(limits.broadcast_subscribers())
        .max_servers(1 + SPARE_PORTS)
        .max_nodes(limits.max_nodes())
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::run_name::{MAX_RUN_NAME_LEN, RunNameError};

    #[test]
    fn run_names_are_validated() {
        assert!(RunName::new("run_01-b").is_ok());
        assert_eq!(RunName::new(""), Err(RunNameError::Empty));
        assert!(matches!(
            RunName::new("a/b"),
            Err(RunNameError::BadChar {
                ch: '/',
                position: 1,
                ..
            })
        ));
        assert!(matches!(
            RunName::new("é"),
            Err(RunNameError::BadChar {
                ch: 'é',
                position: 0,
                ..
            })
        ));
        assert!(RunName::new(&"x".repeat(MAX_RUN_NAME_LEN)).is_ok());
        let err = RunName::new(&"x".repeat(MAX_RUN_NAME_LEN + 1)).expect_err("too long");
        assert!(err.to_string().contains("65 characters"), "{err}");
        let err = RunName::new("my run").expect_err("space");
        assert!(err.to_string().contains("' ' at position 2"), "{err}");
    }

    #[test]
    fn names_follow_the_run() {
        let run = RunName::new("r1").expect("valid");
        assert_eq!(
            service_name(&run, ServiceKind::Transitions),
            "airsep/r1/transitions"
        );
        assert_eq!(service_name(&run, ServiceKind::Hello), "airsep/r1/hello");
        assert_eq!(
            parse_node_name(&actor_node_name(&run, 7)),
            Some((run.clone(), NodeRole::Actor(7)))
        );
        assert_eq!(
            parse_node_name(&learner_node_name(&run)),
            Some((run.clone(), NodeRole::Learner))
        );
        assert_eq!(parse_node_name("other/r1/learner"), None);
        assert_eq!(
            parse_node_name("airsep/r1/tool"),
            Some((run, NodeRole::Other))
        );
    }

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
        // (16 queued + 2 borrowed) * 1 subscriber + 2 loaned = 20 slices of 256 records
        // of 332 bytes, plus headers.
        assert!(bill.transitions_per_actor > 20 * 256 * 332);
        assert!(bill.transitions_per_actor < 20 * 256 * 332 + 20 * 4096);
        assert_eq!(
            bill.total,
            64 * (bill.transitions_per_actor + bill.episodes_per_actor)
                + bill.weights
                + bill.control
        );
        assert!(bill.to_string().contains("MB/actor"));
    }
}
