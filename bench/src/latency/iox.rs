//! iceoryx2 plumbing of the bench: a private namespace per run, the
//! publish + notify / wait + drain pair, and the two wait strategies.

use std::fmt::Debug;
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use altifuse_pipeline::transport::service;
use altifuse_pipeline::wire::monotonic_ns;

use super::work::sleep_until_ns;

/// A private iceoryx2 namespace (file prefix + root folder), so a bench run
/// never meets a daemon under test elsewhere, nor another bench run.
#[derive(Debug, Clone)]
pub struct Namespace {
    pub prefix: String,
    pub root: String,
}

impl Namespace {
    pub fn unique(tag: &str) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        Self {
            prefix: format!("afb{pid}x{n}{tag}_"),
            root: format!("/tmp/altifuse-bench-{pid}/{n}{tag}/"),
        }
    }

    /// Removes what a finished run leaves: iceoryx2 keeps a per-prefix
    /// node counter in /dev/shm forever. Only call once every node of this
    /// (private) namespace is gone.
    pub fn remove_leftovers(&self) {
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            for e in dir.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&self.root);
    }

    pub fn config(&self) -> Result<Config> {
        let mut c = Config::default();
        c.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| anyhow!("iceoryx2 prefix {:?}: {e:?}", self.prefix))?;
        c.global.set_root_path(
            &Path::new(self.root.as_bytes())
                .map_err(|e| anyhow!("iceoryx2 root {:?}: {e:?}", self.root))?,
        );
        Ok(c)
    }

    pub fn node(&self, name: &str) -> Result<Node<service::Service>> {
        let cfg = self.config()?;
        NodeBuilder::new()
            .name(&NodeName::new(name).map_err(|e| anyhow!("node name {name}: {e:?}"))?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<service::Service>()
            .map_err(|e| anyhow!("iceoryx2 node {name}: {e:?}"))
    }
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name {s}: {e:?}"))
}

/// Opens (or creates, whoever comes first) a publish-subscribe service with
/// the capacities every bench process asks for.
fn pubsub<T: Debug + ZeroCopySend + Copy>(
    node: &Node<service::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<service::Service, T, ()>>
{
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(0)
        .subscriber_max_buffer_size(256)
        .max_publishers(2)
        .max_subscribers(8)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow!("service {name}: {e:?}"))
}

fn event(
    node: &Node<service::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<service::Service>> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(8)
        .max_listeners(8)
        .open_or_create()
        .map_err(|e| anyhow!("event {name}: {e:?}"))
}

/// Publishes on `data` and wakes the listeners of `wake`.
pub struct Out<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<service::Service, T, ()>,
    notifier: Notifier<service::Service>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Out<T> {
    pub fn open(node: &Node<service::Service>, data: &str, wake: &str) -> Result<Self> {
        let ps = pubsub::<T>(node, data)?;
        let ev = event(node, wake)?;
        Ok(Self {
            publisher: ps
                .publisher_builder()
                .create()
                .map_err(|e| anyhow!("publisher {data}: {e:?}"))?,
            notifier: ev
                .notifier_builder()
                .create()
                .map_err(|e| anyhow!("notifier {wake}: {e:?}"))?,
        })
    }

    /// Sends one sample (`stamp` runs on it right before the send); a failed
    /// send is counted by the caller, never fatal on the sample path.
    pub fn send(&self, v: &T) -> bool {
        let ok = match self.publisher.loan_uninit() {
            Ok(s) => s.write_payload(*v).send().is_ok(),
            Err(_) => false,
        };
        ok && self.notifier.notify().is_ok()
    }
}

/// A subscriber on `data`.
pub struct In<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<service::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> In<T> {
    pub fn open(node: &Node<service::Service>, data: &str) -> Result<Self> {
        let ps = pubsub::<T>(node, data)?;
        Ok(Self {
            subscriber: ps
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow!("subscriber {data}: {e:?}"))?,
        })
    }

    pub fn try_recv(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s),
            _ => None,
        }
    }
}

/// The wake-up side: a listener on one event service.
pub struct Wake {
    listener: Listener<service::Service>,
}

impl Wake {
    pub fn open(node: &Node<service::Service>, wake: &str) -> Result<Self> {
        let ev = event(node, wake)?;
        Ok(Self {
            listener: ev
                .listener_builder()
                .create()
                .with_context(|| format!("listener {wake}"))
                .map_err(|e| anyhow!("{e:?}"))?,
        })
    }

    /// Blocks until notified or `timeout`, then drains every pending notification.
    pub fn wait(&self, timeout: Duration) {
        let _ = self.listener.timed_wait(|_| {}, timeout);
        let _ = self.listener.try_wait(|_| {});
    }

    pub fn drain(&self) {
        let _ = self.listener.try_wait(|_| {});
    }
}

/// How a receiver waits for its next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Sleep on the event until a publisher notifies (the default; no CPU while idle).
    Event,
    /// Sleep on a timer until just before the next sample is due, then spin
    /// (yielding) on the subscriber for a bounded time; fall back to the event.
    Hybrid,
}

impl WaitStrategy {
    pub fn name(self) -> &'static str {
        match self {
            WaitStrategy::Event => "event",
            WaitStrategy::Hybrid => "hybrid",
        }
    }
}

/// How early the hybrid wakes before a sample is due, and how long it spins.
pub const HYBRID_LEAD_NS: u64 = 60_000;
pub const HYBRID_SPIN_NS: u64 = 400_000;

/// The hybrid's schedule: the next sample is expected one period after the
/// previous one was acquired (the header's `acquired_ns`), plus the chain's
/// own latency, which the spin absorbs.
#[derive(Debug, Clone, Copy)]
pub struct Hybrid {
    period_ns: u64,
    next_acquired_ns: Option<u64>,
}

impl Hybrid {
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            next_acquired_ns: None,
        }
    }

    /// The sample acquired at `acquired_ns` was received.
    pub fn got(&mut self, acquired_ns: u64) {
        self.next_acquired_ns = Some(acquired_ns + self.period_ns);
    }

    /// Waits for the next sample per `strategy`: `poll` returns true once it
    /// received something. Returns when something was received or, at worst,
    /// after the event fallback's `timeout`.
    pub fn wait(
        &mut self,
        strategy: WaitStrategy,
        wake: &Wake,
        timeout: Duration,
        mut poll: impl FnMut() -> bool,
    ) {
        if poll() {
            return;
        }
        if strategy == WaitStrategy::Hybrid {
            if let Some(next) = self.next_acquired_ns {
                let wake_at = next.saturating_sub(HYBRID_LEAD_NS);
                if wake_at > monotonic_ns() {
                    sleep_until_ns(wake_at);
                }
                let give_up = monotonic_ns().max(next) + HYBRID_SPIN_NS;
                loop {
                    if poll() {
                        wake.drain();
                        return;
                    }
                    if monotonic_ns() > give_up {
                        break;
                    }
                    // let a stage sharing this core run: it may be the one we wait for
                    std::thread::yield_now();
                }
            }
        }
        wake.wait(timeout);
    }
}
