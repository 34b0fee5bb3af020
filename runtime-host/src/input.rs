//! Input readers: PGM (P5), DORY `input.txt`, raw `.bin` and `.npy`, into an HWC activation.

use std::path::Path;

use frontnet_ir::{DType, Tensor};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};

/// Reads `path` as a value for the graph input `tensor` (its shape and dtype decide how).
pub fn load_input(path: &Path, tensor: &Tensor) -> Result<Activation> {
    let shown = path.display().to_string();
    let bytes =
        crate::files::read_regular(path, crate::files::INPUT_FILE_LIMIT).map_err(|e| RuntimeError::input(&shown, e))?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    parse_input(&bytes, ext, &shown, tensor)
}

/// Reads the bytes of an input file with extension `ext` (named `shown` in errors) as a value
/// for the graph input `tensor`. A value it returns has the tensor's shape and dtype range.
pub fn parse_input(bytes: &[u8], ext: &str, shown: &str, tensor: &Tensor) -> Result<Activation> {
    let err = |m: String| RuntimeError::input(shown, m);
    let ext = ext.to_ascii_lowercase();
    let (hwc, values) = match ext.as_str() {
        "pgm" => read_pgm(bytes).map_err(err)?,
        "txt" => {
            let text = String::from_utf8_lossy(bytes);
            let values = read_dory_txt(&text).map_err(err)?;
            match dory_txt_shape(&text) {
                Some(shape) => (Some(tensor.shape.clone()), to_hwc(&shape, &tensor.shape, values).map_err(err)?),
                None => (None, values),
            }
        }
        "npy" => read_npy(bytes, &tensor.shape).map_err(err)?,
        "bin" | "raw" => (None, bytes.iter().map(|&b| b as f64).collect()),
        _ => {
            return Err(err(format!(
                "unknown input format '.{ext}': use .pgm (P5), .txt (DORY), .bin (raw uint8) or .npy"
            )));
        }
    };
    if let Some(dims) = hwc
        && dims != tensor.shape
    {
        return Err(err(format!(
            "is {dims:?} (H, W, C), the model's input '{}' expects {:?}",
            tensor.name, tensor.shape
        )));
    }
    if values.len() != tensor.elements() {
        return Err(err(format!(
            "holds {} values, the model's input '{}' {:?} needs {}",
            values.len(),
            tensor.name,
            tensor.shape,
            tensor.elements()
        )));
    }
    let values = match tensor.dtype {
        DType::F32 => Values::Float(values.iter().map(|&v| v as f32).collect()),
        dt => {
            let (lo, hi) = dt.int_range().unwrap_or((i64::MIN, i64::MAX));
            let mut ints = Vec::with_capacity(values.len());
            for (i, &v) in values.iter().enumerate() {
                if v.fract() != 0.0 || v < lo as f64 || v > hi as f64 {
                    return Err(err(format!("value #{i} = {v} is not a {dt} (the model's input is {dt})")));
                }
                ints.push(v as i64);
            }
            Values::Int(ints)
        }
    };
    Ok(Activation { dtype: tensor.dtype, shape: tensor.shape.clone(), values })
}

/// A binary PGM's width, height and pixels.
pub fn parse_pgm(bytes: &[u8]) -> std::result::Result<(usize, usize, Vec<u8>), String> {
    let (shape, values) = read_pgm(bytes)?;
    let (h, w) = shape.map_or((0, 0), |s| (s[0], s[1]));
    Ok((w, h, values.iter().map(|&v| v as u8).collect()))
}

