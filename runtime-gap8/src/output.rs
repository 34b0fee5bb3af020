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
        write!(w, "{}{:?}", if i > 0 { ", " } else { "" }, v)?;
    }
    if !o.heads.is_empty() {
        w.write_str("],\n  \"outputs\": {")?;
        let mut at = 0usize;
        for (k, h) in o.heads.iter().enumerate() {
            write!(w, "{}\n    \"{}\": [", if k > 0 { "," } else { "" }, JsonStr(h.name))?;
            for j in 0..h.count as usize {
                let v = values.get(at + j).copied().unwrap_or(0.0);
                write!(w, "{}{:?}", if j > 0 { ", " } else { "" }, v)?;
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
