//! [`IioSource`]: the acquire stage's Linux IIO source. The IMU comes from
//! buffered capture (`/dev/iio:deviceN`, layout from `scan_elements/`) when
//! the device has a buffer and `[source.iio] buffered` is on, else from
//! polling the sysfs `_raw` files at `imu_rate_hz`; the barometer is polled
//! at `pressure_rate_hz` (most barometer drivers have no buffer). One thread,
//! `poll(2)` on the buffer files: no lock and no allocation per sample.

use std::collections::VecDeque;
use std::fs::File;
use std::io::Read;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use super::layout::{ScanLayout, ScanType};
use super::sysfs::{find, read_attr, write_attr, Device, Kind, PolledChannel};
use super::IioError;
use crate::config::IioConfig;
use crate::import::{baro_record, imu_record};
use crate::recording::Record;
use crate::source::{SampleSource, SourceError};

const AXES: [&str; 3] = ["x", "y", "z"];
/// Scans read per read(2).
const SCANS_PER_READ: usize = 64;
/// Accel scans held while waiting for the gyro (separate devices).
const MAX_ACCEL_WAIT: usize = 4 * SCANS_PER_READ;

/// (element index in the layout, scale, offset) of one channel in a scan.
type Slot = (usize, f64, f64);

struct BufferedDev {
    sysfs_dir: PathBuf,
    path: PathBuf,
    file: File,
    layout: ScanLayout,
    accel: Option<[Slot; 3]>,
    gyro: Option<[Slot; 3]>,
    timestamp: Option<usize>,
    buf: Vec<u8>,
    filled: usize,
    eof: bool,
}

enum Imu {
    Buffered(Vec<BufferedDev>),
    Polled {
        accel: Box<[PolledChannel; 3]>,
        gyro: Box<[PolledChannel; 3]>,
        period_ns: i64,
        next_ns: i64,
    },
}

struct Baro {
    pressure: PolledChannel,
    temperature: Option<PolledChannel>,
    period_ns: i64,
    next_ns: i64,
}

/// Linux IIO accelerometer + gyroscope (+ barometer).
pub struct IioSource {
    describe: String,
    clock: libc::clockid_t,
    imu: Imu,
    baro: Option<Baro>,
    pending: VecDeque<Record>,
    /// Separate accel and gyro devices: accel scans waiting for a gyro scan
    /// at or after them, and the recent gyro scans (time, rad/s).
    accel_wait: VecDeque<(f64, [f64; 3])>,
    gyro_hist: VecDeque<(f64, [f64; 3])>,
    /// Accel scans dropped for want of gyro data around them (separate
    /// devices: before the first gyro scan, after the last, or overflow).
    pub dropped_without_gyro: u64,
    /// Bytes of an incomplete scan left at the end of a buffer file.
    pub trailing_bytes: usize,
}

fn now_ns(clock: libc::clockid_t) -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid pointer.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    // time_t and c_long are 32 bits on some targets.
    #[allow(clippy::unnecessary_cast)]
    let ns = ts.tv_sec as i64 * 1_000_000_000 + ts.tv_nsec as i64;
    ns
}

fn clock_of(dev: &Device) -> libc::clockid_t {
    // Kernels without the attribute stamp with the realtime clock.
    match read_attr(&dev.dir.join("current_timestamp_clock")).as_deref() {
        Ok("monotonic") => libc::CLOCK_MONOTONIC,
        Ok("monotonic_raw") => libc::CLOCK_MONOTONIC_RAW,
        Ok("boottime") => libc::CLOCK_BOOTTIME,
        Ok("realtime") | Err(_) => libc::CLOCK_REALTIME,
        Ok(_) => libc::CLOCK_MONOTONIC,
    }
}

