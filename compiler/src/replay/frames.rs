//! Camera frames from a recording: an MCAP file (the image topic's messages, in log-time
//! order) or a folder of PGM/PNG images (file-name order, 30 frames a second from time 0), and
//! the crop and area-average scaling that fit them to the network's input.

use std::path::Path;

pub use super::decode::Image;
use super::decode::{compressed_to_grey, decode, is_image_schema};
use crate::error::{CompileError, Result};

/// One camera frame and where it came from.
#[derive(Clone, Debug)]
pub struct Frame {
    pub topic: String,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    /// The decoded image, or why it could not be decoded.
    pub image: std::result::Result<Image, ImageError>,
}

/// Why a frame's image could not be decoded: the format, field or size at fault, in words
/// (the decoders of several formats each say it their way).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ImageError(pub String);

/// Why a frame cannot be fitted to the network's input.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    #[error("the AI-deck preset needs an input width dividing 160, the network's is {0}")]
    PresetWidth(u32),
    #[error("is {width}x{height}, too small for the crop {},{},{},{}", crop[0], crop[1], crop[2], crop[3])]
    CropOutside { width: u32, height: u32, crop: [u32; 4] },
    #[error("is {width}x{height}, the preset's camera frame is {}x{}", frame[0], frame[1])]
    PresetFrame { width: u32, height: u32, frame: [u32; 2] },
}

/// Runs `read` over the mcap crate's reader so that a panic inside the crate becomes an error
/// naming the file: mcap 0.26 overflows on some corrupt record lengths inside a chunk (found by
/// fuzzing). The panic hook is silenced meanwhile, so nothing but the error is printed.
pub(super) fn guarded<T>(path: &Path, read: impl FnOnce() -> Result<T>) -> Result<T> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(read));
    std::panic::set_hook(hook);
    result.unwrap_or_else(|_| {
        Err(CompileError::file(
            path.display(),
            "corrupt MCAP: a record's length runs past its data (the mcap reader failed)",
        ))
    })
}

/// Frames of an MCAP recording on `topic` (default: its only image topic).
pub fn mcap_frames(path: &Path, bytes: &[u8], topic: Option<&str>) -> Result<Vec<Frame>> {
    guarded(path, || read_frames(path, bytes, topic))
}

fn read_frames(path: &Path, bytes: &[u8], topic: Option<&str>) -> Result<Vec<Frame>> {
    let bad = |m: String| CompileError::file(path.display(), m);
    let stream = || mcap::MessageStream::new(bytes).map_err(|e| bad(format!("not a readable MCAP file: {e}")));
    // The image topics, in the order their channels appear.
    let mut topics: Vec<(String, String)> = Vec::new();
    for m in stream()? {
        let m = m.map_err(|e| bad(format!("MCAP read error: {e}")))?;
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        if is_image_schema(schema) && !topics.iter().any(|(t, _)| *t == m.channel.topic) {
            topics.push((m.channel.topic.clone(), schema.to_string()));
        }
    }
    let listed = || topics.iter().map(|(t, s)| format!("{t} ({s})")).collect::<Vec<_>>().join(", ");
    let chosen = match topic {
        Some(t) if topics.iter().any(|(x, _)| x == t) => t.to_string(),
        Some(t) => return Err(bad(format!("no image topic '{t}' (image topics: {})", listed()))),
        None => match topics.as_slice() {
            [(t, _)] => t.clone(),
            [] => {
                return Err(bad(
                    "no image topic (foxglove.RawImage, foxglove.CompressedImage, sensor_msgs/msg/Image, \
                     sensor_msgs/msg/CompressedImage)"
                        .into(),
                ));
            }
            _ => return Err(bad(format!("several image topics, choose one with --topic: {}", listed()))),
        },
    };
    let mut frames = Vec::new();
    for m in stream()? {
        let m = m.map_err(|e| bad(format!("MCAP read error: {e}")))?;
        if m.channel.topic != chosen {
            continue;
        }
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        frames.push(Frame {
            topic: chosen.clone(),
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            image: decode(schema, &m.channel.message_encoding, &m.data).map_err(ImageError),
        });
    }
    // Log-time order (chunks may overlap); ties keep file order.
    frames.sort_by_key(|f| f.log_time);
    Ok(frames)
}

/// Nanoseconds between a folder's frames.
const FOLDER_FRAME_NS: u64 = 33_333_333;

/// The PGM and PNG images of a folder, in file-name order.
pub fn folder_frames(dir: &Path) -> Result<Vec<Frame>> {
    let entries = std::fs::read_dir(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot read: {e}")))?;
    // An entry the folder cannot list is an error, not a frame silently left out.
    let paths = entries
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<std::path::PathBuf>>>()
        .map_err(|e| CompileError::file(dir.display(), format!("cannot read: {e}")))?;
    let mut files: Vec<std::path::PathBuf> = paths
        .into_iter()
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "pgm" | "png"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(CompileError::file(dir.display(), "no .pgm or .png images"));
    }
    let mut frames = Vec::new();
    for (k, file) in files.iter().enumerate() {
        let bytes = std::fs::read(file).map_err(|e| CompileError::file(file.display(), format!("cannot read: {e}")))?;
        let is_png = file.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("png"));
        let image = if is_png { compressed_to_grey("png", &bytes) } else { pgm(&bytes) }.map_err(ImageError);
        let t = k as u64 * FOLDER_FRAME_NS;
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
        frames.push(Frame { topic: name, sequence: k as u32, log_time: t, publish_time: t, image });
    }
    Ok(frames)
}

