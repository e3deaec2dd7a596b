//! The Xsens MTi serial source (SENSORS.md 1.8): open the port, go to
//! Config (resend every 100 ms, Reset fallback), SetOutputConfiguration and
//! check the echo, GoToMeasurement, then stream MTData2 as records.
//!
//! Every failure names the device and the step. The sample path reuses a
//! fixed read buffer and the fixed-buffer [`FrameDecoder`].

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use crate::config::{XsensConfig, XsensNumberFormat, XsensTickWrap};
use crate::recording::Record;
use crate::source::{SampleSource, SourceError};
use crate::wire::monotonic_ns;

use super::convert::{Converter, TickWrap};
use super::frame::{self, mid, FrameDecoder, Scanned};
use super::mtdata2::{self, xdi, Precision};

/// Resend period of GoToConfig (1.8).
const RESEND: Duration = Duration::from_millis(100);
/// Serial read timeout: short, so deadlines are checked often.
const POLL: Duration = Duration::from_millis(10);

/// A failure of the device source: which device, which step, what happened.
#[derive(Debug, thiserror::Error)]
#[error("xsens {device}: {step}: {message}")]
pub struct XsensError {
    pub device: String,
    pub step: &'static str,
    pub message: String,
}

impl From<XsensError> for SourceError {
    fn from(e: XsensError) -> Self {
        SourceError {
            source_name: format!("xsens {}", e.device),
            message: format!("{}: {}", e.step, e.message),
        }
    }
}

/// Meaning of an Error (0x42) code.
pub fn error_code_text(code: u8) -> &'static str {
    match code {
        0x03 => "period out of range",
        0x04 => "invalid message",
        0x1E => "timer overflow (output too fast or too much data for the baud rate)",
        0x20 => "invalid baud rate",
        0x21 => "invalid parameter",
        0x28 => "device error",
        _ => "unknown error code",
    }
}

/// The SetOutputConfiguration entries for `cfg`: (DataID, Hz) pairs.
/// Timestamps and status ride along with every message (0xFFFF).
pub fn output_configuration(cfg: &XsensConfig) -> Vec<(u16, u16)> {
    let p = match cfg.number_format {
        XsensNumberFormat::Float32 => Precision::Float32,
        XsensNumberFormat::Fp1220 => Precision::Fp1220,
        XsensNumberFormat::Fp1632 => Precision::Fp1632,
        XsensNumberFormat::Float64 => Precision::Float64,
    }
    .bits();
    let r = cfg.imu_rate_hz;
    let mut v = vec![
        (xdi::PACKET_COUNTER, 0xFFFF),
        (xdi::SAMPLE_TIME_FINE, 0xFFFF),
    ];
    if cfg.orientation {
        v.push((xdi::QUATERNION | p, r));
    }
    v.push((xdi::ACCELERATION | p, r));
    v.push((xdi::RATE_OF_TURN | p, r));
    if cfg.free_acceleration {
        v.push((xdi::FREE_ACCELERATION | p, r));
    }
    if cfg.temperature {
        v.push((xdi::TEMPERATURE | p, r));
    }
    if cfg.baro_rate_hz > 0 {
        v.push((xdi::BARO_PRESSURE, cfg.baro_rate_hz));
    }
    v.push((xdi::STATUS_WORD, 0xFFFF));
    v
}

/// The SetOutputConfiguration DATA for `entries`.
pub fn output_configuration_data(entries: &[(u16, u16)]) -> Vec<u8> {
    entries
        .iter()
        .flat_map(|(id, hz)| id.to_be_bytes().into_iter().chain(hz.to_be_bytes()))
        .collect()
}

/// `struct serial_struct` of Linux `include/uapi/linux/serial.h`.
#[repr(C)]
struct SerialStruct {
    kind: libc::c_int,
    line: libc::c_int,
    port: libc::c_uint,
    irq: libc::c_int,
    flags: libc::c_int,
    xmit_fifo_size: libc::c_int,
    custom_divisor: libc::c_int,
    baud_base: libc::c_int,
    close_delay: libc::c_ushort,
    io_type: libc::c_char,
    reserved_char: [libc::c_char; 1],
    hub6: libc::c_int,
    closing_wait: libc::c_ushort,
    closing_wait2: libc::c_ushort,
    iomem_base: *mut libc::c_uchar,
    iomem_reg_shift: libc::c_ushort,
    port_high: libc::c_uint,
    iomap_base: libc::c_ulong,
}

