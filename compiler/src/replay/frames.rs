//! Camera frames from a recording (read by [`super::source`]: an MCAP file's image topic in file
//! order, or a folder of PGM/PNG images in file-name order, 30 frames a second from time 0), and
//! the crop and area-average scaling that fit them to the network's input.

use std::path::Path;

pub use super::decode::{Image, SourceHeader};
use crate::error::Result;

/// One camera frame and where it came from.
#[derive(Clone, Debug)]
pub struct Frame {
    pub topic: String,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    /// The camera message's own timestamp and frame (empty where it has none or did not decode).
    pub header: SourceHeader,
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

/// The frames of an MCAP recording held in memory, on `topic` (default: its only image topic),
/// in file order: [`super::source`]'s stream, collected (the fuzz targets read this way).
pub fn mcap_frames(path: &Path, bytes: &[u8], topic: Option<&str>) -> Result<Vec<Frame>> {
    use super::source::{McapChecks, Messages, choose_topic, survey};
    let messages = || Messages::new(path, std::io::Cursor::new(bytes), McapChecks::default());
    let found = survey(messages(), None)?;
    let chosen = choose_topic(path, &found.image_topics, topic)?;
    super::source::mcap_frames(messages(), chosen).collect()
}

/// A binary PGM (P5, 8-bit) through the `run` input reader.
pub(super) fn pgm(bytes: &[u8]) -> std::result::Result<Image, String> {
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
    // A power-of-two count (the common halving) divides by a shift: the per-pixel division
    // was a tenth of a 2,000-frame replay.
    let shift = count.is_power_of_two().then(|| count.trailing_zeros());
    let mean = |sum: u32| match shift {
        Some(s) => ((sum + count / 2) >> s) as u8,
        None => ((sum + count / 2) / count) as u8,
    };
    let mut pixels = Vec::with_capacity(w * h);
    // Row by row, each block's sum gathers in `sums` (one pass over the pixels, in order).
    let mut sums = vec![0u32; w];
    for by in 0..h {
        sums.fill(0);
        for row in img.pixels[by * n * src..].chunks(src).take(n) {
            if n == 2 {
                // Pairs, in a loop the compiler vectorises.
                for (sum, pair) in sums.iter_mut().zip(row[..w * 2].chunks_exact(2)) {
                    *sum += u32::from(pair[0]) + u32::from(pair[1]);
                }
            } else {
                for (sum, block) in sums.iter_mut().zip(row[..w * n].chunks_exact(n)) {
                    *sum += block.iter().map(|&p| u32::from(p)).sum::<u32>();
                }
            }
        }
        pixels.extend(sums.iter().map(|&sum| mean(sum)));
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

    /// Every block size (shifted or divided, pairs or general) against the definition, on
    /// extreme and mixed values.
    #[test]
    fn area_average_is_the_rounded_block_mean_for_every_scale() {
        let (w, h) = (25usize, 17usize);
        let pixels: Vec<u8> = (0..w * h).map(|i| if i % 7 == 0 { 255 } else { (i * 53 % 256) as u8 }).collect();
        let img = Image { width: w as u32, height: h as u32, pixels: pixels.clone() };
        for n in 2..=5usize {
            let out = area_average(&img, n as u32);
            let (bw, bh) = (w / n, h / n);
            assert_eq!((out.width as usize, out.height as usize), (bw, bh));
            for by in 0..bh {
                for bx in 0..bw {
                    let sum: u32 = (0..n * n).map(|i| u32::from(pixels[(by * n + i / n) * w + bx * n + i % n])).sum();
                    let count = (n * n) as u32;
                    assert_eq!(u32::from(out.pixels[by * bw + bx]), (sum + count / 2) / count, "n {n} ({by}, {bx})");
                }
            }
        }
    }
}
