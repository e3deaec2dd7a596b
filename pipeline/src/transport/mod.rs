//! The transport of the daemon: iceoryx2 services, their names and
//! capacities, typed publisher/subscriber wrappers with companion event
//! services, and an event-driven wait over any number of inputs.
//!
//! Every data service `<prefix>/<topic>` is a publish-subscribe service of
//! one wire type plus an event service of the same name: a publisher sends
//! the sample, then notifies; a subscriber sleeps on the event listener (no
//! busy loop), drains the events, then receives every queued sample. All
//! capacities come from [`IpcConfig`] and every service is opened with the
//! same settings by whoever comes first (normally the daemon), so a late
//! consumer can always attach while subscriber slots remain.
//!
//! Safe overflow is on everywhere: a slow subscriber loses its own oldest
//! samples and never blocks a publisher. The chain itself stays lossless in
//! replay by flow control (see [`Progress`] and `docs/PIPELINE.md`).
//!
//! Every node and port is of [`service::Service`]: iceoryx2's `ipc::Service`
//! on the wire (plain `ipc::Service` processes interoperate), with its
//! per-loan state recycled by [`pool`] so the per-sample path allocates nothing.

mod leftovers;
pub mod pool;
pub mod service;
mod signals;
mod topics;
mod wait;

pub use leftovers::{
    node_id_origin, node_pid_of, remove_events_of_gone_processes, remove_nodes_of_dead_process,
    remove_nodes_of_gone_processes, Leftovers,
};
pub use signals::{install_stop_handlers, request_stop, stop_requested};
pub use topics::*;
pub use wait::{ms_until, WaitOutcome, Waiter};

use core::fmt::Debug;

use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::config::IpcConfig;

/// A transport failure, naming what was being done.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {detail}")]
pub struct TransportError {
    pub what: String,
    pub detail: String,
}

impl TransportError {
    fn new(what: impl Into<String>, detail: impl Debug) -> Self {
        Self {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

/// The iceoryx2 configuration for `ipc`: iceoryx2's own (its search order)
/// with `iceoryx2_prefix` / `iceoryx2_root` applied when set, so a test or a
/// second installation gets a namespace of its own.
pub fn iceoryx2_config(ipc: &IpcConfig) -> Result<iceoryx2::config::Config, TransportError> {
    // iceoryx2 warns on stderr that it found no config file; only errors
    // are worth showing (IOX2_LOG_LEVEL overrides).
    set_log_level_from_env_or(LogLevel::Error);
    let mut cfg = iceoryx2::config::Config::global_config().clone();
    if !ipc.iceoryx2_prefix.is_empty() {
        cfg.global.prefix = FileName::new(ipc.iceoryx2_prefix.as_bytes())
            .map_err(|e| TransportError::new("ipc.iceoryx2_prefix", e))?;
    }
    if !ipc.iceoryx2_root.is_empty() {
        let mut root = ipc.iceoryx2_root.clone();
        if !root.ends_with('/') {
            root.push('/');
        }
        let p = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| TransportError::new("ipc.iceoryx2_root", e))?;
        cfg.global.set_root_path(&p);
    }
    Ok(cfg)
}

/// Removes the namespace's 16-byte node-counter segment
/// (`<prefix>…node….global_mgmt` in /dev/shm) when no node, alive or dead,
/// is left in it, so a stopped daemon leaves nothing behind. iceoryx2 keeps
/// that segment on purpose; it is recreated by the next node.
pub fn remove_namespace_if_unused(ipc: &IpcConfig) -> Result<bool, TransportError> {
    let cfg = iceoryx2_config(ipc)?;
    let mut nodes = 0;
    Node::<service::Service>::list(&cfg, |_| {
        nodes += 1;
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new("list nodes", e))?;
    if nodes > 0 {
        return Ok(false);
    }
    // SAFETY: no node of this namespace exists (checked just above); a node
    // created concurrently would recreate the segment on open_or_create.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<service::Service>(&cfg) }
        .map_err(|e| TransportError::new("remove the node counter segment", e))
}

/// Why a node cannot be created, when the reason is the usual one: the
/// iceoryx2 folder exists but belongs to another user (the daemon runs as
/// that user; its shared memory is private to it).
fn foreign_root(root: &str) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(root).ok()?;
    let c = std::ffi::CString::new(root).ok()?;
    // SAFETY: access() only reads the NUL-terminated path it is given.
    let usable = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK | libc::X_OK) } == 0;
    // SAFETY: geteuid() has no preconditions.
    let me = unsafe { libc::geteuid() };
    (!usable && meta.uid() != me).then(|| {
        format!(
            "{root} belongs to user {}, not to this one ({me}): run this as the daemon's user, whose shared memory it is, or give this run a namespace of its own with [ipc] iceoryx2_prefix and iceoryx2_root",
            meta.uid()
        )
    })
}