/// Binary PGM (P5), 8-bit, with `#` comment lines anywhere in the header.
fn read_pgm(bytes: &[u8]) -> std::result::Result<(Option<Vec<usize>>, Vec<f64>), String> {
    let mut pos = 0;
    let mut token = || -> std::result::Result<String, String> {
        loop {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < bytes.len() && bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
                continue;
            }
            break;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err("truncated PGM header".into());
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token()?;
    if magic != "P5" {
        return Err(format!("is not a binary PGM: magic '{magic}', expected 'P5'"));
    }
    let num = |t: String, what: &str| t.parse::<usize>().map_err(|_| format!("PGM {what} '{t}' is not a number"));
    let width = num(token()?, "width")?;
    let height = num(token()?, "height")?;
    let maxval = num(token()?, "maxval")?;
    if maxval == 0 || maxval > 255 {
        return Err(format!("PGM maxval {maxval}: only 8-bit images (maxval 1..=255) are supported"));
    }
    let data = &bytes[(pos + 1).min(bytes.len())..];
    let pixels = width.checked_mul(height).ok_or(format!("PGM {width}x{height} is too large"))?;
    if data.len() < pixels {
        return Err(format!("PGM {width}x{height} needs {} pixel bytes, file has {}", pixels, data.len()));
    }
    Ok((Some(vec![height, width, 1]), data[..pixels].iter().map(|&b| b as f64).collect()))
}

/// DORY golden text: an optional `# name (shape [...]),` line, then the values, each followed by
/// a comma — one per line (`9.000,`) or several, a line possibly continued with a trailing `\`
/// (`1.000, 2.000,\`), written as integers or floats.
pub fn read_dory_txt(text: &str) -> std::result::Result<Vec<f64>, String> {
    let mut values = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let line = line.strip_suffix('\\').unwrap_or(line);
        for field in line.split(',').map(str::trim).filter(|f| !f.is_empty()) {
            let v: f64 = field.parse().map_err(|_| format!("line {}: '{field}' is not a number", lineno + 1))?;
            values.push(v);
        }
    }
    Ok(values)
}

/// The shape in a DORY text's header comment (`# input (shape [3, 96, 160]),`), if it has one.
pub fn dory_txt_shape(text: &str) -> Option<Vec<usize>> {
    let header = text.lines().map(str::trim).find(|l| !l.is_empty())?.strip_prefix('#')?;
    let inner = header.split("shape").nth(1)?.split('[').nth(1)?.split(']').next()?;
    inner.split(',').map(|d| d.trim().parse::<usize>().ok()).collect()
}

/// `values` laid out as the header `shape` says, in the model's HWC order `want`: as they are when
/// the header is the model's shape (or its `[1, ...]`), transposed when it is the channel-first
/// `[C, H, W]` (or `[1, C, H, W]`) NEMO writes for multi-channel inputs.
fn to_hwc(shape: &[usize], want: &[usize], values: Vec<f64>) -> std::result::Result<Vec<f64>, String> {
    let shape = match shape {
        [1, rest @ ..] if rest.len() == want.len() => rest,
        s => s,
    };
    if shape == want {
        return Ok(values);
    }
    if let (&[c, h, w], &[wh, ww, wc]) = (shape, want)
        && (h, w, c) == (wh, ww, wc)
    {
        if values.len() != c * h * w {
            return Err(format!("holds {} values, its header shape {shape:?} needs {}", values.len(), c * h * w));
        }
        return Ok(chw_to_hwc(&values, c, h * w));
    }
    Err(format!("its header shape {shape:?} is neither the model's input {want:?} (H, W, C) nor its [C, H, W]"))
}

