//! Typed failures of the `ipc` module; each names the service or node involved.

use std::time::Duration;

use super::run_name::RunNameError;

/// What went wrong in the shared-memory layer.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The run name cannot be used in service names.
    #[error(transparent)]
    RunName(#[from] RunNameError),
    /// The capacity limits are out of range.
    #[error("invalid ipc limits: {0}")]
    Limits(String),
    /// An iceoryx2 node operation failed.
    #[error("iceoryx2 node `{node}`: {what} failed: {detail}")]
    Node {
        /// Node name.
        node: String,
        /// The operation that failed.
        what: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// An operation on a service or one of its ports failed.
    #[error("service `{service}`: {what} failed: {detail}")]
    Service {
        /// Full service name (`airsep/RUN/...`).
        service: String,
        /// The operation that failed.
        what: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// The learner refused this actor in the handshake.
    #[error("service `{service}`: the learner refused actor {actor_id}: {reason}")]
    Refused {
        /// Full service name of the handshake service.
        service: String,
        /// Actor that was refused.
        actor_id: u32,
        /// The learner's reason.
        reason: String,
    },
    /// No answer arrived in time.
    #[error("service `{service}`: no answer from the learner within {waited:?}")]
    Timeout {
        /// Full service name of the handshake service.
        service: String,
        /// How long the caller waited.
        waited: Duration,
    },
    /// Another learner of the same run is alive.
    #[error("run `{run}`: a learner is already running ({}, node `{node}`)", pid.map_or_else(|| "pid unknown".to_string(), |p| format!("pid {p}")))]
    LearnerAlreadyRunning {
        /// The run.
        run: String,
        /// Node name of the running learner.
        node: String,
        /// Its process id, when readable.
        pid: Option<i32>,
    },
    /// A weights slice was offered with an impossible size.
    #[error("service `{service}`: {detail}")]
    BadPayload {
        /// Full service name.
        service: String,
        /// What is wrong with it.
        detail: String,
    },
}

impl IpcError {
    pub(crate) fn service(
        service: &str,
        what: &'static str,
        detail: impl std::fmt::Display,
    ) -> Self {
        Self::Service {
            service: service.to_owned(),
            what,
            detail: detail.to_string(),
        }
    }

    pub(crate) fn node(node: &str, what: &'static str, detail: impl std::fmt::Display) -> Self {
        Self::Node {
            node: node.to_owned(),
            what,
            detail: detail.to_string(),
        }
    }
}
