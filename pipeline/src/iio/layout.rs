//! The buffered-capture scan layout of Linux IIO (SENSORS.md §3.3): the
//! `scan_elements/*_type` strings, the placement of the enabled elements in a
//! scan, and decoding one element of one scan. Pure: no file access.

use std::fmt;

/// One `in_<chan>_type` string: `{be,le}:{s,u}BITS/STORAGEBITS[XREPEAT]>>SHIFT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanType {
    pub big_endian: bool,
    pub signed: bool,
    /// Significant bits (`BITS`).
    pub bits: u8,
    /// Bits the value occupies in the scan (`STORAGEBITS`: 8, 16, 32 or 64).
    pub storage_bits: u8,
    /// Right shift applied to the stored word before masking.
    pub shift: u8,
    /// Number of repeated values (1 unless `X<n>` is given).
    pub repeat: u8,
}

/// A `_type` string that does not follow the ABI.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("scan element type {text:?}: {why}")]
pub struct TypeError {
    pub text: String,
    pub why: &'static str,
}

impl ScanType {
    pub fn parse(text: &str) -> Result<Self, TypeError> {
        let t = text.trim();
        let err = |why| TypeError {
            text: t.chars().take(40).collect(),
            why,
        };
        let (endian, rest) = t
            .split_once(':')
            .ok_or_else(|| err("no `:` after the endianness"))?;
        let big_endian = match endian {
            "be" => true,
            "le" => false,
            _ => return Err(err("endianness must be `be` or `le`")),
        };
        let mut chars = rest.chars();
        let signed = match chars.next() {
            Some('s') => true,
            Some('u') => false,
            _ => return Err(err("sign must be `s` or `u`")),
        };
        let rest = chars.as_str();
        let (sizes, shift) = rest.split_once(">>").ok_or_else(|| err("no `>>SHIFT`"))?;
        let (bits, storage) = sizes
            .split_once('/')
            .ok_or_else(|| err("no `/STORAGEBITS`"))?;
        let (storage, repeat) = match storage.split_once('X') {
            Some((s, r)) => (s, r),
            None => (storage, "1"),
        };
        let num = |s: &str, why| s.parse::<u8>().map_err(|_| err(why));
        let ty = ScanType {
            big_endian,
            signed,
            bits: num(bits, "BITS is not a number")?,
            storage_bits: num(storage, "STORAGEBITS is not a number")?,
            shift: num(shift, "SHIFT is not a number")?,
            repeat: num(repeat, "REPEAT is not a number")?,
        };
        if ![8, 16, 32, 64].contains(&ty.storage_bits) {
            return Err(err("STORAGEBITS must be 8, 16, 32 or 64"));
        }
        if ty.bits == 0 || u32::from(ty.bits) + u32::from(ty.shift) > u32::from(ty.storage_bits) {
            return Err(err("BITS + SHIFT must fit in STORAGEBITS"));
        }
        if ty.repeat == 0 {
            return Err(err("REPEAT must be at least 1"));
        }
        Ok(ty)
    }

    /// Bytes of one stored value.
    pub fn storage_bytes(&self) -> usize {
        usize::from(self.storage_bits / 8)
    }

    /// Bytes the element takes in a scan (all repeats); also its alignment.
    pub fn len(&self) -> usize {
        self.storage_bytes() * usize::from(self.repeat)
    }

    /// Never true (an element has at least one byte); for clippy's len rule.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Decodes value `k` (of `repeat`) from the element's bytes: take
    /// STORAGEBITS/8 bytes in the given endianness, shift right, mask to
    /// BITS, sign-extend if signed. `None` when `bytes` is too short.
    pub fn decode(&self, bytes: &[u8], k: usize) -> Option<i64> {
        let n = self.storage_bytes();
        let b = bytes.get(k * n..(k + 1) * n)?;
        let mut word: u64 = 0;
        if self.big_endian {
            for &x in b {
                word = (word << 8) | u64::from(x);
            }
        } else {
            for &x in b.iter().rev() {
                word = (word << 8) | u64::from(x);
            }
        }
        word >>= self.shift;
        let bits = u32::from(self.bits);
        if bits < 64 {
            word &= (1u64 << bits) - 1;
        }
        Some(if self.signed && bits < 64 {
            let s = 64 - bits;
            ((word << s) as i64) >> s
        } else {
            word as i64
        })
    }
}

