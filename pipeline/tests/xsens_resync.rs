//! Damage never panics the Xbus reader and never costs a valid frame that
//! follows it: streams cut at every byte offset, corrupted, interleaved
//! with random bytes, and fed in random chunks.

use std::ops::Range;

use altifuse_pipeline::xsens::frame::{FrameDecoder, Scanned, Scanner};
use altifuse_pipeline::xsens::mtdata2;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/xsens-xbus");

fn capture(n: u32) -> Vec<u8> {
    let p = format!("{DATA}/{n}/output.bin");
    std::fs::read(&p).unwrap_or_else(|e| panic!("test data {p} missing: {e}"))
}

/// Byte ranges of the frames of an undamaged capture.
fn frame_ranges(b: &[u8]) -> Vec<Range<usize>> {
    Scanner::new(b)
        .map(|e| match e {
            Scanned::Frame { offset, len, .. } => offset as usize..offset as usize + len,
            Scanned::Skipped { offset, len } => panic!("clean capture skipped {len} at {offset}"),
        })
        .collect()
}

/// Frames out of the streaming decoder fed in `chunks`-sized pieces, as
/// (bytes, offset); every MTData2 frame is decoded as well (must not panic).
fn stream(bytes: &[u8], chunks: &[usize]) -> Vec<(Vec<u8>, u64)> {
    let mut d = FrameDecoder::new();
    let mut out = Vec::new();
    let mut at = 0;
    let mut i = 0;
    let drain = |d: &mut FrameDecoder, out: &mut Vec<(Vec<u8>, u64)>| {
        while let Some(ev) = d.next_event() {
            if let Scanned::Frame { frame, offset, .. } = ev {
                if frame.mid == 0x36 {
                    let _ = mtdata2::decode(frame.data);
                }
                out.push((frame.data.to_vec(), offset));
            }
        }
    };
    while at < bytes.len() {
        let want = chunks
            .get(i % chunks.len().max(1))
            .copied()
            .unwrap_or(64)
            .max(1);
        i += 1;
        let end = (at + want).min(bytes.len());
        while at < end {
            at += d.push(&bytes[at..end]);
            drain(&mut d, &mut out);
        }
    }
    d.finish();
    drain(&mut d, &mut out);
    out
}

/// The DATA of the frame spanning `r` in `b`.
fn data_of(b: &[u8], r: &Range<usize>) -> Vec<u8> {
    let head = if b[r.start + 3] == 0xFF { 6 } else { 4 };
    b[r.start + head..r.end - 1].to_vec()
}

/// Asserts that every expected frame appears, in order, at its offset.
fn assert_contains_in_order(got: &[(Vec<u8>, u64)], want: &[(Vec<u8>, u64)], what: &str) {
    let mut it = got.iter();
    for w in want {
        assert!(
            it.any(|g| g == w),
            "{what}: frame at offset {} lost ({} expected, {} decoded)",
            w.1,
            want.len(),
            got.len()
        );
    }
}

#[test]
fn chunking_at_every_offset_gives_the_same_frames() {
    let b = capture(1);
    let whole: Vec<_> = frame_ranges(&b)
        .iter()
        .map(|r| (data_of(&b, r), r.start as u64))
        .collect();
    assert_eq!(whole.len(), 100);
    for cut in 0..=b.len() {
        let got = stream(&b, &[cut.max(1), b.len()]);
        assert_eq!(got, whole, "split at byte {cut}");
    }
    // Byte by byte, and in odd chunk sizes.
    assert_eq!(stream(&b, &[1]), whole);
    assert_eq!(stream(&b, &[7, 300, 1, 4096, 13]), whole);
}

