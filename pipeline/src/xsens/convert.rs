//! Decoded messages → altifuse records: timestamps from SampleTimeFine
//! (with wrap), drops from PacketCounter, barometer as its own stream.

use crate::recording::Record;
use crate::wire::{BaroSample, Header, ImuSample, BARO_MOBILE};

use super::legacy::LegacyPressure;
use super::mtdata2::{euler_deg_to_matrix, matrix_to_quat, Measurement};

/// SampleTimeFine ticks per second (100 µs ticks).
pub const TICKS_PER_S: f64 = 10_000.0;
/// SampleTimeFine wraps after one day on the 10/100-series (incl. MTi-G-710).
pub const DAY_TICKS: u64 = 864_000_000;

/// Where SampleTimeFine wraps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TickWrap {
    /// 10/100-series: 864,000,000 ticks (one day).
    #[default]
    Day,
    /// 1-series and 600-series: 2^32 ticks.
    U32,
}

impl TickWrap {
    pub fn modulus(self) -> u64 {
        match self {
            TickWrap::Day => DAY_TICKS,
            TickWrap::U32 => 1 << 32,
        }
    }
}

/// How far SampleTimeFine may move on per PacketCounter step: the slowest
/// output a device can be set to is 1 Hz (OutputFrequency is whole Hz), so
/// consecutive messages are at most 1 s apart; twice that for margin.
const MAX_TICKS_PER_MESSAGE: u64 = 20_000;
/// How far a message may lag the latest time seen: GNSS messages carry the
/// time of their fix (about 50 ms older in the captures), at 1 Hz at worst.
const MAX_TICKS_BEHIND: u64 = 20_000;

/// What [`SampleClock::time`] made of a message's SampleTimeFine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    /// The unwrapped tick.
    At(u64),
    /// The unwrapped tick, after a jump the message before it (dropped as
    /// [`Wild`](Tick::Wild)) made first: the clock goes on from there.
    Jumped(u64),
    /// Further from the messages before it than their PacketCounter
    /// steps allow: the message is dropped, the clock not moved.
    Wild,
}

/// Unwraps SampleTimeFine into a monotonic tick count. Messages may go
/// slightly backwards (GNSS messages carry the GNSS sample time, 1.7), so
/// the reference is the latest tick seen, and a jump of more than half the
/// modulus is read as a wrap (forwards) or as a late message from before
/// the wrap (backwards).
///
/// [`time`](Self::time) first checks a tick against PacketCounter, which
/// is monotonic: a tick further from the latest than the messages between
/// them can span is [`Tick::Wild`]. Read as time, one such tick used to be
/// taken for a wrap on the next message and shift every later one by a day.
/// Only when the next message goes on from the wild one is it a real jump.
#[derive(Debug, Clone, Copy, Default)]
pub struct SampleClock {
    wrap: TickWrap,
    modulus: u64,
    latest: Option<u64>,
    base: u64,
    /// PacketCounter of the last message taken.
    counter: Option<u16>,
    /// The last message's tick and counter, when it was wild.
    doubt: Option<(u32, Option<u16>)>,
}

/// Messages from counter `from` to `to`: 1 when either is unknown or the
/// counter repeated or went back.
fn steps(from: Option<u16>, to: Option<u16>) -> u64 {
    match (from, to) {
        (Some(a), Some(b)) => match b.wrapping_sub(a) {
            0 | 0x8000.. => 1,
            d => d as u64,
        },
        _ => 1,
    }
}

/// Whether time may move by `ticks` over `steps` messages.
fn fits(ticks: i64, steps: u64) -> bool {
    (-(MAX_TICKS_BEHIND as i64)..=(steps * MAX_TICKS_PER_MESSAGE) as i64).contains(&ticks)
}

impl SampleClock {
    pub fn new(wrap: TickWrap) -> Self {
        Self {
            wrap,
            modulus: wrap.modulus(),
            ..Self::default()
        }
    }

