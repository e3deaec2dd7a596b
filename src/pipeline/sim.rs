//! The simulator source: a scenario looping forever (`altifuse_stages::sim`),
//! paced in real time by acquire.

use altifuse_pipeline::config::SourceConfig;
use altifuse_pipeline::source::SampleSource;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};

pub fn open(cfg: &SourceConfig) -> anyhow::Result<Box<dyn SampleSource>> {
    let scenario = Scenario::from_name(&cfg.scenario).ok_or_else(|| {
        anyhow::anyhow!(
            "config: `source.scenario` must be one of lift, stairs, elevator, office; got {:?}",
            cfg.scenario
        )
    })?;
    let sensor = SensorKind::from_name(&cfg.sensor).ok_or_else(|| {
        anyhow::anyhow!(
            "config: `source.sensor` must be mtig or phone; got {:?}",
            cfg.sensor
        )
    })?;
    let mut spec = SimSpec::new(scenario, sensor, cfg.seed);
    spec.imu_rate_hz = cfg.imu_rate_hz;
    Ok(Box::new(Simulator::looping(&spec)?))
}
