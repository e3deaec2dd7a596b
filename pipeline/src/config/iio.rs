use serde::{Deserialize, Serialize};

use super::{positive, Invalid};

/// `[source.iio]`: Linux IIO accelerometer, gyroscope and pressure sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IioConfig {
    /// Root of the IIO sysfs tree (tests point it at a fake one).
    pub sysfs_root: String,
    /// Where the `iio:deviceN` character devices are.
    pub dev_dir: String,
    /// IIO `name` (or `label`) of the accelerometer; "" = the first device that has one.
    pub accel_device: String,
    /// Name of the gyroscope; "" = the first device that has one (often the same).
    pub gyro_device: String,
    /// Name of the barometer; "" = the first with a pressure channel; "none" = no barometer.
    pub pressure_device: String,
    /// Buffered capture from /dev/iio:deviceN when the device has a buffer;
    /// false (or no buffer) = poll the sysfs `_raw` files.
    pub buffered: bool,
    /// IMU rate, Hz: written to `sampling_frequency` when the device has one;
    /// the poll rate when polled.
    pub imu_rate_hz: f64,
    /// Barometer poll rate, Hz.
    pub pressure_rate_hz: f64,
    /// `buffer/length`, scans.
    pub buffer_length: u32,
}

impl Default for IioConfig {
    fn default() -> Self {
        Self {
            sysfs_root: "/sys/bus/iio/devices".into(),
            dev_dir: "/dev".into(),
            accel_device: String::new(),
            gyro_device: String::new(),
            pressure_device: String::new(),
            buffered: true,
            imu_rate_hz: 200.0,
            pressure_rate_hz: 25.0,
            buffer_length: 256,
        }
    }
}

impl IioConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.sysfs_root.is_empty() {
            return Err(Invalid::new("source.iio.sysfs_root", "must not be empty"));
        }
        if self.dev_dir.is_empty() {
            return Err(Invalid::new("source.iio.dev_dir", "must not be empty"));
        }
        positive("source.iio.imu_rate_hz", self.imu_rate_hz)?;
        positive("source.iio.pressure_rate_hz", self.pressure_rate_hz)?;
        if self.buffer_length == 0 {
            return Err(Invalid::new(
                "source.iio.buffer_length",
                "must be at least 1",
            ));
        }
        Ok(())
    }
}
