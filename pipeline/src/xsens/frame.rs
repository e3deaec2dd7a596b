//! Xbus framing (SENSORS.md 1.1–1.3): `FA BID MID LEN [EXT LEN] DATA CS`.
//!
//! The scanner hunts for the preamble, validates the length and the
//! checksum, and on any failure advances ONE byte, so a damaged or
//! truncated frame never hides the valid frame that follows it (1.7).
//! [`Scanner`] works on a slice; [`FrameDecoder`] takes a byte stream in
//! arbitrary chunks through a fixed buffer and allocates nothing.

/// Preamble of every frame.
pub const PREAMBLE: u8 = 0xFA;
/// Bus id of the master device (messages the MT generates itself).
pub const BID_MASTER: u8 = 0xFF;
/// Bus id a stand-alone MT also answers to.
pub const BID_FIRST: u8 = 0x01;
/// Largest DATA length of an extended frame.
pub const MAX_DATA_LEN: usize = 2048;
/// Largest frame: PRE BID MID 0xFF EXTH EXTL DATA CS.
pub const MAX_FRAME_LEN: usize = 6 + MAX_DATA_LEN + 1;

/// Message identifiers (SENSORS.md 1.4).
pub mod mid {
    pub const REQ_DID: u8 = 0x00;
    pub const DEVICE_ID: u8 = 0x01;
    pub const SET_PERIOD: u8 = 0x04;
    pub const REQ_CONFIGURATION: u8 = 0x0C;
    pub const CONFIGURATION: u8 = 0x0D;
    pub const GO_TO_MEASUREMENT: u8 = 0x10;
    pub const GO_TO_MEASUREMENT_ACK: u8 = 0x11;
    pub const REQ_FW_REV: u8 = 0x12;
    pub const FW_REV: u8 = 0x13;
    pub const SET_BAUDRATE: u8 = 0x18;
    pub const SET_BAUDRATE_ACK: u8 = 0x19;
    pub const REQ_PRODUCT_CODE: u8 = 0x1C;
    pub const PRODUCT_CODE: u8 = 0x1D;
    pub const GO_TO_CONFIG: u8 = 0x30;
    pub const GO_TO_CONFIG_ACK: u8 = 0x31;
    pub const MTDATA: u8 = 0x32;
    pub const REQ_DATA: u8 = 0x34;
    pub const MTDATA2: u8 = 0x36;
    pub const WAKE_UP: u8 = 0x3E;
    pub const WAKE_UP_ACK: u8 = 0x3F;
    pub const RESET: u8 = 0x40;
    pub const RESET_ACK: u8 = 0x41;
    pub const ERROR: u8 = 0x42;
    pub const SET_FILTER_PROFILE: u8 = 0x64;
    pub const SET_FILTER_PROFILE_ACK: u8 = 0x65;
    pub const SET_OUTPUT_CONFIGURATION: u8 = 0xC0;
    pub const SET_OUTPUT_CONFIGURATION_ACK: u8 = 0xC1;
    pub const SET_OUTPUT_MODE: u8 = 0xD0;
    pub const SET_OUTPUT_SETTINGS: u8 = 0xD2;
}

/// One checked frame, borrowing its DATA.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    pub bid: u8,
    pub mid: u8,
    pub data: &'a [u8],
}

/// What the scanner found at a byte offset of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scanned<'a> {
    /// A frame starting at `offset`, `len` bytes long including preamble and checksum.
    Frame {
        offset: u64,
        len: usize,
        frame: Frame<'a>,
    },
    /// `len` bytes starting at `offset` that belong to no valid frame.
    Skipped { offset: u64, len: u64 },
}

/// Result of probing for a frame at the start of a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Probe {
    /// A valid frame of this many bytes.
    Frame(usize),
    /// Could be a frame; more bytes are needed to tell.
    NeedMore,
    /// Not a frame here: advance one byte.
    Bad,
}

/// Checks for a frame at `buf[0]`.
fn probe(buf: &[u8]) -> Probe {
    let Some(&pre) = buf.first() else {
        return Probe::NeedMore;
    };
    if pre != PREAMBLE {
        return Probe::Bad;
    }
    let Some(&bid) = buf.get(1) else {
        return Probe::NeedMore;
    };
    if bid != BID_MASTER && bid != BID_FIRST {
        return Probe::Bad;
    }
    if buf.len() < 4 {
        return Probe::NeedMore;
    }
    let (head, data_len) = if buf[3] == 0xFF {
        if buf.len() < 6 {
            return Probe::NeedMore;
        }
        let n = u16::from_be_bytes([buf[4], buf[5]]) as usize;
        // A length the protocol cannot produce is a resync signal (1.1).
        if n > MAX_DATA_LEN {
            return Probe::Bad;
        }
        (6, n)
    } else {
        (4, buf[3] as usize)
    };
    let total = head + data_len + 1;
    if buf.len() < total {
        return Probe::NeedMore;
    }
    let sum = buf[1..total].iter().fold(0u8, |s, &b| s.wrapping_add(b));
    if sum != 0 {
        return Probe::Bad;
    }
    if !plausible(buf[2], &buf[head..head + data_len]) {
        return Probe::Bad;
    }
    Probe::Frame(total)
}

