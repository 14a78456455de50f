//! The learner's side of a run: reads transitions, episode reports and handshakes,
//! publishes weights and its status (heartbeat, stop).

use std::collections::HashMap;
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use super::cleanup::{NodeInfo, cleanup_dead_nodes_in_run, list_run_nodes};
use super::error::IpcError;
use super::messages::{
    EpisodeReport, Hello, HelloAnswer, LearnerStatus, TransitionHeader, TransitionRecord,
    WeightsHeader, check_compat,
};
use super::run_name::RunName;
use super::services::{
    ControlFactory, EpisodesFactory, HelloFactory, Ipc, IpcLimits, NodeRole, PUBLISHER_LOANED,
    ServiceNames, TransitionsFactory, WeightsFactory, create_node, learner_node_name, open_control,
    open_episodes, open_hello, open_transitions, open_weights,
};

/// Counters of what the learner received.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct LearnerStats {
    /// Transition slices received.
    pub batches: u64,
    /// Transition records received.
    pub transitions: u64,
    /// Slices missing between two slices received from the same actor (gaps in its
    /// sequence numbers): dropped under backpressure.
    pub missed_batches: u64,
    /// Episode reports received.
    pub episodes: u64,
}

/// What the learner answered to one [`Hello`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HelloOutcome {
    /// The actor's description.
    pub hello: Hello,
    /// True when the actor was accepted.
    pub accepted: bool,
    /// The refusal reason (empty when accepted).
    pub reason: String,
}

/// The learner's ports of one run. Not `Send`: iceoryx2's `ipc::Service` ports are
/// single-threaded, so create and use it on one thread.
pub struct LearnerEndpoint {
    run: RunName,
    limits: IpcLimits,
    names: ServiceNames,
    transitions_sub: Subscriber<Ipc, [TransitionRecord], TransitionHeader>,
    weights: WeightsFactory,
    weights_pub: Option<Publisher<Ipc, [f32], WeightsHeader>>,
    episodes_sub: Subscriber<Ipc, EpisodeReport, ()>,
    control_pub: Publisher<Ipc, LearnerStatus, ()>,
    hello_server: Server<Ipc, Hello, (), HelloAnswer, ()>,
    status: LearnerStatus,
    stats: LearnerStats,
    last_sequence: HashMap<(u32, u64), u64>,
    // Ports keep their service alive themselves; the factories are held so that the
    // services' settings stay inspectable and ports can be added later.
    _transitions: TransitionsFactory,
    _episodes: EpisodesFactory,
    _control: ControlFactory,
    _hello: HelloFactory,
    // Dropped last: the node owns every port above.
    _node: Node<Ipc>,
}

impl LearnerEndpoint {
    /// Opens (or creates) every service of `run` and the learner's ports. Refuses to
    /// start when another learner of the run is alive, and first reclaims what dead
    /// processes of the run left behind.
    pub fn create(run: &RunName, limits: IpcLimits) -> Result<Self, IpcError> {
        limits.validate()?;
        let node_name = learner_node_name(run);
        if let Some(other) = list_run_nodes(run)?
            .into_iter()
            .find(|n| n.alive && n.role() == Some(NodeRole::Learner))
        {
            return Err(IpcError::LearnerAlreadyRunning {
                run: run.to_string(),
                node: other.name,
                pid: other.pid,
            });
        }
        // A crashed predecessor still holds the one transitions subscriber slot.
        cleanup_dead_nodes_in_run(run)?;

        let names = ServiceNames::new(run);
        let node = create_node(&node_name)?;
        let transitions = open_transitions(&node, &names.transitions, &limits)?;
        let weights = open_weights(&node, &names.weights, &limits)?;
        let episodes = open_episodes(&node, &names.episodes, &limits)?;
        let control = open_control(&node, &names.control, &limits)?;
        let hello = open_hello(&node, &names.hello, &limits)?;

        let transitions_sub = transitions
            .subscriber_builder()
            .buffer_size(limits.transition_buffer)
            .create()
            .map_err(|e| IpcError::service(&names.transitions, "creating the subscriber", e))?;
        let episodes_sub = episodes
            .subscriber_builder()
            .buffer_size(limits.episode_buffer)
            .create()
            .map_err(|e| IpcError::service(&names.episodes, "creating the subscriber", e))?;
        let control_pub = control
            .publisher_builder()
            .max_loaned_samples(PUBLISHER_LOANED)
            .create()
            .map_err(|e| IpcError::service(&names.control, "creating the publisher", e))?;
        let hello_server = hello
            .server_builder()
            .create()
            .map_err(|e| IpcError::service(&names.hello, "creating the server", e))?;

        let mut me = Self {
            run: run.clone(),
            limits,
            names,
            transitions_sub,
            weights,
            weights_pub: None,
            episodes_sub,
            control_pub,
            hello_server,
            status: LearnerStatus::default(),
            stats: LearnerStats::default(),
            last_sequence: HashMap::new(),
            _transitions: transitions,
            _episodes: episodes,
            _control: control,
            _hello: hello,
            _node: node,
        };
        // A first status lets actors that started before the learner see a heartbeat.
        me.heartbeat()?;
        Ok(me)
    }

