// network.h's C ABI: the network on cluster core 0 over the C platform layer (fn_pmsis.c), so
// a gap_sdk application links this library where the C backend's network.c and fn_kernels.c
// would go. The L2 array is this library's `fn_l2` in the L2 data section.
#![cfg_attr(target_os = "none", no_std)]
#![allow(non_upper_case_globals)]

use core::ffi::{c_char, c_uint};

use frontnet_runtime_gap8::platform::Memory;
use frontnet_runtime_gap8::pmsis::{CText, Pmsis, Slot, c_bytes, c_bytes_mut};
use network::{INPUT_BYTES, L1_BYTES, L2_BYTES, L3_BYTES, LAYERS, NETWORK, Network, OUTPUT_BYTES, VALUE_COUNT};

/// The L2 array the plan addresses (fn_pmsis.c's `fn_l2`), its initial bytes the L2 constants.
#[cfg_attr(target_os = "none", unsafe(link_section = ".l2_data"))]
#[unsafe(export_name = "fn_l2")]
pub static FN_L2: Memory<L2_BYTES> = Memory::new(*include_bytes!("../../network_l2.bin"));

/// The most bytes one cluster-DMA command and one HyperRAM request move (the plan's).
#[unsafe(no_mangle)]
pub static fn_max_command_bytes: u32 = NETWORK.max_command_bytes;
#[unsafe(no_mangle)]
pub static fn_ram_max_command_bytes: u32 = NETWORK.ram_max_command_bytes;

static NET: Slot<Network<Pmsis>> = Slot::new();

/// Stores the L1 constants; on cluster core 0 with L1 allocated (network_gap8.c), before the
/// first run.
#[unsafe(no_mangle)]
pub extern "C" fn network_init() {
    match Network::init(Pmsis::new(L1_BYTES, L2_BYTES, L3_BYTES)) {
        Ok(net) => NET.set(net),
        // The tables were checked when emitted: a mismatch here is a build of another plan.
        Err(_) => panic!("the network's tables do not fit the platform's memories"),
    }
}

#[unsafe(no_mangle)]
pub extern "C" fn network_run(input: *const u8, output: *mut u8) {
    let (Some(input), Some(output)) = (c_bytes::<INPUT_BYTES>(input), c_bytes_mut::<u8, OUTPUT_BYTES>(output)) else {
        return;
    };
    NET.with(|net| net.run(input, output));
}

#[unsafe(no_mangle)]
pub extern "C" fn network_dequantize(output: *const u8, values: *mut f32) {
    if let (Some(output), Some(values)) = (c_bytes::<OUTPUT_BYTES>(output), c_bytes_mut::<f32, VALUE_COUNT>(values)) {
        network::dequantize(output, values);
    }
}

#[unsafe(no_mangle)]
pub extern "C" fn network_layer_byte_sum(i: c_uint) -> u32 {
    NET.with(|net| net.layer_byte_sum(i as usize)).unwrap_or(0)
}

#[unsafe(no_mangle)]
pub extern "C" fn network_layer_crc32(i: c_uint) -> u32 {
    NET.with(|net| net.layer_crc32(i as usize)).unwrap_or(0)
}

#[unsafe(no_mangle)]
pub extern "C" fn network_layer_cycles(i: c_uint) -> u32 {
    NET.with(|net| net.layer_cycles(i as usize)).unwrap_or(0)
}

#[unsafe(no_mangle)]
pub extern "C" fn network_check_cycles() -> u32 {
    NET.with(|net| net.check_cycles()).unwrap_or(0)
}

#[unsafe(no_mangle)]
pub extern "C" fn network_layer_name(i: c_uint) -> *const c_char {
    NAMES.get(i as usize).map_or(c"".as_ptr(), |n| n.0)
}

#[unsafe(no_mangle)]
pub extern "C" fn network_layer_shape(i: c_uint) -> *const u32 {
    let at = if (i as usize) < LAYERS { i as usize } else { 0 };
    SHAPES.get(at).map_or(core::ptr::null(), |s| s.as_ptr())
}
