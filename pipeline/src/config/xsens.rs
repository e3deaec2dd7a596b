use serde::{Deserialize, Serialize};

use super::Invalid;

/// Number format the MTi is asked to send reals in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum XsensNumberFormat {
    #[default]
    Float32,
    Fp1220,
    Fp1632,
    Float64,
}

/// Where the device's SampleTimeFine wraps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum XsensTickWrap {
    /// 10/100-series, MTi-G-700/710: one day (864,000,000 ticks).
    #[default]
    Day,
    /// 1-series and 600-series: 2^32 ticks.
    U32,
}

/// `[source.xsens]`: an Xsens MTi over a serial port (Xbus, MTData2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XsensConfig {
    pub device: String,
    pub baud: u32,
    /// Rate of acceleration, rate of turn (and quaternion, free acceleration), Hz.
    pub imu_rate_hz: u16,
    /// Rate of BaroPressure, Hz (0 = no barometer output; the MTi gives at most 50).
    pub baro_rate_hz: u16,
    /// Ask for the AHRS quaternion (VRU/AHRS/INS models only).
    pub orientation: bool,
    /// Also ask for FreeAcceleration (decoded, not used by the estimator).
    pub free_acceleration: bool,
    /// Also ask for Temperature.
    pub temperature: bool,
    pub number_format: XsensNumberFormat,
    pub tick_wrap: XsensTickWrap,
    /// How long to keep resending GoToConfig (every 100 ms) before a Reset, and after it, ms.
    pub config_timeout_ms: u64,
    /// How long to wait for each other acknowledgement, ms.
    pub ack_timeout_ms: u64,
    /// How many times a command is sent before giving up.
    pub retries: u32,
    /// Error when no byte arrives for this long while measuring, ms.
    pub data_timeout_ms: u64,
}

impl Default for XsensConfig {
    fn default() -> Self {
        Self {
            device: "/dev/ttyUSB0".into(),
            baud: 921_600,
            imu_rate_hz: 200,
            baro_rate_hz: 50,
            orientation: true,
            free_acceleration: false,
            temperature: false,
            number_format: XsensNumberFormat::Float32,
            tick_wrap: XsensTickWrap::Day,
            config_timeout_ms: 3000,
            ack_timeout_ms: 1000,
            retries: 3,
            data_timeout_ms: 1000,
        }
    }
}

impl XsensConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.baud == 0 {
            return Err(Invalid::new(
                "source.xsens.baud",
                "must be a positive baud rate",
            ));
        }
        if self.device.is_empty() {
            return Err(Invalid::new(
                "source.xsens.device",
                "must name a serial device",
            ));
        }
        if !(1..=400).contains(&self.imu_rate_hz) {
            return Err(Invalid::new(
                "source.xsens.imu_rate_hz",
                format!("must be 1..=400 Hz, got {}", self.imu_rate_hz),
            ));
        }
        if self.baro_rate_hz > 50 {
            return Err(Invalid::new(
                "source.xsens.baro_rate_hz",
                format!(
                    "must be 0..=50 Hz (the MTi's maximum), got {}",
                    self.baro_rate_hz
                ),
            ));
        }
        for (key, v) in [
            ("source.xsens.config_timeout_ms", self.config_timeout_ms),
            ("source.xsens.ack_timeout_ms", self.ack_timeout_ms),
            ("source.xsens.data_timeout_ms", self.data_timeout_ms),
        ] {
            if v == 0 {
                return Err(Invalid::new(key, "must be a positive number of ms"));
            }
        }
        if self.retries == 0 {
            return Err(Invalid::new("source.xsens.retries", "must be at least 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Config;

    #[test]
    fn xsens_keys_are_validated_by_name() {
        for (toml, key) in [
            (
                "[source.xsens]\nbaro_rate_hz = 60\n",
                "source.xsens.baro_rate_hz",
            ),
            (
                "[source.xsens]\nimu_rate_hz = 0\n",
                "source.xsens.imu_rate_hz",
            ),
            ("[source.xsens]\nretries = 0\n", "source.xsens.retries"),
            ("[source.xsens]\ndevice = \"\"\n", "source.xsens.device"),
            (
                "[source.xsens]\nack_timeout_ms = 0\n",
                "source.xsens.ack_timeout_ms",
            ),
        ] {
            let e = Config::from_toml(toml, None).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        let e = Config::from_toml("[source.xsens]\nnumber_format = \"float16\"\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("number_format") || e.contains("float16"), "{e}");
        let c = Config::from_toml(
            "[source.xsens]\nnumber_format = \"fp1632\"\ntick_wrap = \"u32\"\nbaro_rate_hz = 0\n",
            None,
        )
        .unwrap();
        assert_eq!(
            c.source.xsens.number_format,
            super::XsensNumberFormat::Fp1632
        );
        assert_eq!(c.source.xsens.tick_wrap, super::XsensTickWrap::U32);
    }
}
