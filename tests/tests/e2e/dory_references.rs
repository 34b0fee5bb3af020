//! DORY's own references: the PenguiNet_32 example (NEMO ONNX + DORY golden outputs) and the
//! nanocockpit weight bundle (DORY's byte-sum checksums and the expected int32 output).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_tests::*;

#[test]
fn penguinet32_every_layer_equals_dory_golden() {
    let graph = load(&reference("dory-penguinet32/model_int.onnx"), &ImportOptions::default());
    let trace = run(&graph, &reference("dory-penguinet32/input.txt"));
    let layers = numbered_layers(&graph, &trace);
    assert_eq!(layers.len(), 9);
    for (i, (name, values)) in layers.iter().enumerate() {
        let golden = read_golden(&reference(&format!("dory-penguinet32/out_layer{i}.txt")));
        assert_eq!(values, &golden, "PenguiNet_32 layer {i} ({name}) differs from DORY's golden output");
    }
    // D = 2^24 - 1 in this export: DORY shifts by round(log2 D) and says so.
    assert!(graph.metadata["import_notes"].contains(">> 24"), "{:?}", graph.metadata);
}

#[test]
fn nanocockpit_bundle_byte_sums_and_output() {
    let manifest_path = reference("nanocockpit-frontnet-160x32-bgaug/manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    let graph = load(&manifest_path, &ImportOptions::default());
    let trace = run(&graph, &reference("nanocockpit-frontnet-160x32-bgaug/bin/inputs.bin"));
    let summary = frontnet_compiler::run::summarize(&graph, &trace);
    let layers = manifest["layers"].as_array().unwrap();
    assert_eq!(summary.layers.len(), layers.len());
    for (ours, theirs) in summary.layers.iter().zip(layers) {
        assert_eq!(ours.name, theirs["name"].as_str().unwrap());
        assert_eq!(ours.byte_sum as u64, theirs["out_byte_sum"].as_u64().unwrap(), "{}: byte sum", ours.name);
    }
    let expected: Vec<i64> = layers[8]["out_int32"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    assert_eq!(summary.output_int.as_ref(), Some(&expected));
    let eps: Vec<f64> =
        manifest["output_dequant_eps"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    for k in 0..4 {
        assert!((summary.output[k] - expected[k] as f64 * eps[k]).abs() < 1e-6);
    }
}
