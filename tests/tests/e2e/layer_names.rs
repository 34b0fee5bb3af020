//! One name per layer: the report, `run --plan`, the emitted C under QEMU and the replay's MCAP
//! profile and output topics name and count every shipped model's layers the same way, so that
//! per-layer tables join by name alone (tests/src/layer_join.rs; the join-layers tool adds the
//! Rust crate, whose JSON rust_crate.rs shows equal to the C build's byte for byte).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_tests::layer_join::{join, shipped, table};

#[test]
fn every_source_names_and_counts_the_layers_as_the_report() {
    frontnet_tests::require_cross_tools();
    for (model, frame) in shipped() {
        let work =
            frontnet_tests::scratch("layer-names", model.parent().unwrap().file_name().unwrap().to_str().unwrap());
        let sources = join(&model, &frame, &work, false).unwrap_or_else(|e| panic!("{}: {e}", model.display()));
        assert_eq!(sources.len(), 5, "{}", table(&sources));
        // The executor and the replay's output topic report the same layers' bytes.
        let sums = |i: usize| sources[i].layers.iter().map(|l| l.1).collect::<Vec<_>>();
        assert_eq!(sums(1), sums(4), "{}", table(&sources));
        // The profile is the report's estimate.
        assert_eq!(sources[0].layers, sources[3].layers, "{}", table(&sources));
    }
}
