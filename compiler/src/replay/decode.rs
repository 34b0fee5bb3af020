//! Camera messages to grey images: `foxglove.RawImage` and `foxglove.CompressedImage` in
//! protobuf and JSON encodings, ROS 2 `sensor_msgs/msg/Image` and
//! `sensor_msgs/msg/CompressedImage` in CDR — the layouts of the Foxglove schemas and the ROS
//! message definitions, field by field.

use base64::Engine;

use crate::front::onnx::proto::{Field, Reader};

/// A grey image, row-major, one byte per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

/// What a camera message says of itself besides its pixels: when the camera took it and in
/// which frame of reference (both absent from a folder's images and from a header left empty).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SourceHeader {
    /// The message's own timestamp, ns since the epoch (a negative one is left out).
    pub stamp_ns: Option<u64>,
    /// The message's `frame_id`; empty when it has none.
    pub frame_id: String,
}

impl SourceHeader {
    fn from_parts(sec: i64, nsec: i64, frame_id: String) -> Self {
        let stamp_ns = u64::try_from(sec)
            .ok()
            .zip(u64::try_from(nsec).ok())
            .and_then(|(s, n)| s.checked_mul(1_000_000_000).and_then(|s| s.checked_add(n)));
        SourceHeader { stamp_ns, frame_id }
    }
}

/// A decoded camera message.
pub type Decoded = (Image, SourceHeader);

/// A message that does not decode as its schema says: what is wrong with it (the caller names the
/// message).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct MessageError(pub String);

impl From<String> for MessageError {
    fn from(s: String) -> Self {
        MessageError(s)
    }
}

impl From<MessageError> for String {
    fn from(e: MessageError) -> String {
        e.0
    }
}

/// The image schemas this reader knows, by MCAP schema name.
pub fn is_image_schema(name: &str) -> bool {
    matches!(
        name,
        "foxglove.RawImage" | "foxglove.CompressedImage" | "sensor_msgs/msg/Image" | "sensor_msgs/msg/CompressedImage"
    )
}

/// The image, timestamp and frame of one message of schema `schema` and message encoding `encoding`.
pub fn decode(schema: &str, encoding: &str, data: &[u8]) -> Result<Decoded, MessageError> {
    let decoded = match (schema, encoding) {
        ("foxglove.RawImage", "protobuf") => raw_protobuf(data),
        ("foxglove.CompressedImage", "protobuf") => compressed_protobuf(data),
        ("foxglove.RawImage", "json") => raw_json(data),
        ("foxglove.CompressedImage", "json") => compressed_json(data),
        ("sensor_msgs/msg/Image", "cdr") => raw_cdr(data),
        ("sensor_msgs/msg/CompressedImage", "cdr") => compressed_cdr(data),
        _ => {
            Err(format!("{schema} in {encoding} encoding is not read (protobuf and json for foxglove, cdr for ROS 2)"))
        }
    };
    Ok(decoded?)
}