impl fmt::Display for ScanType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}{}/{}",
            if self.big_endian { "be" } else { "le" },
            if self.signed { 's' } else { 'u' },
            self.bits,
            self.storage_bits
        )?;
        if self.repeat > 1 {
            write!(f, "X{}", self.repeat)?;
        }
        write!(f, ">>{}", self.shift)
    }
}

/// One enabled element of a scan, placed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Element {
    /// Channel name as in sysfs, e.g. `accel_x`, `anglvel_z`, `timestamp`.
    pub name: String,
    pub index: u32,
    pub ty: ScanType,
    /// Byte offset in the scan.
    pub offset: usize,
}

/// The placement of the enabled elements in one scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanLayout {
    /// In scan order (ascending index).
    pub elements: Vec<Element>,
    /// Bytes per scan, padding included.
    pub scan_bytes: usize,
}

impl ScanLayout {
    /// Places `(name, index, type)` of the enabled elements: ascending
    /// index, each at a multiple of its own size, the scan padded to a
    /// multiple of its largest element (as the kernel's
    /// `iio_compute_scan_bytes`).
    pub fn new(mut enabled: Vec<(String, u32, ScanType)>) -> Self {
        enabled.sort_by_key(|e| e.1);
        let mut offset = 0usize;
        let mut largest = 1usize;
        let mut elements = Vec::with_capacity(enabled.len());
        for (name, index, ty) in enabled {
            let len = ty.len();
            offset = offset.div_ceil(len) * len;
            elements.push(Element {
                name,
                index,
                ty,
                offset,
            });
            offset += len;
            largest = largest.max(len);
        }
        let scan_bytes = if elements.is_empty() {
            0
        } else {
            offset.div_ceil(largest) * largest
        };
        ScanLayout {
            elements,
            scan_bytes,
        }
    }

    pub fn find(&self, name: &str) -> Option<&Element> {
        self.elements.iter().find(|e| e.name == name)
    }

