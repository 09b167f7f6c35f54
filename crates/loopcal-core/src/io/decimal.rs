//! Numbers as `format!("{x}")` writes an `f64` (plain decimal, no exponent, the shortest
//! digits that read back to the same value, `-0`, `NaN`, `inf`), formatted several times
//! faster: the shortest digits come from the `zmij` crate (scientific or plain, its own
//! form) and only their placement is done here. Large CSV files (errors.csv) spend most of
//! their writing time formatting numbers.

/// Appends `x` to `out` exactly as `format!("{x}")` writes it.
pub fn push_f64(out: &mut String, x: f64) {
    let mut buffer = zmij::Buffer::new();
    let printed = if x.is_finite() && x != 0.0 { buffer.format_finite(x) } else { "" };
    let Some(digits) = Digits::of(printed.as_bytes()).filter(|d| !may_tie(x, d.len)) else {
        // NaN, inf, 0, -0 and exact halfway cases (zmij rounds those to even, std up): std.
        use std::fmt::Write;
        let _ = write!(out, "{x}");
        return;
    };
    if x < 0.0 {
        out.push('-');
    }
    let significant = std::str::from_utf8(&digits.text[..digits.len]).expect("ASCII digits");
    let zeros = |out: &mut String, n: i64| (0..n).for_each(|_| out.push('0'));
    let point = digits.point;
    if point <= 0 {
        out.push_str("0.");
        zeros(out, -point);
        out.push_str(significant);
    } else if point as usize >= significant.len() {
        out.push_str(significant);
        zeros(out, point - significant.len() as i64);
    } else {
        let (whole, fraction) = significant.split_at(point as usize);
        out.push_str(whole);
        out.push('.');
        out.push_str(fraction);
    }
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
        let (mut text, mut len) = ([0u8; 32], 0);
        // Zeros before the first significant digit, digits before the point.
        let (mut leading, mut whole, mut in_fraction) = (0i64, 0i64, false);
        let mut rest = unsigned.iter();
        let mut exponent = 0i64;
        for &b in rest.by_ref() {
            match b {
                b'.' => in_fraction = true,
                b'e' | b'E' => {
                    exponent = std::str::from_utf8(rest.as_slice()).ok()?.parse().ok()?;
                    break;
                }
                b'0'..=b'9' => {
                    whole += i64::from(!in_fraction);
                    if len == 0 && b == b'0' {
                        leading += 1;
                    } else if len < text.len() {
                        text[len] = b;
                        len += 1;
                    } else {
                        return None;
                    }
                }
                _ => return None,
            }
        }
        while len > 0 && text[len - 1] == b'0' {
            len -= 1;
        }
        (len > 0).then_some(Digits {
            text,
            len,
            point: whole - leading + exponent,
        })
    }
}

/// Whether finite, nonzero `x` may lie exactly halfway between two numbers of `len`
/// significant digits: its exact decimal value then has `len + 1` digits (the last a 5),
/// and the shortest forms round differently. Exact in u128: |x| = m 2^e with m odd is
/// m 5^-e 10^e for e < 0 (at least 23 digits, never a tie, once -e > 31), and an integer
/// for e >= 0 (`true`, std decides, beyond 2^127).
fn may_tie(x: f64, len: usize) -> bool {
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
    let exact_digits = if e >= 0 {
        if i64::from(u64::BITS - m.leading_zeros()) + e > 127 {
            return true;
        }
        let mut n = u128::from(m) << e;
        while n % 10 == 0 {
            n /= 10;
        }
        n.ilog10() as usize + 1
    } else if -e > 31 {
        return false;
    } else {
        (u128::from(m) * 5u128.pow((-e) as u32)).ilog10() as usize + 1
    };
    exact_digits == len + 1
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
        assert!(may_tie(f64::from_bits(0x424a_e08a_a1cf_ba00), 17));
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
