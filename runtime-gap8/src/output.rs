//! After a run: the integer output as floats (the plan's dequantization and post-processing),
//! and the result as JSON — the same document the C build's `main.c` and `frontnet-compile run
//! --format json` print.

use core::fmt::{self, Write};

use crate::args::{OutputDesc, Post};
use crate::network::Network;
use crate::platform::Platform;

/// The values `dequantize` writes: the output's count, or the heads' together.
pub fn value_count(o: &OutputDesc) -> usize {
    if o.heads.is_empty() { o.count as usize } else { o.heads.iter().map(|h| h.count as usize).sum() }
}

/// Output element `i` as an integer.
pub fn output_int(o: &OutputDesc, output: &[u8], i: usize) -> i32 {
    if o.int32 {
        output.get(4 * i..4 * i + 4).map_or(0, |b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    } else {
        output.get(i).map_or(0, |&b| i32::from(b))
    }
}

fn dequantized(o: &OutputDesc, output: &[u8], i: usize) -> f32 {
    let pick = |v: &[f32], default: f32| if v.is_empty() { default } else { v[i % v.len()] };
    let (scale, offset) = (pick(o.scale, 1.0), pick(o.offset, 0.0));
    (f64::from(output_int(o, output, i)) * f64::from(scale) + f64::from(offset)) as f32
}

/// The float outputs into `values` (`value_count` of them; fewer are filled if it is short):
/// `output[i]·scale[i] + offset[i]`, then the model's trailing Sigmoid / Softmax / LogSoftmax
/// (per head when it has several).
pub fn dequantize(o: &OutputDesc, output: &[u8], values: &mut [f32]) {
    if o.heads.is_empty() {
        for (i, v) in values.iter_mut().enumerate().take(o.count as usize) {
            *v = dequantized(o, output, i);
        }
        apply(o.post, values);
        return;
    }
    let mut at = 0usize;
    for h in o.heads {
        let end = (at + h.count as usize).min(values.len());
        for (j, v) in values[at.min(end)..end].iter_mut().enumerate() {
            *v = dequantized(o, output, h.start as usize + j);
        }
        apply(h.post, &mut values[at.min(end)..end]);
        at = end;
    }
}

fn apply(post: &[Post], v: &mut [f32]) {
    for p in post {
        match *p {
            Post::Sigmoid => {
                for x in v.iter_mut() {
                    *x = (1.0 / (1.0 + crate::math::exp(-f64::from(*x)))) as f32;
                }
            }
            Post::Softmax { row } => softmax(v, row as usize, false),
            Post::LogSoftmax { row } => softmax(v, row as usize, true),
        }
    }
}

/// Over rows of `row` values, in double as the golden interpreter does.
fn softmax(v: &mut [f32], row: usize, take_log: bool) {
    for r in v.chunks_exact_mut(row.max(1)) {
        let max = r.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(f64::from(x)));
        let sum: f64 = r.iter().map(|&x| crate::math::exp(f64::from(x) - max)).sum();
        for x in r.iter_mut() {
            let z = f64::from(*x) - max;
            *x = if take_log { z - crate::math::ln(sum) } else { crate::math::exp(z) / sum } as f32;
        }
    }
}

/// A JSON string's body (quotes and backslashes escaped, controls as `\u00xx`).
struct JsonStr<'a>(&'a str);

impl fmt::Display for JsonStr<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in self.0.chars() {
            match c {
                '"' => f.write_str("\\\"")?,
                '\\' => f.write_str("\\\\")?,
                c if (c as u32) < 0x20 => write!(f, "\\u{:04x}", c as u32)?,
                c => f.write_char(c)?,
            }
        }
        Ok(())
    }
}

/// A float as C prints it with `printf("%.9g", (double)v)` — the emitted C's JSON — so that
/// both backends print the same bytes: 9 significant digits, trailing zeros dropped, an
/// exponent (`e-05`, at least two digits) below 1e-4 or from 1e9 on.
pub struct G9(pub f32);

/// The text of one formatted number (at most 9 digits, a sign, a point and an exponent, or a
/// fixed form of up to 9 + 4 digits).
struct Digits {
    buf: [u8; 48],
    len: usize,
}

impl Digits {
    fn of(args: fmt::Arguments<'_>) -> Result<Digits, fmt::Error> {
        let mut d = Digits { buf: [0; 48], len: 0 };
        fmt::write(&mut d, args)?;
        Ok(d)
    }

