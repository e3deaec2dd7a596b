use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[source.iio]`: Linux IIO accelerometer, gyroscope and pressure sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IioConfig {
    /// Root of the IIO sysfs tree (tests point it at a fake one).
    pub sysfs_root: String,
}

impl Default for IioConfig {
    fn default() -> Self {
        Self {
            sysfs_root: "/sys/bus/iio/devices".into(),
        }
    }
}

impl IioConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.sysfs_root.is_empty() {
            return Err(Invalid::new("source.iio.sysfs_root", "must not be empty"));
        }
        Ok(())
    }
}
