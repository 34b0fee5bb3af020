//! The GAP8 runtime: the C kernels and PMSIS platform layer the C backend copies into its
//! folders (`c/`), and, as a `no_std` crate, DORY's activation checksum that every runtime (C or
//! Rust, host or chip) computes alike.
#![no_std]

/// DORY's checksum of a buffer: the wrapping 32-bit sum of its bytes, each read as unsigned.
#[inline]
pub fn byte_sum(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0u32, |acc, &b| acc.wrapping_add(b as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_sum_is_unsigned_and_wraps() {
        assert_eq!(byte_sum(&[0xff, 0x01]), 256);
        assert_eq!(byte_sum(&(-78690i32).to_le_bytes()), 0x9e + 0xcc + 0xfe + 0xff);
    }
}
