//! An actor's side of a run: sends transitions and episode reports, reads the newest
//! weights and the learner's status.

use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeView;
use iceoryx2::port::client::Client;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;

use super::error::IpcError;
use super::learner::unix_time_ms;
use super::messages::{
    EpisodeReport, Hello, HelloAnswer, LearnerStatus, TransitionHeader, TransitionRecord,
    WeightsHeader,
};
use super::run_name::RunName;
use super::services::{
    ControlFactory, EpisodesFactory, HelloFactory, Ipc, IpcLimits, PUBLISHER_LOANED, ServiceNames,
    TransitionsFactory, WeightsFactory, actor_node_name, create_node, learner_node_name,
    open_control, open_episodes, open_hello, open_transitions, open_weights,
};

type UninitSlice = iceoryx2::sample_mut_uninit::SampleMutUninit<
    Ipc,
    [std::mem::MaybeUninit<TransitionRecord>],
    TransitionHeader,
>;
type InitSlice = iceoryx2::sample_mut::SampleMut<Ipc, [TransitionRecord], TransitionHeader>;

/// A transition slice loaned from shared memory and filled in place as transitions are
/// made, so each record is written once, straight where the learner reads it.
pub struct TransitionBatch {
    sample: UninitSlice,
    filled: usize,
}

impl TransitionBatch {
    /// Writes the next record; false (and nothing written) when the batch is full.
    #[inline]
    pub fn push(&mut self, record: TransitionRecord) -> bool {
        let slots = self.sample.payload_mut();
        match slots.get_mut(self.filled) {
            Some(slot) => {
                slot.write(record);
                self.filled += 1;
                true
            }
            None => false,
        }
    }

    /// Records written so far.
    pub fn len(&self) -> usize {
        self.filled
    }

    /// True before the first record.
    pub fn is_empty(&self) -> bool {
        self.filled == 0
    }

    /// True when every slot holds a record: the batch can be sent.
    pub fn is_full(&self) -> bool {
        self.filled == self.sample.payload().len()
    }
}

/// While no learner answers at all, the hello is repeated this often.
const HELLO_RETRY_UNSEEN: Duration = Duration::from_millis(50);
/// A learner that got the hello but has not answered is asked again this often, in
/// case it was replaced by a new learner in between.
const HELLO_RETRY_SEEN: Duration = Duration::from_secs(1);
/// Poll period while waiting for the handshake answer.
const HELLO_POLL: Duration = Duration::from_millis(1);

/// The first sleep of a send that waits for the learner to free a slot.
const SEND_BACKOFF_FIRST: Duration = Duration::from_micros(50);
/// The longest: short beside a learn step's batch of work, so a freed slot is used soon.
const SEND_BACKOFF_MAX: Duration = Duration::from_millis(1);

/// How long a waiting send sleeps before its next try: doubling from
/// `SEND_BACKOFF_FIRST` up to `SEND_BACKOFF_MAX`.
pub(crate) fn send_backoff(retries: u64) -> Duration {
    let doublings = retries.min(16) as u32;
    SEND_BACKOFF_FIRST
        .saturating_mul(1 << doublings)
        .min(SEND_BACKOFF_MAX)
}

/// Counters of what the actor sent and lost.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ActorStats {
    /// Transition slices delivered to the learner.
    pub sent_batches: u64,
    /// Transition records delivered to the learner.
    pub sent_transitions: u64,
    /// Transition slices not delivered: the learner's queue stayed full for
    /// `send_timeout`, or no learner was connected.
    pub dropped_batches: u64,
    /// Transition records in the dropped slices.
    pub dropped_transitions: u64,
    /// Episode reports delivered.
    pub sent_episodes: u64,
    /// Episode reports not delivered (queue full or no learner).
    pub dropped_episodes: u64,
}

/// One actor's ports of a run. Not `Send`: iceoryx2's `ipc::Service` ports are
/// single-threaded, so create and use it on one thread.
pub struct ActorEndpoint {
    run: RunName,
    actor_id: u32,
    incarnation: u64,
    limits: IpcLimits,
    names: ServiceNames,
    transitions_pub: Publisher<Ipc, [TransitionRecord], TransitionHeader>,
    weights_sub: Subscriber<Ipc, [f32], WeightsHeader>,
    episodes_pub: Publisher<Ipc, EpisodeReport, ()>,
    control_sub: Subscriber<Ipc, LearnerStatus, ()>,
    hello_client: Client<Ipc, Hello, (), HelloAnswer, ()>,
    control: ControlFactory,
    sequence: u64,
    weights_version: Option<u64>,
    weights_origin: Option<UniquePublisherId>,
    status: Option<LearnerStatus>,
    stop: bool,
    stats: ActorStats,
    // Ports keep their service alive themselves; the factories are held so that the
    // services' settings stay inspectable and ports can be added later.
    _transitions: TransitionsFactory,
    _weights: WeightsFactory,
    _episodes: EpisodesFactory,
    _hello: HelloFactory,
    // Dropped last: the node owns every port above.
    _node: Node<Ipc>,
}