    /// The unwrapped tick of the message with SampleTimeFine `tick` and
    /// PacketCounter `counter`, or [`Tick::Wild`].
    pub fn time(&mut self, tick: u32, counter: Option<u16>) -> Tick {
        let Some(latest) = self.latest else {
            self.counter = counter;
            return Tick::At(self.unwrap(tick));
        };
        // unwrapped on a copy: a wild tick changes nothing (not even the
        // modulus, which a tick beyond one day would switch)
        let mut next = *self;
        let t = next.unwrap(tick);
        if fits(
            t as i64 - (self.base + latest) as i64,
            steps(self.counter, counter),
        ) {
            *self = next;
            self.doubt = None;
            self.counter = counter;
            return Tick::At(t);
        }
        if let Some((d, dc)) = self.doubt.take() {
            let m = if tick.max(d) as u64 >= self.modulus {
                TickWrap::U32.modulus()
            } else {
                self.modulus
            } as i64;
            let ahead = (tick as i64 - d as i64).rem_euclid(m);
            let ahead = if ahead > m / 2 { ahead - m } else { ahead };
            if fits(ahead, steps(dc, counter)) {
                // Two messages agree: the time did jump. Taken as before
                // this check was made, the wild one first.
                self.unwrap(d);
                self.counter = counter;
                return Tick::Jumped(self.unwrap(tick));
            }
        }
        self.doubt = Some((tick, counter));
        Tick::Wild
    }

    /// The unwrapped tick of `tick`, unchecked.
    fn unwrap(&mut self, tick: u32) -> u64 {
        let t = tick as u64;
        if t >= self.modulus {
            // A tick beyond one day: this device wraps at 2^32 after all.
            self.modulus = TickWrap::U32.modulus();
        }
        let half = self.modulus / 2;
        match self.latest {
            None => {
                self.latest = Some(t);
                t
            }
            Some(l) if t < l && l - t > half => {
                self.base += self.modulus;
                self.latest = Some(t);
                self.base + t
            }
            Some(l) if t > l && t - l > half && self.base >= self.modulus => {
                self.base - self.modulus + t
            }
            Some(l) => {
                if t > l {
                    self.latest = Some(t);
                }
                self.base + t
            }
        }
    }

    pub fn wrap(&self) -> TickWrap {
        self.wrap
    }
}

/// PacketCounter bookkeeping: +1 per message, wrapping at 65536.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CounterTracker {
    last: Option<u16>,
    /// Messages missing between consecutive counters.
    pub dropped: u64,
    /// Counters that repeated or went backwards.
    pub out_of_order: u64,
    /// Gaps seen (each may hide several messages).
    pub gaps: u64,
}

impl CounterTracker {
    /// Records `c`; returns how many messages were lost just before it.
    pub fn observe(&mut self, c: u16) -> u64 {
        let Some(last) = self.last else {
            self.last = Some(c);
            return 0;
        };
        let d = c.wrapping_sub(last);
        if d == 0 || d >= 0x8000 {
            self.out_of_order += 1;
            return 0;
        }
        self.last = Some(c);
        let lost = (d - 1) as u64;
        if lost > 0 {
            self.dropped += lost;
            self.gaps += 1;
        }
        lost
    }
}

/// Turns decoded messages into [`ImuSample`] / [`BaroSample`].
#[derive(Debug, Clone, Default)]
pub struct Converter {
    pub clock: SampleClock,
    pub counter: CounterTracker,
    /// For legacy MTData without SampleTimeFine: time = unwrapped sample counter × period.
    pub legacy_period_s: Option<f64>,
    legacy_counter_base: u64,
    legacy_last_counter: Option<u16>,
    legacy_last_age: Option<u8>,
    /// Messages without any usable timestamp (skipped).
    pub untimed: u64,
    /// Messages dropped for a SampleTimeFine that does not follow the
    /// messages before it ([`Tick::Wild`]).
    pub wild_times: u64,
    /// Jumps of SampleTimeFine that the next message confirmed.
    pub time_jumps: u64,
    /// Messages dropped for a value that is not finite.
    pub non_finite: u64,
    /// IMU samples whose orientation was dropped because the device flagged
    /// its filter output as not valid (StatusWord/StatusByte bit 1).
    pub orientation_not_valid: u64,
}

/// What one message gave.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Converted {
    pub imu: Option<ImuSample>,
    pub baro: Option<BaroSample>,
    /// Messages lost just before this one (PacketCounter gap).
    pub lost_before: u64,
    /// Why the message gave no record, when it had one to give.
    pub dropped: Option<Dropped>,
    /// SampleTimeFine jumped to this message's (see [`Tick::Jumped`]).
    pub time_jumped: bool,
}

/// Why a message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    /// Its SampleTimeFine does not follow the messages before it.
    WildTime { tick: u32 },
    /// This output (named as in the recording: ax, gx, qw, …) is NaN or
    /// infinite; recording v1 has no way to write it, and the filters
    /// downstream must not see it.
    NonFinite { field: &'static str },
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dropped::WildTime { tick } => write!(
                f,
                "SampleTimeFine {tick} does not follow the messages before it (message dropped)"
            ),
            Dropped::NonFinite { field } => {
                write!(f, "field {field} is not finite (message dropped)")
            }
        }
    }
}

