use serde::{Deserialize, Serialize};

use super::Invalid;

/// iceoryx2 services and their capacities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Prefix of every service name (`<prefix>/imu`, …).
    pub prefix: String,
    /// Subscribers each service admits (the chain's own plus extra consumers).
    pub max_subscribers: usize,
    /// Samples buffered per subscriber before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Samples a late subscriber receives on attach.
    pub history: usize,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "altifuse".into(),
            max_subscribers: 8,
            subscriber_buffer: 256,
            history: 0,
        }
    }
}

impl IpcConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.prefix.is_empty() {
            return Err(Invalid::new("ipc.prefix", "must not be empty"));
        }
        if self.max_subscribers == 0 {
            return Err(Invalid::new("ipc.max_subscribers", "must be at least 1"));
        }
        if self.subscriber_buffer == 0 {
            return Err(Invalid::new("ipc.subscriber_buffer", "must be at least 1"));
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
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5000,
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

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StagesConfig {
    pub acquire: RealtimeConfig,
    pub project: RealtimeConfig,
    pub barocorr: RealtimeConfig,
    pub fuse: RealtimeConfig,
}

impl StagesConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.acquire.validate("acquire")?;
        self.project.validate("project")?;
        self.barocorr.validate("barocorr")?;
        self.fuse.validate("fuse")
    }
}