/// NumPy `.npy` (version 1–3, little endian, C order). `[C, H, W]` / `[1, C, H, W]` arrays are
/// transposed to HWC when the model's input is `[H, W, C]`.
fn read_npy(bytes: &[u8], want: &[usize]) -> std::result::Result<(Option<Vec<usize>>, Vec<f64>), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("is not a .npy file (bad magic)".into());
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes.get(start..start + header_len).ok_or("truncated .npy header")?;
    let header = String::from_utf8_lossy(header);
    let field = |key: &str| -> std::result::Result<String, String> {
        let at = header.find(&format!("'{key}'")).ok_or(format!(".npy header has no '{key}'"))?;
        Ok(header[at + key.len() + 2..].trim_start_matches([' ', ':']).to_string())
    };
    let descr = field("descr")?;
    let descr = descr.trim_start_matches('\'').split('\'').next().unwrap_or("").to_string();
    if field("fortran_order")?.starts_with("True") {
        return Err(".npy arrays in Fortran order are not supported".into());
    }
    let shape_text = field("shape")?;
    let inner = shape_text.trim_start_matches('(').split(')').next().unwrap_or("");
    let shape: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| format!(".npy shape entry '{s}' is not a number")))
        .collect::<std::result::Result<_, _>>()?;
    let data = &bytes[start + header_len..];
    let values: Vec<f64> = match descr.as_str() {
        "|u1" | "<u1" => data.iter().map(|&b| b as f64).collect(),
        "|i1" | "<i1" => data.iter().map(|&b| b as i8 as f64).collect(),
        "<f4" => data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect(),
        "<f8" => {
            data.chunks_exact(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect()
        }
        "<i4" => data.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect(),
        "<i8" => data
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f64)
            .collect(),
        d => {
            return Err(format!(
                ".npy dtype '{d}' is not supported (use uint8, int8, int32, int64, float32 or float64)"
            ));
        }
    };
    let count = frontnet_ir::tensor::element_count(&shape);
    if values.len() < count {
        return Err(format!(".npy shape {shape:?} needs {count} values, the file holds {}", values.len()));
    }
    let values = values[..count].to_vec();
    // Channel-first arrays whose dims match the model's [H, W, C] input reversed: transpose.
    let chw = match (shape.as_slice(), want) {
        (&[1, c, h, w], &[wh, ww, wc]) | (&[c, h, w], &[wh, ww, wc]) if (h, w, c) == (wh, ww, wc) && c > 1 => {
            Some((c, h, w))
        }
        // A 1-D signal [1, C, L] for an input of one row [1, L, C] (an array already of the
        // input's shape is taken as it is).
        (&[1, c, l], &[1, wl, wc]) if (l, c) == (wl, wc) && c > 1 && c != l => Some((c, 1, l)),
        _ => None,
    };
    if let Some((c, h, w)) = chw {
        return Ok((Some(vec![h, w, c]), chw_to_hwc(&values, c, h * w)));
    }
    Ok((None, values))
}

/// Channel-first values (`c` planes of `pixels`) in channel-last order.
fn chw_to_hwc(values: &[f64], c: usize, pixels: usize) -> Vec<f64> {
    let mut hwc = vec![0.0; values.len()];
    for ch in 0..c {
        for i in 0..pixels {
            hwc[i * c + ch] = values[ch * pixels + i];
        }
    }
    hwc
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(shape: Vec<usize>) -> Tensor {
        Tensor::activation("x", DType::U8, shape)
    }

    fn load_text(text: &str, shape: Vec<usize>) -> Result<Activation> {
        let path = std::env::temp_dir().join(format!("frontnet-input-{}-{}.txt", std::process::id(), text.len()));
        std::fs::write(&path, text).unwrap_or_default();
        let r = load_input(&path, &tensor(shape));
        let _ = std::fs::remove_file(&path);
        r
    }

    #[test]
    fn dory_text_in_its_forms() {
        // Floats, several values a line, a `,\` continuation, no header.
        let a = load_text("1.000, 2.000,\\\n3.000,\n4,\n", vec![2, 2, 1]).unwrap();
        assert_eq!(a.values, Values::Int(vec![1, 2, 3, 4]));
        // A channel-first header is transposed to the model's HWC.
        let chw = "# input (shape [2, 1, 3]),\n1.0,\n2.0,\n3.0,\n10.0,\n20.0,\n30.0,\n";
        let a = load_text(chw, vec![1, 3, 2]).unwrap();
        assert_eq!(a.values, Values::Int(vec![1, 10, 2, 20, 3, 30]));
        let a = load_text(&chw.replace("[2, 1, 3]", "[1, 2, 1, 3]"), vec![1, 3, 2]).unwrap();
        assert_eq!(a.values, Values::Int(vec![1, 10, 2, 20, 3, 30]));
        // The model's own HWC header: as written.
        let a = load_text(&chw.replace("[2, 1, 3]", "[1, 3, 2]"), vec![1, 3, 2]).unwrap();
        assert_eq!(a.values, Values::Int(vec![1, 2, 3, 10, 20, 30]));
        // A header that fits neither is named.
        let e = load_text(&chw.replace("[2, 1, 3]", "[3, 2, 1]"), vec![1, 3, 2]).unwrap_err().to_string();
        assert!(e.contains("[3, 2, 1]") && e.contains("[1, 3, 2]"), "{e}");
        assert!(load_text("1.0,\nx,\n", vec![2, 1, 1]).unwrap_err().to_string().contains("line 2"));
    }
}
