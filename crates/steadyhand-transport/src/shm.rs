//! [`ShmLink`]: frames over iceoryx2 publish-subscribe in shared memory, for a device and a
//! VE on the same host.
//!
//! Two publish-subscribe services per session, one per direction: `<prefix>/to_ve` (the
//! device publishes, the environment subscribes) and `<prefix>/to_device` (the reverse). The
//! payload is a byte slice of the frame's own length (`publish_subscribe::<[u8]>`, at most
//! [`MAX_FRAME_LEN`] per publisher): a send loans exactly the frame's bytes and writes them
//! in place (`loan_slice_uninit` → `write_from_slice` → `send`), a receive copies exactly
//! those out.
//!
//! Service settings (the same on every side, so whichever process comes first creates the
//! service and the other opens it): subscriber buffer [`ShmConfig::buffer_size`] (64 by
//! default, against iceoryx2's default of 2), history 0, [`ShmConfig::max_publishers`] and
//! [`ShmConfig::max_subscribers`] (4 each), and safe overflow on: a subscriber that falls more
//! than the buffer behind loses the *oldest* frames, which is what newest-wins receivers want.
//!
//! Waking: beside each direction an event service `<prefix>/<direction>/wake`. A receiver that
//! waits in the kernel ([`Link::recv_timeout`], [`crate::Wait::Block`]) listens on it, and
//! makes its listener on the first such wait; a send notifies it after publishing if the
//! service has a listener (a look at its listener count in shared memory), so a peer that
//! only polls ([`crate::Wait::Spin`]) costs the sender no notification. The listener's
//! socket is polled with the wait's own timeout (iceoryx2's timed wait sleeps whole scheduler
//! ticks). A wake-up goes through a Unix datagram socket, a kernel wake-up against a poll's
//! look at shared memory (what each costs: docs/BENCHMARKS.md).
//!
//! Restarts: a process killed with SIGKILL leaves its node and ports behind. Creating a
//! [`ShmLink`] first removes dead nodes (`try_cleanup_dead_nodes`) and then opens or creates
//! the services, retrying transient failures (a service half-created by a dead process, or
//! being created by the peer at the same moment) for up to [`OPEN_RETRY_FOR`]. The node is
//! created with signal handling disabled: a library must not take over Ctrl-C.
//!
//! Delivery: a frame reaches only subscribers that exist when it is sent (history 0), and a
//! subscriber maps a publisher's memory on its first receive after that publisher appeared,
//! so frames from a peer that already dropped its link before that receive are lost (a Bye
//! sent just before exiting, say). Receivers must not rely on any single frame.
//!
//! `ShmLink` is generic over the iceoryx2 service flavour: the default [`ipc::Service`] gives
//! `!Send` ports; [`ShmLinkThreadsafe`] uses `ipc_threadsafe::Service` so the link can move
//! between threads.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN, Side};

/// The (publish, subscribe) service suffixes of `side`: a device publishes `to_ve` and
/// subscribes `to_device`, a VE the reverse.
fn directions(side: Side) -> (&'static str, &'static str) {
    match side {
        Side::Device => ("to_ve", "to_device"),
        Side::Environment => ("to_device", "to_ve"),
    }
}

/// Where and how the services are set up. Both sides must use the same values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShmConfig {
    /// Service name prefix, e.g. `steadyhand/<session>`; services are `<prefix>/to_ve` and
    /// `<prefix>/to_device`.
    pub prefix: String,
    /// Frames each subscriber buffers before the oldest are overwritten.
    pub buffer_size: usize,
    /// Publishers per service (one live one plus room for a restarting peer).
    pub max_publishers: usize,
    /// Subscribers per service.
    pub max_subscribers: usize,
}

impl ShmConfig {
    /// Defaults with the given service name prefix.
    pub fn new(prefix: impl Into<String>) -> Self {
        ShmConfig { prefix: prefix.into(), buffer_size: 64, max_publishers: 4, max_subscribers: 4 }
    }

    /// Defaults with the prefix `steadyhand/<session>`.
    pub fn for_session(session: &str) -> Self {
        Self::new(format!("steadyhand/{session}"))
    }
}

/// How long [`ShmLink`] construction retries transient service-open failures.
pub const OPEN_RETRY_FOR: Duration = Duration::from_secs(2);

