//! `no_std` integer primitives of the GAP8 runtime.
//!
//! These are the arithmetic contracts every kernel (C or Rust, host or chip) must honour:
//! DORY/NEMO requantization and DORY's activation checksum. The C kernels and the PMSIS host
//! shim join this folder with the C backend (issue 6).
#![no_std]

/// DORY/NEMO requantization of one pre-activation: `clamp(v >> shift, min, max)`.
///
/// `v` is the 64-bit pre-activation (`κ·acc + λ` for a conv); the shift is arithmetic, so it
/// floors, as DORY's kernels do. Shifts of 64 or more saturate to the sign.
#[inline]
pub fn requantize(v: i64, shift: u32, min: i64, max: i64) -> i64 {
    let shifted = if shift >= 64 { v >> 63 } else { v >> shift };
    shifted.clamp(min, max)
}

/// DORY's checksum of a buffer: the wrapping 32-bit sum of its bytes, each read as unsigned.
#[inline]
pub fn byte_sum(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0u32, |acc, &b| acc.wrapping_add(b as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requantize_floors_and_clips() {
        assert_eq!(requantize(-1, 1, -128, 127), -1); // floor(-0.5) = -1
        assert_eq!(requantize(-1, 1, 0, 255), 0);
        assert_eq!(requantize(5 << 24, 24, 0, 255), 5);
        assert_eq!(requantize((300 << 24) + 7, 24, 0, 255), 255);
        assert_eq!(requantize(i64::MIN, 70, -128, 127), -1);
    }

    #[test]
    fn byte_sum_is_unsigned_and_wraps() {
        assert_eq!(byte_sum(&[0xff, 0x01]), 256);
        assert_eq!(byte_sum(&(-78690i32).to_le_bytes()), 0x9e + 0xcc + 0xfe + 0xff);
    }
}