/// A cheap structural check on top of the 8-bit checksum, which alone
/// passes one random header in 256: an MTData2 payload must decode (its
/// packets tile it, known outputs have their sizes, reserved ID bits are
/// clear), and fixed-size replies must have their size.
/// This keeps a false frame found inside damage from swallowing the start
/// of the valid frame after it.
fn plausible(mid: u8, data: &[u8]) -> bool {
    match mid {
        // Packets must tile the payload with the sizes their IDs imply.
        mid::MTDATA2 => super::mtdata2::decode(data).is_ok(),
        mid::GO_TO_CONFIG_ACK
        | mid::GO_TO_MEASUREMENT_ACK
        | mid::WAKE_UP
        | mid::WAKE_UP_ACK
        | mid::RESET_ACK
        | mid::GO_TO_CONFIG
        | mid::GO_TO_MEASUREMENT
        | mid::RESET => data.is_empty(),
        mid::ERROR => (1..=6).contains(&data.len()),
        mid::SET_OUTPUT_CONFIGURATION_ACK | mid::SET_OUTPUT_CONFIGURATION => {
            data.len().is_multiple_of(4) && data.len() <= 4 * 32
        }
        _ => true,
    }
}

/// [`probe`] with an overlap rule. The 8-bit checksum passes one false
/// header in 256, and the likeliest false header is the preamble left by a
/// cut frame, whose claimed length then swallows the start of the next
/// valid frame. So when a candidate contains the start of another frame
/// (valid, or not yet decidable), the two are told apart by what follows
/// the candidate: a real frame is followed by the next preamble (or the end
/// of the stream), a false one ends in the middle of the frame it
/// swallowed. A live stream waits only when a candidate with such an inner
/// preamble is the last thing received, until the next two bytes arrive.
fn probe_checked(buf: &[u8], eof: bool) -> Probe {
    let p = probe(buf);
    let Probe::Frame(len) = p else {
        return p;
    };
    let (mut valid_inner, mut pending_inner) = (false, false);
    for q in 1..len {
        if buf[q] != PREAMBLE {
            continue;
        }
        match probe(&buf[q..]) {
            Probe::Frame(_) => {
                valid_inner = true;
                break;
            }
            // At the end of the stream an undecided inner frame is no frame.
            Probe::NeedMore if !eof => pending_inner = true,
            _ => {}
        }
    }
    if !valid_inner && !pending_inner {
        return p;
    }
    match buf.get(len..len + 2) {
        Some([PREAMBLE, BID_MASTER | BID_FIRST]) => p,
        // Not followed by a frame: a false candidate if the inner frame is
        // real; wait for the inner one to be decided.
        Some(_) if valid_inner => Probe::Bad,
        Some(_) => Probe::NeedMore,
        None if !eof => Probe::NeedMore,
        // At the end of the stream: a real frame's preamble may be all that is left.
        None => match buf.get(len) {
            None | Some(&PREAMBLE) => p,
            Some(_) => Probe::Bad,
        },
    }
}

fn frame_at(buf: &[u8], len: usize) -> Frame<'_> {
    let head = if buf[3] == 0xFF { 6 } else { 4 };
    Frame {
        bid: buf[1],
        mid: buf[2],
        data: &buf[head..len - 1],
    }
}

/// Scans a complete byte slice (e.g. a capture file). Bytes after the last
/// frame that cannot complete one are reported as skipped.
pub struct Scanner<'a> {
    buf: &'a [u8],
    pos: usize,
    skip_start: Option<usize>,
}

impl<'a> Scanner<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Self {
            buf,
            pos: 0,
            skip_start: None,
        }
    }
}

impl<'a> Iterator for Scanner<'a> {
    type Item = Scanned<'a>;

