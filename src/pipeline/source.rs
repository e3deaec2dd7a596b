//! The acquire stage's source, chosen by `[source] kind`.

use std::path::Path;

use altifuse_pipeline::config::{SourceConfig, SourceKind};
use altifuse_pipeline::source::SampleSource;
use altifuse_pipeline::sources::open_replay;

/// Opens the configured source.
pub fn open(cfg: &SourceConfig) -> anyhow::Result<Box<dyn SampleSource>> {
    match cfg.kind {
        SourceKind::Replay => Ok(Box::new(open_replay(Path::new(&cfg.file), &cfg.format)?)),
        SourceKind::Sim => super::sim::open(cfg),
        SourceKind::Xsens => Ok(Box::new(
            altifuse_pipeline::xsens::device::XsensSource::open(&cfg.xsens)?,
        )),
        SourceKind::Iio => Ok(Box::new(altifuse_pipeline::iio::IioSource::open(&cfg.iio)?)),
    }
}

/// Real-time factor the source is paced at.
pub fn speed(cfg: &SourceConfig) -> f64 {
    match cfg.kind {
        SourceKind::Replay => cfg.speed,
        _ => 1.0,
    }
}

/// Replay must be lossless (determinism); live sources must never wait.
pub fn is_replay(cfg: &SourceConfig) -> bool {
    cfg.kind == SourceKind::Replay
}

/// Says once, when it happens, that the source skipped a bad line (a
/// replayed file's; `warned` remembers that it was said). Cheap enough for
/// every sample: a check of a field until the first bad line.
#[inline]
pub fn warn_first_skip(source: &dyn SampleSource, warned: &mut bool) {
    if *warned {
        return;
    }
    if let Some((_, first)) = source.skipped() {
        *warned = true;
        tracing::warn!(
            source = %source.describe(),
            "skipping a bad line, as `altifuse replay --skip-bad-lines` does (the count comes at the end): {first}"
        );
    }
}

/// At the end of the source: what was skipped, and a warning when there was
/// nothing to estimate (a file of another format read as recording v1
/// gives only bad lines) or no worn barometer to hold the heights (`baro`
/// counts the worn one's samples: a reference's alone do not).
pub fn report_end(source: &dyn SampleSource, imu: u64, baro: u64, warned: &mut bool) {
    *warned = true;
    if let Some((n, first)) = source.skipped() {
        tracing::warn!(
            source = %source.describe(),
            skipped = n,
            "{}",
            match n {
                1 => format!("1 bad line was skipped: {first}"),
                n => format!("{n} bad lines were skipped; the first: {first}"),
            }
        );
    }
    if imu == 0 {
        tracing::warn!(
            source = %source.describe(),
            baro,
            "the source gave no IMU sample: nothing was estimated (a file of another format is replayed with source.format, e.g. \"ipin\"; or import it first with `altifuse import`)"
        );
    } else if baro == 0 {
        tracing::warn!(
            source = %source.describe(),
            imu,
            "the source gave no worn barometer sample (a reference's, if any, only corrects the weather): the heights are the accelerometer's alone and drift"
        );
    }
}
