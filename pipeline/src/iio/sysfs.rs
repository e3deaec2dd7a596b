//! Discovery and direct (polled) reading of IIO devices through sysfs
//! (SENSORS.md §3.1). Value rule: value = (raw + offset) × scale, `offset`
//! absent = 0, a per-axis attribute before the shared one; `_input` files
//! are already processed.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::IioError;

/// One `iio:deviceN` directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Device {
    pub dir: PathBuf,
    /// Contents of `name` (the part or driver name), trimmed.
    pub name: String,
    /// Contents of `label`, if any.
    pub label: Option<String>,
    /// N of `iio:deviceN`.
    pub number: u32,
}

/// The three sensor kinds the pipeline reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Accel,
    Gyro,
    Pressure,
}

impl Kind {
    /// The IIO channel type.
    pub fn channel(self) -> &'static str {
        match self {
            Kind::Accel => "accel",
            Kind::Gyro => "anglvel",
            Kind::Pressure => "pressure",
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Kind::Accel => "accelerometer",
            Kind::Gyro => "gyroscope",
            Kind::Pressure => "pressure sensor",
        }
    }
}

/// Reads a small sysfs text attribute, trimmed.
pub fn read_attr(path: &Path) -> Result<String, IioError> {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .map_err(|e| IioError::new(path, format!("cannot read: {e}")))
}

/// Writes a sysfs attribute (configuration; needs permission on a real system).
pub fn write_attr(path: &Path, value: &str) -> Result<(), IioError> {
    std::fs::write(path, value)
        .map_err(|e| IioError::new(path, format!("cannot write {value:?}: {e}")))
}

fn parse_num(path: &Path, text: &str) -> Result<f64, IioError> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| IioError::new(path, format!("{text:?} is not a number")))
}

/// The devices under `root`, by number.
pub fn list_devices(root: &Path) -> Result<Vec<Device>, IioError> {
    let rd = std::fs::read_dir(root)
        .map_err(|e| IioError::new(root, format!("cannot list IIO devices: {e}")))?;
    let mut out = Vec::new();
    for entry in rd.flatten() {
        let file_name = entry.file_name();
        let Some(n) = file_name
            .to_str()
            .and_then(|s| s.strip_prefix("iio:device"))
        else {
            continue;
        };
        let Ok(number) = n.parse::<u32>() else {
            continue;
        };
        let dir = entry.path();
        let name = read_attr(&dir.join("name")).unwrap_or_default();
        let label = read_attr(&dir.join("label")).ok();
        out.push(Device {
            dir,
            name,
            label,
            number,
        });
    }
    out.sort_by_key(|d| d.number);
    Ok(out)
}

impl Device {
    /// True when the device exposes `kind` (direct or buffered).
    pub fn has(&self, kind: Kind) -> bool {
        let c = kind.channel();
        let candidates: Vec<String> = match kind {
            Kind::Pressure => vec![
                format!("in_{c}_raw"),
                format!("in_{c}_input"),
                format!("in_{c}0_raw"),
                format!("in_{c}0_input"),
            ],
            _ => vec![
                format!("in_{c}_x_raw"),
                format!("scan_elements/in_{c}_x_en"),
            ],
        };
        candidates.iter().any(|f| self.dir.join(f).exists())
    }

    /// The character device: `dev_dir/DEVNAME` with DEVNAME from the
    /// device's `uevent` (what udev names the node), else `dev_dir/iio:deviceN`.
    pub fn dev_path(&self, dev_dir: &Path) -> PathBuf {
        let devname = std::fs::read_to_string(self.dir.join("uevent"))
            .ok()
            .and_then(|u| {
                u.lines()
                    .find_map(|l| l.strip_prefix("DEVNAME="))
                    .map(|n| n.trim().to_string())
                    .filter(|n| !n.is_empty() && !n.contains(".."))
            });
        match devname {
            Some(n) => dev_dir.join(n),
            None => dev_dir.join(format!("iio:device{}", self.number)),
        }
    }

    /// `name (label) at dir`.
    pub fn describe(&self) -> String {
        match &self.label {
            Some(l) => format!("{} ({l}) at {}", self.name, self.dir.display()),
            None => format!("{} at {}", self.name, self.dir.display()),
        }
    }