/// Reads the layout of the enabled scan elements of `dev`.
pub fn read_layout(dev: &Device) -> Result<ScanLayout, IioError> {
    let se = dev.dir.join("scan_elements");
    let rd = std::fs::read_dir(&se).map_err(|e| IioError::new(&se, format!("cannot list: {e}")))?;
    let mut enabled = Vec::new();
    for entry in rd.flatten() {
        let f = entry.file_name();
        let Some(name) = f
            .to_str()
            .and_then(|s| s.strip_prefix("in_"))
            .and_then(|s| s.strip_suffix("_en"))
        else {
            continue;
        };
        if read_attr(&entry.path())? != "1" {
            continue;
        }
        let ip = se.join(format!("in_{name}_index"));
        let index = read_attr(&ip)?
            .parse::<u32>()
            .map_err(|_| IioError::new(&ip, "index is not a number"))?;
        let tp = se.join(format!("in_{name}_type"));
        let ty =
            ScanType::parse(&read_attr(&tp)?).map_err(|e| IioError::new(&tp, e.to_string()))?;
        enabled.push((name.to_string(), index, ty));
    }
    Ok(ScanLayout::new(enabled))
}

fn has_buffer(dev: &Device) -> bool {
    dev.dir.join("scan_elements").is_dir() && dev.dir.join("buffer").join("enable").exists()
}

impl BufferedDev {
    /// Configures and enables the buffer of `dev` for the channels of `kinds`.
    fn open(dev: &Device, kinds: &[Kind], cfg: &IioConfig) -> Result<Self, IioError> {
        let se = dev.dir.join("scan_elements");
        let buffer = dev.dir.join("buffer");
        // Most attributes are locked while the buffer runs.
        write_attr(&buffer.join("enable"), "0")?;
        for k in kinds {
            for a in AXES {
                write_attr(&se.join(format!("in_{}_{a}_en", k.channel())), "1")?;
            }
        }
        // Best effort: timestamps on the monotonic clock, the rate, the length.
        let ts_en = se.join("in_timestamp_en");
        if ts_en.exists() {
            write_attr(&ts_en, "1")?;
        }
        let clk = dev.dir.join("current_timestamp_clock");
        if clk.exists() {
            let _ = write_attr(&clk, "monotonic");
        }
        let sf = dev.dir.join("sampling_frequency");
        if sf.exists() {
            let _ = write_attr(&sf, &format!("{}", cfg.imu_rate_hz));
        }
        let _ = write_attr(&buffer.join("length"), &cfg.buffer_length.to_string());
        let layout = read_layout(dev)?;
        if layout.scan_bytes == 0 {
            return Err(IioError::new(&se, "no scan element is enabled"));
        }
        let slots = |k: Kind| -> Result<Option<[Slot; 3]>, IioError> {
            if !kinds.contains(&k) {
                return Ok(None);
            }
            let mut out = [(0usize, 1.0, 0.0); 3];
            for (i, a) in AXES.iter().enumerate() {
                let chan = format!("{}_{a}", k.channel());
                let idx = layout
                    .elements
                    .iter()
                    .position(|e| e.name == chan)
                    .ok_or_else(|| {
                        IioError::new(&se, format!("{chan} is not enabled in the scan"))
                    })?;
                let (scale, offset) = dev.conversion(&chan)?;
                out[i] = (idx, scale, offset);
            }
            Ok(Some(out))
        };
        let accel = slots(Kind::Accel)?;
        let gyro = slots(Kind::Gyro)?;
        let timestamp = layout.elements.iter().position(|e| e.name == "timestamp");
        write_attr(&buffer.join("enable"), "1")?;
        let path = dev.dev_path(Path::new(&cfg.dev_dir));
        let file = File::open(&path)
            .map_err(|e| IioError::new(&path, format!("cannot open the buffer: {e}")))?;
        Ok(Self {
            sysfs_dir: dev.dir.clone(),
            path,
            file,
            buf: vec![0; layout.scan_bytes * SCANS_PER_READ],
            layout,
            accel,
            gyro,
            timestamp,
            filled: 0,
            eof: false,
        })
    }

