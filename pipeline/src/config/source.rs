use serde::{Deserialize, Serialize};

use super::{positive, Invalid};

/// Where the acquire stage gets its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// The built-in simulator, looping a scenario forever, paced in real time.
    #[default]
    Sim,
    /// A recording, paced at `speed` × real time.
    Replay,
    /// An Xsens MTi on a serial port (`[source.xsens]`).
    Xsens,
    /// Linux IIO sensors (`[source.iio]`).
    Iio,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceConfig {
    pub kind: SourceKind,
    /// Simulator scenario (`lift`, `stairs`, `elevator`, `office`).
    pub scenario: String,
    /// Simulated sensor (`mtig` or `phone`).
    pub sensor: String,
    pub seed: u64,
    /// IMU rate of the simulator, Hz.
    pub imu_rate_hz: f64,
    /// Recording to replay (kind = "replay").
    pub file: String,
    /// Format of `file`: "v1" (recording v1) or an import format
    /// (`ipin`, `phyphox`, `coremotion`, `xbus`, `mtmanager`).
    pub format: String,
    /// Replay speed factor (1 = real time).
    pub speed: f64,
    pub xsens: super::XsensConfig,
    pub iio: super::IioConfig,
}

impl Default for SourceConfig {
    fn default() -> Self {
        Self {
            kind: SourceKind::Sim,
            scenario: "office".into(),
            sensor: "phone".into(),
            seed: 1,
            imu_rate_hz: 200.0,
            file: String::new(),
            format: "v1".into(),
            speed: 1.0,
            xsens: Default::default(),
            iio: Default::default(),
        }
    }
}

impl SourceConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        positive("source.imu_rate_hz", self.imu_rate_hz)?;
        positive("source.speed", self.speed)?;
        if !["mtig", "phone"].contains(&self.sensor.as_str()) {
            return Err(Invalid::new(
                "source.sensor",
                format!("must be \"mtig\" or \"phone\", got {:?}", self.sensor),
            ));
        }
        if self.kind == super::SourceKind::Replay && self.file.is_empty() {
            return Err(Invalid::new(
                "source.file",
                "must name a recording when source.kind = \"replay\"",
            ));
        }
        self.xsens.validate()?;
        self.iio.validate()
    }
}
