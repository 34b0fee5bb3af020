//! The GAP8 runtime of frontnet-compile, as a `#![no_std]` crate: the integer tile kernels
//! (the same algorithm and arithmetic as the C kernels in `c/`), a `Platform` trait for what
//! differs per target, and `Network`, which runs a DeployPlan's steps — written by the Rust
//! backend as `static` tables of [`args`] — on a platform. No allocation, and no floats on
//! the run path (the dequantization after it has them).
//!
//! Platforms: [`platform::InTurn`] (memories the caller owns, cores in turn: the host and bare
//! metal), `threads::Threads` (feature `std`: the host, each core a thread), `pmsis::Pmsis`
//! (feature `pmsis`: GAP8, through the C platform layer `c/fn_pmsis.c` over PMSIS) and
//! `qemu_virt` (bare-metal RV32 on QEMU's `virt` machine: UART, exit, instruction counter).
//! Feature `xpulpv2`: the dot products as the GAP8 cores' `pv.sdotusp.b` (an emulation of it
//! off RISC-V, so the SIMD loops are tested on the host).
//!
//! The kernels index L1 by the plan's offsets; `Network::new` checks once that every kernel
//! call's and transfer's bytes lie inside the memories the platform has, so on a plan it
//! accepted no index on the run path is out of range.
#![no_std]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

#[cfg(feature = "std")]
extern crate std;

pub mod abi;
pub mod args;
pub mod input;
pub mod kernels;
pub mod math;
pub mod network;
pub mod output;
pub mod platform;
#[cfg(feature = "pmsis")]
pub mod pmsis;
#[cfg(all(target_arch = "riscv32", target_os = "none"))]
pub mod qemu_virt;
pub mod shared;
#[cfg(feature = "std")]
pub mod threads;

/// DORY's checksum of a buffer: the wrapping 32-bit sum of its bytes, each read as unsigned.
#[inline]
pub fn byte_sum(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0u32, |acc, &b| acc.wrapping_add(b as u32))
}

/// zlib's CRC-32 table (the reflected polynomial 0xEDB88320), built at compile time.
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut b = 0;
        while b < 8 {
            c = (c >> 1) ^ (0xEDB8_8320 & 0u32.wrapping_sub(c & 1));
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// Feeds `bytes` to a CRC-32 register (start from `!0`, finish with `!`).
pub fn crc32_update(crc: u32, bytes: &[u8]) -> u32 {
    bytes.iter().fold(crc, |c, &b| (c >> 8) ^ CRC_TABLE[((c ^ u32::from(b)) & 0xff) as usize])
}

/// CRC-32 as zlib computes it.
pub fn crc32(bytes: &[u8]) -> u32 {
    !crc32_update(!0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_sum_is_unsigned_and_wraps() {
        assert_eq!(byte_sum(&[0xff, 0x01]), 256);
        assert_eq!(byte_sum(&(-78690i32).to_le_bytes()), 0x9e + 0xcc + 0xfe + 0xff);
    }

    #[test]
    fn crc32_is_zlibs() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }
}
