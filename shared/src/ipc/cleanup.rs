//! Finding nodes of a run and reclaiming the shared memory of processes that died
//! without cleaning up (SIGKILL, OOM killer, power loss of a container).
//!
//! iceoryx2 decides "dead" by a lock the owning process held: the kernel releases it
//! when the process dies, so detection is immediate and never guesses from timing. The
//! stale files are removed through iceoryx2 (`DeadNodeView::blocking_remove_stale_resources`),
//! which also detaches the dead ports from every service; deleting `/dev/shm` entries
//! by hand would leave services pointing at vanished segments.

use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use super::error::IpcError;
use super::run_name::RunName;
use super::services::{Ipc, NodeRole, parse_node_name};

/// How long a cleanup waits for another process that is already cleaning the same
/// dead node before reporting it as not done.
const CLEANUP_WAIT: Duration = Duration::from_millis(500);

/// One iceoryx2 node as seen in a listing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// Node name (empty when iceoryx2 could not read the node's details).
    pub name: String,
    /// Owning process, when readable.
    pub pid: Option<i32>,
    /// Run and role, for nodes made by this module.
    pub run_role: Option<(RunName, NodeRole)>,
    /// False for a node whose process died.
    pub alive: bool,
}

impl NodeInfo {
    fn from_view(view: &impl NodeView, alive: bool) -> Self {
        let (name, pid) = match view.details() {
            Some(d) => (d.name().as_str().to_owned(), Some(d.process_id().value())),
            None => (String::new(), None),
        };
        let run_role = parse_node_name(&name);
        Self {
            name,
            pid,
            run_role,
            alive,
        }
    }

    /// True when the node belongs to `run`.
    pub fn in_run(&self, run: &RunName) -> bool {
        matches!(&self.run_role, Some((r, _)) if r == run)
    }

    /// The role within its run, for nodes made by this module.
    pub fn role(&self) -> Option<NodeRole> {
        self.run_role.as_ref().map(|(_, role)| *role)
    }
}

/// What a cleanup did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources are gone now (by this call or a concurrent one).
    pub removed: Vec<NodeInfo>,
    /// Dead nodes that could not be cleaned, with the reason.
    pub failed: Vec<(NodeInfo, String)>,
}

fn list_failed(e: impl std::fmt::Display) -> IpcError {
    IpcError::node("<all nodes>", "listing the nodes", e)
}

/// Every node this process can see, alive or dead, with their run and role.
pub fn list_nodes() -> Result<Vec<NodeInfo>, IpcError> {
    let mut out = Vec::new();
    Node::<Ipc>::list(Config::global_config(), |state| {
        match &state {
            NodeState::Alive(view) => out.push(NodeInfo::from_view(view, true)),
            NodeState::Dead(view) => out.push(NodeInfo::from_view(view, false)),
            // Another user's node or a half-written one: nothing we may touch.
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(list_failed)?;
    Ok(out)
}

/// The nodes of one run (learner, actors, tools), alive or dead.
pub fn list_run_nodes(run: &RunName) -> Result<Vec<NodeInfo>, IpcError> {
    Ok(list_nodes()?
        .into_iter()
        .filter(|n| n.in_run(run))
        .collect())
}

fn cleanup_where(keep: impl Fn(&NodeInfo) -> bool) -> Result<CleanupReport, IpcError> {
    let mut dead = Vec::new();
    Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let info = NodeInfo::from_view(&view, false);
            if keep(&info) {
                dead.push((info, view));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(list_failed)?;

    // Cleaning after the listing, not inside its callback, keeps the directory scan
    // independent of the files the cleanup removes.
    let mut report = CleanupReport::default();
    for (info, view) in dead {
        match view.blocking_remove_stale_resources(CLEANUP_WAIT) {
            Ok(()) => report.removed.push(info),
            Err(e) => report.failed.push((info, e.to_string())),
        }
    }
    Ok(report)
}

/// Reclaims the resources of every dead iceoryx2 node on this machine (any run, any
/// program), like iceoryx2's own health-monitoring daemon does.
pub fn cleanup_dead_nodes() -> Result<CleanupReport, IpcError> {
    cleanup_where(|_| true)
}

/// Reclaims the resources of the dead nodes of one run only, so that parallel runs
/// (and parallel tests) do not interfere with each other's crash handling.
pub fn cleanup_dead_nodes_in_run(run: &RunName) -> Result<CleanupReport, IpcError> {
    cleanup_where(|n| n.in_run(run))
}
