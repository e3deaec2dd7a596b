//! The serial source on its real code path: a pseudo-terminal pair, the
//! source opening the slave through `serialport`, and a fake MTi on the
//! master side that answers the configuration messages like a device and
//! then streams the frames of the real captures.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use altifuse_pipeline::config::XsensConfig;
use altifuse_pipeline::import::xbus;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::source::SampleSource;
use altifuse_pipeline::xsens::device::XsensStats;
use altifuse_pipeline::xsens::device::{output_configuration, output_configuration_data};
use altifuse_pipeline::xsens::frame::{self, mid, FrameDecoder, Scanned};
use altifuse_pipeline::xsens::XsensSource;

#[path = "common/xbus_synth.rs"]
mod xbus_synth;
use xbus_synth::synthetic_capture;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/xsens-xbus");

fn capture(n: u32) -> Vec<u8> {
    let p = format!("{DATA}/{n}/output.bin");
    std::fs::read(&p).unwrap_or_else(|e| panic!("test data {p} missing: {e}"))
}

/// A pty pair: the master for the fake device, the slave's path for the
/// source. The slave fd is kept open (raw, no echo) so the master never
/// sees a hang-up while the source reopens it.
struct Pty {
    master: File,
    _slave: OwnedFd,
    path: String,
}

fn pty() -> Pty {
    let (mut m, mut s) = (-1, -1);
    // SAFETY: openpty writes two fds into the ints we own; null name/termios/winsize are allowed.
    let rc = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both fds were just returned by openpty and are owned by nobody else.
    let (master, slave) = unsafe { (File::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
    let mut buf = [0 as libc::c_char; 128];
    // SAFETY: ptsname_r writes a NUL-terminated name into buf of the given length.
    let rc = unsafe { libc::ptsname_r(m, buf.as_mut_ptr(), buf.len()) };
    assert_eq!(rc, 0);
    // SAFETY: buf is NUL-terminated by ptsname_r.
    let path = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    // SAFETY: termios is plain data; tcgetattr fills it; cfmakeraw and tcsetattr act on our fd.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(s, &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(s, libc::TCSANOW, &t), 0);
    }
    Pty {
        master,
        _slave: slave,
        path,
    }
}

#[derive(Clone, Copy, PartialEq)]
enum GoToConfig {
    Ack,
    /// Ignore GoToConfig until a Reset, then send WakeUp and ack.
    OnlyAfterReset,
    /// Never ack; answer GoToConfig with Error 0x1E (timer overflow).
    Never,
}

#[derive(Clone, Copy, PartialEq)]
enum OutputConfigReply {
    Echo,
    Error(u8),
    /// Echo with every rate halved (a device that cannot do the rate).
    Altered,
}

#[derive(Clone)]
struct Fake {
    goto_config: GoToConfig,
    output_config: OutputConfigReply,
    /// Streamed (in odd-sized chunks) after the GoToMeasurement ack.
    stream: Vec<u8>,
    /// Stream these frames (whole frames, as a device does) until
    /// GoToConfig is acknowledged, like a device already measuring.
    already_measuring: Option<Vec<u8>>,
    /// GoToConfig messages ignored before the first ack (a busy device).
    ignore_first: usize,
}

/// What the fake received, in order.
type Log = Vec<(u8, Vec<u8>)>;

fn send(out: &mut File, msg: u8, data: &[u8]) {
    out.write_all(&frame::frame(msg, data)).unwrap();
}

fn readable(f: &File, ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd: f.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one pollfd we own.
    unsafe { libc::poll(&mut p, 1, ms) > 0 && p.revents & libc::POLLIN != 0 }
}

fn spawn_fake(mut master: File, fake: Fake, stop: Arc<AtomicBool>) -> JoinHandle<Log> {
    std::thread::spawn(move || {
        let mut log = Log::new();
        let mut dec = FrameDecoder::new();
        let mut buf = [0u8; 512];
        let mut was_reset = false;
        let mut pre: Vec<Vec<u8>> = fake
            .already_measuring
            .as_deref()
            .map(|b| {
                frame::Scanner::new(b)
                    .filter_map(|e| match e {
                        Scanned::Frame { offset, len, .. } => {
                            Some(b[offset as usize..offset as usize + len].to_vec())
                        }
                        _ => None,
                    })
                    .collect()
            })
            .unwrap_or_default();
        pre.reverse();
        let mut pre_streaming = !pre.is_empty();
        let mut gotos = 0;
        let mut measuring_out: Option<(Vec<u8>, usize)> = None;
        let mut chunk = 37usize;
        while !stop.load(Ordering::Relaxed) {
            if readable(&master, 2) {
                match master.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        dec.push(&buf[..n]);
                    }
                }
            }
            let mut replies: Vec<(u8, Vec<u8>)> = Vec::new();
            while let Some(ev) = dec.next_event() {
                let Scanned::Frame { frame, .. } = ev else {
                    continue;
                };
                log.push((frame.mid, frame.data.to_vec()));
                match frame.mid {
                    mid::GO_TO_CONFIG => {
                        gotos += 1;
                        let ok = gotos > fake.ignore_first
                            && match fake.goto_config {
                                GoToConfig::Ack => true,
                                GoToConfig::OnlyAfterReset => was_reset,
                                GoToConfig::Never => false,
                            };
                        if fake.goto_config == GoToConfig::Never {
                            // Streaming too fast for the link, it only complains.
                            replies.push((mid::ERROR, vec![0x1E]));
                        }
                        if ok {
                            measuring_out = None;
                            pre_streaming = false;
                            replies.push((mid::GO_TO_CONFIG_ACK, vec![]));
                        }
                    }
                    mid::RESET => {
                        if fake.goto_config != GoToConfig::Never {
                            was_reset = true;
                            replies.push((mid::RESET_ACK, vec![]));
                            replies.push((mid::WAKE_UP, vec![]));
                        }
                    }
                    mid::WAKE_UP_ACK => {}
                    mid::REQ_DID => replies.push((mid::DEVICE_ID, vec![0x03, 0x88, 0x00, 0x01])),
                    mid::REQ_PRODUCT_CODE => {
                        replies.push((mid::PRODUCT_CODE, b"MTi-G-710-2A8G4\0".to_vec()))
                    }
                    // Firmware revision unsupported: answered with an Error.
                    mid::SET_OUTPUT_CONFIGURATION => match fake.output_config {
                        OutputConfigReply::Echo => {
                            replies.push((mid::SET_OUTPUT_CONFIGURATION_ACK, frame.data.to_vec()))
                        }
                        OutputConfigReply::Error(code) => replies.push((mid::ERROR, vec![code])),
                        OutputConfigReply::Altered => {
                            let mut d = frame.data.to_vec();
                            for c in d.chunks_mut(4) {
                                let hz = u16::from_be_bytes([c[2], c[3]]);
                                if hz != 0xFFFF {
                                    c[2..4].copy_from_slice(&(hz / 2).to_be_bytes());
                                }
                            }
                            replies.push((mid::SET_OUTPUT_CONFIGURATION_ACK, d));
                        }
                    },
                    mid::GO_TO_MEASUREMENT => {
                        replies.push((mid::GO_TO_MEASUREMENT_ACK, vec![]));
                        measuring_out = Some((fake.stream.clone(), 0));
                    }
                    _ => replies.push((mid::ERROR, vec![0x04])),
                }
            }
            for (m, d) in replies {
                send(&mut master, m, &d);
            }
            if pre_streaming {
                if let Some(f) = pre.pop() {
                    if master.write_all(&f).is_err() {
                        break;
                    }
                }
            }
            // Stream in odd chunk sizes, so frames straddle reads.
            if let Some((s, at)) = measuring_out.as_mut() {
                if *at < s.len() {
                    let end = (*at + chunk).min(s.len());
                    if master.write_all(&s[*at..end]).is_err() {
                        break;
                    }
                    *at = end;
                    chunk = chunk * 7 % 401 + 1;
                }
            }
        }
        log
    })
}