/// Pixels of a raw image in `encoding` with rows of `step` bytes, as grey. Colour is converted
/// with ITU-R BT.601 luma weights, `(299 R + 587 G + 114 B + 500) / 1000`.
pub(crate) fn raw_to_grey(width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> Result<Image, String> {
    // (bytes per pixel, offsets of R, G, B; None for grey)
    let (bpp, rgb): (usize, Option<[usize; 3]>) = match encoding {
        "mono8" | "8UC1" => (1, None),
        "rgb8" => (3, Some([0, 1, 2])),
        "bgr8" | "8UC3" => (3, Some([2, 1, 0])),
        "rgba8" => (4, Some([0, 1, 2])),
        "bgra8" | "8UC4" => (4, Some([2, 1, 0])),
        other => {
            return Err(format!(
                "image encoding '{other}' is not read (mono8/8UC1, rgb8, bgr8/8UC3, rgba8, bgra8/8UC4 are)"
            ));
        }
    };
    let (w, h) = (width as usize, height as usize);
    let row = w.checked_mul(bpp).ok_or("the image width overflows")?;
    let step = if step == 0 { row } else { step as usize };
    let needed =
        step.checked_mul(h.saturating_sub(1)).and_then(|n| n.checked_add(row)).ok_or("the image size overflows")?;
    if step < row || (h > 0 && data.len() < needed) {
        return Err(format!(
            "a {width}x{height} {encoding} image with rows of {step} B needs {needed} B, the message has {}",
            data.len()
        ));
    }
    let mut pixels = Vec::with_capacity(w * h);
    for r in 0..h {
        let line = &data[r * step..r * step + row];
        match rgb {
            None => pixels.extend_from_slice(line),
            Some([ri, gi, bi]) => pixels.extend(line.chunks_exact(bpp).map(|p| {
                let y = 299 * u32::from(p[ri]) + 587 * u32::from(p[gi]) + 114 * u32::from(p[bi]) + 500;
                (y / 1000) as u8
            })),
        }
    }
    Ok(Image { width, height, pixels })
}

/// The most pixels a compressed frame may declare: its header is checked before anything is
/// decoded (a 791-byte JPEG can claim 65500×65500).
pub const IMAGE_PIXEL_LIMIT: u64 = 64 << 20;

fn check_pixels(what: &str, width: u64, height: u64) -> Result<(), String> {
    if width * height > IMAGE_PIXEL_LIMIT {
        return Err(format!(
            "is a {what} declaring {width}x{height} pixels, more than the {IMAGE_PIXEL_LIMIT} a frame may have"
        ));
    }
    Ok(())
}

/// A PNG or JPEG as grey (colour converted as [`raw_to_grey`] does).
pub fn compressed_to_grey(format: &str, data: &[u8]) -> Result<Image, MessageError> {
    Ok(compressed_grey(format, data)?)
}

fn compressed_grey(format: &str, data: &[u8]) -> Result<Image, String> {
    let f = format.to_ascii_lowercase();
    if f.contains("png") {
        png_to_grey(data)
    } else if f.contains("jpeg") || f.contains("jpg") {
        jpeg_to_grey(data)
    } else {
        Err(format!("compressed image format '{format}' is not read (png, jpeg are)"))
    }
}

fn png_to_grey(data: &[u8]) -> Result<Image, String> {
    // Four bytes a pixel at most after expansion: the decoder refuses more than that itself.
    let limits = png::Limits { bytes: (4 * IMAGE_PIXEL_LIMIT) as usize };
    let mut decoder = png::Decoder::new_with_limits(std::io::Cursor::new(data), limits);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| format!("not a readable PNG: {e}"))?;
    let header = reader.info();
    check_pixels("PNG", u64::from(header.width), u64::from(header.height))?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or("the PNG is too large")?];
    let info = reader.next_frame(&mut buf).map_err(|e| format!("not a readable PNG: {e}"))?;
    let encoding = match info.color_type {
        png::ColorType::Grayscale => "mono8",
        png::ColorType::Rgb => "rgb8",
        png::ColorType::Rgba => "rgba8",
        png::ColorType::GrayscaleAlpha => {
            let grey: Vec<u8> = buf[..info.buffer_size()].chunks_exact(2).map(|p| p[0]).collect();
            return raw_to_grey(info.width, info.height, "mono8", info.width, &grey);
        }
        png::ColorType::Indexed => return Err("an indexed PNG was not expanded".into()),
    };
    raw_to_grey(info.width, info.height, encoding, info.line_size as u32, &buf[..info.buffer_size()])
}

fn jpeg_to_grey(data: &[u8]) -> Result<Image, String> {
    let mut decoder = jpeg_decoder::Decoder::new(std::io::Cursor::new(data));
    decoder.read_info().map_err(|e| format!("not a readable JPEG: {e}"))?;
    let header = decoder.info().ok_or("a JPEG without a frame header")?;
    check_pixels("JPEG", u64::from(header.width), u64::from(header.height))?;
    let pixels = decoder.decode().map_err(|e| format!("not a readable JPEG: {e}"))?;
    let info = decoder.info().ok_or("a JPEG without a frame header")?;
    let (w, h) = (u32::from(info.width), u32::from(info.height));
    match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => raw_to_grey(w, h, "mono8", w, &pixels),
        jpeg_decoder::PixelFormat::RGB24 => raw_to_grey(w, h, "rgb8", 3 * w, &pixels),
        other => Err(format!("JPEG pixel format {other:?} is not read (grey and RGB are)")),
    }
}

fn bytes_of<'a>(f: &Field<'a>, what: &str) -> Result<&'a [u8], String> {
    match f {
        Field::Bytes(b) => Ok(b),
        _ => Err(format!("{what}: expected bytes")),
    }
}