    fn as_str(&self) -> &str {
        core::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl Write for Digits {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        self.buf.get_mut(self.len..end).ok_or(fmt::Error)?.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// `%g` drops a fraction's trailing zeros, and its point if nothing is left after it.
fn without_trailing_zeros(s: &str) -> &str {
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { s }
}

impl fmt::Display for G9 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = f64::from(self.0);
        if v.is_nan() {
            return f.write_str(if v.is_sign_negative() { "-nan" } else { "nan" });
        }
        if v.is_infinite() {
            return f.write_str(if v < 0.0 { "-inf" } else { "inf" });
        }
        if v == 0.0 {
            return f.write_str(if v.is_sign_negative() { "-0" } else { "0" });
        }
        // The decimal exponent after rounding to 9 significant digits decides the form (both
        // roundings are exact, as glibc's and picolibc's printf are).
        let sci = Digits::of(format_args!("{v:.8e}"))?;
        let (mantissa, exponent) = sci.as_str().split_once('e').ok_or(fmt::Error)?;
        let x: i32 = exponent.parse().map_err(|_| fmt::Error)?;
        if (-4..9).contains(&x) {
            let fixed = Digits::of(format_args!("{v:.*}", (8 - x) as usize))?;
            f.write_str(without_trailing_zeros(fixed.as_str()))
        } else {
            write!(f, "{}e{}{:02}", without_trailing_zeros(mantissa), if x < 0 { '-' } else { '+' }, x.unsigned_abs())
        }
    }
}

/// The last run's result as JSON: the integer and float outputs (and each named output when
/// the model has several), every layer's name, shape, byte sum, CRC-32 and cycles, the run's
/// cycles and the network's (the run's less the checksums'). `values` as `dequantize` made them.
pub fn write_json<P: Platform, const L: usize>(
    w: &mut impl Write,
    net: &Network<P, L>,
    output: &[u8],
    values: &[f32],
    run_cycles: u32,
) -> fmt::Result {
    let d = net.desc();
    let o = &d.output_desc;
    write!(w, "{{\n  \"model\": \"{}\",\n  \"output_int\": [", JsonStr(d.model))?;
    for i in 0..o.count as usize {
        write!(w, "{}{}", if i > 0 { ", " } else { "" }, output_int(o, output, i))?;
    }
    w.write_str("],\n  \"output\": [")?;
    for (i, v) in values.iter().enumerate() {
        write!(w, "{}{}", if i > 0 { ", " } else { "" }, G9(*v))?;
    }
    if !o.heads.is_empty() {
        w.write_str("],\n  \"outputs\": {")?;
        let mut at = 0usize;
        for (k, h) in o.heads.iter().enumerate() {
            write!(w, "{}\n    \"{}\": [", if k > 0 { "," } else { "" }, JsonStr(h.name))?;
            for j in 0..h.count as usize {
                let v = values.get(at + j).copied().unwrap_or(0.0);
                write!(w, "{}{}", if j > 0 { ", " } else { "" }, G9(v))?;
            }
            w.write_str("]")?;
            at += h.count as usize;
        }
        w.write_str("\n  },\n  \"layers\": [")?;
    } else {
        w.write_str("],\n  \"layers\": [")?;
    }
    for (i, l) in d.layers.iter().enumerate() {
        write!(w, "{}\n    {{\"name\": \"{}\", \"shape\": [", if i > 0 { "," } else { "" }, JsonStr(l.name))?;
        for (k, s) in l.shape.iter().enumerate() {
            write!(w, "{}{}", if k > 0 { ", " } else { "" }, s)?;
        }
        write!(
            w,
            "], \"byte_sum\": {}, \"crc32\": {}, \"cycles\": {}}}",
            net.layer_byte_sum(i),
            net.layer_crc32(i),
            net.layer_cycles(i)
        )?;
    }
    writeln!(
        w,
        "\n  ],\n  \"cluster_cycles\": {},\n  \"network_cycles\": {}\n}}",
        run_cycles,
        run_cycles.wrapping_sub(net.check_cycles())
    )
}

// The reference is the C library itself, called through its ABI.
#[cfg(all(test, feature = "std"))]
#[allow(unsafe_code, clippy::unwrap_used, clippy::excessive_precision)] // test code; values as C prints them
mod tests {
    use super::G9;
    use std::string::{String, ToString};

    unsafe extern "C" {
        fn snprintf(buf: *mut core::ffi::c_char, size: usize, format: *const core::ffi::c_char, ...) -> i32;
    }

    /// What the emitted C prints for `v`: the C library's `%.9g` of it as a double.
    fn c_printf(v: f32) -> String {
        let mut buf = [0 as core::ffi::c_char; 64];
        // SAFETY: the buffer's size is passed; the format takes one double, which is passed.
        let n = unsafe { snprintf(buf.as_mut_ptr(), buf.len(), c"%.9g".as_ptr(), f64::from(v)) };
        let bytes: std::vec::Vec<u8> = buf[..n as usize].iter().map(|&c| c as u8).collect();
        String::from_utf8(bytes).unwrap()
    }

    /// Every kind of value — both forms and the edges between them, roundings that carry into
    /// a new digit, subnormals, zeros, infinities, NaN and a sweep of bit patterns — prints as
    /// the C library prints it.
    #[test]
    fn floats_print_as_c_prints_them() {
        let mut values = std::vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            0.5,
            0.1,
            1e-4,
            9.99999e-5,
            1e-5,
            123456789.0,
            999999999.0,
            1e9,
            1e10,
            0.971634209,
            -0.114943393,
            3.4028235e38,
            1.1754944e-38,
            1e-45,
            9.9999999e-5,
            99999999.5,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let mut bits = 0x0001_0001u32;
        for _ in 0..20_000 {
            bits = bits.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            values.push(f32::from_bits(bits));
        }
        for v in values {
            assert_eq!(G9(v).to_string(), c_printf(v), "{v:?} ({:#010x})", v.to_bits());
        }
    }
}