    fn vec3(&self, scan: &[u8], slots: &[Slot; 3]) -> Option<[f64; 3]> {
        let mut v = [0.0; 3];
        for (o, &(idx, scale, offset)) in v.iter_mut().zip(slots) {
            let raw = self.layout.raw(&self.layout.elements[idx], scan, 0)?;
            *o = (raw as f64 + offset) * scale;
        }
        Some(v)
    }
}

impl Drop for BufferedDev {
    fn drop(&mut self) {
        let _ = write_attr(&self.sysfs_dir.join("buffer").join("enable"), "0");
    }
}

impl IioSource {
    pub fn open(cfg: &IioConfig) -> Result<Self, IioError> {
        cfg.validate().map_err(|i| {
            IioError::new(
                Path::new(&cfg.sysfs_root),
                format!("config `{}` {}", i.key, i.problem),
            )
        })?;
        let root = Path::new(&cfg.sysfs_root);
        let accel = find(root, Kind::Accel, &cfg.accel_device)?;
        let gyro = if cfg.gyro_device.is_empty() && accel.has(Kind::Gyro) {
            accel.clone()
        } else {
            find(root, Kind::Gyro, &cfg.gyro_device)?
        };
        let mut describe = format!("iio: accel {}", accel.describe());
        if gyro.dir != accel.dir {
            describe.push_str(&format!(", gyro {}", gyro.describe()));
        }
        let buffered = cfg.buffered && has_buffer(&accel) && has_buffer(&gyro);
        let (imu, clock) = if buffered {
            let devs = if gyro.dir == accel.dir {
                vec![BufferedDev::open(&accel, &[Kind::Accel, Kind::Gyro], cfg)?]
            } else {
                vec![
                    BufferedDev::open(&accel, &[Kind::Accel], cfg)?,
                    BufferedDev::open(&gyro, &[Kind::Gyro], cfg)?,
                ]
            };
            describe.push_str(&format!(
                ", buffered from {} ({} bytes a scan)",
                devs.iter()
                    .map(|d| d.path.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" + "),
                devs[0].layout.scan_bytes
            ));
            (Imu::Buffered(devs), clock_of(&accel))
        } else {
            let open3 = |d: &Device, k: Kind| -> Result<Box<[PolledChannel; 3]>, IioError> {
                let [x, y, z] =
                    AXES.map(|a| PolledChannel::open(d, &format!("{}_{a}", k.channel())));
                Ok(Box::new([x?, y?, z?]))
            };
            let period_ns = (1e9 / cfg.imu_rate_hz).round() as i64;
            describe.push_str(&format!(
                ", polled from sysfs at {} Hz{}",
                cfg.imu_rate_hz,
                if cfg.buffered { " (no buffer)" } else { "" }
            ));
            (
                Imu::Polled {
                    accel: open3(&accel, Kind::Accel)?,
                    gyro: open3(&gyro, Kind::Gyro)?,
                    period_ns,
                    next_ns: now_ns(libc::CLOCK_MONOTONIC),
                },
                libc::CLOCK_MONOTONIC,
            )
        };
        let baro = if cfg.pressure_device == "none" {
            describe.push_str(", no barometer");
            None
        } else {
            let dev = find(root, Kind::Pressure, &cfg.pressure_device)?;
            let chan = if dev.dir.join("in_pressure_raw").exists()
                || dev.dir.join("in_pressure_input").exists()
            {
                "pressure"
            } else {
                "pressure0"
            };
            let pressure = PolledChannel::open(&dev, chan)?;
            let temperature = ["temp", "temp0"]
                .iter()
                .find(|t| {
                    dev.dir.join(format!("in_{t}_raw")).exists()
                        || dev.dir.join(format!("in_{t}_input")).exists()
                })
                .map(|t| PolledChannel::open(&dev, t))
                .transpose()?;
            describe.push_str(&format!(
                ", baro {} polled at {} Hz",
                dev.describe(),
                cfg.pressure_rate_hz
            ));
            Some(Baro {
                pressure,
                temperature,
                period_ns: (1e9 / cfg.pressure_rate_hz).round() as i64,
                next_ns: now_ns(clock),
            })
        };
        Ok(Self {
            describe,
            clock,
            imu,
            baro,
            pending: VecDeque::with_capacity(MAX_ACCEL_WAIT + SCANS_PER_READ),
            accel_wait: VecDeque::with_capacity(MAX_ACCEL_WAIT),
            gyro_hist: VecDeque::with_capacity(MAX_ACCEL_WAIT),
            dropped_without_gyro: 0,
            trailing_bytes: 0,
        })
    }