    fn next(&mut self) -> Option<Scanned<'a>> {
        loop {
            if self.pos >= self.buf.len() {
                let s = self.skip_start.take()?;
                return Some(Scanned::Skipped {
                    offset: s as u64,
                    len: (self.buf.len() - s) as u64,
                });
            }
            let rest = &self.buf[self.pos..];
            match probe_checked(rest, true) {
                Probe::Frame(len) => {
                    if let Some(s) = self.skip_start.take() {
                        return Some(Scanned::Skipped {
                            offset: s as u64,
                            len: (self.pos - s) as u64,
                        });
                    }
                    let offset = self.pos as u64;
                    self.pos += len;
                    return Some(Scanned::Frame {
                        offset,
                        len,
                        frame: frame_at(rest, len),
                    });
                }
                // At the end of a slice nothing more will come: a partial
                // frame is damage like any other.
                Probe::NeedMore | Probe::Bad => {
                    self.skip_start.get_or_insert(self.pos);
                    self.pos += 1;
                }
            }
        }
    }
}

/// Capacity of the streaming buffer: room for a whole maximal frame plus a
/// read's worth of the next ones.
pub const STREAM_BUFFER: usize = 2 * MAX_FRAME_LEN;

/// Streaming frame decoder: [`push`](Self::push) bytes in any chunking,
/// then call [`next`](Self::next) until it returns `None`. Fixed buffer, no
/// allocation per frame.
pub struct FrameDecoder {
    buf: Box<[u8; STREAM_BUFFER]>,
    start: usize,
    end: usize,
    /// Stream offset of `buf[start]`.
    offset: u64,
    skip_start: Option<u64>,
    skip_len: u64,
    eof: bool,
    frames: u64,
    skipped: u64,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    pub fn new() -> Self {
        Self {
            buf: Box::new([0; STREAM_BUFFER]),
            start: 0,
            end: 0,
            offset: 0,
            skip_start: None,
            skip_len: 0,
            eof: false,
            frames: 0,
            skipped: 0,
        }
    }

    /// Copies as much of `input` as fits and returns how many bytes were
    /// taken; call [`next`](Self::next) until `None`, then push the rest.
    pub fn push(&mut self, input: &[u8]) -> usize {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        let n = input.len().min(STREAM_BUFFER - self.end);
        self.buf[self.end..self.end + n].copy_from_slice(&input[..n]);
        self.end += n;
        n
    }

    /// Marks the end of the stream: an incomplete frame at the end becomes
    /// skipped bytes, so the frames behind a false preamble still come out.
    pub fn finish(&mut self) {
        self.eof = true;
    }

    /// Frames returned so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes skipped so far (damage, partial frames, noise).
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// Bytes [`push`](Self::push) will take now.
    pub fn free(&self) -> usize {
        STREAM_BUFFER - (self.end - self.start)
    }

    /// Bytes buffered and not yet decided.
    pub fn pending(&self) -> usize {
        self.end - self.start
    }

    /// The next frame or skipped run, or `None` when more input is needed.
    pub fn next_event(&mut self) -> Option<Scanned<'_>> {
        loop {
            let rest = &self.buf[self.start..self.end];
            let probe = if rest.is_empty() {
                Probe::NeedMore
            } else {
                probe_checked(rest, self.eof)
            };
            match probe {
                Probe::Frame(len) => {
                    if let Some(s) = self.skip_start.take() {
                        let len = std::mem::take(&mut self.skip_len);
                        return Some(Scanned::Skipped { offset: s, len });
                    }
                    let offset = self.offset;
                    let at = self.start;
                    self.start += len;
                    self.offset += len as u64;
                    self.frames += 1;
                    let frame = frame_at(&self.buf[at..at + len], len);
                    return Some(Scanned::Frame { offset, len, frame });
                }
                Probe::NeedMore if !self.eof || rest.is_empty() => {
                    if self.eof {
                        if let Some(s) = self.skip_start.take() {
                            let len = std::mem::take(&mut self.skip_len);
                            return Some(Scanned::Skipped { offset: s, len });
                        }
                    }
                    return None;
                }
                _ => {
                    self.skip_start.get_or_insert(self.offset);
                    self.skip_len += 1;
                    self.skipped += 1;
                    self.start += 1;
                    self.offset += 1;
                }
            }
        }
    }
}

/// 8-bit two's-complement checksum over BID..last DATA byte (1.2).
pub fn checksum(bytes_after_preamble: &[u8]) -> u8 {
    bytes_after_preamble
        .iter()
        .fold(0u8, |s, &b| s.wrapping_add(b))
        .wrapping_neg()
}

/// Writes a frame for `mid` with `data` into `out`, returning its length,
/// or `None` when `out` is too small or `data` exceeds [`MAX_DATA_LEN`].
pub fn write_frame(bid: u8, mid: u8, data: &[u8], out: &mut [u8]) -> Option<usize> {
    if data.len() > MAX_DATA_LEN {
        return None;
    }
    let head = if data.len() < 0xFF { 4 } else { 6 };
    let total = head + data.len() + 1;
    let out = out.get_mut(..total)?;
    out[0] = PREAMBLE;
    out[1] = bid;
    out[2] = mid;
    if head == 4 {
        out[3] = data.len() as u8;
    } else {
        out[3] = 0xFF;
        out[4..6].copy_from_slice(&(data.len() as u16).to_be_bytes());
    }
    out[head..head + data.len()].copy_from_slice(data);
    out[total - 1] = checksum(&out[1..total - 1]);
    Some(total)
}