/// A binary PGM (P5, 8-bit) through the `run` input reader.
fn pgm(bytes: &[u8]) -> std::result::Result<Image, String> {
    let (w, h, pixels) = frontnet_runtime_host::input::parse_pgm(bytes).map_err(|e| e.to_string())?;
    Ok(Image { width: w as u32, height: h as u32, pixels })
}

/// How frames are fitted to the network's input: a crop, then an area-average downscale, then
/// the top rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Fit {
    /// The camera frame's size a preset is made for (width, height): any other is refused.
    pub frame: Option<[u32; 2]>,
    pub crop: Option<[u32; 4]>,
    pub scale: u32,
    pub top_rows: Option<u32>,
}

/// The HM01B0's half-mode frame (width, height) the AI-deck application reads.
const AIDECK_FRAME: [u32; 2] = [162, 162];

impl Fit {
    /// The AI-deck's own preprocessing for an input `width` wide and `height` high: the
    /// HM01B0's 162×162 half-mode frame cropped to 160×160 at (1, 1), scaled by 160 / width,
    /// the network reading the top `height` rows.
    pub fn aideck(width: u32, height: u32) -> std::result::Result<Fit, FitError> {
        if width == 0 || 160 % width != 0 {
            return Err(FitError::PresetWidth(width));
        }
        Ok(Fit { frame: Some(AIDECK_FRAME), crop: Some([1, 1, 160, 160]), scale: 160 / width, top_rows: Some(height) })
    }

    pub fn apply(&self, img: &Image) -> std::result::Result<Image, FitError> {
        if let Some(frame) = self.frame.filter(|&f| f != [img.width, img.height]) {
            return Err(FitError::PresetFrame { width: img.width, height: img.height, frame });
        }
        let mut img = img.clone();
        if let Some([x, y, w, h]) = self.crop {
            if u64::from(x) + u64::from(w) > u64::from(img.width) || u64::from(y) + u64::from(h) > u64::from(img.height)
            {
                return Err(FitError::CropOutside { width: img.width, height: img.height, crop: [x, y, w, h] });
            }
            let src = img.width as usize;
            let pixels = (y..y + h)
                .flat_map(|r| img.pixels[r as usize * src + x as usize..r as usize * src + (x + w) as usize].to_vec())
                .collect();
            img = Image { width: w, height: h, pixels };
        }
        if self.scale > 1 {
            img = area_average(&img, self.scale);
        }
        if let Some(rows) = self.top_rows.filter(|&r| r < img.height) {
            img.pixels.truncate(rows as usize * img.width as usize);
            img.height = rows;
        }
        Ok(img)
    }
}

/// Each `n`×`n` block's mean, rounded half up (a partial block at the edge is dropped).
fn area_average(img: &Image, n: u32) -> Image {
    let (w, h) = (img.width / n, img.height / n);
    let (n, src) = (n as usize, img.width as usize);
    let (w, h) = (w as usize, h as usize);
    let count = (n * n) as u32;
    let mut pixels = Vec::with_capacity(w * h);
    // Row by row, each block's sum gathers in `sums` (one pass over the pixels, in order).
    let mut sums = vec![0u32; w];
    for by in 0..h {
        sums.fill(0);
        for row in img.pixels[by * n * src..].chunks(src).take(n) {
            for (sum, block) in sums.iter_mut().zip(row[..w * n].chunks_exact(n)) {
                *sum += block.iter().map(|&p| u32::from(p)).sum::<u32>();
            }
        }
        pixels.extend(sums.iter().map(|&sum| ((sum + count / 2) / count) as u8));
    }
    Image { width: w as u32, height: h as u32, pixels }
}

#[cfg(test)]
mod tests {
    use super::{Fit, Image, area_average};

    #[test]
    fn the_aideck_preset_crops_scales_and_keeps_the_top_rows() {
        let pixels = (0..162u32 * 162).map(|i| (i % 162) as u8).collect();
        let frame = Image { width: 162, height: 162, pixels };
        let half = Fit::aideck(80, 48).unwrap().apply(&frame).unwrap();
        assert_eq!((half.width, half.height), (80, 48));
        // Columns 1 and 2 average to 1.5, rounded to 2.
        assert_eq!(half.pixels[0], 2);
        let full = Fit::aideck(160, 96).unwrap().apply(&frame).unwrap();
        assert_eq!((full.width, full.height, full.pixels[0]), (160, 96, 1));
        assert!(Fit::aideck(70, 48).is_err());
        let wrong = Image { width: 160, height: 160, pixels: vec![0; 160 * 160] };
        assert!(Fit::aideck(160, 96).unwrap().apply(&wrong).unwrap_err().to_string().contains("162x162"));
    }

    #[test]
    fn area_average_drops_partial_blocks_and_rounds_half_up() {
        // 7x5 with n = 2: 3x2 blocks; the last column and row are dropped.
        let pixels: Vec<u8> = (0..35u32).map(|i| (i * 37 % 256) as u8).collect();
        let img = Image { width: 7, height: 5, pixels: pixels.clone() };
        let out = area_average(&img, 2);
        assert_eq!((out.width, out.height), (3, 2));
        for by in 0..2 {
            for bx in 0..3 {
                let at = |y: usize, x: usize| u32::from(pixels[y * 7 + x]);
                let sum =
                    at(2 * by, 2 * bx) + at(2 * by, 2 * bx + 1) + at(2 * by + 1, 2 * bx) + at(2 * by + 1, 2 * bx + 1);
                assert_eq!(u32::from(out.pixels[by * 3 + bx]), (sum + 2) / 4, "block ({by}, {bx})");
            }
        }
    }
}
