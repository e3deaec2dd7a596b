//! Service names, their payload types and capacities.

use std::marker::PhantomData;

use iceoryx2::prelude::*;

use crate::config::IpcConfig;
use crate::events::StepEvent;
use crate::wire::{BaroHeight, BaroSample, Header, HeightEstimate, ImuSample, VerticalAccel};

/// One service: its name below the prefix and its payload type.
#[derive(Debug)]
pub struct Topic<T> {
    pub suffix: &'static str,
    kind: Kind,
    _payload: PhantomData<fn() -> T>,
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    /// A sample stream of the chain: capacities from `[ipc]`.
    Data,
    /// Once-a-second stage statistics.
    Status,
    /// Flow-control acknowledgements (replay).
    Progress,
}

impl<T> Topic<T> {
    const fn new(suffix: &'static str, kind: Kind) -> Self {
        Self {
            suffix,
            kind,
            _payload: PhantomData,
        }
    }

    /// The capacities this topic is created with.
    pub fn capacities(&self, ipc: &IpcConfig) -> Capacities {
        let (max_publishers, buffer, history) = match self.kind {
            // 2 publishers: a restarted stage may open its publisher before
            // the dead one's port has been reclaimed.
            Kind::Data => (2, ipc.subscriber_buffer, ipc.history),
            // 4 stages + the recorder, with room for restarts.
            Kind::Status => (8, 16, 0),
            Kind::Progress => (4, ipc.subscriber_buffer, 0),
        };
        let max_subscribers = ipc.max_subscribers + STAGE_SUBSCRIBER_SLOTS;
        Capacities {
            max_publishers,
            consumers: ipc.max_subscribers,
            max_subscribers,
            max_nodes: max_subscribers + max_publishers + 4,
            buffer,
            history,
        }
    }
}

/// Subscriber (and listener) slots every service keeps for the stages on top
/// of the consumers' `ipc.max_subscribers`: the stage's port and, while the
/// port of a killed predecessor is not yet reclaimed, its restart's. No
/// consumer can take them (see [`Transport::subscriber`]), so a stage
/// restarted while its service is full of consumers still gets its slot.
///
/// [`Transport::subscriber`]: super::Transport::subscriber
pub const STAGE_SUBSCRIBER_SLOTS: usize = 2;

/// What a service is created with (see [`Topic::capacities`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacities {
    pub max_publishers: usize,
    /// Consumers (taps, monitors, recorders, `status`, your code) the service
    /// admits: `ipc.max_subscribers`, counted by its consumer-slot service.
    pub consumers: usize,
    /// `consumers` + [`STAGE_SUBSCRIBER_SLOTS`].
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// Samples queued per subscriber before the oldest is overwritten.
    pub buffer: usize,
    /// Samples a subscriber gets on attach.
    pub history: usize,
}

/// `<prefix>/<suffix>`.
pub fn service_name(prefix: &str, suffix: &str) -> String {
    format!("{prefix}/{suffix}")
}

/// `<prefix>/<suffix>/consumers`: the event service whose listeners are the
/// consumer slots of `<prefix>/<suffix>` (one per consumer, at most
/// `ipc.max_subscribers`).
pub fn consumer_slots_name(prefix: &str, suffix: &str) -> String {
    format!("{prefix}/{suffix}/consumers")
}

/// Raw IMU samples from acquire.
pub const IMU: Topic<ImuSample> = Topic::new("imu", Kind::Data);
/// Raw barometer samples from acquire, mobile AND reference on one service
/// so barocorr sees them in acquisition order.
pub const BARO: Topic<BaroSample> = Topic::new("baro", Kind::Data);
/// Vertical acceleration from project.
pub const VERTICAL: Topic<VerticalAccel> = Topic::new("vertical", Kind::Data);
/// Barometric height from barocorr.
pub const HEIGHT: Topic<BaroHeight> = Topic::new("height", Kind::Data);
/// Fused height estimates from fuse.
pub const ESTIMATE: Topic<HeightEstimate> = Topic::new("estimate", Kind::Data);
/// Once-a-second [`StageStats`] of every stage.
pub const STATUS: Topic<StageStats> = Topic::new("status", Kind::Status);
/// Once-a-second [`FilterHealth`] of the fuse stage.
pub const FILTER: Topic<FilterHealth> = Topic::new("filter", Kind::Status);
/// [`Progress`] acknowledgements that pace a replay to the chain.
pub const PROGRESS: Topic<Progress> = Topic::new("progress", Kind::Progress);
/// Step and transit events from the step classifier (`altifuse steps`).
pub const EVENTS: Topic<StepEvent> = Topic::new("events", Kind::Data);

