//! The services of a run: their names and the roles read back from node names; their
//! capacity (`limits.rs`) and the one place where their iceoryx2 settings are chosen
//! (`open.rs`), so that both sides always open identical services.

mod limits;
mod open;

pub(crate) use limits::PUBLISHER_LOANED;
pub use limits::{IpcLimits, MemoryBill, SPARE_PORTS};
pub use open::Ipc;
pub(crate) use open::{
    ControlFactory, EpisodesFactory, HelloFactory, TransitionsFactory, WeightsFactory, create_node,
    open_control, open_episodes, open_hello, open_transitions, open_weights,
};

use super::run_name::RunName;

/// Prefix of every service and node name of this project.
pub const NAME_PREFIX: &str = "airsep";

/// The services of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// Actors to learner: slices of [`TransitionRecord`](super::TransitionRecord).
    Transitions,
    /// Learner to actors: the newest weights.
    Weights,
    /// Actors to learner: one [`EpisodeReport`](super::EpisodeReport) per finished episode.
    Episodes,
    /// Learner to actors: [`LearnerStatus`](super::LearnerStatus) heartbeat and stop request.
    Control,
    /// Actor to learner request, learner answer: the [`Hello`](super::Hello) handshake.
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
}
