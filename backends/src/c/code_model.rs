//! The emitted C's size on the chip without compiling it: what the network's objects take
//! besides the plan's L2 array (`fn_l2`, whose size is the plan's own), as the sum of bytes
//! known exactly from the plan (strings, L1 constant blobs, the dequantization tables) and
//! counts of what `network.c` emits (layers, transfers with their waits, kernel calls by kind, …) times
//! bytes per item fitted to rv32imc -O3 builds of many plans (`code_model_fit.rs`, made by
//! `cargo run --release -p frontnet-tests --bin fit-code-model`). Planning reserves the
//! estimate plus the fit's largest error, so that a plan is never short of the code it emits;
//! `--measure-code` compiles instead (code_size.rs).

use frontnet_ir::DType;
use frontnet_ir::plan::{CodeEstimate, DeployPlan, Engine, Kernel, Level, Step};

use super::code_model_fit as fit;

/// The counted features, in the fit's order (each the number of times `network.c` or the
/// fixed sources' configuration emits it).
pub const FEATURES: [&str; 17] = [
    "fixed",
    "layers",
    "cluster_transfers",
    "micro_transfers",
    "conv_calls",
    "linear_calls",
    "maxpool_calls",
    "avgpool_calls",
    "add_calls",
    "requant_calls",
    "long_offsets",
    "long_ids",
    "l3_file",
    "post_ops",
    "heads",
    "unrolled_u8_values",
    "unrolled_i32_values",
];

/// A compressed `li` takes a 6-bit immediate, a plain one 12 bits; larger values take a `lui`
/// too. Offsets beyond 12 bits and transfer ids beyond 5 are what moves a call's size.
const SHORT_IMMEDIATE: u32 = 2047;
const COMPRESSED_IMMEDIATE: u32 = 31;

/// The longest dequantization loops gcc 12 unrolls at -O3 (uint8, int32 outputs).
const UNROLLED_U8: u32 = 17;
const UNROLLED_I32: u32 = 16;

/// `fn_store(FN_L1, offset, blob, size)`: four arguments and a call, uncompressed.
const L1_BLOB_CALL_BYTES: u64 = 24;

/// The plan's counts, in [`FEATURES`] order.
pub fn features(plan: &DeployPlan) -> [f64; 17] {
    let mut f = [0.0; 17];
    f[0] = 1.0;
    f[1] = plan.layers.len() as f64;
    // Every transfer is waited for once: a start and its wait are one item.
    let steps = plan.prologue.iter().chain(plan.layers.iter().flat_map(|l| &l.steps));
    for step in steps {
        match step {
            Step::Start(t) => {
                f[if t.engine == Engine::ClusterDma { 2 } else { 3 }] += 1.0;
                f[10] += [t.src.offset, t.dst.offset].iter().filter(|&&o| o > SHORT_IMMEDIATE).count() as f64;
                f[11] += f64::from(u8::from(t.id > COMPRESSED_IMMEDIATE)) * 2.0;
            }
            Step::Wait(_) => {}
            Step::Kernel(call) => {
                let kind = match &plan.layers[call.layer as usize].kernel {
                    Kernel::Conv(_) => 4,
                    Kernel::Linear(_) => 5,
                    Kernel::MaxPool(_) => 6,
                    Kernel::AvgPool(_) => 7,
                    Kernel::Add(_) => 8,
                    Kernel::Requant(_) => 9,
                };
                f[kind] += 1.0;
            }
        }
    }
    f[12] = f64::from(u8::from(plan.l3_constant_bytes() > 0));
    // The post-processing: its helpers and a call per step (the samples have one step where
    // they have any, so the two are one feature).
    f[13] = (plan.io.post.len() + plan.io.heads.iter().map(|h| h.post.len()).sum::<usize>()) as f64;
    f[14] = plan.io.heads.len() as f64;
    // network_dequantize's loop runs a constant count: -O3 unrolls it when short (measured: up
    // to 17 uint8 or 16 int32 values), a few dozen bytes per value.
    let count = f64::from(plan.io.output_count);
    match plan.io.output_dtype {
        DType::I32 if plan.io.output_count <= UNROLLED_I32 => f[16] = count,
        DType::I32 => {}
        _ if plan.io.output_count <= UNROLLED_U8 => f[15] = count,
        _ => {}
    }
    f
}

/// Bytes the plan gives exactly: the strings `network.c` holds (model and layer names), the
/// L1 constants' blobs (with the call that stores each, `L1_BLOB_CALL_BYTES`: the tiler makes
/// none, so no sample fits it) and the dequantization tables (doubles), each padded to a word.
pub fn exact_bytes(plan: &DeployPlan) -> u64 {
    let word = |n: usize| n.div_ceil(4) as u64 * 4;
    let strings: u64 = word(plan.model.len() + 1) + plan.layers.iter().map(|l| word(l.name.len() + 1)).sum::<u64>();
    let blobs: u64 = plan
        .preloads
        .iter()
        .filter(|p| p.addr.level == Level::L1)
        .map(|p| word(p.bytes.len()) + L1_BLOB_CALL_BYTES)
        .sum();
    let tables = plan.io.dequantize.as_ref().map_or(2, |d| d.scale.len().max(1) + d.offset.len().max(1)) as u64 * 8;
    strings + blobs + tables
}

/// The estimate of the network objects' bytes besides the L2 array.
pub fn estimate(plan: &DeployPlan) -> CodeEstimate {
    let counted: f64 = features(plan).iter().zip(fit::BYTES_PER_FEATURE).map(|(n, b)| n * b).sum();
    let bytes = (counted.max(0.0).round() as u64) + exact_bytes(plan);
    CodeEstimate { bytes, error_bytes: fit::MAX_ERROR_BYTES }
}
