//! Shared-memory messages and services between the actors and the learner (iceoryx2).
//!
//! One run owns five services, all named `airsep/RUN/...`, so two runs on one machine
//! never see each other's data:
//!
//! | service       | pattern          | direction        | payload                                   |
//! |---------------|------------------|------------------|-------------------------------------------|
//! | `transitions` | publish-subscribe| actors -> learner| `[TransitionRecord]` + `TransitionHeader` |
//! | `weights`     | publish-subscribe| learner -> actors| `[f32]` + `WeightsHeader`, history 1      |
//! | `episodes`    | publish-subscribe| actors -> learner| `EpisodeReport`                           |
//! | `control`     | publish-subscribe| learner -> actors| `LearnerStatus` (heartbeat, stop), hist. 1|
//! | `hello`       | request-response | actor <-> learner| `Hello` -> `HelloAnswer`                  |
//!
//! An actor's life: [`ActorEndpoint::connect`], [`ActorEndpoint::handshake`], then a loop
//! of [`ActorEndpoint::send_transitions`], [`ActorEndpoint::latest_weights`],
//! [`ActorEndpoint::send_episode`] and [`ActorEndpoint::stop_requested`] /
//! [`ActorEndpoint::learner_alive`]. The learner's: [`LearnerEndpoint::create`], then a
//! loop of [`LearnerEndpoint::answer_hellos`], [`LearnerEndpoint::recv_transitions`],
//! [`LearnerEndpoint::publish_weights`], [`LearnerEndpoint::recv_episodes`],
//! [`LearnerEndpoint::heartbeat`] (every 100 ms or so) and [`LearnerEndpoint::reap_dead_actors`],
//! and finally [`LearnerEndpoint::send_stop`].
//!
//! Nothing here blocks for long: receiving never waits, a transition send waits at most
//! [`IpcLimits::send_timeout`] and then drops and counts, the handshake has a timeout.
//! Nodes are created without iceoryx2's SIGINT/SIGTERM handler, so the binaries keep
//! control over graceful shutdown.

#![warn(missing_docs)]

mod actor;
mod cleanup;
mod error;
mod learner;
mod messages;
mod run_name;
mod services;

#[cfg(test)]
mod tests;

pub use actor::{ActorEndpoint, ActorStats, TransitionBatch};
pub use cleanup::{
    CleanupReport, NodeInfo, cleanup_dead_nodes, cleanup_dead_nodes_in_run, list_nodes,
    list_run_nodes,
};
pub use error::IpcError;

/// Quiets iceoryx2's own logging to errors (it otherwise warns on every start that no
/// config file was loaded); `IOX2_LOG_LEVEL` still overrides it.
pub fn quiet_iceoryx2_logs() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}
pub use learner::{HelloOutcome, LearnerEndpoint, LearnerStats};
pub use messages::{
    Difference, EpisodeReport, Hello, HelloAnswer, HelloError, IPC_FORMAT_VERSION, LearnerStatus,
    MAX_LAYERS, MAX_LAYOUT_NAME, MAX_OBS_DIM, MAX_REASON, Mismatch, TransitionHeader,
    TransitionRecord, WeightsHeader, check_compat,
};
pub use run_name::{MAX_RUN_NAME_LEN, RunName, RunNameError};
pub use services::{
    Ipc, IpcLimits, MemoryBill, NAME_PREFIX, NodeRole, SPARE_PORTS, ServiceKind, actor_node_name,
    learner_node_name, parse_node_name, service_name,
};