impl Converter {
    pub fn new(wrap: TickWrap) -> Self {
        Self {
            clock: SampleClock::new(wrap),
            ..Default::default()
        }
    }

    fn legacy_time(&mut self, c: u16) -> Option<f64> {
        let period = self.legacy_period_s?;
        if let Some(l) = self.legacy_last_counter {
            if c < l {
                self.legacy_counter_base += 1 << 16;
            }
        }
        self.legacy_last_counter = Some(c);
        Some((self.legacy_counter_base + c as u64) as f64 * period)
    }

    /// Converts one message. `legacy_pressure` is the raw-GPS block of a
    /// legacy MTData message, if any.
    pub fn convert(
        &mut self,
        m: &Measurement,
        legacy_pressure: Option<LegacyPressure>,
        acquired_ns: u64,
    ) -> Converted {
        let mut out = Converted::default();
        let t_s = match (m.sample_time_fine, m.packet_counter) {
            (Some(tick), c) => match self.clock.time(tick, c) {
                Tick::At(t) => Some(t as f64 / TICKS_PER_S),
                Tick::Jumped(t) => {
                    self.time_jumps += 1;
                    out.time_jumped = true;
                    Some(t as f64 / TICKS_PER_S)
                }
                Tick::Wild => {
                    if let Some(c) = m.packet_counter {
                        out.lost_before = self.counter.observe(c);
                    }
                    self.wild_times += 1;
                    out.dropped = Some(Dropped::WildTime { tick });
                    return out;
                }
            },
            (None, Some(c)) => self.legacy_time(c),
            (None, None) => None,
        };
        if let Some(c) = m.packet_counter {
            out.lost_before = self.counter.observe(c);
        }
        let Some(t_s) = t_s else {
            self.untimed += 1;
            return out;
        };
        let header = Header {
            sensor_time_s: t_s,
            acquired_ns,
            ..Default::default()
        };
        if let (Some(acc), Some(gyr)) = (m.acceleration, m.rate_of_turn) {
            // matrix_to_quat makes a matrix that is not finite the identity:
            // such a rotation stays not finite, so the message is dropped below
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            let rotation = |m: [f64; 9]| {
                if finite(&m) {
                    matrix_to_quat(m)
                } else {
                    [f64::NAN; 4]
                }
            };
            let q = m
                .quaternion
                .or_else(|| m.rotation_matrix.map(rotation))
                .or_else(|| m.euler_deg.map(|e| rotation(euler_deg_to_matrix(e))));
            // Bit 1 of the status is "filter valid": without it the device
            // itself says the orientation is not reliable, so the attitude
            // filter downstream estimates it instead.
            let filter_valid = m
                .status_word
                .or(m.status_byte.map(u32::from))
                .is_none_or(|s| s & 0x2 != 0);
            let q = match q {
                Some(_) if !filter_valid => {
                    self.orientation_not_valid += 1;
                    None
                }
                q => q,
            };
            out.imu = Some(ImuSample {
                header,
                accel_mps2: acc,
                gyro_rps: gyr,
                orientation_wxyz: q.unwrap_or([1.0, 0.0, 0.0, 0.0]),
                has_orientation: q.is_some() as u32,
                _reserved: 0,
            });
        }
        let pressure = match (m.baro_pressure_pa, legacy_pressure) {
            (Some(p), _) => Some(p as f64),
            (None, Some(lp)) if lp.age != 255 => {
                // A new legacy sample shows as a drop in its age.
                let fresh = self.legacy_last_age.is_none_or(|a| lp.age < a);
                self.legacy_last_age = Some(lp.age);
                fresh.then_some(lp.pressure_pa as f64)
            }
            _ => None,
        };
        if let Some(p) = pressure {
            out.baro = Some(BaroSample {
                header,
                pressure_pa: p,
                // an optional field: one that is not finite is not given
                temperature_c: m
                    .temperature_c
                    .filter(|t| t.is_finite())
                    .unwrap_or(f64::NAN),
                source: BARO_MOBILE,
                _reserved: 0,
            });
        }
        let bad = out
            .imu
            .map(Record::Imu)
            .and_then(|r| r.non_finite_field())
            .or_else(|| {
                out.baro
                    .map(Record::Baro)
                    .and_then(|r| r.non_finite_field())
            });
        if let Some(field) = bad {
            self.non_finite += 1;
            out.imu = None;
            out.baro = None;
            out.dropped = Some(Dropped::NonFinite { field });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn day_wrap_and_backwards_gnss_ticks() {
        let mut c = SampleClock::new(TickWrap::Day);
        assert_eq!(c.unwrap(51_749_918), 51_749_918);
        // GNSS message with an older sample time: not a wrap.
        assert_eq!(c.unwrap(51_749_404), 51_749_404);
        assert_eq!(c.unwrap(51_750_018), 51_750_018);
        assert_eq!(c.unwrap(863_999_950), 863_999_950);
        assert_eq!(c.unwrap(0), 864_000_000);
        assert_eq!(c.unwrap(50), 864_000_050);
        // A late message from just before the wrap.
        assert_eq!(c.unwrap(863_999_990), 863_999_990);
        assert_eq!(c.unwrap(100), 864_000_100);
    }

    #[test]
    fn u32_wrap() {
        let mut c = SampleClock::new(TickWrap::U32);
        c.unwrap(u32::MAX - 10);
        assert_eq!(c.unwrap(39), (1u64 << 32) + 39);
        // A Day-wrap clock that sees a tick beyond one day switches to 2^32.
        let mut c = SampleClock::new(TickWrap::Day);
        c.unwrap(900_000_000);
        c.unwrap(u32::MAX);
        assert_eq!(c.unwrap(5), (1u64 << 32) + 5);
    }

    /// Ticks of messages with consecutive PacketCounters from 0, through `time`.
    fn timed(c: &mut SampleClock, ticks: &[u32]) -> Vec<Tick> {
        ticks
            .iter()
            .enumerate()
            .map(|(k, &t)| c.time(t, Some(k as u16)))
            .collect()
    }

    #[test]
    fn a_wild_tick_costs_one_message_not_a_day() {
        let mut c = SampleClock::new(TickWrap::Day);
        let mut ticks: Vec<u32> = (0..200).map(|k| 1_000_000 + 50 * k).collect();
        ticks[100] += 800_000_000;
        // beyond one day: must not switch the clock to 2^32 either
        ticks[150] = 3_000_000_000;
        // backwards, by more than a GNSS fix lags
        ticks[170] -= 60_000;
        let got = timed(&mut c, &ticks);
        for (k, t) in got.iter().enumerate() {
            let want = match k {
                100 | 150 | 170 => Tick::Wild,
                _ => Tick::At(1_000_000 + 50 * k as u64),
            };
            assert_eq!(*t, want, "message {k}");
        }
        assert_eq!(c.modulus, DAY_TICKS);
    }

    #[test]
    fn real_wraps_and_late_gnss_ticks_pass_the_check() {
        // one day, with a wild tick just before it
        let mut c = SampleClock::new(TickWrap::Day);
        let got = timed(&mut c, &[863_999_900, 863_999_950, 5_000_000, 0, 50]);
        assert_eq!(
            got,
            [
                Tick::At(863_999_900),
                Tick::At(863_999_950),
                Tick::Wild,
                Tick::At(864_000_000),
                Tick::At(864_000_050)
            ]
        );
        // 2^32
        let mut c = SampleClock::new(TickWrap::U32);
        let got = timed(&mut c, &[u32::MAX - 60, u32::MAX - 10, 39]);
        assert_eq!(got[2], Tick::At((1 << 32) + 39));
        // a device taken for a one-day one that wraps at 2^32
        let mut c = SampleClock::new(TickWrap::Day);
        let got = timed(&mut c, &[863_999_990, 864_000_040, u32::MAX - 10, 39]);
        assert_eq!(got[1], Tick::At(864_000_040));
        assert_eq!(got[2], Tick::Wild, "a jump of 3.4e9 ticks in one message");
        // GNSS messages carry the older time of their fix (SENSORS.md 1.7)
        let mut c = SampleClock::new(TickWrap::Day);
        let got = timed(&mut c, &[51_749_918, 51_749_404, 51_750_018]);
        assert!(got.iter().all(|t| matches!(t, Tick::At(_))), "{got:?}");
        // lost messages: the counter gap allows for the time they took
        let mut c = SampleClock::new(TickWrap::Day);
        assert_eq!(c.time(1000, Some(7)), Tick::At(1000));
        assert_eq!(c.time(1000 + 11 * 50, Some(18)), Tick::At(1550));
        assert_eq!(c.time(1600 + 40_000, Some(19)), Tick::Wild);
    }

    #[test]
    fn a_jump_the_next_message_confirms_costs_one_message() {
        // an hour's gap the counter does not show (it went round)
        let mut c = SampleClock::new(TickWrap::Day);
        let hour = 36_000_000;
        let got = timed(&mut c, &[1000, 1050, 1100 + hour, 1150 + hour, 1200 + hour]);
        assert_eq!(
            got,
            [
                Tick::At(1000),
                Tick::At(1050),
                Tick::Wild,
                Tick::Jumped(1150 + hour as u64),
                Tick::At(1200 + hour as u64)
            ]
        );
        // two wild ticks that do not agree: both dropped, the clock unmoved
        let got = timed(&mut c, &[1250 + hour, 9, 700_000_000, 1400 + hour]);
        assert_eq!(got[1..3], [Tick::Wild, Tick::Wild]);
        assert_eq!(got[3], Tick::At(1400 + hour as u64));
    }

    #[test]
    fn records_from_a_message() {
        let mut c = Converter::new(TickWrap::Day);
        let mut m = Measurement {
            packet_counter: Some(7),
            sample_time_fine: Some(123_456),
            acceleration: Some([0.0, 0.0, 9.8]),
            rate_of_turn: Some([0.1, 0.0, 0.0]),
            quaternion: Some([1.0, 0.0, 0.0, 0.0]),
            baro_pressure_pa: Some(101_325),
            status_word: Some(0x3),
            ..Default::default()
        };
        let r = c.convert(&m, None, 5);
        let imu = r.imu.unwrap();
        assert_eq!(imu.header.sensor_time_s, 12.3456);
        assert_eq!(imu.header.acquired_ns, 5);
        assert_eq!(imu.has_orientation, 1);
        let b = r.baro.unwrap();
        assert_eq!((b.pressure_pa, b.source), (101_325.0, BARO_MOBILE));
        assert!(b.temperature_c.is_nan());
        // Filter not valid (bit 1 clear): the orientation is not passed on.
        m.status_word = Some(0x1);
        m.packet_counter = Some(9);
        let r = c.convert(&m, None, 0);
        assert_eq!(r.imu.unwrap().has_orientation, 0);
        assert_eq!(r.lost_before, 1);
        assert_eq!(c.orientation_not_valid, 1);
        // No timestamp at all: nothing, counted.
        let r = c.convert(
            &Measurement {
                acceleration: m.acceleration,
                rate_of_turn: m.rate_of_turn,
                ..Default::default()
            },
            None,
            0,
        );
        assert!(r.imu.is_none() && c.untimed == 1);
    }

    #[test]
    fn a_message_with_a_value_that_is_not_finite_is_dropped() {
        let mut c = Converter::new(TickWrap::Day);
        let good = Measurement {
            packet_counter: Some(1),
            sample_time_fine: Some(100),
            acceleration: Some([0.0, 0.0, 9.8]),
            rate_of_turn: Some([0.1, 0.0, 0.0]),
            quaternion: Some([1.0, 0.0, 0.0, 0.0]),
            baro_pressure_pa: Some(101_325),
            status_word: Some(0x3),
            ..Default::default()
        };
        let mut n = 1;
        let mut next = |f: &dyn Fn(&mut Measurement)| {
            n += 1;
            let mut m = good;
            m.packet_counter = Some(n);
            m.sample_time_fine = Some(100 * n as u32);
            f(&mut m);
            m
        };
        for (m, field) in [
            (next(&|m| m.acceleration = Some([f64::NAN, 0.0, 9.8])), "ax"),
            (
                next(&|m| m.rate_of_turn = Some([0.0, 0.0, f64::INFINITY])),
                "gz",
            ),
            (next(&|m| m.quaternion = Some([f64::NAN; 4])), "qw"),
            (
                next(&|m| {
                    m.quaternion = None;
                    m.euler_deg = Some([0.0, f64::NEG_INFINITY, 0.0]);
                }),
                "qw",
            ),
        ] {
            let r = c.convert(&m, None, 0);
            assert_eq!(r.dropped, Some(Dropped::NonFinite { field }), "{m:?}");
            // the whole message: its barometer sample too
            assert!(r.imu.is_none() && r.baro.is_none());
            assert_eq!(r.lost_before, 0);
        }
        assert_eq!(c.non_finite, 4);
        // a temperature that is not finite is an optional field not given
        let r = c.convert(&next(&|m| m.temperature_c = Some(f64::INFINITY)), None, 0);
        assert!(r.dropped.is_none() && r.imu.is_some());
        assert!(r.baro.unwrap().temperature_c.is_nan());
    }

    #[test]
    fn drops_are_counted_across_the_u16_wrap() {
        let mut t = CounterTracker::default();
        assert_eq!(t.observe(65_534), 0);
        assert_eq!(t.observe(65_535), 0);
        assert_eq!(t.observe(1), 1);
        assert_eq!(t.observe(5), 3);
        assert_eq!(t.observe(5), 0);
        assert_eq!((t.dropped, t.gaps, t.out_of_order), (4, 2, 1));
    }
}
