//! Fast, exact decimal → f64 for the common shape of recording fields.
//!
//! [`parse_partial`] reads `-?digits[.digits][(e|E)[+-]digits]` with at most
//! 19 significant digits and returns the correctly rounded f64 (Clinger's
//! fast path when the digits fit in 2^53 and |exponent| ≤ 22, Eisel-Lemire
//! otherwise). Anything else — more digits, `+`, `inf`, `.5`, an ambiguous
//! Eisel-Lemire case, a non-finite result — gives `None`, and the caller
//! falls back to the general parser, so no input is ever decided here
//! unless the answer is certain.

use super::pow5::{LARGEST_POWER_OF_FIVE, POWER_OF_FIVE_128, SMALLEST_POWER_OF_FIVE};

const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

const INT_POW10: [u64; 8] = [1, 10, 100, 1000, 10_000, 100_000, 1_000_000, 10_000_000];

/// The value of eight digit bytes (each already minus b'0'), the first in the
/// lowest byte (the SWAR conversion of fast_float).
#[inline]
fn swar_value(mut v: u64) -> u64 {
    v = v.wrapping_mul(10).wrapping_add(v >> 8);
    let v1 = (v & 0x0000_00FF_0000_00FF).wrapping_mul(0x000F_4240_0000_0064);
    let v2 = ((v >> 16) & 0x0000_00FF_0000_00FF).wrapping_mul(0x0000_2710_0000_0001);
    ((v1.wrapping_add(v2)) >> 32) as u32 as u64
}

/// Digits from `s[i..]` into `w`; returns the index after them and adds their count.
#[inline]
fn digits(s: &[u8], mut i: usize, w: &mut u64, count: &mut usize) -> usize {
    // At most 19 significant digits are kept exactly; the caller rejects more,
    // so wrapping here only ever affects values that are thrown away.
    while let Some(chunk) = s.get(i..i + 8) {
        let v = u64::from_le_bytes(chunk.try_into().unwrap_or([0; 8]));
        let d = v.wrapping_sub(0x3030_3030_3030_3030);
        // high bit of a byte set ⇔ that byte is not a digit; exact up to and
        // including the first non-digit (digits carry and borrow nothing)
        let non_digit = (v.wrapping_add(0x4646_4646_4646_4646) | d) & 0x8080_8080_8080_8080;
        if non_digit == 0 {
            *w = w.wrapping_mul(100_000_000).wrapping_add(swar_value(d));
            *count += 8;
            i += 8;
            continue;
        }
        // k < 8 digits, then the end of the number: shift them up so that
        // zeros lead, and convert all eight at once
        let k = (non_digit.trailing_zeros() / 8) as usize;
        if k > 0 {
            let v = swar_value(d << (8 * (8 - k)));
            *w = w.wrapping_mul(INT_POW10[k]).wrapping_add(v);
            *count += k;
            i += k;
        }
        return i;
    }
    while let Some(&c) = s.get(i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        *w = w.wrapping_mul(10).wrapping_add(d as u64);
        *count += 1;
        i += 1;
    }
    i
}

/// A number at the start of `s`: its value and how many bytes it took.
// always inlined into the row parser: the call and the returned pair cost
// more than the body's common path
#[inline(always)]
pub fn parse_partial(s: &[u8]) -> Option<(f64, usize)> {
    let mut i = 0;
    let negative = s.first() == Some(&b'-');
    if negative {
        i = 1;
    }
    let int_start = i;
    // leading zeros are not significant digits
    while s.get(i) == Some(&b'0') {
        i += 1;
    }
    let mut w = 0u64;
    let mut n_sig = 0usize;
    // "0.…": no digit run to read before the dot
    if s.get(i) != Some(&b'.') {
        i = digits(s, i, &mut w, &mut n_sig);
    }
    if i == int_start {
        return None; // no integer digit (".5", "-", "", "inf", …)
    }
    let mut exp: i64 = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        let frac_start = i;
        if n_sig == 0 {
            // the fraction's leading zeros, eight at a time: their count
            // varies from number to number, so a loop by byte mispredicts
            while let Some(c) = s.get(i..i + 8) {
                let zeros = (u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))
                    ^ 0x3030_3030_3030_3030)
                    .trailing_zeros()
                    / 8;
                i += zeros as usize;
                if zeros < 8 {
                    break;
                }
            }
            while s.get(i) == Some(&b'0') {
                i += 1;
            }
        }
        i = digits(s, i, &mut w, &mut n_sig);
        if i == frac_start {
            return None; // "1." — leave it to the general parser
        }
        exp = -((i - frac_start) as i64);
    }
    if n_sig > 19 {
        return None;
    }
    if let Some(b'e' | b'E') = s.get(i) {
        i += 1;
        let neg_exp = match s.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let start = i;
        let mut e: i64 = 0;
        while let Some(&c) = s.get(i) {
            let d = c.wrapping_sub(b'0');
            if d > 9 || i - start >= 5 {
                break;
            }
            e = e * 10 + d as i64;
            i += 1;
        }
        if i == start || s.get(i).is_some_and(u8::is_ascii_digit) {
            return None; // no exponent digits, or absurdly many
        }
        exp += if neg_exp { -e } else { e };
    }
    let v = if w == 0 {
        0.0
    } else if w <= 1 << 53 && (-22..=22).contains(&exp) {
        // Clinger: both operands exact, one correctly rounded operation
        let m = w as f64;
        if exp < 0 {
            m / POW10[(-exp) as usize]
        } else {
            m * POW10[exp as usize]
        }
    } else {
        eisel_lemire(exp, w)?
    };
    Some((if negative { -v } else { v }, i))
}

