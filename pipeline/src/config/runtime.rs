use serde::{Deserialize, Serialize};

use super::Invalid;

/// iceoryx2 services and their capacities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Prefix of every service name (`<prefix>/imu`, …).
    pub prefix: String,
    /// Consumers (taps, monitors, recorders, `status`, your code) each
    /// service admits; the stages' subscribers have slots of their own on
    /// top (`transport::STAGE_SUBSCRIBER_SLOTS`), which no consumer takes.
    pub max_subscribers: usize,
    /// Samples buffered per subscriber before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Samples a late subscriber receives on attach.
    pub history: usize,
    /// Replay flow control: samples acquire may have in flight ahead of the
    /// slowest lossless consumer (fuse, and the recorder when recording).
    /// Must be below `subscriber_buffer` so no chain buffer can overflow.
    pub replay_window: usize,
    /// iceoryx2 file prefix (empty = iceoryx2's own config); a separate
    /// value gives a separate namespace (tests, a second installation).
    pub iceoryx2_prefix: String,
    /// iceoryx2 root folder (empty = iceoryx2's own config).
    pub iceoryx2_root: String,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "altifuse".into(),
            max_subscribers: 8,
            subscriber_buffer: 256,
            history: 0,
            replay_window: 64,
            iceoryx2_prefix: String::new(),
            iceoryx2_root: String::new(),
        }
    }
}

/// The most consumers a service may have (`ipc.max_subscribers`).
pub const MAX_SUBSCRIBERS: usize = 256;
/// The longest subscriber buffer or history, samples.
pub const MAX_BUFFER: usize = 65_536;

impl IpcConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.prefix.is_empty() {
            return Err(Invalid::new("ipc.prefix", "must not be empty"));
        }
        // the upper bounds keep the shared memory of a service within reason:
        // each subscriber's buffer is set aside for every publisher of it
        if !(1..=MAX_SUBSCRIBERS).contains(&self.max_subscribers) {
            return Err(Invalid::new(
                "ipc.max_subscribers",
                format!(
                    "must be 1 to {MAX_SUBSCRIBERS}, got {}",
                    self.max_subscribers
                ),
            ));
        }
        if !(1..=MAX_BUFFER).contains(&self.subscriber_buffer) {
            return Err(Invalid::new(
                "ipc.subscriber_buffer",
                format!(
                    "must be 1 to {MAX_BUFFER} samples (at 200 Hz, {} s), got {}",
                    MAX_BUFFER / 200,
                    self.subscriber_buffer
                ),
            ));
        }
        if self.history > MAX_BUFFER {
            return Err(Invalid::new(
                "ipc.history",
                format!("must be at most {MAX_BUFFER} samples, got {}", self.history),
            ));
        }
        if self.replay_window == 0 || self.replay_window >= self.subscriber_buffer {
            return Err(Invalid::new(
                "ipc.replay_window",
                format!(
                    "must be at least 1 and below ipc.subscriber_buffer ({}), got {}",
                    self.subscriber_buffer, self.replay_window
                ),
            ));
        }
        if self.prefix.contains(char::is_whitespace) {
            return Err(Invalid::new("ipc.prefix", "must not contain whitespace"));
        }
        if self.iceoryx2_prefix.contains('/') {
            return Err(Invalid::new("ipc.iceoryx2_prefix", "must not contain '/'"));
        }
        Ok(())
    }
}

/// Supervision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// First restart delay after a stage dies, ms; doubles up to `restart_backoff_max_ms`.
    pub restart_backoff_ms: u64,
    pub restart_backoff_max_ms: u64,
    /// A stage that ran this long is considered healthy again: its backoff resets.
    pub restart_reset_after_ms: u64,
    /// Live sources only: fuse stops waiting for a silent input after this
    /// long (a restarting stage) and merges what it has by sequence number.
    /// Replay never skips (that would break determinism); it waits.
    pub merge_timeout_ms: u64,
    /// Grace period for a stage to exit after SIGTERM before SIGKILL, ms.
    pub stop_timeout_ms: u64,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5000,
            restart_reset_after_ms: 10000,
            merge_timeout_ms: 200,
            stop_timeout_ms: 2000,
        }
    }
}

