//! Step and vertical-transit events (issue 6): the wire type the step
//! classifier publishes, and the events CSV (`replay --events FILE`).
//!
//! CSV, one event a row, with the header `t_start,t_end,kind,mode,rise_m`:
//! `kind` is `step` (mode `up`, `down` or `level`) or `transit` (mode
//! `stairs`, `elevator` or `other`). Rows come in the order the classifier
//! decided them: a transit is decided a few seconds after it ended, so a
//! transit row may follow the rows of steps taken after it. `rise_m` is
//! `NaN` for a step taken while the estimate had no barometer (its height
//! change is unknown; such steps are reported `level`).

use std::fmt;
use std::io::{self, BufRead, Write};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;

use crate::wire::Header;

/// The events CSV header, exactly.
pub const EVENTS_HEADER: &str = "t_start,t_end,kind,mode,rise_m";

/// [`StepEvent::kind`] values.
pub const KIND_STEP: u32 = 0;
pub const KIND_TRANSIT: u32 = 1;

/// [`StepEvent::mode`] values: of a step ...
pub const MODE_UP: u32 = 0;
pub const MODE_DOWN: u32 = 1;
pub const MODE_LEVEL: u32 = 2;
/// ... and of a transit.
pub const MODE_STAIRS: u32 = 3;
pub const MODE_ELEVATOR: u32 = 4;
pub const MODE_OTHER: u32 = 5;

/// What kind of event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    Step,
    Transit,
}

/// How the height changed: `Up`/`Down`/`Level` for steps,
/// `Stairs`/`Elevator`/`Other` for transits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventMode {
    Up,
    Down,
    Level,
    Stairs,
    Elevator,
    Other,
}

impl EventKind {
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Step => "step",
            EventKind::Transit => "transit",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "step" => Some(EventKind::Step),
            "transit" => Some(EventKind::Transit),
            _ => None,
        }
    }

    pub fn wire(self) -> u32 {
        match self {
            EventKind::Step => KIND_STEP,
            EventKind::Transit => KIND_TRANSIT,
        }
    }

    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            KIND_STEP => Some(EventKind::Step),
            KIND_TRANSIT => Some(EventKind::Transit),
            _ => None,
        }
    }
}

impl EventMode {
    pub const ALL: [EventMode; 6] = [
        EventMode::Up,
        EventMode::Down,
        EventMode::Level,
        EventMode::Stairs,
        EventMode::Elevator,
        EventMode::Other,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EventMode::Up => "up",
            EventMode::Down => "down",
            EventMode::Level => "level",
            EventMode::Stairs => "stairs",
            EventMode::Elevator => "elevator",
            EventMode::Other => "other",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }

    pub fn wire(self) -> u32 {
        match self {
            EventMode::Up => MODE_UP,
            EventMode::Down => MODE_DOWN,
            EventMode::Level => MODE_LEVEL,
            EventMode::Stairs => MODE_STAIRS,
            EventMode::Elevator => MODE_ELEVATOR,
            EventMode::Other => MODE_OTHER,
        }
    }

    pub fn from_wire(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.wire() == v)
    }

    /// The kind of event this mode belongs to.
    pub fn kind(self) -> EventKind {
        match self {
            EventMode::Up | EventMode::Down | EventMode::Level => EventKind::Step,
            _ => EventKind::Transit,
        }
    }
}

impl fmt::Display for EventMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One step or vertical transit, as the step classifier publishes it.
///
/// `kind`/`mode` are plain `u32` on the wire (see the `KIND_*`/`MODE_*`
/// constants) so that no bit pattern read from shared memory is invalid;
/// [`StepEvent::kind`] and [`StepEvent::mode`] decode them.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.StepEvent.v1")]
pub struct StepEvent {
    /// Header of the sample at which the event was decided (latency is measurable).
    pub header: Header,
    /// Start and end on the recording / sensor clock, s.
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Height change from start to end, m (a stair is ~0.15–0.20 m).
    pub rise_m: f64,
    pub kind: u32,
    pub mode: u32,
    /// Floors changed by this transit (0 for steps, `other`, or when no floor height is set).
    pub floor_change: i32,
    /// Floor after this event, counted from 0 at the start (0 when no floor height is set).
    pub floor: i32,
    /// Steps found during a transit (0 for a step event).
    pub steps: u32,
    pub _reserved: u32,
}

const _: () = assert!(core::mem::size_of::<StepEvent>() == 120);