fn config(path: &str) -> XsensConfig {
    XsensConfig {
        device: path.to_string(),
        config_timeout_ms: 400,
        ack_timeout_ms: 300,
        data_timeout_ms: 500,
        ..XsensConfig::default()
    }
}

struct Running {
    stop: Arc<AtomicBool>,
    fake: JoinHandle<Log>,
}

impl Running {
    fn finish(self) -> Log {
        self.stop.store(true, Ordering::Relaxed);
        self.fake.join().expect("fake device thread panicked")
    }
}

fn start(fake: Fake) -> (Pty, Running) {
    let p = pty();
    let stop = Arc::new(AtomicBool::new(false));
    let master = p.master.try_clone().unwrap();
    let fake = spawn_fake(master, fake, stop.clone());
    (p, Running { stop, fake })
}

/// The record without its acquisition time, with NaN made comparable.
fn strip(r: &Record) -> Record {
    let mut r = *r;
    match &mut r {
        Record::Imu(s) => s.header.acquired_ns = 0,
        Record::Baro(s) => {
            s.header.acquired_ns = 0;
            if s.temperature_c.is_nan() {
                s.temperature_c = -999.0;
            }
        }
        _ => {}
    }
    r
}

#[test]
fn fake_mti_on_a_pty_streams_every_capture_through_the_source() {
    for n in 1..=5 {
        let bytes = capture(n);
        let want: Vec<Record> = xbus::import_bytes(&bytes, std::path::Path::new("capture"))
            .unwrap()
            .records
            .iter()
            .map(strip)
            .collect();
        assert!(!want.is_empty());
        let (p, run) = start(Fake {
            goto_config: GoToConfig::Ack,
            output_config: OutputConfigReply::Echo,
            stream: bytes.clone(),
            // The device is already streaming when we connect.
            already_measuring: Some(capture(if n == 1 { 2 } else { 1 })),
            ignore_first: 2,
        });
        let cfg = config(&p.path);
        let mut src = XsensSource::open(&cfg).unwrap_or_else(|e| panic!("capture {n}: {e}"));
        assert!(!src.needs_pacing());
        assert!(src.describe().contains(&p.path));
        assert_eq!(
            src.identity().to_string(),
            "MTi-G-710-2A8G4 id 03880001",
            "firmware unsupported by this fake: left unknown"
        );
        let mut got = Vec::new();
        let t0 = Instant::now();
        while got.len() < want.len() {
            match src.next_record() {
                Ok(Some(r)) => got.push(strip(&r)),
                Ok(None) => break,
                Err(e) => panic!("capture {n}: after {} records: {e}", got.len()),
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "capture {n}: too slow"
            );
        }
        let stats = src.stats();
        drop(src);
        let log = run.finish();
        assert_eq!(
            got, want,
            "capture {n}: records differ from the capture's decoding"
        );
        assert_eq!(stats.imu + stats.baro, want.len() as u64);
        // Frames streamed before GoToConfig was acknowledged were read and passed over.
        assert!(stats.frames > 100 + 3, "{stats:?}");
        assert_eq!(stats.skipped_bytes, 0, "{stats:?}");
        // The handshake, as a device saw it.
        let mids: Vec<u8> = log.iter().map(|(m, _)| *m).collect();
        let first_id = mids.iter().position(|m| *m == mid::REQ_DID).unwrap();
        assert!(
            mids[..first_id].iter().all(|m| *m == mid::GO_TO_CONFIG),
            "{mids:02X?}"
        );
        assert!(first_id >= 3, "GoToConfig not resent: {mids:02X?}");
        let first_cfg = first_id + 3;
        assert_eq!(
            &mids[first_id..],
            &[
                mid::REQ_DID,
                mid::REQ_PRODUCT_CODE,
                mid::REQ_FW_REV,
                mid::SET_OUTPUT_CONFIGURATION,
                mid::GO_TO_MEASUREMENT
            ]
        );
        let expected = output_configuration_data(&output_configuration(&cfg));
        assert_eq!(log[first_cfg].1, expected);
        eprintln!(
            "capture {n}: {} records through the pty, stats {stats:?}",
            got.len()
        );
    }
}