impl DaemonConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.restart_backoff_ms == 0 {
            return Err(Invalid::new(
                "daemon.restart_backoff_ms",
                "must be at least 1",
            ));
        }
        if self.restart_backoff_max_ms < self.restart_backoff_ms {
            return Err(Invalid::new(
                "daemon.restart_backoff_max_ms",
                "must be at least daemon.restart_backoff_ms",
            ));
        }
        if self.merge_timeout_ms == 0 {
            return Err(Invalid::new(
                "daemon.merge_timeout_ms",
                "must be at least 1",
            ));
        }
        if self.stop_timeout_ms == 0 {
            return Err(Invalid::new("daemon.stop_timeout_ms", "must be at least 1"));
        }
        Ok(())
    }
}

/// Real-time settings of one stage process.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// Pin to this core (none = let the scheduler choose).
    pub core: Option<usize>,
    /// SCHED_FIFO priority 1–99 (none = normal scheduling).
    pub fifo_priority: Option<i32>,
    pub mlockall: bool,
    /// Hold /dev/cpu_dma_latency at 0 while running.
    pub cpu_dma_latency_zero: bool,
}

impl RealtimeConfig {
    /// Anything to apply at all?
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl RealtimeConfig {
    fn validate(&self, stage: &str) -> Result<(), Invalid> {
        if let Some(p) = self.fifo_priority {
            if !(1..=99).contains(&p) {
                return Err(Invalid::new(
                    format!("stages.{stage}.fifo_priority"),
                    format!("must be 1–99, got {p}"),
                ));
            }
        }
        Ok(())
    }
}

/// How a stage waits for its next input (`[stages] wait`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Sleep on the iceoryx2 event until the publisher notifies (no CPU while idle).
    #[default]
    Event,
    /// Sleep until just before the next sample is due (learned from the
    /// samples' schedule), spin on the subscriber for a bounded time, then
    /// fall back to the event: lower latency for a little CPU.
    Hybrid,
}

impl WaitMode {
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Event => "event",
            WaitMode::Hybrid => "hybrid",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StagesConfig {
    /// The wait strategy of every stage.
    pub wait: WaitMode,
    /// hybrid: wake this long before the next sample is due, µs (on top of
    /// the learned wake-up lateness when `hybrid_adaptive`).
    pub hybrid_margin_us: u64,
    /// hybrid: spin at most this long past the due time, µs, then fall back
    /// to the event.
    pub hybrid_spin_limit_us: u64,
    /// hybrid: add the learned lateness of this stage's timer wake-ups to the margin.
    pub hybrid_adaptive: bool,
    pub acquire: RealtimeConfig,
    pub project: RealtimeConfig,
    pub barocorr: RealtimeConfig,
    pub fuse: RealtimeConfig,
}

impl Default for StagesConfig {
    fn default() -> Self {
        Self {
            wait: WaitMode::Event,
            hybrid_margin_us: 20,
            hybrid_spin_limit_us: 300,
            hybrid_adaptive: true,
            acquire: RealtimeConfig::default(),
            project: RealtimeConfig::default(),
            barocorr: RealtimeConfig::default(),
            fuse: RealtimeConfig::default(),
        }
    }
}

/// Longest margin or spin limit accepted, µs (one period at 200 Hz).
pub const HYBRID_MAX_US: u64 = 5_000;

impl StagesConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.hybrid_margin_us > HYBRID_MAX_US {
            return Err(Invalid::new(
                "stages.hybrid_margin_us",
                format!(
                    "must be at most {HYBRID_MAX_US}, got {}",
                    self.hybrid_margin_us
                ),
            ));
        }
        if self.hybrid_spin_limit_us == 0 || self.hybrid_spin_limit_us > HYBRID_MAX_US {
            return Err(Invalid::new(
                "stages.hybrid_spin_limit_us",
                format!(
                    "must be 1–{HYBRID_MAX_US}, got {}",
                    self.hybrid_spin_limit_us
                ),
            ));
        }
        self.acquire.validate("acquire")?;
        self.project.validate("project")?;
        self.barocorr.validate("barocorr")?;
        self.fuse.validate("fuse")
    }
}
