//! The Rust backend: a self-contained Cargo package that runs a DeployPlan on the no_std
//! runtime-gap8 kernels — the plan's steps as `static` tables of the runtime's argument types,
//! the L2 and L3 memory images as files, a host and a bare-metal QEMU example, and a staticlib
//! with the C backend's `network.h` for gap_sdk firmware.

pub mod lower;
