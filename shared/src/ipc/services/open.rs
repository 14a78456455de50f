//! The one place where every service's iceoryx2 settings are chosen: the learner and the
//! actors both open through these functions, so their settings cannot differ.

use std::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PubSubBuilder, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{publish_subscribe, request_response};

use super::limits::{
    IpcLimits, LATEST_BORROWED, SPARE_PORTS, SUBSCRIBER_BORROWED, TRANSITION_SUBSCRIBERS,
};
use crate::ipc::error::IpcError;
use crate::ipc::messages::{
    EpisodeReport, Hello, HelloAnswer, LearnerStatus, TransitionHeader, TransitionRecord,
    WeightsHeader,
};

/// The iceoryx2 service flavour used everywhere: inter-process, POSIX shared memory.
pub type Ipc = ipc::Service;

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

/// Opens (or creates) the publish-subscribe service `name` with `delivery` and `limits`.
fn open_pub_sub<P, H>(
    node: &Node<Ipc>,
    name: &str,
    delivery: Delivery,
    limits: &IpcLimits,
) -> Result<publish_subscribe::PortFactory<Ipc, P, H>, IpcError>
where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
    PubSubBuilder<P, H, Ipc>: OpenOrCreate<Factory = publish_subscribe::PortFactory<Ipc, P, H>>,
{
    let builder = node
        .service_builder(&iox_service_name(name)?)
        .publish_subscribe::<P>()
        .user_header::<H>();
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
    builder
        .max_nodes(limits.max_nodes())
        .open()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}

/// iceoryx2's `open_or_create`, which it defines apart for fixed-size and slice payloads,
/// as one method a generic function can call.
trait OpenOrCreate {
    /// The opened service.
    type Factory;
    /// Why it could not be opened.
    type Error: std::fmt::Display;
    /// Opens the service, creating it if it does not exist yet.
    fn open(self) -> Result<Self::Factory, Self::Error>;
}

impl<P, H> OpenOrCreate for PubSubBuilder<P, H, Ipc>
where
    P: Debug + IceoryxSend + ZeroCopySend,
    H: Debug + ZeroCopySend,
{
    type Factory = publish_subscribe::PortFactory<Ipc, P, H>;
    type Error = PublishSubscribeOpenOrCreateError;
    fn open(self) -> Result<Self::Factory, Self::Error> {
        self.open_or_create()
    }
}

impl<P, H> OpenOrCreate for PubSubBuilder<[P], H, Ipc>
where
    P: Debug + IceoryxSend + ZeroCopySend,
    H: Debug + ZeroCopySend,
{
    type Factory = publish_subscribe::PortFactory<Ipc, [P], H>;
    type Error = PublishSubscribeOpenOrCreateError;
    fn open(self) -> Result<Self::Factory, Self::Error> {
        self.open_or_create()
    }
}

/// One opener per publish-subscribe service, each with its delivery: the table the
/// learner and the actors both open from.
macro_rules! pub_sub_openers {
    ($($(#[doc = $doc:literal])* $opener:ident -> $factory:ident: |$limits:ident| $delivery:expr;)*) => {
        $(
            $(#[doc = $doc])*
            pub(crate) fn $opener(
                node: &Node<Ipc>,
                name: &str,
                $limits: &IpcLimits,
            ) -> Result<$factory, IpcError> {
                open_pub_sub(node, name, $delivery, $limits)
            }
        )*
    };
}

pub_sub_openers! {
    /// Transitions: a queue with one reader, so a full learner queue makes the actor wait
    /// up to `send_timeout` and then drop (and count) instead of replacing old slices.
    open_transitions -> TransitionsFactory: |limits| Delivery::Queue {
        buffer: limits.transition_buffer,
        subscribers: TRANSITION_SUBSCRIBERS,
    };
    /// Latest weights: the newest version wins.
    open_weights -> WeightsFactory: |limits| Delivery::Latest;
    /// Episode reports: a queue the learner and the spare tools read, so a report that
    /// finds it full is counted as dropped by the actor rather than overwriting an older one.
    open_episodes -> EpisodesFactory: |limits| Delivery::Queue {
        buffer: limits.episode_buffer,
        subscribers: 1 + SPARE_PORTS,
    };
    /// Learner status: latest value wins, like the weights.
    open_control -> ControlFactory: |limits| Delivery::Latest;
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
    builder
        .open_or_create()
        .map_err(|e| IpcError::service(name, "opening or creating", e))
}
