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