/// One end of a shared-memory link.
pub struct ShmLink<S: Service = ipc::Service> {
    // Field order is drop order: ports before their services, services before the node.
    publisher: Publisher<S, [u8], ()>,
    subscriber: Subscriber<S, [u8], ()>,
    notifier: Notifier<S>,
    /// Made on the first blocking wait (module docs).
    listener: Option<Listener<S>>,
    _pub_service: PortFactory<S, [u8], ()>,
    _sub_service: PortFactory<S, [u8], ()>,
    notify_service: EventFactory<S>,
    listen_service: EventFactory<S>,
    node: Node<S>,
    role: Side,
    stats: LinkStats,
}

/// A [`ShmLink`] whose ports may cross threads (`ipc_threadsafe::Service`).
pub type ShmLinkThreadsafe = ShmLink<ipc_threadsafe::Service>;

impl<S: Service> std::fmt::Debug for ShmLink<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmLink")
            .field("role", &self.role)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn shm_err(what: &str, e: impl std::fmt::Display) -> LinkError {
    LinkError::Shm(format!("{what}: {e}"))
}

/// Whether an open-or-create failure may go away on a retry.
fn is_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => matches!(
            o,
            O::DoesNotExist
                | O::InternalFailure
                | O::ServiceInCorruptedState
                | O::HangsInCreation
                | O::IsMarkedForDestruction
                | O::ExceedsMaxNumberOfNodes
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => matches!(
            c,
            C::ServiceInCorruptedState
                | C::AlreadyExists
                | C::InternalFailure
                | C::IsBeingCreatedByAnotherInstance
                | C::HangsInCreation
        ),
    }
}

/// Whether an event service open-or-create failure may go away on a retry.
fn is_transient_event(e: &EventOpenOrCreateError) -> bool {
    use EventCreateError as C;
    use EventOpenError as O;
    match e {
        EventOpenOrCreateError::SystemInFlux => true,
        EventOpenOrCreateError::EventOpenError(o) => matches!(
            o,
            O::DoesNotExist
                | O::InternalFailure
                | O::ServiceInCorruptedState
                | O::HangsInCreation
                | O::IsMarkedForDestruction
                | O::ExceedsMaxNumberOfNodes
        ),
        EventOpenOrCreateError::EventCreateError(c) => matches!(
            c,
            C::ServiceInCorruptedState
                | C::AlreadyExists
                | C::InternalFailure
                | C::IsBeingCreatedByAnotherInstance
        ),
    }
}

impl ShmLink<ipc::Service> {
    /// Opens the link for `role` with [`ShmConfig::new`]`(prefix)`.
    pub fn open(role: Side, prefix: &str) -> Result<Self, LinkError> {
        Self::with_config(role, &ShmConfig::new(prefix))
    }
}

impl<S: Service> ShmLink<S> {
    /// Creates a node, cleans up dead nodes, opens (or creates) both services and the ports.
    pub fn with_config(role: Side, config: &ShmConfig) -> Result<Self, LinkError> {
        let node_name = match role {
            Side::Device => "steadyhand-device",
            Side::Environment => "steadyhand-environment",
        };
        // iceoryx2 warns on stdout-adjacent stderr that no config file was loaded (harmless,
        // defaults are what we want); keep its log to errors unless IOX2_LOG_LEVEL says else.
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let node = NodeBuilder::new()
            .name(&NodeName::new(node_name).map_err(|e| shm_err("node name", e))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| shm_err("create node", e))?;
        node.try_cleanup_dead_nodes();

        let (pub_suffix, sub_suffix) = directions(role);
        let pub_service = open_service(&node, config, pub_suffix)?;
        let sub_service = open_service(&node, config, sub_suffix)?;
        let notify_service = open_event(&node, config, pub_suffix)?;
        let listen_service = open_event(&node, config, sub_suffix)?;
        let publisher = pub_service
            .publisher_builder()
            .initial_max_slice_len(MAX_FRAME_LEN)
            .create()
            .map_err(|e| shm_err("create publisher", e))?;
        let subscriber = sub_service
            .subscriber_builder()
            .buffer_size(config.buffer_size)
            .create()
            .map_err(|e| shm_err("create subscriber", e))?;
        let notifier = notify_service
            .notifier_builder()
            .create()
            .map_err(|e| shm_err("create notifier", e))?;
        Ok(ShmLink {
            publisher,
            subscriber,
            notifier,
            listener: None,
            _pub_service: pub_service,
            _sub_service: sub_service,
            notify_service,
            listen_service,
            node,
            role,
            stats: LinkStats::default(),
        })
    }

    /// This end's role.
    pub fn role(&self) -> Side {
        self.role
    }

    /// The iceoryx2 node this link owns.
    pub fn node(&self) -> &Node<S> {
        &self.node
    }
}