/// One process's (or thread's) connection: an iceoryx2 node and the capacities.
pub struct Transport {
    node: Option<Node<service::Service>>,
    ipc: IpcConfig,
}

impl Drop for Transport {
    /// The last node of a namespace to go also removes its node counter,
    /// so a tap, a stage run by hand or a test leaves nothing in /dev/shm.
    fn drop(&mut self) {
        drop(self.node.take());
        let _ = remove_namespace_if_unused(&self.ipc);
    }
}

impl Transport {
    /// A node named `name`. iceoryx2's own signal handling is disabled: the
    /// process installs [`install_stop_handlers`] so that a SIGTERM at any
    /// moment (even before the first wait) ends in an orderly shutdown.
    pub fn new(name: &str, ipc: &IpcConfig) -> Result<Self, TransportError> {
        let cfg = iceoryx2_config(ipc)?;
        let node_name: NodeName = name
            .try_into()
            .map_err(|e| TransportError::new(format!("node name {name:?}"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<service::Service>()
            .map_err(|e| {
                let mut what = format!("create node {name}");
                if let Some(hint) = foreign_root(&cfg.global.root_path().to_string()) {
                    what += &format!(" ({hint})");
                }
                TransportError::new(what, e)
            })?;
        Ok(Self {
            node: Some(node),
            ipc: ipc.clone(),
        })
    }

    fn node(&self) -> &Node<service::Service> {
        // only None inside Drop
        self.node.as_ref().expect("node present until drop")
    }

    pub fn ipc(&self) -> &IpcConfig {
        &self.ipc
    }

    fn service_name(&self, suffix: &str) -> Result<ServiceName, TransportError> {
        let s = service_name(&self.ipc.prefix, suffix);
        s.as_str()
            .try_into()
            .map_err(|e| TransportError::new(format!("service name {s:?}"), e))
    }

    fn open_pubsub<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<PubSubFactory<service::Service, T, ()>, TransportError> {
        let name = self.service_name(topic.suffix)?;
        let c = topic.capacities(&self.ipc);
        self.node()
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(c.max_publishers)
            .max_subscribers(c.max_subscribers)
            .max_nodes(c.max_nodes)
            .subscriber_max_buffer_size(c.buffer)
            .history_size(c.history)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| {
                TransportError::new(
                    format!(
                        "open service {}",
                        service_name(&self.ipc.prefix, topic.suffix)
                    ),
                    e,
                )
            })
    }

    fn open_event<T>(
        &self,
        topic: &Topic<T>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<service::Service>, TransportError>
    {
        let name = self.service_name(topic.suffix)?;
        let c = topic.capacities(&self.ipc);
        self.node()
            .service_builder(&name)
            .event()
            .max_notifiers(c.max_publishers)
            .max_listeners(c.max_subscribers)
            .max_nodes(c.max_nodes)
            .open_or_create()
            .map_err(|e| {
                TransportError::new(
                    format!(
                        "open event service {}",
                        service_name(&self.ipc.prefix, topic.suffix)
                    ),
                    e,
                )
            })
    }

    /// The event service whose listeners are `topic`'s consumer slots
    /// ([`consumer_slots_name`]): `ipc.max_subscribers` listeners, one per consumer.
    fn open_consumer_slots<T>(
        &self,
        topic: &Topic<T>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<service::Service>, TransportError>
    {
        let s = consumer_slots_name(&self.ipc.prefix, topic.suffix);
        let name: ServiceName = s
            .as_str()
            .try_into()
            .map_err(|e| TransportError::new(format!("service name {s:?}"), e))?;
        let c = topic.capacities(&self.ipc);
        self.node()
            .service_builder(&name)
            .event()
            .max_notifiers(1)
            .max_listeners(c.consumers)
            .max_nodes(c.consumers + 4)
            .open_or_create()
            .map_err(|e| self.consumers_full(topic.suffix, &e))
    }

    /// A consumer slot of `topic` could not be taken (the error says why).
    fn consumers_full(&self, suffix: &str, e: &dyn Debug) -> TransportError {
        let mut err = TransportError::new(format!("consumer slot on {suffix}"), e);
        if err.detail.contains("ExceedsMax") {
            err.detail += &format!(
                " (every consumer slot of {} is taken: the daemon's ipc.max_subscribers, {} in this configuration, sets how many consumers (taps, monitors, recorders, status, steps, your code) each service admits, apart from the stages' own slots; stop a consumer, or raise it in the daemon's configuration and restart the daemon)",
                service_name(&self.ipc.prefix, suffix),
                self.ipc.max_subscribers
            );
        }
        err
    }

    /// Creates (or opens) the data and event services of `topic` and its
    /// consumer slots, and keeps them open for as long as the returned value
    /// lives (the daemon holds all).
    pub fn hold<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Held, TransportError> {
        let ps = self.open_pubsub(topic)?;
        let ev = self.open_event(topic)?;
        let slots = self.open_consumer_slots(topic)?;
        Ok(Held {
            _keep: Box::new((ps, ev, slots)),
        })
    }

    pub fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Outlet<T>, TransportError> {
        let service = self.open_pubsub(topic)?;
        let events = self.open_event(topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| TransportError::new(format!("publisher on {}", topic.suffix), e))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::new(format!("notifier on {}", topic.suffix), e))?;
        Ok(Outlet {
            publisher,
            notifier,
            service,
            sent: 0,
            failed: 0,
        })
    }

    /// A consumer's subscriber (taps, monitors, recorders, `status`, your
    /// code): it first takes one of `topic`'s `ipc.max_subscribers` consumer
    /// slots, and fails at once, naming the limit, when none is free. It
    /// never takes a slot the stages keep ([`STAGE_SUBSCRIBER_SLOTS`]).
    pub fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Inlet<T>, TransportError> {
        let slot = self.consumer_slot(topic)?;
        let mut inlet = self.inlet(topic, "consumer")?;
        inlet._slot = Some(slot);
        Ok(inlet)
    }

    /// One of `topic`'s consumer slots, held for as long as the returned
    /// value lives (a listener of its consumer-slot service).
    fn consumer_slot<T>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Box<dyn core::any::Any>, TransportError> {
        let slots = self.open_consumer_slots(topic)?;
        let slot = slots
            .listener_builder()
            .create()
            .map_err(|e| self.consumers_full(topic.suffix, &e))?;
        Ok(Box::new((slot, slots)))
    }

    /// A stage's subscriber: on the slots kept for the stages
    /// ([`STAGE_SUBSCRIBER_SLOTS`]), which consumers cannot take.
    pub fn stage_subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Inlet<T>, TransportError> {
        self.inlet(topic, "stage")
    }

    fn inlet<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
        who: &str,
    ) -> Result<Inlet<T>, TransportError> {
        let service = self.open_pubsub(topic)?;
        let events = self.open_event(topic)?;
        // the service itself is full: only a process attached without a
        // consumer slot (plain iceoryx2) or more stages than it keeps slots
        // for can do that
        let full = |what: &str, e: &dyn Debug| {
            let mut err = TransportError::new(format!("{what} on {}", topic.suffix), e);
            if err.detail.contains("ExceedsMax") {
                err.detail += &format!(
                    " (every subscriber slot of {} is taken ({} for consumers, {STAGE_SUBSCRIBER_SLOTS} for the stages; this is a {who}): a process attached to it without an altifuse consumer slot, a plain iceoryx2 subscriber, holds one)",
                    service_name(&self.ipc.prefix, topic.suffix),
                    self.ipc.max_subscribers
                );
            }
            err
        };
        // the listener first: a sample sent after the subscriber exists
        // then always has a pending notification
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| full("listener", &e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| full("subscriber", &e))?;
        Ok(Inlet {
            subscriber,
            listener,
            service,
            _slot: None,
        })
    }

    /// A subscriber without a listener, for a consumer that polls now and
    /// then (the daemon watching for a replay's end): it adds no wake-up to
    /// the publisher's per-sample notify. Like every subscriber it loses its
    /// own oldest samples when it falls behind, never the newest.
    pub fn poller<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Poller<T>, TransportError> {
        // a consumer like any other: on a consumer slot, never a stage's
        let slot = self.consumer_slot(topic)?;
        let service = self.open_pubsub(topic)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| TransportError::new(format!("subscriber on {}", topic.suffix), e))?;
        Ok(Poller {
            subscriber,
            _slot: slot,
        })
    }

    /// Number of (publishers, subscribers) currently on `topic`'s data service.
    pub fn participants<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<(usize, usize), TransportError> {
        let s = self.open_pubsub(topic)?;
        let d = s.dynamic_config();
        Ok((d.number_of_publishers(), d.number_of_subscribers()))
    }

    /// Removes what dead nodes (e.g. a stage killed with SIGKILL) left
    /// behind in this namespace; returns how many dead nodes were cleaned.
    pub fn remove_dead_nodes(&self) -> u64 {
        self.node().try_cleanup_dead_nodes().cleanups
    }
}

/// Keeps a service alive.
pub struct Held {
    _keep: Box<dyn core::any::Any>,
}

/// Removes the stale resources of every dead node in `ipc`'s namespace
/// without creating a node of our own; returns how many were removed.
pub fn remove_dead_nodes(ipc: &IpcConfig) -> Result<usize, TransportError> {
    let cfg = iceoryx2_config(ipc)?;
    let mut removed = 0;
    Node::<service::Service>::list(&cfg, |n| {
        if let NodeState::Dead(v) = n {
            if v.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new("list nodes", e))?;
    Ok(removed)
}

/// A publisher and its notifier. `send` is the per-sample path: a loan, a
/// copy into shared memory, a send and a notify; no allocation (the loan's
/// state is a pooled block, see [`service`]), no lock, no log.
pub struct Outlet<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<service::Service, T, ()>,
    notifier: Notifier<service::Service>,
    service: PubSubFactory<service::Service, T, ()>,
    /// Samples handed to iceoryx2.
    pub sent: u64,
    /// Samples that could not be loaned or sent (counted, never logged here).
    pub failed: u64,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// Sends one sample and wakes the subscribers.
    pub fn send(&mut self, value: &T) -> bool {
        let ok = match self.publisher.loan_uninit() {
            Ok(s) => s.write_payload(*value).send().is_ok(),
            Err(_) => false,
        };
        if ok {
            self.sent += 1;
            let _ = self.notifier.notify();
        } else {
            self.failed += 1;
        }
        ok
    }

    /// Subscribers currently connected to this service.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// A subscriber that is polled (see [`Transport::poller`]).
pub struct Poller<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<service::Service, T, ()>,
    /// Its consumer slot, held for as long as it is attached (after the port).
    _slot: Box<dyn core::any::Any>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Poller<T> {
    /// The next queued sample, copied out of shared memory.
    pub fn receive(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s.payload()),
            _ => None,
        }
    }
}

/// A subscriber and the listener it sleeps on.
pub struct Inlet<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<service::Service, T, ()>,
    listener: Listener<service::Service>,
    service: PubSubFactory<service::Service, T, ()>,
    /// A consumer's slot, held for as long as it is attached (after the ports).
    _slot: Option<Box<dyn core::any::Any>>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Inlet<T> {
    /// Consumes the pending wake-ups (call before draining with [`Inlet::receive`]).
    pub fn clear_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// The next queued sample, copied out of shared memory.
    pub fn receive(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s.payload()),
            _ => None,
        }
    }

    /// Whether a sample is queued, without taking it (the hybrid wait's probe).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// The file descriptor a [`Waiter`] sleeps on.
    pub fn fd(&self) -> i32 {
        // SAFETY: the listener outlives every Waiter registration made from
        // it (the Waiter only stores the number and never closes it).
        unsafe { self.listener.file_descriptor().native_handle() }
    }

    /// Publishers currently connected to this service.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Samples this subscriber queues (per publisher) before it loses its
    /// own oldest: the service's buffer, as its creator set it.
    pub fn buffer_size(&self) -> usize {
        self.subscriber.buffer_size()
    }
}

#[cfg(test)]
mod tests {
    use super::foreign_root;

    #[test]
    fn a_root_folder_of_ours_or_none_needs_no_hint() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(foreign_root(dir.path().to_str().unwrap()), None);
        assert_eq!(foreign_root("/nonexistent/iceoryx2/"), None);
    }
}