    /// The run this endpoint serves.
    pub fn run(&self) -> &RunName {
        &self.run
    }

    /// The limits the services were opened with.
    pub fn limits(&self) -> &IpcLimits {
        &self.limits
    }

    /// Counters of what was received so far.
    pub fn stats(&self) -> LearnerStats {
        self.stats
    }

    /// Newest weights version published (0 before the first).
    pub fn weights_version(&self) -> u64 {
        self.status.weights_version
    }

    /// Hands up to `max_batches` queued transition slices to `f`, each with its header,
    /// straight from shared memory (the slices are released when this returns). Returns
    /// the number of records handed over; never waits.
    ///
    /// iceoryx2 always serves the first publisher with data first, which would starve
    /// every other actor while the first keeps the queue full. Holding the received
    /// slices until the pass ends makes a publisher that reached its borrow limit be
    /// skipped, so one pass takes at most that many slices from each actor: round robin.
    pub fn recv_transitions(
        &mut self,
        max_batches: usize,
        mut f: impl FnMut(&TransitionHeader, &[TransitionRecord]),
    ) -> Result<usize, IpcError> {
        let mut held = Vec::with_capacity(max_batches);
        while held.len() < max_batches {
            match self.transitions_sub.receive() {
                Ok(Some(sample)) => held.push(sample),
                Ok(None) => break,
                // Every publisher with data is at its borrow limit: this pass is full.
                Err(iceoryx2::port::ReceiveError::ExceedsMaxBorrows) => break,
                Err(e) => return Err(IpcError::service(&self.names.transitions, "receiving", e)),
            }
        }
        let mut records = 0;
        for sample in &held {
            let header = *sample.user_header();
            let payload = sample.payload();
            self.account(&header);
            f(&header, payload);
            records += payload.len();
        }
        self.stats.transitions += records as u64;
        Ok(records)
    }

    fn account(&mut self, header: &TransitionHeader) {
        self.stats.batches += 1;
        // Only gaps between slices this learner received count: what an actor sent
        // before this learner existed was never meant for it. A lower number means
        // the actor restarted and counts from 0 again.
        let sender = (header.actor_id, header.incarnation);
        if let Some(last) = self.last_sequence.insert(sender, header.sequence)
            && header.sequence > last
        {
            self.stats.missed_batches += header.sequence - last - 1;
        }
    }