/// A frame as a new vector (configuration messages; not the sample path).
/// `data` longer than [`MAX_DATA_LEN`] cannot be framed: the result is
/// empty, never a partial frame.
pub fn frame(mid: u8, data: &[u8]) -> Vec<u8> {
    let mut out = vec![0; MAX_FRAME_LEN];
    let n = write_frame(BID_MASTER, mid, data, &mut out).unwrap_or(0);
    out.truncate(n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_the_documented_frames() {
        assert_eq!(
            frame(mid::GO_TO_CONFIG, &[]),
            [0xFA, 0xFF, 0x30, 0x00, 0xD1]
        );
        assert_eq!(
            frame(mid::GO_TO_MEASUREMENT, &[]),
            [0xFA, 0xFF, 0x10, 0x00, 0xF1]
        );
        assert_eq!(frame(mid::RESET, &[]), [0xFA, 0xFF, 0x40, 0x00, 0xC1]);
        assert_eq!(
            frame(mid::SET_BAUDRATE, &[0x80]),
            [0xFA, 0xFF, 0x18, 0x01, 0x80, 0x68]
        );
        assert_eq!(
            frame(mid::SET_FILTER_PROFILE, &[0x00, 0x02]),
            [0xFA, 0xFF, 0x64, 0x02, 0x00, 0x02, 0x99]
        );
    }

    #[test]
    fn extended_frame_round_trips() {
        let data: Vec<u8> = (0..337u32).map(|i| (i * 7) as u8).collect();
        let f = frame(0x77, &data);
        assert_eq!(&f[..6], &[0xFA, 0xFF, 0x77, 0xFF, 0x01, 0x51]);
        assert_eq!(f.len(), 344);
        let got: Vec<_> = Scanner::new(&f).collect();
        assert_eq!(got.len(), 1);
        match got[0] {
            Scanned::Frame { frame, len, .. } => {
                assert_eq!(len, 344);
                assert_eq!(frame.data, &data[..]);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn ext_len_over_2048_is_a_resync_signal() {
        let good = [0xFA, 0xFF, 0x31, 0x00, 0xD0];
        let mut s = vec![0xFA, 0xFF, 0x36, 0xFF, 0x08, 0x01];
        s.extend_from_slice(&good);
        let got: Vec<_> = Scanner::new(&s).collect();
        assert_eq!(
            got,
            [
                Scanned::Skipped { offset: 0, len: 6 },
                Scanned::Frame {
                    offset: 6,
                    len: 5,
                    frame: Frame {
                        bid: 0xFF,
                        mid: 0x31,
                        data: &[]
                    }
                }
            ]
        );
    }

    #[test]
    fn bad_checksum_advances_one_byte() {
        // A frame whose checksum is wrong, overlapping a valid frame that
        // starts one byte into it.
        let s = [0xFA, 0xFA, 0xFF, 0x31, 0x00, 0xD0];
        let got: Vec<_> = Scanner::new(&s).collect();
        assert_eq!(got[0], Scanned::Skipped { offset: 0, len: 1 });
        assert!(matches!(got[1], Scanned::Frame { offset: 1, .. }));
    }

    #[test]
    fn replies_with_bid_01_are_accepted() {
        let mut out = [0u8; 8];
        let n = write_frame(BID_FIRST, mid::GO_TO_CONFIG_ACK, &[], &mut out).unwrap();
        let got: Vec<_> = Scanner::new(&out[..n]).collect();
        assert!(matches!(
            got[0],
            Scanned::Frame {
                frame: Frame {
                    bid: 0x01,
                    mid: 0x31,
                    ..
                },
                ..
            }
        ));
    }

    #[test]
    fn stream_decoder_waits_for_a_partial_frame_then_gives_up_at_eof() {
        let mut d = FrameDecoder::new();
        // A false preamble announcing 200 bytes, then a whole valid frame.
        let s = [0xFA, 0xFF, 0x55, 200, 0xFA, 0xFF, 0x31, 0x00, 0xD0];
        d.push(&s);
        assert!(
            d.next_event().is_none(),
            "must wait: the 200 bytes may still come"
        );
        d.finish();
        assert_eq!(d.next_event(), Some(Scanned::Skipped { offset: 0, len: 4 }));
        assert!(matches!(
            d.next_event(),
            Some(Scanned::Frame { offset: 4, .. })
        ));
        assert_eq!(d.next_event(), None);
    }
}