    fn read_baro(&mut self, now: i64) -> Result<Option<Record>, IioError> {
        let Some(b) = &mut self.baro else {
            return Ok(None);
        };
        if now < b.next_ns {
            return Ok(None);
        }
        b.next_ns += b.period_ns;
        if b.next_ns < now {
            b.next_ns = now + b.period_ns;
        }
        // IIO units: pressure kPa, temperature milli-°C.
        let pa = b.pressure.read()? * 1000.0;
        let c = match &mut b.temperature {
            Some(t) => t.read()? / 1000.0,
            None => f64::NAN,
        };
        Ok(Some(baro_record(now as f64 / 1e9, pa, c)))
    }

    /// Waits for and decodes buffered scans; false when every buffer ended.
    fn read_buffers(&mut self, timeout_ms: i32) -> Result<bool, IioError> {
        let Imu::Buffered(devs) = &mut self.imu else {
            return Ok(true);
        };
        if devs.iter().all(|d| d.eof) {
            return Ok(false);
        }
        let mut fds = [libc::pollfd {
            fd: -1,
            events: libc::POLLIN,
            revents: 0,
        }; 2];
        for (p, d) in fds.iter_mut().zip(devs.iter()) {
            p.fd = if d.eof { -1 } else { d.file.as_raw_fd() };
        }
        // SAFETY: fds is a valid array of devs.len() <= 2 pollfd.
        let r = unsafe { libc::poll(fds.as_mut_ptr(), devs.len() as libc::nfds_t, timeout_ms) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(true);
            }
            return Err(IioError::new(&devs[0].path, format!("poll: {e}")));
        }
        let clock = self.clock;
        for (k, d) in devs.iter_mut().enumerate() {
            if fds[k].revents & (libc::POLLIN | libc::POLLERR | libc::POLLHUP) == 0 || d.eof {
                continue;
            }
            let n = match d.file.read(&mut d.buf[d.filled..]) {
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::Interrupted | std::io::ErrorKind::WouldBlock
                    ) =>
                {
                    continue
                }
                Err(e) => return Err(IioError::new(&d.path, format!("read: {e}"))),
            };
            if n == 0 {
                d.eof = true;
                self.trailing_bytes += d.filled;
                continue;
            }
            d.filled += n;
            let sb = d.layout.scan_bytes;
            let whole = d.filled / sb;
            for s in 0..whole {
                let scan = &d.buf[s * sb..(s + 1) * sb];
                let t_s = match d.timestamp {
                    Some(i) => {
                        d.layout.raw(&d.layout.elements[i], scan, 0).unwrap_or(0) as f64 / 1e9
                    }
                    None => now_ns(clock) as f64 / 1e9,
                };
                let accel = d.accel.and_then(|a| d.vec3(scan, &a));
                let gyro = d.gyro.and_then(|g| d.vec3(scan, &g));
                match (accel, gyro) {
                    // one device: accel and gyro of the same instant
                    (Some(a), Some(g)) => self.pending.push_back(imu_record(t_s, a, g, None)),
                    (Some(a), None) => {
                        if self.accel_wait.len() == MAX_ACCEL_WAIT {
                            self.accel_wait.pop_front();
                            self.dropped_without_gyro += 1;
                        }
                        self.accel_wait.push_back((t_s, a));
                    }
                    (None, Some(g)) => {
                        if self.gyro_hist.len() == MAX_ACCEL_WAIT {
                            self.gyro_hist.pop_front();
                        }
                        self.gyro_hist.push_back((t_s, g));
                    }
                    (None, None) => {}
                }
            }
            if d.accel.is_none() || d.gyro.is_none() {
                Self::pair_separate(
                    &mut self.accel_wait,
                    &mut self.gyro_hist,
                    &mut self.pending,
                    &mut self.dropped_without_gyro,
                );
            }
            let used = whole * sb;
            d.buf.copy_within(used..d.filled, 0);
            d.filled -= used;
        }
        Ok(true)
    }

    /// Separate devices: every waiting accel scan with a gyro scan at or
    /// after it gets the gyro linearly interpolated at its time (latency of
    /// at most one gyro period); accel scans older than the kept gyro history
    /// (before the first gyro scan) are dropped and counted.
    fn pair_separate(
        wait: &mut VecDeque<(f64, [f64; 3])>,
        hist: &mut VecDeque<(f64, [f64; 3])>,
        pending: &mut VecDeque<Record>,
        dropped: &mut u64,
    ) {
        while let Some(&(t, a)) = wait.front() {
            let Some(&(newest, _)) = hist.back() else {
                break;
            };
            if t > newest {
                break;
            }
            wait.pop_front();
            // accel times increase: older gyro scans are not needed again
            while hist.len() >= 2 && hist[1].0 <= t {
                hist.pop_front();
            }
            let (t0, g0) = hist[0];
            let g = if t < t0 {
                *dropped += 1;
                continue;
            } else if hist.len() == 1 || t == t0 {
                g0
            } else {
                let (t1, g1) = hist[1];
                let w = (t - t0) / (t1 - t0);
                [0, 1, 2].map(|k| g0[k] + w * (g1[k] - g0[k]))
            };
            pending.push_back(imu_record(t, a, g, None));
        }
    }

    fn next(&mut self) -> Result<Option<Record>, IioError> {
        loop {
            if let Some(r) = self.pending.pop_front() {
                return Ok(Some(r));
            }
            let now = now_ns(self.clock);
            if let Some(r) = self.read_baro(now)? {
                return Ok(Some(r));
            }
            let baro_wait_ns = self.baro.as_ref().map(|b| (b.next_ns - now).max(0));
            match &mut self.imu {
                Imu::Buffered(_) => {
                    let timeout_ms =
                        baro_wait_ns.map_or(1000, |w| (w / 1_000_000).clamp(0, 1000) as i32);
                    if !self.read_buffers(timeout_ms)? {
                        // every buffer ended (a file): what still waits has no gyro after it
                        self.dropped_without_gyro += self.accel_wait.len() as u64;
                        self.accel_wait.clear();
                        return Ok(None);
                    }
                }
                Imu::Polled {
                    accel,
                    gyro,
                    period_ns,
                    next_ns,
                } => {
                    if now >= *next_ns {
                        *next_ns += *period_ns;
                        if *next_ns < now {
                            *next_ns = now + *period_ns;
                        }
                        let mut a = [0.0; 3];
                        let mut g = [0.0; 3];
                        for k in 0..3 {
                            a[k] = accel[k].read()?;
                            g[k] = gyro[k].read()?;
                        }
                        return Ok(Some(imu_record(now as f64 / 1e9, a, g, None)));
                    }
                    let wait = baro_wait_ns.map_or(*next_ns - now, |w| w.min(*next_ns - now));
                    std::thread::sleep(std::time::Duration::from_nanos(wait.max(0) as u64));
                }
            }
        }
    }
}

impl SampleSource for IioSource {
    fn next_record(&mut self) -> Result<Option<Record>, SourceError> {
        let mut r = self.next().map_err(|e| SourceError {
            source_name: "iio".into(),
            message: e.to_string(),
        })?;
        // When the sample left the device (buffered: when it was read).
        let acquired = now_ns(libc::CLOCK_MONOTONIC).max(0) as u64;
        match &mut r {
            Some(Record::Imu(s)) => s.header.acquired_ns = acquired,
            Some(Record::Baro(s)) => s.header.acquired_ns = acquired,
            _ => {}
        }
        Ok(r)
    }

    fn needs_pacing(&self) -> bool {
        false
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }
}