/// A fixed32 field (the current Foxglove schema) or a varint (older ones).
fn unsigned(f: &Field, what: &str) -> Result<u32, String> {
    match f {
        Field::Fixed32(b) => Ok(u32::from_le_bytes(*b)),
        Field::Varint(v) => u32::try_from(*v).map_err(|_| format!("{what} {v} does not fit 32 bits")),
        _ => Err(format!("{what}: expected a number")),
    }
}

fn text(f: &Field, what: &str) -> Result<String, String> {
    String::from_utf8(bytes_of(f, what)?.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
}

/// foxglove.RawImage: timestamp 1, width 2, height 3, encoding 4, step 5, data 6, frame_id 7.
fn raw_protobuf(data: &[u8]) -> Result<Decoded, String> {
    let mut r = Reader::new(data, "foxglove.RawImage");
    let (mut w, mut h, mut step, mut encoding, mut pixels) = (0, 0, 0, String::new(), &[][..]);
    let (mut stamp, mut frame_id) = ((0, 0), String::new());
    while let Some((n, f)) = r.next().map_err(|e| e.0)? {
        match n {
            1 => stamp = protobuf_timestamp(&f)?,
            7 => frame_id = text(&f, "frame_id")?,
            2 => w = unsigned(&f, "width")?,
            3 => h = unsigned(&f, "height")?,
            4 => encoding = text(&f, "encoding")?,
            5 => step = unsigned(&f, "step")?,
            6 => pixels = bytes_of(&f, "data")?,
            _ => {}
        }
    }
    Ok((raw_to_grey(w, h, &encoding, step, pixels)?, SourceHeader::from_parts(stamp.0, stamp.1, frame_id)))
}

/// A google.protobuf.Timestamp: seconds 1 (int64), nanos 2 (int32), as (sec, nsec).
fn protobuf_timestamp(f: &Field) -> Result<(i64, i64), String> {
    let mut r = Reader::new(bytes_of(f, "timestamp")?, "google.protobuf.Timestamp");
    let (mut sec, mut nsec) = (0, 0);
    while let Some((n, f)) = r.next().map_err(|e| e.0)? {
        // int64 and int32 varints carry negative numbers in two's complement.
        match (n, f) {
            (1, Field::Varint(v)) => sec = v as i64,
            (2, Field::Varint(v)) => nsec = i64::from(v as i32),
            (1 | 2, _) => return Err("timestamp: expected varint seconds and nanos".into()),
            _ => {}
        }
    }
    Ok((sec, nsec))
}

/// foxglove.CompressedImage: timestamp 1, data 2, format 3, frame_id 4.
fn compressed_protobuf(data: &[u8]) -> Result<Decoded, String> {
    let mut r = Reader::new(data, "foxglove.CompressedImage");
    let (mut format, mut bytes) = (String::new(), &[][..]);
    let (mut stamp, mut frame_id) = ((0, 0), String::new());
    while let Some((n, f)) = r.next().map_err(|e| e.0)? {
        match n {
            1 => stamp = protobuf_timestamp(&f)?,
            2 => bytes = bytes_of(&f, "data")?,
            3 => format = text(&f, "format")?,
            4 => frame_id = text(&f, "frame_id")?,
            _ => {}
        }
    }
    Ok((compressed_to_grey(&format, bytes)?, SourceHeader::from_parts(stamp.0, stamp.1, frame_id)))
}

fn json_of(data: &[u8]) -> Result<serde_json::Value, String> {
    serde_json::from_slice(data).map_err(|e| format!("not JSON: {e}"))
}

/// Bytes in Foxglove's JSON encoding: a base64 string (or, leniently, an array of numbers).
fn json_bytes(v: &serde_json::Value, what: &str) -> Result<Vec<u8>, String> {
    match v {
        serde_json::Value::String(s) => {
            base64::engine::general_purpose::STANDARD.decode(s).map_err(|e| format!("{what}: not base64: {e}"))
        }
        serde_json::Value::Array(a) => a
            .iter()
            .map(|x| x.as_u64().and_then(|b| u8::try_from(b).ok()).ok_or_else(|| format!("{what}: not a byte array")))
            .collect(),
        _ => Err(format!("{what}: expected a base64 string")),
    }
}

fn json_u32(v: &serde_json::Value, key: &str) -> Result<u32, String> {
    v.get(key)
        .and_then(serde_json::Value::as_u64)
        .and_then(|x| u32::try_from(x).ok())
        .ok_or(format!("no '{key}' number"))
}

/// Foxglove's JSON header fields: `timestamp` as `{sec, nsec}`, `frame_id` a string (both optional).
fn json_header(v: &serde_json::Value) -> Result<SourceHeader, String> {
    let frame_id = match v.get("frame_id") {
        None => String::new(),
        Some(f) => f.as_str().ok_or("'frame_id' is not a string")?.to_string(),
    };
    let Some(t) = v.get("timestamp") else { return Ok(SourceHeader { stamp_ns: None, frame_id }) };
    let part =
        |k: &str| t.get(k).and_then(serde_json::Value::as_i64).ok_or(format!("'timestamp' has no '{k}' integer"));
    Ok(SourceHeader::from_parts(part("sec")?, part("nsec")?, frame_id))
}

fn raw_json(data: &[u8]) -> Result<Decoded, String> {
    let v = json_of(data)?;
    let encoding = v.get("encoding").and_then(|e| e.as_str()).ok_or("no 'encoding' string")?;
    let pixels = json_bytes(v.get("data").unwrap_or(&serde_json::Value::Null), "data")?;
    let step = v.get("step").and_then(serde_json::Value::as_u64).unwrap_or(0) as u32;
    let image = raw_to_grey(json_u32(&v, "width")?, json_u32(&v, "height")?, encoding, step, &pixels)?;
    Ok((image, json_header(&v)?))
}

fn compressed_json(data: &[u8]) -> Result<Decoded, String> {
    let v = json_of(data)?;
    let format = v.get("format").and_then(|e| e.as_str()).ok_or("no 'format' string")?;
    let image = compressed_to_grey(format, &json_bytes(v.get("data").unwrap_or(&serde_json::Value::Null), "data")?)?;
    Ok((image, json_header(&v)?))
}

/// A CDR (XCDR1) stream: the 4-byte encapsulation header, then fields aligned to their size
/// from the end of that header.
pub(super) struct Cdr<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    pub(super) fn new(buf: &'a [u8]) -> Result<Self, String> {
        let little = match buf.get(..2) {
            Some([0, 1]) | Some([0, 3]) => true,
            Some([0, 0]) | Some([0, 2]) => false,
            _ => return Err("not CDR: the encapsulation header is missing or unknown".into()),
        };
        Ok(Cdr { buf, pos: 4, little })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len()).ok_or("the CDR message is truncated")?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    /// Skips to the next multiple of `n` from the end of the encapsulation header.
    fn align(&mut self, n: usize) -> Result<(), String> {
        let pad = (n - (self.pos - 4) % n) % n;
        self.take(pad).map(|_| ())
    }

    fn u32(&mut self) -> Result<u32, String> {
        self.align(4)?;
        let b: [u8; 4] = self.take(4)?.try_into().map_err(|_| "short u32")?;
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    pub(super) fn f64(&mut self) -> Result<f64, String> {
        self.align(8)?;
        let b: [u8; 8] = self.take(8)?.try_into().map_err(|_| "short f64")?;
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let bytes = self.take(n)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec()).map_err(|_| "a CDR string is not UTF-8".to_string())
    }

    fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    /// std_msgs/Header: stamp (builtin_interfaces/Time: int32 sec, uint32 nanosec), frame_id.
    pub(super) fn header(&mut self) -> Result<SourceHeader, String> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        let frame_id = self.string()?;
        Ok(SourceHeader::from_parts(i64::from(sec), i64::from(nanosec), frame_id))
    }
}

