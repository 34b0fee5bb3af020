//! The frame the examples read: a binary 8-bit PGM (P5) of the network's pixel count, or the
//! raw uint8 HWC bytes themselves — as the C build's `fn_io.c` takes them.

/// Why a file is not a frame of the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// A P5 header that is not `P5 width height maxval<=255` then the pixels.
    NotPgm,
    /// A PGM of another size: (width, height, pixel bytes present).
    PgmSize(u64, u64, usize),
    /// Neither a PGM nor exactly the frame's bytes: (bytes).
    NotRaw(usize),
}

impl FrameError {
    /// The error as the C build prints it, for a network of `expected` input bytes.
    pub fn describe(&self, f: &mut impl core::fmt::Write, expected: usize) -> core::fmt::Result {
        match *self {
            FrameError::NotPgm => write!(f, "not a binary 8-bit PGM (P5 width height maxval<=255, then the pixels)"),
            FrameError::PgmSize(w, h, n) => {
                write!(f, "the PGM is {w}x{h} with {n} pixel bytes, the network needs {expected} pixels")
            }
            FrameError::NotRaw(n) => {
                write!(f, "not a P5 PGM, and {n} bytes are not a raw frame of {expected} bytes (uint8, HWC)")
            }
        }
    }
}

/// A decimal header field after whitespace and comments.
fn field(buf: &[u8], at: &mut usize) -> Option<u64> {
    loop {
        while buf.get(*at).is_some_and(|b| b" \t\r\n".contains(b)) {
            *at += 1;
        }
        if buf.get(*at) == Some(&b'#') {
            while buf.get(*at).is_some_and(|&b| b != b'\n') {
                *at += 1;
            }
            continue;
        }
        break;
    }
    let start = *at;
    let mut v = 0u64;
    while let Some(d) = buf.get(*at).filter(|b| b.is_ascii_digit()) {
        v = v.saturating_mul(10).saturating_add(u64::from(d - b'0'));
        *at += 1;
    }
    (*at > start).then_some(v)
}

/// The frame's `expected` pixel bytes in `buf`.
pub fn parse_frame(buf: &[u8], expected: usize) -> Result<&[u8], FrameError> {
    if buf.starts_with(b"P5") {
        let mut at = 2;
        let (w, h, max) = (field(buf, &mut at), field(buf, &mut at), field(buf, &mut at));
        let (Some(w), Some(h), Some(max)) = (w, h, max) else { return Err(FrameError::NotPgm) };
        if w == 0 || h == 0 || max == 0 || max > 255 || at >= buf.len() {
            return Err(FrameError::NotPgm);
        }
        let pixels = &buf[at + 1..];
        if w.saturating_mul(h) != expected as u64 || pixels.len() < expected {
            return Err(FrameError::PgmSize(w, h, pixels.len()));
        }
        return Ok(&pixels[..expected]);
    }
    if buf.len() != expected {
        return Err(FrameError::NotRaw(buf.len()));
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_and_raw_frames() {
        assert_eq!(parse_frame(b"P5 2 2 255\n\x01\x02\x03\x04", 4), Ok(&b"\x01\x02\x03\x04"[..]));
        assert_eq!(parse_frame(b"P5\n# c\n2 2\n255\n\x01\x02\x03\x04", 4), Ok(&b"\x01\x02\x03\x04"[..]));
        assert_eq!(parse_frame(b"P5 2 3 255\n\x01\x02\x03\x04", 4), Err(FrameError::PgmSize(2, 3, 4)));
        assert_eq!(parse_frame(b"P5 2 2 256\n\x01\x02\x03\x04", 4), Err(FrameError::NotPgm));
        assert_eq!(parse_frame(b"\x01\x02\x03", 4), Err(FrameError::NotRaw(3)));
        assert_eq!(parse_frame(b"\x01\x02\x03\x04", 4), Ok(&b"\x01\x02\x03\x04"[..]));
    }
}
