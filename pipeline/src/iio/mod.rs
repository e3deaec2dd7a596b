//! Linux IIO sensors (SENSORS.md §3), pure Rust over the sysfs / character
//! device ABI: [`layout`] parses `scan_elements` types and decodes scans,
//! [`sysfs`] finds devices by name and reads channels with scale and offset,
//! [`source`] is the acquire stage's [`IioSource`].

pub mod layout;
pub mod source;
pub mod sysfs;

pub use layout::{Element, ScanLayout, ScanType};
pub use source::IioSource;
pub use sysfs::{Device, Kind};

use std::path::{Path, PathBuf};

/// An IIO failure, naming the sysfs or device file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {what}", path.display())]
pub struct IioError {
    pub path: PathBuf,
    pub what: String,
}

impl IioError {
    pub fn new(path: &Path, what: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}
