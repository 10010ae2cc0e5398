//! A field's number: a fast exact parser for plain decimals, falling back on
//! `fast_float2` and then on [`parse_finite`] for the message.

use crate::io::{parse_finite, CsvPos, IoError};

/// Parses a field's bytes as a finite number: the fast path of [`parse_finite`],
/// which gives the message when the bytes are not one.
pub(super) fn parse_field(bytes: &[u8], pos: &CsvPos<'_>) -> Result<f64, IoError> {
    if let Some(v) = parse_plain(bytes) {
        return Ok(v);
    }
    match fast_float2::parse::<f64, _>(bytes) {
        Ok(v) if v.is_finite() => Ok(v),
        _ => parse_finite(&String::from_utf8_lossy(bytes), pos),
    }
}

/// Exact powers of ten, 10⁰ … 10¹⁹.
pub(super) const POW10: [f64; 20] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19,
];

/// A plain decimal (`[+-]digits[.digits]`, at least one digit, at most 19)
/// whose digits, read as an integer `w`, have `w ≤ 2⁵³` (at most 19 after
/// the point): then `w` and `10^frac` are exact doubles and `w / 10^frac` is
/// one correctly rounded operation, the same bits as any correct parser
/// (fast-float's own fast path). `None` for anything else, which the full
/// parser then reads.
#[inline]
pub(super) fn parse_plain(bytes: &[u8]) -> Option<f64> {
    let (neg, digits) = match bytes.first()? {
        b'-' => (true, &bytes[1..]),
        b'+' => (false, &bytes[1..]),
        _ => (false, bytes),
    };
    if digits.is_empty() || digits.len() > 20 {
        return None;
    }
    // The integer part a byte at a time (it is short), up to the point.
    let mut w: u64 = 0;
    let mut i = 0;
    while let Some(&b) = digits.get(i) {
        let d = b.wrapping_sub(b'0');
        if d >= 10 {
            break;
        }
        // Past 19 digits `w` may wrap: such fields are refused below.
        w = w.wrapping_mul(10).wrapping_add(d as u64);
        i += 1;
    }
    let frac = match digits.get(i) {
        None => &digits[i..],
        Some(b'.') => &digits[i + 1..],
        Some(_) => return None,
    };
    if i + frac.len() == 0 || i + frac.len() > 19 {
        return None;
    }
    let w = decimal_digits(bytes, frac, w)?;
    if w > 1 << 53 {
        return None;
    }
    let v = w as f64 / POW10[frac.len()];
    Some(if neg { -v } else { v })
}

/// `w` followed by the decimal digits `s`, a suffix of `field`, eight at a
/// time (the last few padded with leading zeros), or `None` if a byte is not
/// a digit. The caller keeps the count small enough not to overflow.
#[inline(always)]
pub(super) fn decimal_digits(field: &[u8], mut s: &[u8], mut w: u64) -> Option<u64> {
    while let Some((chunk, rest)) = s.split_first_chunk::<8>() {
        w = w * 100_000_000 + eight_digits(u64::from_le_bytes(*chunk))?;
        s = rest;
    }
    let k = s.len();
    if k > 0 {
        let v = match field.last_chunk::<8>() {
            // The field's last eight bytes end with `s`: the 8 − k before it become '0's.
            Some(last) => {
                let keep = !0u64 << (8 * (8 - k));
                (u64::from_le_bytes(*last) & keep) | (0x3030_3030_3030_3030 & !keep)
            }
            None => s.iter().fold(0x3030_3030_3030_3030u64, |v, &b| {
                (v >> 8) | (b as u64) << 56
            }),
        };
        w = w * TEN_TO[k] + eight_digits(v)?;
    }
    Some(w)
}

/// 10⁰ … 10⁷ as integers.
pub(super) const TEN_TO: [u64; 8] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000];

/// The value of eight ASCII digits (the first byte the most significant), or
/// `None` if a byte is not a digit.
#[inline(always)]
pub(super) fn eight_digits(v: u64) -> Option<u64> {
    // Every byte in b'0'..=b'9': neither v − '0' nor v + (0x7f − '9') sets bit 7
    // of the lowest byte that is not a digit.
    let lo = v.wrapping_sub(0x3030_3030_3030_3030);
    let hi = v.wrapping_add(0x4646_4646_4646_4646);
    if (lo | hi) & 0x8080_8080_8080_8080 != 0 {
        return None;
    }
    // Pairs, then quadruples, then the eight.
    let v = lo.wrapping_mul(10).wrapping_add(lo >> 8);
    let m = 0x0000_00ff_0000_00ff;
    let v = ((v & m).wrapping_mul(100 + (1_000_000 << 32)))
        .wrapping_add(((v >> 16) & m).wrapping_mul(1 + (10_000 << 32)))
        >> 32;
    Some(v & 0xffff_ffff)
}