/// `ASYNC_LOW_LATENCY` (`ASYNCB_LOW_LATENCY` = 13).
const ASYNC_LOW_LATENCY: libc::c_int = 1 << 13;

/// Asks a usb-serial/UART driver for low-latency mode, best effort: FTDI
/// cables otherwise deliver in 16 ms bursts (SENSORS.md 1.8). Returns
/// whether the flag is now set; ptys and many drivers refuse, harmlessly.
fn set_low_latency(fd: std::os::fd::RawFd) -> bool {
    // SAFETY: all-zero is a valid SerialStruct (integers and a null pointer).
    let mut ss: SerialStruct = unsafe { std::mem::zeroed() };
    // SAFETY: TIOCGSERIAL fills a serial_struct we own; the fd is the open port.
    if unsafe { libc::ioctl(fd, libc::TIOCGSERIAL, &mut ss) } != 0 {
        return false;
    }
    if ss.flags & ASYNC_LOW_LATENCY != 0 {
        return true;
    }
    ss.flags |= ASYNC_LOW_LATENCY;
    // SAFETY: TIOCSSERIAL reads the serial_struct we just obtained and modified.
    unsafe { libc::ioctl(fd, libc::TIOCSSERIAL, &ss) == 0 }
}

/// Counters of a running source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct XsensStats {
    pub frames: u64,
    pub skipped_bytes: u64,
    pub bad_messages: u64,
    /// Messages lost (PacketCounter gaps).
    pub dropped: u64,
    /// Messages dropped for a SampleTimeFine that does not follow the
    /// messages before it, and for a value that is not finite (as the
    /// importer drops them).
    pub wild_times: u64,
    pub non_finite: u64,
    pub imu: u64,
    pub baro: u64,
}

/// What the device said about itself.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceIdentity {
    pub device_id: Option<u64>,
    pub product_code: Option<String>,
    /// Major, minor, revision.
    pub firmware: Option<(u8, u8, u8)>,
}

impl std::fmt::Display for DeviceIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.product_code {
            Some(p) => write!(f, "{p}")?,
            None => write!(f, "unknown MTi")?,
        }
        if let Some(id) = self.device_id {
            write!(f, " id {id:08X}")?;
        }
        if let Some((a, b, c)) = self.firmware {
            write!(f, " fw {a}.{b}.{c}")?;
        }
        Ok(())
    }
}

/// An MTi streaming MTData2 over a serial port.
pub struct XsensSource {
    port: TTYPort,
    device: String,
    decoder: FrameDecoder,
    converter: Converter,
    read_buf: [u8; 1024],
    /// At most two records per message (IMU, barometer).
    queue: [Option<Record>; 2],
    data_timeout: Duration,
    /// When the last sample was decoded.
    last_data: Instant,
    /// Bytes came since then (that decoded to no sample).
    bytes_without_sample: bool,
    stats: XsensStats,
    applied: Vec<(u16, u16)>,
    low_latency: bool,
    identity: DeviceIdentity,
}

