//! The simulator source: a scenario looping forever (`altifuse_stages::sim`).

use altifuse_pipeline::config::SourceConfig;
use altifuse_pipeline::source::SampleSource;

pub fn open(_cfg: &SourceConfig) -> anyhow::Result<Box<dyn SampleSource>> {
    anyhow::bail!("the simulator source is not merged into this build yet; use --replay FILE")
}