    /// Publishes new weights; actors that join later get the newest at once (on their
    /// handshake, or at the latest on the next [`LearnerEndpoint::heartbeat`]).
    pub fn publish_weights(&mut self, version: u64, weights: &[f32]) -> Result<(), IpcError> {
        let name = &self.names.weights;
        let num_params = u32::try_from(weights.len())
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| IpcError::BadPayload {
                service: name.clone(),
                detail: format!("cannot publish {} weights", weights.len()),
            })?;
        if self.weights_pub.is_none() {
            // Created on first use because only now the network size is known;
            // PowerOfTwo lets a later, larger network grow the segment.
            let publisher = self
                .weights
                .publisher_builder()
                .initial_max_slice_len(weights.len())
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .max_loaned_samples(PUBLISHER_LOANED)
                .create()
                .map_err(|e| IpcError::service(name, "creating the publisher", e))?;
            self.weights_pub = Some(publisher);
        }
        let publisher = self
            .weights_pub
            .as_ref()
            .ok_or_else(|| IpcError::service(name, "creating the publisher", "no publisher"))?;
        let sample = publisher
            .loan_slice_uninit(weights.len())
            .map_err(|e| IpcError::service(name, "loaning a weights slice", e))?;
        let mut sample = sample.write_from_slice(weights);
        *sample.user_header_mut() = WeightsHeader {
            version,
            num_params,
            _pad: 0,
        };
        sample
            .send()
            .map_err(|e| IpcError::service(name, "sending weights", e))?;
        self.status.weights_version = version;
        Ok(())
    }

    /// Hands every queued episode report to `f` (at most one queue's worth per actor,
    /// so a flood cannot keep the learner here). Returns how many.
    pub fn recv_episodes(&mut self, mut f: impl FnMut(&EpisodeReport)) -> Result<usize, IpcError> {
        let cap = self.limits.episode_buffer * self.limits.max_actors;
        let mut n = 0;
        while n < cap {
            let Some(sample) = self
                .episodes_sub
                .receive()
                .map_err(|e| IpcError::service(&self.names.episodes, "receiving", e))?
            else {
                break;
            };
            f(sample.payload());
            n += 1;
        }
        self.stats.episodes += n as u64;
        Ok(n)
    }

    /// Answers every pending handshake: accepted when [`check_compat`] finds `own` and
    /// the actor's [`Hello`] compatible and no other live process has the actor's id.
    pub fn answer_hellos(&mut self, own: &Hello) -> Result<Vec<HelloOutcome>, IpcError> {
        self.answer_hellos_with(own, |_| Ok(()))
    }

    /// Like [`LearnerEndpoint::answer_hellos`], with an extra verdict of the caller
    /// (e.g. refusing a duplicate actor id) for compatible actors.
    pub fn answer_hellos_with(
        &mut self,
        own: &Hello,
        mut decide: impl FnMut(&Hello) -> Result<(), String>,
    ) -> Result<Vec<HelloOutcome>, IpcError> {
        let mut outcomes = Vec::new();
        let mut live: Vec<(u32, Option<i32>)> = Vec::new();
        loop {
            let Some(request) = self
                .hello_server
                .receive()
                .map_err(|e| IpcError::service(&self.names.hello, "receiving a hello", e))?
            else {
                break;
            };
            if outcomes.is_empty() {
                // The actor subscribed before it asked: delivering history now means it
                // holds the newest weights and status by the time it reads the answer.
                self.update_connections()?;
                live = list_run_nodes(&self.run)?
                    .into_iter()
                    .filter(|n| n.alive)
                    .filter_map(|n| match n.role() {
                        Some(NodeRole::Actor(id)) => Some((id, n.pid)),
                        _ => None,
                    })
                    .collect();
            }
            let hello = *request.payload();
            let verdict = check_compat(own, &hello)
                .map_err(|m| m.to_string())
                .and_then(|()| refuse_duplicate_id(&hello, &live))
                .and_then(|()| decide(&hello));
            let version = self.status.weights_version;
            let answer = match &verdict {
                Ok(()) => HelloAnswer::accept(*own, version),
                Err(reason) => HelloAnswer::refuse(*own, version, reason),
            };
            request
                .send_copy(answer)
                .map_err(|e| IpcError::service(&self.names.hello, "answering a hello", e))?;
            outcomes.push(HelloOutcome {
                hello,
                accepted: verdict.is_ok(),
                reason: verdict.err().unwrap_or_default(),
            });
        }
        Ok(outcomes)
    }

    /// Delivers the newest weights and status to subscribers that joined since the last
    /// send; iceoryx2 hands history to a late subscriber only on such a call.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        if let Some(p) = &self.weights_pub {
            p.update_connections()
                .map_err(|e| IpcError::service(&self.names.weights, "updating connections", e))?;
        }
        self.control_pub
            .update_connections()
            .map_err(|e| IpcError::service(&self.names.control, "updating connections", e))
    }

    /// Publishes the learner's status with the current time and updates connections.
    /// Call it periodically (every 100 ms or so); actors judge liveness by its age.
    pub fn heartbeat(&mut self) -> Result<(), IpcError> {
        self.status.sequence += 1;
        self.status.unix_time_ms = unix_time_ms();
        self.control_pub
            .send_copy(self.status)
            .map_err(|e| IpcError::service(&self.names.control, "sending the status", e))?;
        self.update_connections()
    }

    /// Asks every actor to stop; the request is latched in every later status, so
    /// actors that look late still see it.
    pub fn send_stop(&mut self) -> Result<(), IpcError> {
        self.status.stop = 1;
        self.heartbeat()
    }

    /// The actor nodes of the run, alive or dead (a dead one was killed and not yet
    /// reclaimed).
    pub fn actors(&self) -> Result<Vec<NodeInfo>, IpcError> {
        Ok(list_run_nodes(&self.run)?
            .into_iter()
            .filter(|n| matches!(n.role(), Some(NodeRole::Actor(_))))
            .collect())
    }

    /// Reclaims the resources of the run's dead nodes and returns the ids of the
    /// actors among them, so the learner can log and forget them.
    pub fn reap_dead_actors(&mut self) -> Result<Vec<u32>, IpcError> {
        let report = cleanup_dead_nodes_in_run(&self.run)?;
        let ids: Vec<u32> = report
            .removed
            .iter()
            .filter_map(|n| match n.role() {
                Some(NodeRole::Actor(id)) => Some(id),
                _ => None,
            })
            .collect();
        self.last_sequence.retain(|(id, _), _| !ids.contains(id));
        Ok(ids)
    }
}

/// Refuses `hello` when another live actor process of the run has its id (`live`: id
/// and pid of every live actor node, the asking one included): two processes of one id
/// would mix their reports and step counts.
fn refuse_duplicate_id(hello: &Hello, live: &[(u32, Option<i32>)]) -> Result<(), String> {
    let same_id: Vec<Option<i32>> = live
        .iter()
        .filter(|(id, _)| *id == hello.actor_id)
        .map(|&(_, pid)| pid)
        .collect();
    let others: Vec<Option<i32>> = if hello.pid == 0 {
        // Unknown sender pid: only a second node of the id tells.
        same_id.into_iter().skip(1).collect()
    } else {
        same_id
            .into_iter()
            .filter(|&p| p != i32::try_from(hello.pid).ok())
            .collect()
    };
    match others.first() {
        None => Ok(()),
        Some(pid) => Err(format!(
            "actor id {} is already in use by a live actor process ({}); give every actor of a run its own --id",
            hello.actor_id,
            pid.map_or_else(|| "pid unknown".to_string(), |p| format!("pid {p}"))
        )),
    }
}

pub(crate) fn unix_time_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}