/// w · 10^q correctly rounded, or `None` when the approximation cannot
/// decide (or the result is zero/infinite/subnormal: left to the general parser).
/// After fast_float's `compute_float` (Lemire, "Number parsing at a gigabyte
/// per second", 2021), specialised to f64.
#[inline]
fn eisel_lemire(q: i64, mut w: u64) -> Option<f64> {
    const MANTISSA_BITS: i32 = 52;
    if !(-342..=308).contains(&q) {
        return None;
    }
    let lz = w.leading_zeros();
    w <<= lz;
    let (lo, hi) = product_approx(q, w);
    if lo == u64::MAX && !(-27..=55).contains(&q) {
        return None;
    }
    let upperbit = (hi >> 63) as i32;
    let mut mantissa = hi >> (upperbit + 64 - MANTISSA_BITS - 3);
    let mut power2 =
        (((q as i32).wrapping_mul(152_170 + 65536)) >> 16) + 63 + upperbit - lz as i32 + 1023;
    if power2 <= 0 {
        return None; // subnormal or zero
    }
    if lo <= 1
        && (-4..=23).contains(&q)
        && mantissa & 3 == 1
        && (mantissa << (upperbit + 64 - MANTISSA_BITS - 3)) == hi
    {
        // exactly halfway: round to even
        mantissa &= !1;
    }
    mantissa += mantissa & 1;
    mantissa >>= 1;
    if mantissa >= (2 << MANTISSA_BITS) {
        mantissa = 1 << MANTISSA_BITS;
        power2 += 1;
    }
    mantissa &= !(1 << MANTISSA_BITS);
    if power2 >= 0x7FF {
        return None; // infinite
    }
    Some(f64::from_bits(
        mantissa | ((power2 as u64) << MANTISSA_BITS),
    ))
}

#[inline]
fn product_approx(q: i64, w: u64) -> (u64, u64) {
    const MASK: u64 = u64::MAX >> (52 + 3);
    debug_assert!((SMALLEST_POWER_OF_FIVE as i64..=LARGEST_POWER_OF_FIVE as i64).contains(&q));
    let index = (q - SMALLEST_POWER_OF_FIVE as i64) as usize;
    let (lo5, hi5) = POWER_OF_FIVE_128[index];
    let r = (w as u128) * (lo5 as u128);
    let (mut first_lo, mut first_hi) = (r as u64, (r >> 64) as u64);
    if first_hi & MASK == MASK {
        let second_hi = (((w as u128) * (hi5 as u128)) >> 64) as u64;
        first_lo = first_lo.wrapping_add(second_hi);
        if second_hi > first_lo {
            first_hi += 1;
        }
    }
    (first_lo, first_hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The fast path either declines or agrees with std bit for bit, and
    /// consumes exactly the number.
    fn check(text: &str) {
        if let Some((v, n)) = parse_partial(text.as_bytes()) {
            let want: f64 = text[..n].parse().unwrap();
            assert_eq!(v.to_bits(), want.to_bits(), "{text:?}");
            assert_eq!(n, text.len(), "{text:?} consumed {n}");
        }
        // inside a row, the eight-byte reads run past the number's end
        let row = format!("{text},98765432,1");
        let inside = parse_partial(row.as_bytes());
        assert_eq!(
            inside.map(|(v, n)| (v.to_bits(), n)),
            parse_partial(text.as_bytes()).map(|(v, n)| (v.to_bits(), n)),
            "{row:?}"
        );
    }

    #[test]
    fn known_cases() {
        for t in [
            "0",
            "-0",
            "0.0",
            "-0.0",
            "1",
            "9.81",
            "-0.0021840417076567243",
            "99494.62890625",
            "9.849346270473315",
            "0.1",
            "1e22",
            "1e23",
            "9007199254740993",
            "18446744073709551615",
            "1.7976931348623157e308",
            "2.2250738585072014e-308",
            "4.9e-324",
            "1e-400",
            "1e400",
            "123456789012345678e-5",
            "0.30000000000000004",
            "2.5E+3",
        ] {
            check(t);
        }
        assert_eq!(parse_partial(b"9.81"), Some((9.81, 4)));
        assert_eq!(parse_partial(b"1.5,2"), Some((1.5, 3)));
        assert_eq!(
            parse_partial(b"-0").map(|v| v.0.to_bits()),
            Some((-0.0f64).to_bits())
        );
        for declined in [
            "", "-", ".5", "1.", "+1", "inf", "NaN", "1e", "1e+", "1e999999",
        ] {
            assert_eq!(parse_partial(declined.as_bytes()), None, "{declined:?}");
        }
        // 20 significant digits: declined, the general parser rounds them
        assert_eq!(parse_partial(b"12345678901234567890"), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn shortest_form_of_any_finite_f64_parses_back_exactly(bits in any::<u64>()) {
            let v = f64::from_bits(bits);
            prop_assume!(v.is_finite());
            let mut b = ryu::Buffer::new();
            let text = b.format_finite(v);
            check(text);
            // the fast path really takes what the writers produce
            if v.is_normal() {
                prop_assert!(parse_partial(text.as_bytes()).is_some(), "declined {text}");
            }
            check(&format!("{v}"));
            check(&format!("{v:e}"));
        }

        #[test]
        fn random_decimal_strings_match_std(
            neg in any::<bool>(),
            int in "[0-9]{1,12}",
            frac in proptest::option::of("[0-9]{1,20}"),
            exp in proptest::option::of(-330i32..330),
        ) {
            let mut t = String::new();
            if neg { t.push('-'); }
            t.push_str(&int);
            if let Some(f) = frac { t.push('.'); t.push_str(&f); }
            if let Some(e) = exp { t.push_str(&format!("e{e}")); }
            check(&t);
        }
    }
}