/// `bytes` streamed by a fake device through the source: the records (as
/// many as the importer makes of them) and the source's counts.
fn live(bytes: &[u8], want: usize) -> (Vec<Record>, XsensStats) {
    let (p, run) = start(Fake {
        goto_config: GoToConfig::Ack,
        output_config: OutputConfigReply::Echo,
        stream: bytes.to_vec(),
        already_measuring: None,
        ignore_first: 0,
    });
    let mut src = XsensSource::open(&config(&p.path)).unwrap();
    let mut got = Vec::new();
    while got.len() < want {
        match src.next_record() {
            Ok(Some(r)) => got.push(strip(&r)),
            Ok(None) => break,
            Err(e) => panic!("after {} records: {e}", got.len()),
        }
    }
    let stats = src.stats();
    drop(src);
    run.finish();
    (got, stats)
}

#[test]
fn a_sample_that_is_not_finite_is_dropped_live_as_on_import() {
    let (bytes, _) = synthetic_capture(
        200,
        |k| 1000 + 50 * k as u32,
        |k| {
            let mut a = [0.1, 0.2, 9.8];
            let mut g = [0.0, 0.0, 0.01];
            if k == 100 {
                a[0] = f32::NAN;
            }
            if k == 150 {
                g[1] = f32::NEG_INFINITY;
            }
            (a, g, [1.0, 0.0, 0.0, 0.0])
        },
    );
    let want: Vec<Record> = xbus::import_bytes(&bytes, std::path::Path::new("nan.bin"))
        .unwrap()
        .records
        .iter()
        .map(strip)
        .collect();
    let (got, stats) = live(&bytes, want.len());
    // a message's barometer sample comes first live, after its IMU sample
    // once imported (sorted by time, stably): compare each stream
    let by_kind = |r: &[Record]| -> (Vec<Record>, Vec<Record>) {
        r.iter().partition(|r| matches!(r, Record::Imu(_)))
    };
    assert!(by_kind(&got) == by_kind(&want), "the live records differ");
    assert_eq!((stats.imu, stats.non_finite), (198, 2), "{stats:?}");
    // nothing that the filters downstream or the recorder cannot take
    assert!(got.iter().all(|r| r.non_finite_field().is_none()));
}