    /// Raw value `k` of element `e` in `scan` (one scan's bytes).
    pub fn raw(&self, e: &Element, scan: &[u8], k: usize) -> Option<i64> {
        e.ty.decode(scan.get(e.offset..e.offset + e.ty.len())?, k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn el(name: &str, index: u32, ty: &str) -> (String, u32, ScanType) {
        (name.into(), index, ScanType::parse(ty).unwrap())
    }

    #[test]
    fn parses_the_abi_forms() {
        let t = ScanType::parse("le:s16/16>>0").unwrap();
        assert_eq!(
            t,
            ScanType {
                big_endian: false,
                signed: true,
                bits: 16,
                storage_bits: 16,
                shift: 0,
                repeat: 1
            }
        );
        let t = ScanType::parse("be:u32/32>>0\n").unwrap();
        assert!(t.big_endian && !t.signed && t.storage_bits == 32);
        let t = ScanType::parse("le:s12/16>>4").unwrap();
        assert_eq!((t.bits, t.shift), (12, 4));
        let t = ScanType::parse("le:s16/16X3>>0").unwrap();
        assert_eq!((t.repeat, t.len()), (3, 6));
        assert_eq!(t.to_string(), "le:s16/16X3>>0");
        assert_eq!(ScanType::parse("le:s64/64>>0").unwrap().len(), 8);
        for bad in [
            "",
            "xx:s16/16>>0",
            "le:q16/16>>0",
            "le:s16/16",
            "le:s16>>0",
            "le:s16/12>>0",
            "le:s16/16>>4",
            "le:s0/16>>0",
            "le:sa/16>>0",
            "le:s16/16X0>>0",
            "le:s300/16>>0",
        ] {
            assert!(ScanType::parse(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn decodes_sign_shift_mask_and_endianness() {
        let t = ScanType::parse("le:s16/16>>0").unwrap();
        assert_eq!(t.decode(&[0xff, 0xff], 0), Some(-1));
        assert_eq!(t.decode(&[0x00, 0x80], 0), Some(-32768));
        assert_eq!(t.decode(&[0x34, 0x12], 0), Some(0x1234));
        let t = ScanType::parse("be:s16/16>>0").unwrap();
        assert_eq!(t.decode(&[0x12, 0x34], 0), Some(0x1234));
        // 12 significant bits stored high in 16: 0xFFF0 >> 4 = 0xFFF = −1
        let t = ScanType::parse("le:s12/16>>4").unwrap();
        assert_eq!(t.decode(&[0xf0, 0xff], 0), Some(-1));
        assert_eq!(t.decode(&[0x10, 0x00], 0), Some(1));
        let t = ScanType::parse("le:u12/16>>4").unwrap();
        assert_eq!(t.decode(&[0xf0, 0xff], 0), Some(4095));
        // 24-bit signed in 32: the top byte is ignored
        let t = ScanType::parse("le:s24/32>>0").unwrap();
        assert_eq!(t.decode(&[0xff, 0xff, 0xff, 0x7f], 0), Some(-1));
        assert_eq!(t.decode(&4150272u32.to_le_bytes(), 0), Some(4150272));
        let t = ScanType::parse("be:u32/32>>0").unwrap();
        assert_eq!(t.decode(&[0x80, 0, 0, 1], 0), Some(0x8000_0001));
        let t = ScanType::parse("le:s64/64>>0").unwrap();
        assert_eq!(t.decode(&(-5i64).to_le_bytes(), 0), Some(-5));
        let t = ScanType::parse("le:u8/8X2>>0").unwrap();
        assert_eq!(
            (t.decode(&[1, 2], 0), t.decode(&[1, 2], 1)),
            (Some(1), Some(2))
        );
        assert_eq!(t.decode(&[1], 1), None);
    }

    #[test]
    fn layout_of_the_imu_example_is_24_bytes() {
        // SENSORS.md §3.3: accel x,y,z + anglvel x,y,z (le:s16/16>>0) + timestamp
        let mut v = vec![el("timestamp", 6, "le:s64/64>>0")];
        for (i, n) in [
            "accel_x",
            "accel_y",
            "accel_z",
            "anglvel_x",
            "anglvel_y",
            "anglvel_z",
        ]
        .iter()
        .enumerate()
        {
            v.push(el(n, i as u32, "le:s16/16>>0"));
        }
        let l = ScanLayout::new(v);
        let offs: Vec<usize> = l.elements.iter().map(|e| e.offset).collect();
        assert_eq!(offs, vec![0, 2, 4, 6, 8, 10, 16]);
        assert_eq!(l.scan_bytes, 24);
        assert_eq!(l.elements[6].name, "timestamp");
    }

    #[test]
    fn layout_of_the_lps22hb_example_is_16_bytes() {
        let l = ScanLayout::new(vec![
            el("pressure", 0, "le:s24/32>>0"),
            el("temp", 1, "le:s16/16>>0"),
            el("timestamp", 2, "le:s64/64>>0"),
        ]);
        let offs: Vec<usize> = l.elements.iter().map(|e| e.offset).collect();
        assert_eq!((offs, l.scan_bytes), (vec![0, 4, 8], 16));
        let mut scan = vec![0u8; 16];
        scan[0..4].copy_from_slice(&4150272i32.to_le_bytes());
        let raw = l.raw(&l.elements[0], &scan, 0).unwrap();
        let kpa = raw as f64 * 0.000024414;
        assert!((kpa - 101.3247).abs() < 1e-4, "{kpa}");
    }

    #[test]
    fn odd_sizes_pad_to_the_largest_element() {
        let l = ScanLayout::new(vec![
            el("a", 0, "le:u8/8>>0"),
            el("b", 1, "le:s32/32>>0"),
            el("c", 2, "le:u8/8>>0"),
        ]);
        let offs: Vec<usize> = l.elements.iter().map(|e| e.offset).collect();
        assert_eq!((offs, l.scan_bytes), (vec![0, 4, 8], 12));
        assert_eq!(ScanLayout::new(vec![]).scan_bytes, 0);
    }
}
