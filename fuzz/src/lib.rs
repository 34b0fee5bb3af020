//! The pieces every fuzz target shares: the check of one input and the structure-aware
//! mutator, both from `frontnet_tests` so that the stable tests replay exactly what is fuzzed.

pub use frontnet_tests::fuzzing::{Format, exercise};
pub use libfuzzer_sys;

/// libFuzzer's mutation hook: three in four mutations are structure-aware (JSON values,
/// protobuf fields), the rest libFuzzer's own byte-level ones.
pub fn mutate_in_place(data: &mut [u8], size: usize, max_size: usize, seed: u32) -> usize {
    if seed % 4 == 0 {
        return libfuzzer_sys::fuzzer_mutate(data, size, max_size);
    }
    let mutant = frontnet_tests::mutate::mutate(&data[..size], u64::from(seed));
    let n = mutant.len().min(max_size).min(data.len());
    data[..n].copy_from_slice(&mutant[..n]);
    n
}

/// A fuzz target for `format`: a broken promise is a crash, as a panic is.
#[macro_export]
macro_rules! target {
    ($format:expr) => {
        $crate::libfuzzer_sys::fuzz_target!(|data: &[u8]| {
            if let Err(broken) = $crate::exercise($format, data) {
                panic!("{broken}");
            }
        });
        $crate::libfuzzer_sys::fuzz_mutator!(|data: &mut [u8], size: usize, max_size: usize, seed: u32| {
            $crate::mutate_in_place(data, size, max_size, seed)
        });
    };
}