#[test]
fn a_wild_sample_time_costs_one_message_live_as_on_import() {
    let (bytes, _) = synthetic_capture(
        200,
        |k| 1000 + 50 * k as u32 + if k == 100 { 800_000_000 } else { 0 },
        |_| ([0.1, 0.2, 9.8], [0.0, 0.0, 0.01], [1.0, 0.0, 0.0, 0.0]),
    );
    let want: Vec<Record> = xbus::import_bytes(&bytes, std::path::Path::new("glitch.bin"))
        .unwrap()
        .records
        .iter()
        .map(strip)
        .collect();
    let (got, stats) = live(&bytes, want.len());
    let imu = |r: &[Record]| -> Vec<Record> {
        r.iter()
            .filter(|r| matches!(r, Record::Imu(_)))
            .copied()
            .collect()
    };
    assert!(imu(&got) == imu(&want), "the live IMU records differ");
    assert_eq!((stats.imu, stats.wild_times), (199, 1), "{stats:?}");
    // in time order, as they come: none a day late
    let t: Vec<f64> = imu(&got).iter().map(Record::t_s).collect();
    assert!(
        t.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] < 0.011),
        "{t:?}"
    );
}

#[test]
fn default_output_configuration_is_200hz_imu_50hz_baro() {
    let cfg = XsensConfig::default();
    let e = output_configuration(&cfg);
    assert_eq!(
        e,
        [
            (0x1020, 0xFFFF),
            (0x1060, 0xFFFF),
            (0x2010, 200),
            (0x4020, 200),
            (0x8020, 200),
            (0x3010, 50),
            (0xE020, 0xFFFF)
        ]
    );
    let f = frame::frame(
        mid::SET_OUTPUT_CONFIGURATION,
        &output_configuration_data(&e),
    );
    assert_eq!(&f[..4], &[0xFA, 0xFF, 0xC0, 28]);
    let fp = XsensConfig {
        imu_rate_hz: 100,
        baro_rate_hz: 0,
        orientation: false,
        number_format: altifuse_pipeline::config::XsensNumberFormat::Fp1632,
        ..XsensConfig::default()
    };
    assert_eq!(
        output_configuration(&fp),
        [
            (0x1020, 0xFFFF),
            (0x1060, 0xFFFF),
            (0x4022, 100),
            (0x8022, 100),
            (0xE020, 0xFFFF)
        ]
    );
}

