use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[source.xsens]`: an Xsens MTi over a serial port (Xbus, MTData2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XsensConfig {
    pub device: String,
    pub baud: u32,
}

impl Default for XsensConfig {
    fn default() -> Self {
        Self {
            device: "/dev/ttyUSB0".into(),
            baud: 921_600,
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
        Ok(())
    }
}