    /// (scale, offset) of channel `chan` (e.g. `accel_x`, `pressure`): the
    /// channel's own attribute, else the type's shared one (`in_accel_scale`),
    /// else 1 and 0.
    pub fn conversion(&self, chan: &str) -> Result<(f64, f64), IioError> {
        let ty = chan.split('_').next().unwrap_or(chan);
        let pick = |what: &str, default: f64| -> Result<f64, IioError> {
            for f in [format!("in_{chan}_{what}"), format!("in_{ty}_{what}")] {
                let p = self.dir.join(&f);
                if let Ok(text) = std::fs::read_to_string(&p) {
                    return parse_num(&p, &text);
                }
            }
            Ok(default)
        };
        Ok((pick("scale", 1.0)?, pick("offset", 0.0)?))
    }
}

/// Finds the device for `kind`: the one whose `name` or `label` is `wanted`,
/// or, when `wanted` is empty, the first that has the channels.
pub fn find(root: &Path, kind: Kind, wanted: &str) -> Result<Device, IioError> {
    let devices = list_devices(root)?;
    let found = devices.iter().find(|d| {
        d.has(kind) && (wanted.is_empty() || d.name == wanted || d.label.as_deref() == Some(wanted))
    });
    match found {
        Some(d) => Ok(d.clone()),
        None => {
            let list: Vec<String> = devices
                .iter()
                .map(|d| format!("iio:device{} = {:?}", d.number, d.name))
                .collect();
            let want = if wanted.is_empty() {
                String::new()
            } else {
                format!(" named {wanted:?}")
            };
            Err(IioError::new(
                root,
                format!(
                    "no {}{want} found (devices: {})",
                    kind.describe(),
                    if list.is_empty() {
                        "none".into()
                    } else {
                        list.join(", ")
                    }
                ),
            ))
        }
    }
}

/// A channel read directly from sysfs, its file kept open and re-read from
/// the start each time (sysfs attributes allow that); no allocation per read.
#[derive(Debug)]
pub struct PolledChannel {
    path: PathBuf,
    file: File,
    /// `_raw` (apply scale/offset) or `_input` (processed).
    processed: bool,
    scale: f64,
    offset: f64,
    buf: [u8; 64],
}

impl PolledChannel {
    /// Opens `in_<chan>_raw` (with its conversion) or else `in_<chan>_input`.
    pub fn open(dev: &Device, chan: &str) -> Result<Self, IioError> {
        let raw = dev.dir.join(format!("in_{chan}_raw"));
        let input = dev.dir.join(format!("in_{chan}_input"));
        let (path, processed) = if raw.exists() {
            (raw, false)
        } else if input.exists() {
            (input, true)
        } else {
            // neither: name the one a driver usually has
            return Err(IioError::new(
                &raw,
                format!(
                    "cannot open: no such file (nor in_{chan}_input): the device has no {chan} channel"
                ),
            ));
        };
        let file =
            File::open(&path).map_err(|e| IioError::new(&path, format!("cannot open: {e}")))?;
        let (scale, offset) = if processed {
            (1.0, 0.0)
        } else {
            dev.conversion(chan)?
        };
        Ok(Self {
            path,
            file,
            processed,
            scale,
            offset,
            buf: [0; 64],
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn is_processed(&self) -> bool {
        self.processed
    }

    /// The value in the channel's IIO unit (m/s², rad/s, kPa, m°C).
    pub fn read(&mut self) -> Result<f64, IioError> {
        self.file
            .seek(SeekFrom::Start(0))
            .map_err(|e| IioError::new(&self.path, format!("seek: {e}")))?;
        let mut n = 0;
        loop {
            match self.file.read(&mut self.buf[n..]) {
                Ok(0) => break,
                Ok(k) => {
                    n += k;
                    if n == self.buf.len() {
                        break;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(IioError::new(&self.path, format!("read: {e}"))),
            }
        }
        let text = std::str::from_utf8(&self.buf[..n]).unwrap_or("");
        let v = parse_num(&self.path, text)?;
        Ok((v + self.offset) * self.scale)
    }
}