fn open_service<S: Service>(
    node: &Node<S>,
    config: &ShmConfig,
    suffix: &str,
) -> Result<PortFactory<S, [u8], ()>, LinkError> {
    let full = format!("{}/{suffix}", config.prefix);
    let name = ServiceName::new(&full).map_err(|e| shm_err(&format!("service name {full}"), e))?;
    let start = Instant::now();
    loop {
        let result = node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .subscriber_max_buffer_size(config.buffer_size)
            .history_size(0)
            .max_publishers(config.max_publishers)
            .max_subscribers(config.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create();
        match result {
            Ok(service) => return Ok(service),
            Err(e) if is_transient(&e) && start.elapsed() < OPEN_RETRY_FOR => {
                node.try_cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(shm_err(&format!("open service {full}"), e)),
        }
    }
}

/// Opens (or creates) the wake-up event service beside direction `suffix`.
fn open_event<S: Service>(
    node: &Node<S>,
    config: &ShmConfig,
    suffix: &str,
) -> Result<EventFactory<S>, LinkError> {
    let full = format!("{}/{suffix}/wake", config.prefix);
    let name = ServiceName::new(&full).map_err(|e| shm_err(&format!("service name {full}"), e))?;
    let start = Instant::now();
    loop {
        let result = node
            .service_builder(&name)
            .event()
            .max_notifiers(config.max_publishers)
            .max_listeners(config.max_subscribers)
            .open_or_create();
        match result {
            Ok(service) => return Ok(service),
            Err(e) if is_transient_event(&e) && start.elapsed() < OPEN_RETRY_FOR => {
                node.try_cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(shm_err(&format!("open event service {full}"), e)),
        }
    }
}

impl<S: Service> Link for ShmLink<S>
where
    Listener<S>: FileDescriptorBased,
{
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        if frame.len() > MAX_FRAME_LEN {
            self.stats.send_errors += 1;
            return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
        }
        let sent =
            self.publisher.loan_slice_uninit(frame.len()).map_err(|e| shm_err("loan", e)).and_then(
                |sample| sample.write_from_slice(frame).send().map_err(|e| shm_err("send", e)),
            );
        match sent {
            Ok(_) => {
                self.stats.sent += 1;
                // Wakes a peer that waits in the kernel; one that only polls has no listener,
                // and a look at the service's listener count (shared memory) spares the
                // notification. The frame is out either way: a failed wake-up only makes a
                // sleeping peer see it at the end of its wait.
                if self.notify_service.dynamic_config().number_of_listeners() > 0 {
                    let _ = self.notifier.notify();
                }
                Ok(())
            }
            Err(e) => {
                self.stats.send_errors += 1;
                Err(e)
            }
        }
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => return Ok(None),
                Err(e) => {
                    self.stats.recv_errors += 1;
                    return Err(shm_err("receive", e));
                }
            };
            let frame = sample.payload();
            let len = frame.len();
            if len > MAX_FRAME_LEN {
                // (A publisher of another build with a larger slice.)
                self.stats.dropped_oversize += 1;
                continue;
            }
            if len > buf.len() {
                self.stats.dropped_oversize += 1;
                return Err(LinkError::BufferTooSmall { needed: len, got: buf.len() });
            }
            buf[..len].copy_from_slice(frame);
            self.stats.received += 1;
            return Ok(Some(len));
        }
    }

    /// Sleeps on the wake-up event between receives (module docs); the listener is made on
    /// the first call.
    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        let deadline = crate::link::deadline_after(timeout);
        loop {
            if let Some(n) = self.try_recv(buf)? {
                return Ok(Some(n));
            }
            let Some(listener) = &self.listener else {
                // From now on every send of the peer wakes us; look again for a frame sent
                // before the listener existed.
                let listener = self
                    .listen_service
                    .listener_builder()
                    .create()
                    .map_err(|e| shm_err("create listener", e))?;
                self.listener = Some(listener);
                continue;
            };
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Sleep on the listener's socket ourselves: iceoryx2's timed wait sleeps whole
            // scheduler ticks (module `readable`). Then take every notification pending (a
            // frame already read leaves at most one early wake-up).
            // SAFETY: the descriptor belongs to the listener, which outlives this call.
            let fd = unsafe { listener.file_descriptor().native_handle() };
            if crate::readable::wait_readable(fd, deadline - now)? {
                listener.try_wait(|_| {}).map_err(|e| shm_err("wait", e))?;
            }
        }
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }
}
