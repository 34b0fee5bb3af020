//! The integer tile kernels, each one core's share of a call on the whole L1 (`core` of
//! `team`). `Network` forks them over the layer's cores through its `Platform`.

pub mod arith;
pub mod conv;
pub mod dot;
pub mod elementwise;
pub mod linear;
pub mod pool;