/// Every service name suffix, for documentation and `status`.
pub const ALL_SUFFIXES: [&str; 9] = [
    IMU.suffix,
    BARO.suffix,
    VERTICAL.suffix,
    HEIGHT.suffix,
    ESTIMATE.suffix,
    STATUS.suffix,
    FILTER.suffix,
    PROGRESS.suffix,
    EVENTS.suffix,
];

/// `seq` of the end-of-stream marker. It is a normal sample of the IMU
/// stream (and of vertical and estimate after it) whose header carries the
/// totals: `imu_count` / `baro_count` = every IMU / mobile-barometer sample
/// emitted. fuse releases it only after every barometer sample, so its
/// arrival downstream means every estimate has been published.
pub const EOS_SEQ: u64 = u64::MAX;

pub fn is_eos(h: &Header) -> bool {
    h.seq == EOS_SEQ
}

/// The end-of-stream header after `imu` IMU and `baro` mobile-barometer samples.
pub fn eos_header(imu: u64, baro: u64, sensor_time_s: f64) -> Header {
    Header {
        seq: EOS_SEQ,
        imu_count: imu,
        baro_count: baro,
        sensor_time_s,
        ..Header::default()
    }
}

/// Stage ids of [`StageStats::stage`] and [`Progress::stage`].
pub const STAGE_ACQUIRE: u32 = 0;
pub const STAGE_PROJECT: u32 = 1;
pub const STAGE_BAROCORR: u32 = 2;
pub const STAGE_FUSE: u32 = 3;
pub const STAGE_RECORDER: u32 = 4;
pub const STAGE_NAMES: [&str; 5] = ["acquire", "project", "barocorr", "fuse", "recorder"];

/// What a stage publishes once a second on [`STATUS`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.StageStats.v1")]
pub struct StageStats {
    pub stage: u32,
    pub pid: u32,
    /// CLOCK_MONOTONIC of this report, ns.
    pub at_ns: u64,
    pub uptime_s: f64,
    /// Totals since the stage started.
    pub samples_in: u64,
    pub samples_out: u64,
    /// Inputs missing from the sequence (lost upstream or overwritten here).
    pub dropped: u64,
    /// Output rate over the last report period, Hz.
    pub rate_hz: f64,
    /// acquisition → this stage's publish, over the last period, µs.
    pub latency_mean_us: f64,
    pub latency_max_us: f64,
    /// acquire: wake-up lateness against the absolute deadline, max over the period, µs.
    pub jitter_max_us: f64,
    /// Times the replay flow control had to wait for the chain (acquire).
    pub flow_waits: u64,
}

/// What the fuse stage's filter has done since it started, once a second on
/// [`FILTER`]: its counters, and the barometer innovations' NIS (sum and
/// count, in motion and at rest: the mean is 1 when the noise model fits).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.FilterHealth.v2")]
pub struct FilterHealth {
    /// CLOCK_MONOTONIC of this report, ns.
    pub at_ns: u64,
    pub pid: u32,
    pub _reserved: u32,
    pub imu_samples: u64,
    pub stationary_samples: u64,
    pub zupts: u64,
    pub baro_fused: u64,
    pub baro_rejected: u64,
    pub baro_invalid: u64,
    pub gate_reopens: u64,
    pub accel_invalid: u64,
    pub time_gaps: u64,
    pub time_backwards: u64,
    pub filter_resets: u64,
    pub nis_sum_moving: f64,
    pub nis_count_moving: u64,
    pub nis_sum_at_rest: f64,
    pub nis_count_at_rest: u64,
    /// The barometer noise std in use (white, with quantisation), m.
    pub baro_noise_std_m: f64,
    /// Barometer samples not fused: too far past the last IMU sample.
    pub baro_without_imu: u64,
}

/// "Everything up to `seq` has been consumed by `stage`": the replay flow control.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.Progress.v1")]
pub struct Progress {
    pub seq: u64,
    pub stage: u32,
    pub _reserved: u32,
}

const _: () = assert!(core::mem::size_of::<StageStats>() == 88);
const _: () = assert!(core::mem::size_of::<Progress>() == 16);
const _: () = assert!(core::mem::size_of::<FilterHealth>() == 152);