#[test]
fn a_cut_at_every_byte_offset_loses_only_the_cut_frame() {
    // Bytes `cut..cut+gap` vanish (a dropped USB packet, a replugged cable):
    // every frame wholly before or wholly after the gap must survive, and
    // no frame may be invented.
    let mut b = capture(1);
    b.extend_from_slice(&capture(5));
    let ranges = frame_ranges(&b);
    let originals: std::collections::HashSet<Vec<u8>> =
        ranges.iter().map(|r| data_of(&b, r)).collect();
    let mut spliced = 0;
    let mut cuts = 0;
    for cut in 0..b.len() {
        let gap = 1 + (cut * 7919) % 400;
        let end = (cut + gap).min(b.len());
        let mut damaged = b[..cut].to_vec();
        damaged.extend_from_slice(&b[end..]);
        let want: Vec<_> = ranges
            .iter()
            .filter(|r| r.end <= cut || r.start >= end)
            .map(|r| {
                let off = if r.start >= end {
                    r.start - (end - cut)
                } else {
                    r.start
                };
                (data_of(&b, r), off as u64)
            })
            .collect();
        let got: Vec<_> = Scanner::new(&damaged)
            .filter_map(|e| match e {
                Scanned::Frame { frame, offset, .. } => Some((frame.data.to_vec(), offset)),
                _ => None,
            })
            .collect();
        assert_contains_in_order(&got, &want, &format!("cut {cut}+{gap}"));
        // A decoded frame must be one the device sent, or else straddle the
        // join: an 8-bit checksum passes one splice in 256 of two frames of
        // the same layout (the head of one, the tail of another, all
        // genuine bytes), and nothing at the framing level can tell such a
        // splice from a frame. Such splices are counted; a false frame away
        // from the damage fails the test. (When a cut leaves exactly a
        // preamble and the rest of a later frame, the joined bytes ARE that
        // frame and count as genuine.)
        for g in &got {
            if !originals.contains(&g.0) {
                let len = g.0.len() + if g.0.len() < 255 { 5 } else { 7 };
                let (o, e) = (g.1 as usize, g.1 as usize + len);
                assert!(
                    o < cut && cut < e,
                    "cut {cut}+{gap}: false frame at {o}..{e}, away from the cut"
                );
                spliced += 1;
            }
        }
        cuts += 1;
    }
    eprintln!("{cuts} cuts: {spliced} spliced frames accepted (checksum collisions at the cut)");
    // One in 256 of the layout-aligned splices; far fewer than one per 100 cuts.
    assert!(
        spliced * 100 < cuts,
        "{spliced} spliced frames in {cuts} cuts"
    );
}