impl XsensSource {
    /// Opens `cfg.device`, configures the MTi and starts measurement.
    pub fn open(cfg: &XsensConfig) -> Result<Self, XsensError> {
        let device = cfg.device.clone();
        let err = |step: &'static str, message: String| XsensError {
            device: device.clone(),
            step,
            message,
        };
        let port = serialport::new(&cfg.device, cfg.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(POLL)
            .open_native()
            .map_err(|e| err("open", format!("at {} baud: {e}", cfg.baud)))?;
        let _ = port.clear(serialport::ClearBuffer::Input);
        let low_latency = set_low_latency(std::os::fd::AsRawFd::as_raw_fd(&port));
        let mut s = Self {
            port,
            device: device.clone(),
            decoder: FrameDecoder::new(),
            converter: Converter::new(match cfg.tick_wrap {
                XsensTickWrap::Day => TickWrap::Day,
                XsensTickWrap::U32 => TickWrap::U32,
            }),
            read_buf: [0; 1024],
            queue: [None, None],
            data_timeout: Duration::from_millis(cfg.data_timeout_ms),
            last_data: Instant::now(),
            bytes_without_sample: false,
            stats: XsensStats::default(),
            applied: Vec::new(),
            low_latency,
            identity: DeviceIdentity::default(),
        };
        s.go_to_config(Duration::from_millis(cfg.config_timeout_ms))?;
        s.identify(cfg)?;
        let entries = output_configuration(cfg);
        let data = output_configuration_data(&entries);
        let ack = s.command(
            "SetOutputConfiguration",
            mid::SET_OUTPUT_CONFIGURATION,
            &data,
            mid::SET_OUTPUT_CONFIGURATION_ACK,
            cfg,
        )?;
        if ack != data {
            return Err(err(
                "SetOutputConfiguration",
                format!(
                    "the device applied {} instead of the requested {}",
                    describe_entries(&ack),
                    describe_entries(&data)
                ),
            ));
        }
        s.applied = entries;
        s.command(
            "GoToMeasurement",
            mid::GO_TO_MEASUREMENT,
            &[],
            mid::GO_TO_MEASUREMENT_ACK,
            cfg,
        )?;
        s.last_data = Instant::now();
        Ok(s)
    }

    /// Device id, product code and firmware, as the device reported them
    /// (SENSORS.md 1.8 step 3; worth keeping as a recording header).
    pub fn identity(&self) -> &DeviceIdentity {
        &self.identity
    }

