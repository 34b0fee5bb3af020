//! Reader of QExport's `output_dequant.txt` (`FLOAT_X = INT_X * 2.46902e-05 + 1.02329e+00`).

use super::onnx::Dequant;
use crate::error::{CompileError, Result};

pub fn parse_output_dequant(text: &str, path: &str) -> Result<Dequant> {
    let mut d = Dequant::default();
    for (no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = || {
            CompileError::file(
                path,
                format!("line {}: expected 'NAME = INT_NAME * SCALE + OFFSET', found '{line}'", no + 1),
            )
        };
        let rhs = line.split_once('=').ok_or_else(bad)?.1;
        let (_, rest) = rhs.split_once('*').ok_or_else(bad)?;
        let (scale, offset) = match rest.split_once('+') {
            Some((s, o)) => (s, o.trim().to_string()),
            None => match rest.trim().split_once(" -") {
                Some((s, o)) => (s, format!("-{}", o.trim())),
                None => (rest, "0".to_string()),
            },
        };
        let num = |s: &str| s.trim().parse::<f32>().ok().filter(|v| v.is_finite()).ok_or_else(bad);
        d.scale.push(num(scale)?);
        d.offset.push(num(&offset)?);
    }
    if d.scale.is_empty() {
        return Err(CompileError::file(path, "no dequantization lines found"));
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_qexport_lines() {
        let d = parse_output_dequant(
            "FLOAT_X   = INT_X   * 2.46902e-05 + 1.02329e+00\nFLOAT_Y = INT_Y * 2e-05 + -3e-01\n",
            "f",
        )
        .unwrap();
        assert_eq!(d.scale, vec![2.46902e-05, 2e-05]);
        assert_eq!(d.offset, vec![1.02329, -0.3]);
    }

    #[test]
    fn rejects_garbage() {
        assert!(parse_output_dequant("hello", "f").is_err());
        assert!(parse_output_dequant("", "f").is_err());
    }
}
