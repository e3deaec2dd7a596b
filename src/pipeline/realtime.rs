//! Real-time settings of one stage (config `[stages.<name>]`): core
//! pinning, SCHED_FIFO, mlockall, a /dev/cpu_dma_latency hold. Each one that
//! is not permitted gives a warning and the stage runs on.

use std::io::Write;

use altifuse_pipeline::config::RealtimeConfig;

/// Keeps what must stay open while the stage runs (the cpu_dma_latency fd).
#[derive(Debug, Default)]
pub struct RealtimeGuard {
    _dma_latency: Option<std::fs::File>,
}

pub fn apply(stage: &str, rt: &RealtimeConfig) -> RealtimeGuard {
    let mut guard = RealtimeGuard::default();
    if let Some(core) = rt.core {
        let ok = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|c| c.id == core))
            .map(core_affinity::set_for_current)
            .unwrap_or(false);
        if ok {
            tracing::info!(stage, core, "pinned to core");
        } else {
            tracing::warn!(stage, core, "cannot pin to core; running unpinned");
        }
    }
    if let Some(prio) = rt.fifo_priority {
        let p = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: plain syscall on the calling thread with a valid sched_param.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) };
        if r == 0 {
            tracing::info!(stage, prio, "SCHED_FIFO");
        } else {
            tracing::warn!(stage, prio, error = %std::io::Error::last_os_error(),
                "SCHED_FIFO not permitted; running with normal scheduling");
        }
    }
    if rt.mlockall {
        // SAFETY: plain syscall.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r == 0 {
            tracing::info!(stage, "memory locked");
        } else {
            tracing::warn!(stage, error = %std::io::Error::last_os_error(),
                "mlockall not permitted; running unlocked");
        }
    }
    if rt.cpu_dma_latency_zero {
        match std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
        {
            Ok(mut f) => match f.write_all(&0i32.to_ne_bytes()) {
                Ok(()) => {
                    tracing::info!(stage, "holding /dev/cpu_dma_latency at 0");
                    guard._dma_latency = Some(f);
                }
                Err(e) => tracing::warn!(stage, error = %e, "cannot write /dev/cpu_dma_latency"),
            },
            Err(e) => {
                tracing::warn!(stage, error = %e, "cannot open /dev/cpu_dma_latency; running on")
            }
        }
    }
    guard
}