impl ActorEndpoint {
    /// Opens (or creates, if the learner is not up yet) every service of `run` and this
    /// actor's ports. `limits` must not exceed the learner's.
    pub fn connect(run: &RunName, actor_id: u32, limits: IpcLimits) -> Result<Self, IpcError> {
        limits.validate()?;
        let names = ServiceNames::new(run);
        let node = create_node(&actor_node_name(run, actor_id))?;
        let transitions = open_transitions(&node, &names.transitions, &limits)?;
        let weights = open_weights(&node, &names.weights, &limits)?;
        let episodes = open_episodes(&node, &names.episodes, &limits)?;
        let control = open_control(&node, &names.control, &limits)?;
        let hello = open_hello(&node, &names.hello, &limits)?;

        let timeout = limits.send_timeout;
        let builder = transitions
            .publisher_builder()
            .initial_max_slice_len(limits.max_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(PUBLISHER_LOANED)
            .backpressure_strategy(BackpressureStrategy::DiscardData);
        // Without a handler iceoryx2 discards at once; the handler waits until the
        // learner frees a slot or the timeout runs out, so a momentarily busy learner
        // costs the actor time, not data, and a dead or hung one never blocks it for
        // longer than the timeout. It sleeps between retries ([`send_backoff`]): left
        // to itself iceoryx2 yields up to 10,000 times before it sleeps, and an actor
        // that the learner's rate limiter holds back would take a core from it.
        let builder = if timeout.is_zero() {
            builder
        } else {
            builder.set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time >= timeout {
                    return BackpressureAction::DiscardData;
                }
                std::thread::sleep(send_backoff(info.retries));
                BackpressureAction::Retry
            })
        };
        let transitions_pub = builder
            .create()
            .map_err(|e| IpcError::service(&names.transitions, "creating the publisher", e))?;
        let weights_sub = weights
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| IpcError::service(&names.weights, "creating the subscriber", e))?;
        let episodes_pub = episodes
            .publisher_builder()
            .max_loaned_samples(PUBLISHER_LOANED)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| IpcError::service(&names.episodes, "creating the publisher", e))?;
        let control_sub = control
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| IpcError::service(&names.control, "creating the subscriber", e))?;
        let hello_client = hello
            .client_builder()
            .create()
            .map_err(|e| IpcError::service(&names.hello, "creating the client", e))?;

        Ok(Self {
            run: run.clone(),
            actor_id,
            incarnation: new_incarnation(),
            limits,
            names,
            transitions_pub,
            weights_sub,
            episodes_pub,
            control_sub,
            hello_client,
            control,
            sequence: 0,
            weights_version: None,
            weights_origin: None,
            status: None,
            stop: false,
            stats: ActorStats::default(),
            _transitions: transitions,
            _weights: weights,
            _episodes: episodes,
            _hello: hello,
            _node: node,
        })
    }

    /// The run this endpoint belongs to.
    pub fn run(&self) -> &RunName {
        &self.run
    }

    /// This actor's id.
    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }

    /// This process's incarnation, stamped on its handshake and everything it sends.
    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }

    /// Counters of what was sent and dropped so far.
    pub fn stats(&self) -> ActorStats {
        self.stats
    }

    /// Transition records dropped so far (see [`ActorStats::dropped_transitions`]).
    pub fn dropped_transitions(&self) -> u64 {
        self.stats.dropped_transitions
    }

    /// Sends `hello` (with this actor's id) to the learner and waits up to `timeout`
    /// for the answer, repeating the request while no learner is there yet. After an
    /// acceptance the newest weights and status are already in this actor's queues.
    pub fn handshake(&mut self, hello: &Hello, timeout: Duration) -> Result<HelloAnswer, IpcError> {
        let name = &self.names.hello;
        let mut hello = *hello;
        hello.actor_id = self.actor_id;
        hello.pid = std::process::id();
        hello.incarnation = self.incarnation;
        let start = Instant::now();
        loop {
            let pending = self
                .hello_client
                .send_copy(hello)
                .map_err(|e| IpcError::service(name, "sending the hello", e))?;
            let retry = if pending.number_of_server_connections() == 0 {
                HELLO_RETRY_UNSEEN
            } else {
                HELLO_RETRY_SEEN
            };
            let sent = Instant::now();
            loop {
                if let Some(response) = pending
                    .receive()
                    .map_err(|e| IpcError::service(name, "receiving the answer", e))?
                {
                    let answer = *response.payload();
                    return if answer.is_accepted() {
                        Ok(answer)
                    } else {
                        Err(IpcError::Refused {
                            service: name.clone(),
                            actor_id: self.actor_id,
                            reason: answer.reason_text(),
                        })
                    };
                }
                if start.elapsed() >= timeout {
                    return Err(IpcError::Timeout {
                        service: name.clone(),
                        waited: start.elapsed(),
                    });
                }
                if sent.elapsed() >= retry {
                    break;
                }
                std::thread::sleep(HELLO_POLL);
            }
        }
    }

    /// Copies `records` into shared memory and sends them, split into slices of at
    /// most `max_slice_len`. Returns how many records were delivered; the rest were
    /// dropped and counted. Waits at most `send_timeout` per slice.
    pub fn send_transitions(
        &mut self,
        policy_version: u64,
        records: &[TransitionRecord],
    ) -> Result<usize, IpcError> {
        let mut delivered = 0;
        for chunk in records.chunks(self.limits.max_slice_len) {
            delivered +=
                self.send_slice(policy_version, chunk.len(), |s| s.write_from_slice(chunk))?;
        }
        Ok(delivered)
    }

    /// Builds `len` records in place in shared memory, `fill(i)` giving record `i`
    /// (no intermediate buffer), and sends them like
    /// [`ActorEndpoint::send_transitions`].
    pub fn send_transitions_with(
        &mut self,
        policy_version: u64,
        len: usize,
        mut fill: impl FnMut(usize) -> TransitionRecord,
    ) -> Result<usize, IpcError> {
        let mut delivered = 0;
        let mut start = 0;
        while start < len {
            let n = (len - start).min(self.limits.max_slice_len);
            delivered +=
                self.send_slice(policy_version, n, |s| s.write_from_fn(|i| fill(start + i)))?;
            start += n;
        }
        Ok(delivered)
    }

    /// Loans a slice of `max_slice_len` records to fill with [`TransitionBatch::push`].
    pub fn begin_batch(&mut self) -> Result<TransitionBatch, IpcError> {
        let sample = self
            .transitions_pub
            .loan_slice_uninit(self.limits.max_slice_len)
            .map_err(|e| {
                IpcError::service(&self.names.transitions, "loaning a transition slice", e)
            })?;
        Ok(TransitionBatch { sample, filled: 0 })
    }

    /// Sends a full batch (waiting at most `send_timeout` for room) and returns the
    /// records delivered; a batch that is not full is dropped and counted, since only
    /// initialised records may be sent.
    pub fn send_batch(
        &mut self,
        policy_version: u64,
        batch: TransitionBatch,
    ) -> Result<usize, IpcError> {
        let len = batch.filled;
        if !batch.is_full() {
            self.stats.dropped_batches += 1;
            self.stats.dropped_transitions += len as u64;
            return Ok(0);
        }
        // SAFETY: every slot was written by `push` (filled == capacity).
        let sample = unsafe { batch.sample.assume_init() };
        self.send_loaned(policy_version, len, sample)
    }

    fn send_slice(
        &mut self,
        policy_version: u64,
        len: usize,
        write: impl FnOnce(UninitSlice) -> InitSlice,
    ) -> Result<usize, IpcError> {
        let sample = self.transitions_pub.loan_slice_uninit(len).map_err(|e| {
            IpcError::service(&self.names.transitions, "loaning a transition slice", e)
        })?;
        self.send_loaned(policy_version, len, write(sample))
    }

    fn send_loaned(
        &mut self,
        policy_version: u64,
        len: usize,
        mut sample: InitSlice,
    ) -> Result<usize, IpcError> {
        let name = &self.names.transitions;
        *sample.user_header_mut() = TransitionHeader {
            actor_id: self.actor_id,
            incarnation: self.incarnation,
            count: len as u32,
            policy_version,
            sequence: self.sequence,
        };
        self.sequence += 1;
        let receivers = sample
            .send()
            .map_err(|e| IpcError::service(name, "sending transitions", e))?;
        if receivers == 0 {
            self.stats.dropped_batches += 1;
            self.stats.dropped_transitions += len as u64;
            Ok(0)
        } else {
            self.stats.sent_batches += 1;
            self.stats.sent_transitions += len as u64;
            Ok(len)
        }
    }

    /// Copies the newest weights into `buf` when a version newer than the last one
    /// returned has arrived, and returns that version; otherwise leaves `buf` alone and
    /// returns None. Never waits.
    pub fn latest_weights(&mut self, buf: &mut Vec<f32>) -> Result<Option<u64>, IpcError> {
        let mut newest = None;
        while let Some(sample) = self
            .weights_sub
            .receive()
            .map_err(|e| IpcError::service(&self.names.weights, "receiving", e))?
        {
            let header = *sample.user_header();
            let payload = sample.payload();
            if payload.len() != header.num_params as usize {
                return Err(IpcError::BadPayload {
                    service: self.names.weights.clone(),
                    detail: format!(
                        "weights v{} announce {} parameters but carry {}",
                        header.version,
                        header.num_params,
                        payload.len()
                    ),
                });
            }
            // A replacement learner may count versions from scratch: weights from a
            // new publisher are taken whatever their number.
            let origin = sample.origin();
            if self.weights_origin != Some(origin)
                || self.weights_version.is_none_or(|v| header.version > v)
            {
                buf.clear();
                buf.extend_from_slice(payload);
                self.weights_version = Some(header.version);
                self.weights_origin = Some(origin);
                newest = Some(header.version);
            }
        }
        Ok(newest)
    }

    /// The version of the weights last returned by
    /// [`ActorEndpoint::latest_weights`].
    pub fn weights_version(&self) -> Option<u64> {
        self.weights_version
    }

    /// Sends one episode report; false when it was dropped (and counted).
    pub fn send_episode(&mut self, report: &EpisodeReport) -> Result<bool, IpcError> {
        let report = EpisodeReport {
            actor_id: self.actor_id,
            incarnation: self.incarnation,
            ..*report
        };
        let receivers = self
            .episodes_pub
            .send_copy(report)
            .map_err(|e| IpcError::service(&self.names.episodes, "sending a report", e))?;
        if receivers == 0 {
            self.stats.dropped_episodes += 1;
            Ok(false)
        } else {
            self.stats.sent_episodes += 1;
            Ok(true)
        }
    }

    fn poll_status(&mut self) -> Result<(), IpcError> {
        while let Some(sample) = self
            .control_sub
            .receive()
            .map_err(|e| IpcError::service(&self.names.control, "receiving", e))?
        {
            let status = *sample.payload();
            self.stop |= status.stop != 0;
            if self
                .status
                .is_none_or(|s| status.unix_time_ms >= s.unix_time_ms)
            {
                self.status = Some(status);
            }
        }
        Ok(())
    }

    /// True once the learner asked the actors to stop (latched). Never waits.
    pub fn stop_requested(&mut self) -> Result<bool, IpcError> {
        self.poll_status()?;
        Ok(self.stop)
    }

    /// The learner's newest status, if one was ever received.
    pub fn learner_status(&mut self) -> Result<Option<LearnerStatus>, IpcError> {
        self.poll_status()?;
        Ok(self.status)
    }

    /// Time since the learner's newest heartbeat was sent (same machine, same clock);
    /// None before the first. A learner that is alive but hung shows a growing age.
    pub fn learner_heartbeat_age(&mut self) -> Result<Option<Duration>, IpcError> {
        self.poll_status()?;
        Ok(self
            .status
            .map(|s| Duration::from_millis(unix_time_ms().saturating_sub(s.unix_time_ms))))
    }

    /// True when this run's learner process is alive: its node is attached to the
    /// control service and the lock it holds is still held. A SIGKILLed learner reads
    /// false at once, without waiting for a heartbeat to go stale.
    pub fn learner_alive(&self) -> Result<bool, IpcError> {
        let learner = learner_node_name(&self.run);
        let mut alive = false;
        self.control
            .nodes(|state| {
                if let NodeState::Alive(view) = &state
                    && view
                        .details()
                        .as_ref()
                        .is_some_and(|d| d.name().as_str() == learner)
                {
                    alive = true;
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            })
            .map_err(|e| IpcError::service(&self.names.control, "listing its nodes", e))?;
        Ok(alive)
    }
}

/// An incarnation no other process of this machine has: the process id in the high
/// half, the clock's nanoseconds in the low half (a restart gets a new pid or a new
/// time). Identifies a process, it draws nothing, so it need not be seeded.
fn new_incarnation() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() ^ (d.as_secs() as u32));
    (u64::from(std::process::id()) << 32) | u64::from(nanos)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_waiting_send_backs_off_to_a_bounded_sleep() {
        assert_eq!(send_backoff(0), SEND_BACKOFF_FIRST);
        let sleeps: Vec<Duration> = (0..40).map(send_backoff).collect();
        assert!(sleeps.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(*sleeps.last().unwrap(), SEND_BACKOFF_MAX);
        assert_eq!(send_backoff(u64::MAX), SEND_BACKOFF_MAX);
    }
}
