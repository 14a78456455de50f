//! The one place where every service's iceoryx2 settings are chosen: the learner and the
//! actors both open through these functions, so their settings cannot differ.

use std::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use iceoryx2::service::port_factory::{publish_subscribe, request_response};

use super::Ipc;
use super::limits::{
    IpcLimits, LATEST_BORROWED, SPARE_PORTS, SUBSCRIBER_BORROWED, TRANSITION_SUBSCRIBERS,
};
use crate::ipc::error::IpcError;
use crate::ipc::messages::{
    EpisodeReport, Hello, HelloAnswer, LearnerStatus, TransitionHeader, TransitionRecord,
    WeightsHeader,
};

pub(crate) type TransitionsFactory =
    publish_subscribe::PortFactory<Ipc, [TransitionRecord], TransitionHeader>;
pub(crate) type WeightsFactory = publish_subscribe::PortFactory<Ipc, [f32], WeightsHeader>;
pub(crate) type EpisodesFactory = publish_subscribe::PortFactory<Ipc, EpisodeReport, ()>;
pub(crate) type ControlFactory = publish_subscribe::PortFactory<Ipc, LearnerStatus, ()>;
pub(crate) type HelloFactory = request_response::PortFactory<Ipc, Hello, (), HelloAnswer, ()>;

/// How a publish-subscribe service delivers: the two kinds this project has.
#[derive(Debug, Clone, Copy)]
enum Delivery {
    /// Many actors publish into the learner's queue of `buffer` samples for each of
    /// `subscribers` readers; a full queue refuses (no overflow), so the publisher
    /// waits or counts a drop instead of overwriting older data unnoticed.
    Queue { buffer: usize, subscribers: usize },
    /// The learner publishes one value every actor reads: history 1 and a one-slot
    /// overflowing queue, so a reader always holds the newest version and a late joiner
    /// gets it on its next `update_connections`.
    Latest,
}

/// Applies `delivery` and `limits` to a publish-subscribe builder. The payload types
/// differ per service (and iceoryx2 has a separate `open_or_create` for slices), so the
/// caller finishes with [`opened`].
fn configure<P, H>(
    builder: PubSubBuilder<P, H, Ipc>,
    delivery: Delivery,
    limits: &IpcLimits,
) -> PubSubBuilder<P, H, Ipc>
where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    let builder = match delivery {
        Delivery::Queue {
            buffer,
            subscribers,
        } => builder
            .enable_safe_overflow(false)
            .history_size(0)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(SUBSCRIBER_BORROWED)
            .max_publishers(limits.max_actors)
            .max_subscribers(subscribers),
        Delivery::Latest => builder
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(LATEST_BORROWED)
            .max_publishers(1 + SPARE_PORTS)
            .max_subscribers(limits.broadcast_subscribers()),
    };
    builder.max_nodes(limits.max_nodes())
}

/// The result of `open_or_create` with the service named in the error.
fn opened<T, E: std::fmt::Display>(name: &str, result: Result<T, E>) -> Result<T, IpcError> {
    result.map_err(|e| IpcError::service(name, "opening or creating", e))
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

/// Transitions: a queue with one reader, so a full learner queue makes the actor wait up
/// to `send_timeout` and then drop (and count) instead of silently replacing old slices.
pub(crate) fn open_transitions(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<TransitionsFactory, IpcError> {
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .publish_subscribe::<[TransitionRecord]>()
        .user_header::<TransitionHeader>();
    let delivery = Delivery::Queue {
        buffer: limits.transition_buffer,
        subscribers: TRANSITION_SUBSCRIBERS,
    };
    opened(name, configure(builder, delivery, limits).open_or_create())
}

/// Latest weights: the newest version wins.
pub(crate) fn open_weights(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<WeightsFactory, IpcError> {
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>();
    opened(
        name,
        configure(builder, Delivery::Latest, limits).open_or_create(),
    )
}

/// Episode reports: a queue the learner and the spare tools read, so a report that finds
/// it full is counted as dropped by the actor rather than overwriting an older one.
pub(crate) fn open_episodes(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<EpisodesFactory, IpcError> {
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .publish_subscribe::<EpisodeReport>();
    let delivery = Delivery::Queue {
        buffer: limits.episode_buffer,
        subscribers: 1 + SPARE_PORTS,
    };
    opened(name, configure(builder, delivery, limits).open_or_create())
}

/// Learner status: latest value wins, like the weights.
pub(crate) fn open_control(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<ControlFactory, IpcError> {
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .publish_subscribe::<LearnerStatus>();
    opened(
        name,
        configure(builder, Delivery::Latest, limits).open_or_create(),
    )
}

/// Handshake: request-response so each answer reaches only the actor that asked.
pub(crate) fn open_hello(
    node: &Node<Ipc>,
    name: &str,
    limits: &IpcLimits,
) -> Result<HelloFactory, IpcError> {
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .request_response::<Hello, HelloAnswer>()
        .max_clients(limits.broadcast_subscribers())
        .max_servers(1 + SPARE_PORTS)
        .max_nodes(limits.max_nodes())
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2);
    opened(name, builder.open_or_create())
}