#[test]
fn reset_fallback_when_go_to_config_is_not_acknowledged() {
    let (p, run) = start(Fake {
        goto_config: GoToConfig::OnlyAfterReset,
        output_config: OutputConfigReply::Echo,
        stream: capture(5),
        already_measuring: Some(capture(1)),
        ignore_first: 0,
    });
    let mut src = XsensSource::open(&config(&p.path)).expect("Reset fallback");
    let r = src.next_record().unwrap().unwrap();
    assert!(
        matches!(r, Record::Baro(b) if b.pressure_pa == 101389.0),
        "{r:?}"
    );
    drop(src);
    let log = run.finish();
    let mids: Vec<u8> = log.iter().map(|(m, _)| *m).collect();
    let reset = mids
        .iter()
        .position(|m| *m == mid::RESET)
        .expect("no Reset sent");
    // Several GoToConfig resends (every 100 ms) before the Reset.
    assert!(reset >= 3, "{mids:02X?}");
    // After the Reset, GoToConfig again, then the configuration proceeds.
    // The rebooting device's WakeUp may arrive while GoToConfig is being
    // retried; answering it (WakeUpAck) is allowed at any point, so it is not
    // part of the order checked here (its timing depends on the scheduler).
    let after: Vec<u8> = mids[reset..]
        .iter()
        .copied()
        .filter(|m| *m != mid::WAKE_UP_ACK)
        .collect();
    assert_eq!(
        &after[..],
        &[
            mid::RESET,
            mid::GO_TO_CONFIG,
            mid::REQ_DID,
            mid::REQ_PRODUCT_CODE,
            mid::REQ_FW_REV,
            mid::SET_OUTPUT_CONFIGURATION,
            mid::GO_TO_MEASUREMENT
        ],
        "{mids:02X?}"
    );
}

#[test]
fn a_device_that_never_acknowledges_fails_naming_device_and_step() {
    let (p, run) = start(Fake {
        goto_config: GoToConfig::Never,
        output_config: OutputConfigReply::Echo,
        stream: vec![],
        already_measuring: None,
        ignore_first: 0,
    });
    let t0 = Instant::now();
    let e = XsensSource::open(&config(&p.path))
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains(&p.path) && e.contains("GoToConfig") && e.contains("Reset"),
        "{e}"
    );
    assert!(
        e.contains("last reply: device answered Error 0x1E (timer overflow"),
        "{e}"
    );
    // 400 ms before the Reset and 400 ms after it.
    assert!(
        t0.elapsed() >= Duration::from_millis(800),
        "{:?}",
        t0.elapsed()
    );
    let log = run.finish();
    let gotos = log.iter().filter(|(m, _)| *m == mid::GO_TO_CONFIG).count();
    assert!(gotos >= 6, "GoToConfig resent only {gotos} times");
    // every 100 ms, not again at once after each Error reply (that sent
    // tens of thousands a second to a device whose link is overloaded)
    assert!(gotos <= 20, "GoToConfig sent {gotos} times in 800 ms");
}