    /// Asks for device id, product code and firmware revision. Optional
    /// information: a device that answers with an Error or not at all is
    /// still used, and the gap is visible in [`identity`](Self::identity).
    fn identify(&mut self, cfg: &XsensConfig) -> Result<(), XsensError> {
        let timeout = Duration::from_millis(cfg.ack_timeout_ms);
        let ask = |s: &mut Self, step: &'static str, req: u8, ack: u8| {
            s.send(step, req, &[])?;
            match s.await_reply(step, ack, Instant::now() + timeout) {
                Ok(r) => Ok(r),
                // An Error reply: the device does not support the request.
                Err(e) if e.message.contains("Error 0x") => Ok(None),
                Err(e) => Err(e),
            }
        };
        let did = ask(self, "ReqDID", mid::REQ_DID, mid::DEVICE_ID)?;
        self.identity.device_id = did.and_then(|d| match d.len() {
            4 => Some(u32::from_be_bytes([d[0], d[1], d[2], d[3]]) as u64),
            8 => Some(u64::from_be_bytes([
                d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7],
            ])),
            _ => None,
        });
        let pc = ask(
            self,
            "ReqProductCode",
            mid::REQ_PRODUCT_CODE,
            mid::PRODUCT_CODE,
        )?;
        self.identity.product_code = pc.map(|p| {
            String::from_utf8_lossy(&p)
                .trim_end_matches(['\0', ' '])
                .to_string()
        });
        let fw = ask(self, "ReqFWRev", mid::REQ_FW_REV, mid::FW_REV)?;
        self.identity.firmware = fw.and_then(|f| (f.len() >= 3).then(|| (f[0], f[1], f[2])));
        Ok(())
    }

    /// The output configuration the device acknowledged.
    pub fn applied_configuration(&self) -> &[(u16, u16)] {
        &self.applied
    }

    /// Whether the driver accepted low-latency mode.
    pub fn low_latency(&self) -> bool {
        self.low_latency
    }

    pub fn stats(&self) -> XsensStats {
        XsensStats {
            frames: self.decoder.frames(),
            skipped_bytes: self.decoder.skipped_bytes(),
            dropped: self.converter.counter.dropped,
            wild_times: self.converter.wild_times,
            non_finite: self.converter.non_finite,
            ..self.stats
        }
    }

    fn error(&self, step: &'static str, message: impl Into<String>) -> XsensError {
        XsensError {
            device: self.device.clone(),
            step,
            message: message.into(),
        }
    }

    fn send(&mut self, step: &'static str, msg_id: u8, data: &[u8]) -> Result<(), XsensError> {
        if data.len() > frame::MAX_DATA_LEN {
            return Err(self.error(step, format!("{} data bytes cannot be framed", data.len())));
        }
        let f = frame::frame(msg_id, data);
        self.port
            .write_all(&f)
            .and_then(|_| self.port.flush())
            .map_err(|e| self.error(step, format!("write failed: {e}")))
    }

    /// Reads what is available into the decoder; `Ok(false)` on timeout.
    /// Called only after the decoder returned `None`, so at most one
    /// partial frame is buffered and a full read always fits.
    fn fill(&mut self, step: &'static str) -> Result<bool, XsensError> {
        let room = self.read_buf.len().min(self.decoder.free());
        match self.port.read(&mut self.read_buf[..room]) {
            Ok(0) => Err(self.error(step, "the device closed the connection")),
            Ok(n) => {
                let took = self.decoder.push(&self.read_buf[..n]);
                debug_assert_eq!(took, n);
                Ok(true)
            }
            Err(e)
                if e.kind() == io::ErrorKind::TimedOut
                    || e.kind() == io::ErrorKind::Interrupted =>
            {
                Ok(false)
            }
            Err(e) => Err(self.error(step, format!("read failed: {e}"))),
        }
    }

    /// Waits until `deadline` for a frame with `want`; returns its DATA.
    /// An Error (0x42) frame fails the step; a WakeUp is acknowledged so the
    /// device stays in Config. Other frames (MTData2 still streaming) are passed over.
    fn await_reply(
        &mut self,
        step: &'static str,
        want: u8,
        deadline: Instant,
    ) -> Result<Option<Vec<u8>>, XsensError> {
        loop {
            let mut wake = false;
            while let Some(ev) = self.decoder.next_event() {
                if let Scanned::Frame { frame, .. } = ev {
                    if frame.mid == want {
                        return Ok(Some(frame.data.to_vec()));
                    }
                    if frame.mid == mid::ERROR {
                        let code = frame.data.first().copied().unwrap_or(0);
                        return Err(XsensError {
                            device: self.device.clone(),
                            step,
                            message: format!(
                                "device answered Error 0x{code:02X} ({})",
                                error_code_text(code)
                            ),
                        });
                    }
                    wake |= frame.mid == mid::WAKE_UP;
                }
            }
            if wake {
                self.send(step, mid::WAKE_UP_ACK, &[])?;
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            self.fill(step)?;
        }
    }

    fn go_to_config(&mut self, timeout: Duration) -> Result<(), XsensError> {
        const STEP: &str = "GoToConfig";
        // Error frames are not fatal here: a device streaming too fast for
        // the baud rate reports Error 0x1E until it hears us.
        let mut last_error: Option<String> = None;
        for attempt in 0..2 {
            if attempt == 1 {
                // No ack: the device may be wedged or streaming too fast to hear us.
                self.send("Reset", mid::RESET, &[])?;
            }
            let end = Instant::now() + timeout;
            while Instant::now() < end {
                self.send(STEP, mid::GO_TO_CONFIG, &[])?;
                let next = (Instant::now() + RESEND).min(end);
                match self.await_reply(STEP, mid::GO_TO_CONFIG_ACK, next) {
                    Ok(Some(_)) => return Ok(()),
                    Ok(None) => {}
                    Err(e) if e.message.starts_with("device answered Error") => {
                        last_error = Some(e.message);
                        // listen on until the resend is due (an ack may
                        // follow): resending at once flooded the device with
                        // GoToConfig, 25 000 a second, on a link that is
                        // already overloaded
                        loop {
                            match self.await_reply(STEP, mid::GO_TO_CONFIG_ACK, next) {
                                Ok(Some(_)) => return Ok(()),
                                Ok(None) => break,
                                Err(e) if e.message.starts_with("device answered Error") => {
                                    last_error = Some(e.message);
                                    if Instant::now() >= next {
                                        break;
                                    }
                                }
                                Err(e) => return Err(e),
                            }
                        }
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        Err(self.error(
            STEP,
            format!(
                "no acknowledgement within {} ms, nor within {} ms after a Reset \
                 (wrong baud rate? not an MTi?){}",
                timeout.as_millis(),
                timeout.as_millis(),
                last_error
                    .map(|e| format!("; last reply: {e}"))
                    .unwrap_or_default()
            ),
        ))
    }

    /// Sends a command up to `cfg.retries` times, waiting for `ack` each time.
    fn command(
        &mut self,
        step: &'static str,
        msg_id: u8,
        data: &[u8],
        ack: u8,
        cfg: &XsensConfig,
    ) -> Result<Vec<u8>, XsensError> {
        for _ in 0..cfg.retries {
            self.send(step, msg_id, data)?;
            let deadline = Instant::now() + Duration::from_millis(cfg.ack_timeout_ms);
            if let Some(reply) = self.await_reply(step, ack, deadline)? {
                return Ok(reply);
            }
        }
        Err(self.error(
            step,
            format!(
                "no acknowledgement (MID 0x{ack:02X}) after {} tries of {} ms",
                cfg.retries, cfg.ack_timeout_ms
            ),
        ))
    }

    fn pop(&mut self) -> Option<Record> {
        let r = self.queue[0].take();
        if r.is_some() {
            self.queue[0] = self.queue[1].take();
        }
        r
    }
}

fn describe_entries(data: &[u8]) -> String {
    let parts: Vec<String> = data
        .chunks(4)
        .map(|c| match c {
            [a, b, x, y] => format!(
                "{:04X}@{}",
                u16::from_be_bytes([*a, *b]),
                u16::from_be_bytes([*x, *y])
            ),
            _ => format!("{c:02X?}"),
        })
        .collect();
    format!("[{}]", parts.join(" "))
}

impl SampleSource for XsensSource {
    fn next_record(&mut self) -> Result<Option<Record>, SourceError> {
        const STEP: &str = "measurement";
        loop {
            if let Some(r) = self.pop() {
                return Ok(Some(r));
            }
            while let Some(ev) = self.decoder.next_event() {
                let Scanned::Frame { frame, .. } = ev else {
                    continue;
                };
                match frame.mid {
                    mid::MTDATA2 => {
                        let Ok(m) = mtdata2::decode(frame.data) else {
                            self.stats.bad_messages += 1;
                            continue;
                        };
                        let c = self.converter.convert(&m, None, monotonic_ns());
                        if c.imu.is_some() || c.baro.is_some() {
                            self.last_data = Instant::now();
                            self.bytes_without_sample = false;
                        }
                        if let Some(imu) = c.imu {
                            self.stats.imu += 1;
                            self.queue[0] = Some(Record::Imu(imu));
                        }
                        if let Some(baro) = c.baro {
                            self.stats.baro += 1;
                            // Barometer first: same instant, and it is the older sample.
                            self.queue[1] = self.queue[0].take();
                            self.queue[0] = Some(Record::Baro(baro));
                        }
                        if self.queue[0].is_some() {
                            break;
                        }
                    }
                    mid::ERROR => {
                        let code = frame.data.first().copied().unwrap_or(0);
                        return Err(self
                            .error(
                                STEP,
                                format!(
                                    "device reported Error 0x{code:02X} ({})",
                                    error_code_text(code)
                                ),
                            )
                            .into());
                    }
                    _ => {}
                }
            }
            if self.queue[0].is_some() {
                continue;
            }
            // the timeout counts from the last *sample*: bytes that decode to
            // none (a wrong baud rate, line noise) used to hold the stream
            // open, silent, for as long as they came
            let bytes = self.fill(STEP)?;
            self.bytes_without_sample |= bytes;
            if self.last_data.elapsed() > self.data_timeout {
                let why = if self.bytes_without_sample {
                    format!(
                        ": bytes arrive but none is a sample ({} undecodable messages so far; a wrong baud rate, line noise, or another output configuration?)",
                        self.stats.bad_messages
                    )
                } else {
                    String::new()
                };
                return Err(self
                    .error(
                        STEP,
                        format!("no data for {} ms{why}", self.data_timeout.as_millis()),
                    )
                    .into());
            }
        }
    }

    fn needs_pacing(&self) -> bool {
        false
    }

    fn describe(&self) -> String {
        format!(
            "xsens {} on {} ({} outputs{})",
            self.identity,
            self.device,
            self.applied.len(),
            if self.low_latency {
                ", low-latency"
            } else {
                ""
            }
        )
    }
}
