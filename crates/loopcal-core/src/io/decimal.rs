//! Numbers as `format!("{x}")` writes an `f64` (plain decimal, no exponent, the shortest
//! digits that read back to the same value, `-0`, `NaN`, `inf`), formatted several times
//! faster: the shortest digits come from the `zmij` crate (scientific or plain, its own
//! form) and only their placement is done here. Large CSV files (errors.csv) spend most of
//! their writing time formatting numbers.

/// Appends `x` to `out` exactly as `format!("{x}")` writes it.
pub fn push_f64(out: &mut String, x: f64) {
    let mut buffer = zmij::Buffer::new();
    let finite = x.is_finite() && x != 0.0;
    let printed = if finite { buffer.format_finite(x) } else { "" };
    let exact = if finite { exact_digits(x) } else { None };
    // A plain form other than an integer's ("100.0") is std's too, unless x may be a tie
    // (its exact value has at most 18 digits, one more than the shortest can have).
    if exact.is_some_and(|d| d > 18) && !printed.as_bytes().contains(&b'e') && !printed.ends_with(".0") {
        out.push_str(printed);
        return;
    }
    let Some(digits) = Digits::of(printed.as_bytes()).filter(|d| exact.is_some_and(|e| e != d.len + 1)) else {
        // NaN, inf, 0, -0 and exact halfway cases (zmij rounds those to even, std up): std.
        use std::fmt::Write;
        let _ = write!(out, "{x}");
        return;
    };
    // Placed in a stack buffer and appended once: the longest plain form is the sign,
    // "0.", 323 zeros and 17 digits (5e-324's neighbours), or 17 digits and 292 zeros.
    let mut text = [0u8; 352];
    let mut at = usize::from(x < 0.0);
    text[0] = b'-';
    let mut put = |bytes: &[u8]| {
        text[at..at + bytes.len()].copy_from_slice(bytes);
        at += bytes.len();
    };
    let significant = &digits.text[..digits.len];
    let point = digits.point;
    if point <= 0 {
        put(b"0.");
        (0..-point).for_each(|_| put(b"0"));
        put(significant);
    } else if point as usize >= significant.len() {
        put(significant);
        (0..point - significant.len() as i64).for_each(|_| put(b"0"));
    } else {
        let (whole, fraction) = significant.split_at(point as usize);
        put(whole);
        put(b".");
        put(fraction);
    }
    out.push_str(std::str::from_utf8(&text[..at]).expect("ASCII digits"));
}

/// The significant digits of a number as zmij prints it (`1.25e-7`, `0.001`, `100.0`),
/// without leading or trailing zeros, and where the decimal point falls among them.
struct Digits {
    /// ASCII digits (the first `len`; zmij writes at most 17).
    text: [u8; 32],
    /// Significant digits.
    len: usize,
    /// Digits before the decimal point (negative or past `len`: zeros between).
    point: i64,
}

impl Digits {
    fn of(printed: &[u8]) -> Option<Digits> {
        let unsigned = printed.strip_prefix(b"-").unwrap_or(printed);
        let (mantissa, exponent) = match unsigned.iter().position(|&b| b == b'e' || b == b'E') {
            Some(k) => (&unsigned[..k], exponent_of(&unsigned[k + 1..])?),
            None => (unsigned, 0),
        };
        let whole = mantissa.iter().position(|&b| b == b'.').unwrap_or(mantissa.len());
        let (mut text, mut len) = ([0u8; 32], 0);
        for &b in mantissa.iter().filter(|&&b| b != b'.') {
            if !b.is_ascii_digit() || len == text.len() {
                return None;
            }
            text[len] = b;
            len += 1;
        }
        // Zeros before the first significant digit (on either side of the point).
        let leading = text[..len].iter().take_while(|&&b| b == b'0').count();
        text.copy_within(leading..len, 0);
        len -= leading;
        while len > 0 && text[len - 1] == b'0' {
            len -= 1;
        }
        (len > 0).then_some(Digits {
            text,
            len,
            point: whole as i64 - leading as i64 + exponent,
        })
    }
}

/// The exponent after zmij's `e`: an optional sign and at most four digits.
fn exponent_of(text: &[u8]) -> Option<i64> {
    let (negative, digits) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        Some((b'+', rest)) => (false, rest),
        _ => (false, text),
    };
    if digits.is_empty() || digits.len() > 4 || !digits.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let value = digits.iter().fold(0i64, |v, &b| 10 * v + i64::from(b - b'0'));
    Some(if negative { -value } else { value })
}

/// The number of digits of finite, nonzero `x`'s exact decimal value, or a lower bound of
/// it above 18; `None` for an integer beyond 2^127 (not counted). `x` may lie exactly
/// halfway between two numbers of `len` significant digits (where the shortest forms of
/// zmij and std round differently) only when this is `len + 1`, the last digit a 5.
/// Exact in u128: |x| = m 2^e with m odd is m 5^-e 10^e for e < 0 (at least 23 digits
/// once -e > 31), and an integer for e >= 0.
fn exact_digits(x: f64) -> Option<usize> {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i64;
    let fraction = bits & ((1u64 << 52) - 1);
    let (m, e) = if biased == 0 {
        (fraction, -1074)
    } else {
        (fraction | 1 << 52, biased - 1075)
    };
    let zeros = m.trailing_zeros();
    let (m, e) = (m >> zeros, e + i64::from(zeros));
    if e >= 0 {
        if i64::from(u64::BITS - m.leading_zeros()) + e > 127 {
            return None;
        }
        let mut n = u128::from(m) << e;
        while n % 10 == 0 {
            n /= 10;
        }
        Some(n.ilog10() as usize + 1)
    } else if -e > 31 {
        Some(23)
    } else {
        Some((u128::from(m) * 5u128.pow((-e) as u32)).ilog10() as usize + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn shown(x: f64) -> String {
        let mut s = String::new();
        push_f64(&mut s, x);
        s
    }

    /// Every case equals std's `Display`: special values, edges of the range, integers,
    /// powers of ten, and random bit patterns and magnitudes (seeded).
    #[test]
    fn agrees_with_std_display() {
        let mut cases = vec![
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            5e-324,
            -5e-324,
            1.0,
            -1.0,
            0.1,
            0.3,
            100.0,
            123456789.0,
            1e15,
            1e16,
            1e17,
            1e21,
            1e22,
            1e23,
            9007199254740993.0,
            0.000033582911919343123,
            -0.0010817564125109591,
            1.5977551654662627,
            // Exactly halfway between ...312 and ...313: zmij rounds to even, std up.
            f64::from_bits(0x424a_e08a_a1cf_ba00),
        ];
        // Its exact value has 18 digits: one more than its 17 shortest ones.
        assert_eq!(exact_digits(f64::from_bits(0x424a_e08a_a1cf_ba00)), Some(18));
        for k in -320..=308 {
            cases.push(10f64.powi(k));
            cases.push(-1.5 * 10f64.powi(k));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..100_000 {
            cases.push(f64::from_bits(rng.random()));
            cases.push(rng.random_range(-10.0..10.0) * 10f64.powi(rng.random_range(-12..12)));
            cases.push(f64::from(rng.random_range(-1_000_000..1_000_000)));
        }
        for x in cases {
            assert_eq!(shown(x), format!("{x}"), "bits {:#x}", x.to_bits());
        }
    }
}