/// Bytes that decode to no sample (a wrong baud rate, line noise) count as
/// silence: they used to hold the stream open, no sample and no word, for
/// as long as they came.
#[test]
fn bytes_that_are_no_sample_are_silence_too() {
    let good = capture(5)[..2000].to_vec();
    // 2 s of noise at the fake's pace (~100 kB/s), with no frame start in it
    let mut noise = Vec::with_capacity(200_000);
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..200_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let b = (x >> 32) as u8;
        noise.push(if b == 0xFA { 0 } else { b });
    }
    let (p, run) = start(Fake {
        goto_config: GoToConfig::Ack,
        output_config: OutputConfigReply::Echo,
        stream: [good, noise].concat(),
        already_measuring: None,
        ignore_first: 0,
    });
    let mut src = XsensSource::open(&config(&p.path)).unwrap();
    let t0 = Instant::now();
    let mut last_sample = Instant::now();
    let e = loop {
        match src.next_record() {
            Ok(Some(_)) => last_sample = Instant::now(),
            Ok(None) => panic!("a device never ends"),
            Err(e) => break e.to_string(),
        }
        assert!(t0.elapsed() < Duration::from_secs(10));
    };
    assert!(
        e.contains("no data for 500 ms") && e.contains("bytes arrive but none is a sample"),
        "{e}"
    );
    // within the noise, not after it (it lasts ~2 s)
    let after = last_sample.elapsed();
    assert!(
        after < Duration::from_millis(1500),
        "error {after:?} after the last sample"
    );
    run.finish();
}

#[test]
fn output_configuration_error_and_mismatch_fail_with_the_step() {
    for (reply, needle) in [
        (
            OutputConfigReply::Error(0x21),
            "Error 0x21 (invalid parameter)",
        ),
        (OutputConfigReply::Altered, "applied"),
    ] {
        let (p, run) = start(Fake {
            goto_config: GoToConfig::Ack,
            output_config: reply,
            stream: vec![],
            already_measuring: None,
            ignore_first: 0,
        });
        let e = XsensSource::open(&config(&p.path))
            .err()
            .expect("must fail")
            .to_string();
        assert!(
            e.contains(&p.path) && e.contains("SetOutputConfiguration") && e.contains(needle),
            "{e}"
        );
        let log = run.finish();
        assert!(!log.iter().any(|(m, _)| *m == mid::GO_TO_MEASUREMENT));
    }
}

#[test]
fn a_device_that_stops_streaming_is_an_error_not_a_hang() {
    let (p, run) = start(Fake {
        goto_config: GoToConfig::Ack,
        output_config: OutputConfigReply::Echo,
        stream: capture(5)[..2000].to_vec(),
        already_measuring: None,
        ignore_first: 0,
    });
    let mut src = XsensSource::open(&config(&p.path)).unwrap();
    let t0 = Instant::now();
    let e = loop {
        match src.next_record() {
            Ok(Some(_)) => {}
            Ok(None) => panic!("a device never ends"),
            Err(e) => break e.to_string(),
        }
        assert!(t0.elapsed() < Duration::from_secs(10));
    };
    assert!(
        e.contains(&p.path) && e.contains("no data for 500 ms"),
        "{e}"
    );
    run.finish();
}

#[test]
fn a_missing_device_fails_at_open() {
    let e = XsensSource::open(&config("/dev/no-such-mti"))
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("/dev/no-such-mti") && e.contains("open"), "{e}");
}