/// sensor_msgs/msg/Image: header, height, width, encoding, is_bigendian, step, data.
fn raw_cdr(data: &[u8]) -> Result<Decoded, String> {
    let mut c = Cdr::new(data)?;
    let header = c.header()?;
    let (height, width) = (c.u32()?, c.u32()?);
    let encoding = c.string()?;
    c.u8()?;
    let step = c.u32()?;
    Ok((raw_to_grey(width, height, &encoding, step, c.bytes()?)?, header))
}

/// sensor_msgs/msg/CompressedImage: header, format, data.
fn compressed_cdr(data: &[u8]) -> Result<Decoded, String> {
    let mut c = Cdr::new(data)?;
    let header = c.header()?;
    let format = c.string()?;
    Ok((compressed_to_grey(&format, c.bytes()?)?, header))
}

#[cfg(test)]
mod tests {
    use super::{SourceHeader, decode, raw_to_grey};

    /// A protobuf length-delimited field.
    fn bytes_field(n: u8, b: &[u8]) -> Vec<u8> {
        let mut v = vec![n << 3 | 2, b.len() as u8];
        v.extend_from_slice(b);
        v
    }

    #[test]
    fn the_source_header_is_read_in_every_encoding() {
        let want = SourceHeader { stamp_ns: Some(1_700_000_000_000_000_007), frame_id: "himax".into() };
        // google.protobuf.Timestamp { seconds: 1700000000, nanos: 7 }
        let mut stamp = vec![1 << 3];
        let mut s = 1_700_000_000u64;
        while s >= 0x80 {
            stamp.push((s as u8) | 0x80);
            s >>= 7;
        }
        stamp.extend([s as u8, 2 << 3, 7]);
        let mut raw = bytes_field(1, &stamp);
        raw.extend([2 << 3, 1, 3 << 3, 1]);
        raw.extend(bytes_field(4, b"mono8"));
        raw.extend(bytes_field(6, &[42]));
        raw.extend(bytes_field(7, b"himax"));
        let (img, header) = decode("foxglove.RawImage", "protobuf", &raw).unwrap();
        assert_eq!((img.pixels, header), (vec![42], want.clone()));
        // sensor_msgs/msg/Image in little-endian CDR: stamp, frame_id, 1x1 mono8.
        let mut cdr = vec![0, 1, 0, 0];
        cdr.extend(1_700_000_000u32.to_le_bytes());
        cdr.extend(7u32.to_le_bytes());
        cdr.extend(6u32.to_le_bytes());
        cdr.extend(b"himax\0\0\0"); // 6 bytes and 2 of padding
        cdr.extend(1u32.to_le_bytes());
        cdr.extend(1u32.to_le_bytes());
        cdr.extend(6u32.to_le_bytes());
        cdr.extend(b"mono8\0");
        cdr.extend([0, 0]); // is_bigendian, then padding to the step's 4-byte alignment
        cdr.extend(1u32.to_le_bytes());
        cdr.extend(1u32.to_le_bytes());
        cdr.push(42);
        let (img, header) = decode("sensor_msgs/msg/Image", "cdr", &cdr).unwrap();
        assert_eq!((img.pixels, header), (vec![42], want.clone()));
        let json = br#"{"timestamp": {"sec": 1700000000, "nsec": 7}, "frame_id": "himax", "width": 1, "height": 1,
            "encoding": "mono8", "step": 1, "data": "Kg=="}"#;
        let (img, header) = decode("foxglove.RawImage", "json", json).unwrap();
        assert_eq!((img.pixels, header), (vec![42], want));
        // No header, or a time before the epoch: no stamp (the log time stands in).
        let bare = br#"{"width": 1, "height": 1, "encoding": "mono8", "data": "Kg=="}"#;
        assert_eq!(decode("foxglove.RawImage", "json", bare).unwrap().1, SourceHeader::default());
        let early =
            br#"{"timestamp": {"sec": -1, "nsec": 0}, "width": 1, "height": 1, "encoding": "mono8", "data": "Kg=="}"#;
        assert_eq!(decode("foxglove.RawImage", "json", early).unwrap().1.stamp_ns, None);
        let wrong = br#"{"timestamp": {"sec": 1}, "width": 1, "height": 1, "encoding": "mono8", "data": "Kg=="}"#;
        assert!(decode("foxglove.RawImage", "json", wrong).unwrap_err().0.contains("'nsec'"));
    }

    #[test]
    fn colour_converts_with_bt601_weights_and_padded_rows_are_skipped() {
        let img = raw_to_grey(2, 1, "bgr8", 8, &[0, 0, 255, 255, 0, 0, 9, 9]).unwrap();
        assert_eq!(img.pixels, vec![76, 29]); // pure red, pure blue
        let grey = raw_to_grey(1, 2, "mono8", 2, &[7, 0, 8]).unwrap();
        assert_eq!(grey.pixels, vec![7, 8]);
        assert!(raw_to_grey(4, 4, "mono8", 4, &[0; 15]).unwrap_err().contains("needs 16 B"));
        assert!(raw_to_grey(1, 1, "yuv422", 2, &[0; 2]).unwrap_err().contains("'yuv422'"));
    }
}
