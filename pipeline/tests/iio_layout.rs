//! Properties of the IIO scan-type parser and decoder.

use altifuse_pipeline::iio::{ScanLayout, ScanType};
use proptest::prelude::*;

/// Encodes `v` the way a driver stores it for type `t`, with `junk` in
/// every stored bit outside the field (drivers leave such bits undefined).
fn encode(t: &ScanType, v: i64, junk: u64) -> Vec<u8> {
    let mask = if t.bits == 64 {
        u64::MAX
    } else {
        (1u64 << t.bits) - 1
    };
    let storage = if t.storage_bits == 64 {
        u64::MAX
    } else {
        (1u64 << t.storage_bits) - 1
    };
    let word = ((((v as u64) & mask) << t.shift) | (junk & !(mask << t.shift))) & storage;
    let n = t.storage_bytes();
    let mut b: Vec<u8> = word.to_le_bytes()[..n].to_vec();
    if t.big_endian {
        b.reverse();
    }
    b
}

fn any_type() -> impl Strategy<Value = ScanType> {
    (
        any::<bool>(),
        any::<bool>(),
        prop_oneof![Just(8u8), Just(16), Just(32), Just(64)],
        1u8..4,
    )
        .prop_flat_map(|(be, s, storage, repeat)| {
            (1u8..=storage).prop_flat_map(move |bits| {
                (0u8..=(storage - bits)).prop_map(move |shift| ScanType {
                    big_endian: be,
                    signed: s,
                    bits,
                    storage_bits: storage,
                    shift,
                    repeat,
                })
            })
        })
}

proptest! {
    #[test]
    fn display_parses_back(t in any_type()) {
        prop_assert_eq!(ScanType::parse(&t.to_string()).unwrap(), t);
    }

    #[test]
    fn decode_inverts_encode(t in any_type(), x in any::<i64>(), junk in any::<u64>()) {
        // a value representable in BITS with the type's signedness
        let bits = u32::from(t.bits);
        let v = if t.signed {
            if bits == 64 { x } else { (x << (64 - bits)) >> (64 - bits) }
        } else if bits == 64 {
            x
        } else {
            ((x as u64) & ((1u64 << bits) - 1)) as i64
        };
        let bytes = encode(&t, v, junk);
        prop_assert_eq!(t.decode(&bytes, 0), Some(v));
        prop_assert_eq!(t.decode(&bytes[..bytes.len() - 1], 0), None);
    }

    #[test]
    fn junk_never_panics(text in ".{0,24}", bytes in proptest::collection::vec(any::<u8>(), 0..40), k in 0usize..5) {
        if let Ok(t) = ScanType::parse(&text) {
            let _ = t.decode(&bytes, k);
        }
    }

    #[test]
    fn layout_elements_are_aligned_and_inside(types in proptest::collection::vec(any_type(), 1..8), bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let enabled: Vec<(String, u32, ScanType)> = types.iter().enumerate().map(|(i, t)| (format!("c{i}"), (7 - i) as u32, *t)).collect();
        let l = ScanLayout::new(enabled);
        let largest = types.iter().map(|t| t.len()).max().unwrap();
        prop_assert_eq!(l.scan_bytes % largest, 0);
        let mut end = 0;
        for e in &l.elements {
            prop_assert_eq!(e.offset % e.ty.len(), 0);
            prop_assert!(e.offset >= end);
            end = e.offset + e.ty.len();
            let _ = l.raw(e, &bytes, 0);
        }
        prop_assert!(end <= l.scan_bytes);
        prop_assert!(l.elements.windows(2).all(|w| w[0].index < w[1].index));
    }
}