fn seeded(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5EED_0A17),
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(seeded(256))]

    /// Corrupted bytes and inserted noise anywhere; random chunking.
    #[test]
    fn corruption_and_noise_lose_no_undamaged_frame(
        which in 1u32..=5,
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..40),
        inserts in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::collection::vec(any::<u8>(), 1..300)),
            0..6
        ),
        chunks in prop::collection::vec(1usize..700, 1..8),
    ) {
        let clean = capture(which);
        let ranges = frame_ranges(&clean);
        // Damage: flipped bytes (by original index) and insertions (before an index).
        let mut damaged_at = vec![false; clean.len()];
        let mut b = clean.clone();
        for (i, v) in &flips {
            let i = i.index(clean.len());
            if b[i] != *v {
                b[i] = *v;
                damaged_at[i] = true;
            }
        }
        let mut ins: Vec<(usize, Vec<u8>)> =
            inserts.iter().map(|(i, v)| (i.index(clean.len()), v.clone())).collect();
        ins.sort_by_key(|x| x.0);
        let mut out = Vec::with_capacity(b.len());
        let mut shift = vec![0usize; clean.len() + 1];
        let mut k = 0;
        let mut added = 0;
        for i in 0..clean.len() {
            while k < ins.len() && ins[k].0 == i {
                out.extend_from_slice(&ins[k].1);
                added += ins[k].1.len();
                k += 1;
            }
            shift[i] = added;
            out.push(b[i]);
        }
        // A frame is intact when none of its bytes changed and nothing was inserted inside it.
        let want: Vec<_> = ranges
            .iter()
            .filter(|r| {
                !damaged_at[r.start..r.end].iter().any(|d| *d) && shift[r.start] == shift[r.end - 1]
            })
            .map(|r| (data_of(&clean, r), (r.start + shift[r.start]) as u64))
            .collect();
        let got = stream(&out, &chunks);
        assert_contains_in_order(&got, &want, "damaged stream");
        // The slice scanner agrees with the streaming decoder.
        let sliced: Vec<_> = Scanner::new(&out)
            .filter_map(|e| match e {
                Scanned::Frame { frame, offset, .. } => Some((frame.data.to_vec(), offset)),
                _ => None,
            })
            .collect();
        prop_assert_eq!(sliced, got);
    }

    /// Pure noise, and noise in front of a capture: no panic, and the
    /// capture's frames all come out.
    #[test]
    fn random_bytes_never_panic(
        noise in prop::collection::vec(any::<u8>(), 0..4000),
        chunks in prop::collection::vec(1usize..500, 1..5),
    ) {
        let _ = stream(&noise, &chunks);
        for ev in Scanner::new(&noise) {
            if let Scanned::Frame { frame, .. } = ev {
                let _ = mtdata2::decode(frame.data);
            }
        }
        let clean = capture(2);
        let mut b = noise.clone();
        b.extend_from_slice(&clean);
        let want: Vec<_> = frame_ranges(&clean)
            .iter()
            .map(|r| (data_of(&clean, r), (r.start + noise.len()) as u64))
            .collect();
        assert_contains_in_order(&stream(&b, &chunks), &want, "noise + capture");
    }

    /// Random payloads as MTData2: the decoder never panics.
    #[test]
    fn mtdata2_decoder_never_panics(data in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = mtdata2::decode(&data);
    }
}

#[test]
fn a_live_stream_delivers_each_frame_without_waiting_for_the_next() {
    // A device read usually ends where a frame ends. A frame must then come
    // out at once, unless it holds an inner preamble (FA FF / FA 01) — then
    // it may wait for the two bytes that follow it, and no longer.
    // (Reads are split after the next frame's first two bytes here.)
    let (mut immediate, mut waited, mut total) = (0, 0, 0);
    for n in 1..=5 {
        let b = capture(n);
        let ranges = frame_ranges(&b);
        let mut d = FrameDecoder::new();
        let mut pending: Option<usize> = None;
        for (i, r) in ranges.iter().enumerate() {
            // First the two bytes that start this frame, then the rest.
            let split = (r.start + 2).min(r.end);
            assert_eq!(d.push(&b[r.start..split]), split - r.start);
            if let Some(prev) = pending.take() {
                match d.next_event() {
                    Some(Scanned::Frame { offset, .. }) => {
                        assert_eq!(offset as usize, ranges[prev].start)
                    }
                    other => panic!("capture {n} frame {prev} still held: {other:?}"),
                }
            }
            assert_eq!(d.push(&b[split..r.end]), r.end - split);
            total += 1;
            // (A checksum byte of 0xFA counts: what follows it is not known yet.)
            let inner = (r.start + 1..r.end)
                .any(|q| b[q] == 0xFA && (q + 1 == r.end || b[q + 1] == 0xFF || b[q + 1] == 0x01));
            match d.next_event() {
                Some(Scanned::Frame { offset, .. }) => {
                    assert_eq!(offset as usize, r.start);
                    immediate += 1;
                }
                None => {
                    assert!(
                        inner,
                        "capture {n} frame {i} held without an inner preamble"
                    );
                    waited += 1;
                    pending = Some(i);
                }
                Some(other) => panic!("capture {n} frame {i}: {other:?}"),
            }
        }
    }
    eprintln!("{total} frames: {immediate} delivered at once, {waited} after the next 2 bytes");
    assert_eq!(immediate + waited, total);
}