impl StepEvent {
    /// A step or transit event with no header, floor or step count.
    pub fn new(mode: EventMode, t_start_s: f64, t_end_s: f64, rise_m: f64) -> Self {
        Self {
            t_start_s,
            t_end_s,
            rise_m,
            kind: mode.kind().wire(),
            mode: mode.wire(),
            ..Self::default()
        }
    }

    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_wire(self.kind)
    }

    pub fn mode(&self) -> Option<EventMode> {
        EventMode::from_wire(self.mode)
    }
}

/// Writes the events CSV. Floats in shortest exact form (bit-exact round trip).
pub struct EventWriter<W: Write> {
    out: W,
    fmt: ryu::Buffer,
    rows: u64,
}

impl<W: Write> EventWriter<W> {
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(EVENTS_HEADER.as_bytes())?;
        out.write_all(b"\n")?;
        Ok(Self {
            out,
            fmt: ryu::Buffer::new(),
            rows: 0,
        })
    }

    fn num(&mut self, v: f64) -> io::Result<()> {
        if v.is_finite() {
            self.out.write_all(self.fmt.format_finite(v).as_bytes())
        } else {
            self.out.write_all(b"NaN")
        }
    }

    /// Writes one event; an event whose kind or mode is not a known value is an error.
    pub fn write(&mut self, e: &StepEvent) -> io::Result<()> {
        let (Some(kind), Some(mode)) = (e.kind(), e.mode()) else {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("event with unknown kind {} / mode {}", e.kind, e.mode),
            ));
        };
        self.num(e.t_start_s)?;
        self.out.write_all(b",")?;
        self.num(e.t_end_s)?;
        self.out.write_all(b",")?;
        self.out.write_all(kind.name().as_bytes())?;
        self.out.write_all(b",")?;
        self.out.write_all(mode.name().as_bytes())?;
        self.out.write_all(b",")?;
        self.num(e.rise_m)?;
        self.out.write_all(b"\n")?;
        self.rows += 1;
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

/// One row of an events CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRow {
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub kind: EventKind,
    pub mode: EventMode,
    pub rise_m: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum EventReadError {
    #[error("cannot read events {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}:1: not an events file: header must be {EVENTS_HEADER:?}", path.display())]
    Header { path: PathBuf },
    #[error("{}:{line}: {what}", path.display())]
    Line {
        path: PathBuf,
        line: u64,
        what: String,
    },
}

