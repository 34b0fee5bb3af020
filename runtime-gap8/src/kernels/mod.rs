//! The integer tile kernels, each one core's share of a call on L1 (`core` of `team`), reached
//! through the call's [`SharedL1`] view (why that is sound: `crate::shared`). `Network` forks
//! them over the layer's cores through its `Platform`.

pub mod arith;
pub mod conv;
pub mod dot;
pub mod elementwise;
pub mod linear;
pub mod pool;

use crate::shared::SharedL1;

/// The little-endian int32 at `at`.
#[inline(always)]
fn i32_at(l1: &SharedL1<'_>, at: usize) -> i32 {
    arith::read_i32(l1.read(at, 4), 0)
}

/// The little-endian signed integer of `width` bytes (1, 4 or 8) at `at`.
#[inline(always)]
fn int_at(l1: &SharedL1<'_>, at: usize, width: u32) -> i64 {
    let n = match width {
        1 | 4 => width as usize,
        _ => 8,
    };
    arith::read_int(l1.read(at, n), 0, width)
}
