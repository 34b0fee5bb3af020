//! The network on the frontnet runtime's no_std kernels: `Network::init(platform)` once,
//! `run(&input, &mut output)` per frame, `dequantize` for the float outputs, each layer's byte
//! sum / CRC-32 / cycles after a run. The sizes, layer names and shapes are constants
//! (`tables.rs`). No allocation; `run` cannot fail: the plan's tables were checked against the
//! platform's memories in `init`, and the arrays' sizes are the network's.
#![no_std]

mod tables;

pub use frontnet_runtime_gap8 as runtime;
pub use frontnet_runtime_gap8::network::PlanError;
use frontnet_runtime_gap8::platform::Platform;
pub use tables::*;

pub struct Network<P: Platform>(runtime::network::Network<P, LAYERS>);

impl<P: Platform> Network<P> {
    /// The network on `platform` (its memories at least `L1_BYTES`, `L2_BYTES` holding
    /// `L2_IMAGE`, `L3_BYTES` starting with `L3_IMAGE`); the L1 constants are stored.
    pub fn init(platform: P) -> Result<Self, PlanError> {
        runtime::network::Network::new(&NETWORK, platform).map(Network)
    }

    /// One frame: `input` uint8 HWC, `output` the integer output (int32 little endian when
    /// `OUTPUT_INT32`, else uint8).
    pub fn run(&mut self, input: &[u8; INPUT_BYTES], output: &mut [u8; OUTPUT_BYTES]) {
        // The runtime refuses only slices of other sizes; these are the network's.
        let _ = self.0.run(input, output);
    }

    /// Layer `i`'s output byte sum (DORY's checksum) after the last run; 0 past the last layer.
    pub fn layer_byte_sum(&self, i: usize) -> u32 {
        self.0.layer_byte_sum(i)
    }

    /// Layer `i`'s output CRC-32 (zlib's) after the last run.
    pub fn layer_crc32(&self, i: usize) -> u32 {
        self.0.layer_crc32(i)
    }

    /// The cycles layer `i` took in the last run (0 where the platform has no counter).
    pub fn layer_cycles(&self, i: usize) -> u32 {
        self.0.layer_cycles(i)
    }

    /// Cycles the last run spent on the per-layer checksums.
    pub fn check_cycles(&self) -> u32 {
        self.0.check_cycles()
    }

    /// The runtime's network (for `runtime::output::write_json`).
    pub fn inner(&self) -> &runtime::network::Network<P, LAYERS> {
        &self.0
    }

    pub fn platform(&mut self) -> &mut P {
        self.0.platform()
    }
}

/// The `VALUE_COUNT` float outputs: `output[i]·scale[i] + offset[i]`, then the model's trailing
/// Sigmoid / Softmax / LogSoftmax (per output when it has several).
pub fn dequantize(output: &[u8; OUTPUT_BYTES], values: &mut [f32; VALUE_COUNT]) {
    runtime::output::dequantize(&NETWORK.output_desc, output, values)
}