/// Reads a whole events CSV (for `eval`, the benchmark and tests).
pub fn read_events(path: &Path) -> Result<Vec<EventRow>, EventReadError> {
    let f = std::fs::File::open(path).map_err(|source| EventReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_events_from(io::BufReader::new(f), path)
}

pub fn read_events_from<R: BufRead>(
    input: R,
    path: &Path,
) -> Result<Vec<EventRow>, EventReadError> {
    let bad = |line: u64, what: String| EventReadError::Line {
        path: path.to_path_buf(),
        line,
        what,
    };
    // a line that is not UTF-8 is a bad line, named; other read errors are I/O
    let read_err = |line: u64, source: io::Error| {
        if source.kind() == io::ErrorKind::InvalidData {
            bad(line, "not UTF-8 text".into())
        } else {
            EventReadError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    };
    let mut lines = input.lines();
    match lines.next() {
        Some(Ok(h)) if h.trim_end() == EVENTS_HEADER => {}
        Some(Err(e)) => return Err(read_err(1, e)),
        _ => {
            return Err(EventReadError::Header {
                path: path.to_path_buf(),
            })
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i as u64 + 2;
        let line = line.map_err(|e| read_err(n, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != 5 {
            return Err(bad(n, format!("expected 5 fields, got {}", f.len())));
        }
        let num = |k: usize, name: &str| -> Result<f64, EventReadError> {
            let v: f64 = f[k]
                .parse()
                .map_err(|_| bad(n, format!("field {name}: {:?} is not a number", f[k])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(n, format!("field {name} is not finite")))
            }
        };
        let t_start_s = num(0, "t_start")?;
        let t_end_s = num(1, "t_end")?;
        // NaN: a step whose rise is unknown (the estimate had no barometer).
        let rise_m = match f[4] {
            "NaN" => f64::NAN,
            _ => num(4, "rise_m")?,
        };
        let kind = EventKind::from_name(f[2])
            .ok_or_else(|| bad(n, format!("field kind: {:?} is not step or transit", f[2])))?;
        let mode = EventMode::from_name(f[3])
            .filter(|m| m.kind() == kind)
            .ok_or_else(|| {
                let allowed = match kind {
                    EventKind::Step => "up, down or level",
                    EventKind::Transit => "stairs, elevator or other",
                };
                bad(
                    n,
                    format!(
                        "field mode: {:?} is not {allowed} (kind {})",
                        f[3],
                        kind.name()
                    ),
                )
            })?;
        if t_end_s < t_start_s {
            return Err(bad(
                n,
                format!("t_end {t_end_s} is before t_start {t_start_s}"),
            ));
        }
        rows.push(EventRow {
            t_start_s,
            t_end_s,
            kind,
            mode,
            rise_m,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_bit_exact() {
        let events = [
            StepEvent::new(EventMode::Up, 1.0, 1.55, 0.17),
            StepEvent::new(EventMode::Level, 1.55, 2.1, 1.0 / 3.0 * 0.01),
            StepEvent::new(EventMode::Elevator, 10.0, 20.25, -7.123456789),
            StepEvent::new(EventMode::Other, 30.0, 33.0, 0.0),
        ];
        let mut w = EventWriter::new(Vec::new()).unwrap();
        for e in &events {
            w.write(e).unwrap();
        }
        assert_eq!(w.rows(), 4);
        let bytes = w.into_inner();
        let text = std::str::from_utf8(&bytes).unwrap();
        assert!(text.starts_with("t_start,t_end,kind,mode,rise_m\n1.0,1.55,step,up,0.17\n"));
        let rows = read_events_from(&bytes[..], Path::new("ev.csv")).unwrap();
        assert_eq!(rows.len(), 4);
        for (r, e) in rows.iter().zip(&events) {
            assert_eq!(r.t_start_s.to_bits(), e.t_start_s.to_bits());
            assert_eq!(r.t_end_s.to_bits(), e.t_end_s.to_bits());
            assert_eq!(r.rise_m.to_bits(), e.rise_m.to_bits());
            assert_eq!(Some(r.mode), e.mode());
            assert_eq!(Some(r.kind), e.kind());
        }
    }

    #[test]
    fn unknown_rise_round_trips_as_nan() {
        let mut w = EventWriter::new(Vec::new()).unwrap();
        w.write(&StepEvent::new(EventMode::Level, 1.0, 1.5, f64::NAN))
            .unwrap();
        let bytes = w.into_inner();
        assert!(std::str::from_utf8(&bytes)
            .unwrap()
            .ends_with(",step,level,NaN\n"));
        let rows = read_events_from(&bytes[..], Path::new("ev.csv")).unwrap();
        assert!(rows[0].rise_m.is_nan());
    }

    #[test]
    fn unknown_wire_values_are_refused() {
        let mut e = StepEvent::new(EventMode::Up, 0.0, 1.0, 0.2);
        e.mode = 99;
        let mut w = EventWriter::new(Vec::new()).unwrap();
        assert!(w.write(&e).is_err());
        assert_eq!(w.rows(), 0);
    }

    #[test]
    fn bad_rows_name_the_line_and_field() {
        let p = Path::new("ev.csv");
        let cases = [
            ("0,1,step,up\n", "expected 5 fields"),
            ("0,x,step,up,0.1\n", "field t_end"),
            ("0,1,hop,up,0.1\n", "field kind"),
            ("0,1,step,elevator,0.1\n", "field mode"),
            ("0,1,transit,sideways,0.1\n", "field mode"),
            ("0,1,step,up,inf\n", "rise_m is not finite"),
            ("2,1,step,up,0.1\n", "before t_start"),
        ];
        for (row, want) in cases {
            let text = format!("{EVENTS_HEADER}\n0,1,step,level,0.0\n{row}");
            let e = read_events_from(text.as_bytes(), p).unwrap_err();
            let msg = e.to_string();
            assert!(msg.starts_with("ev.csv:3: "), "{msg}");
            assert!(msg.contains(want), "{msg} should mention {want}");
        }
        let e = read_events_from(&b"t,height_m\n"[..], p).unwrap_err();
        assert!(matches!(e, EventReadError::Header { .. }), "{e}");
        let e = read_events_from(&b""[..], p).unwrap_err();
        assert!(matches!(e, EventReadError::Header { .. }), "{e}");
        let e = read_events(Path::new("/nonexistent/ev.csv")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/ev.csv"), "{e}");
    }

    #[test]
    fn mode_kind_names_agree() {
        for m in EventMode::ALL {
            assert_eq!(EventMode::from_name(m.name()), Some(m));
            assert_eq!(EventMode::from_wire(m.wire()), Some(m));
            assert_eq!(EventKind::from_name(m.kind().name()), Some(m.kind()));
        }
    }
}
