//! NEMO integer-deployable ONNX of the three Frontnet variants against NEMO's own golden
//! activations, bit for bit.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_tests::*;

fn nemo_model(variant: &str) -> std::path::PathBuf {
    reference(&format!("pulp-frontnet/frontnet-{variant}.nemo-id.onnx"))
}

#[test]
fn every_layer_equals_nemo_golden_files() {
    for variant in VARIANTS {
        let graph = load(&nemo_model(variant), &ImportOptions::default());
        for img in ["sample-87", "himax-test0"] {
            let dir = format!("pulp-frontnet/nemo-id/{variant}/golden-{img}");
            let input = read_golden(&reference(&format!("{dir}/input.txt")));
            let trace = run(&graph, &image(variant, img));
            assert_eq!(trace.layers[0].value.shape.len(), 3);
            let layers = numbered_layers(&graph, &trace);
            assert_eq!(layers.len(), 9, "{variant}: 8 activation layers + fc");
            let fed =
                frontnet_runtime_host::input::load_input(&image(variant, img), graph.tensor(&graph.inputs[0]).unwrap())
                    .unwrap();
            assert_eq!(fed.to_f64(), input, "{variant} {img}: the PGM is the golden input.txt");
            for (i, (name, values)) in layers.iter().take(8).enumerate() {
                let golden = read_golden(&reference(&format!("{dir}/out_layer{i}.txt")));
                assert_eq!(values.len(), golden.len(), "{variant} {img} layer {i} ({name}): element count");
                let wrong = values.iter().zip(&golden).filter(|(a, b)| a != b).count();
                assert_eq!(wrong, 0, "{variant} {img} layer {i} ({name}): {wrong} elements differ from NEMO");
            }
        }
    }
}

#[test]
fn fc_accumulator_and_activation_sums_match_for_all_four_images() {
    let refs = reference_outputs();
    for variant in VARIANTS {
        let dequant = reference(&format!("pulp-frontnet/nemo-id/{variant}/output_dequant.txt"));
        let faithful =
            load(&nemo_model(variant), &ImportOptions { dequant_file: Some(dequant.clone()), nemo_fc_bias: false });
        let intent = load(&nemo_model(variant), &ImportOptions { dequant_file: Some(dequant), nemo_fc_bias: true });
        for img in IMAGES {
            let r = &refs["outputs"][variant]["images"][img];
            let ints =
                |key: &str| -> Vec<i64> { r[key].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect() };
            // NEMO's intent: the pure integer accumulator.
            let t = run(&intent, &image(variant, img));
            let acc = t.output_int.as_ref().and_then(|a| a.as_int().map(<[i64]>::to_vec)).unwrap();
            assert_eq!(acc, ints("nemo_id_fc_int_accumulator"), "{variant} {img}: FC accumulator");
            // ... dequantized as QExport does it.
            let pose = t.outputs[0].to_f64();
            for (k, (p, e)) in pose.iter().zip(r["nemo_id_dequantized"].as_array().unwrap()).enumerate() {
                assert!((p - e.as_f64().unwrap()).abs() < 1e-5, "{variant} {img} output {k}: {p} vs {e}");
            }
            // The ONNX as written: accumulator + the rounded bias, as onnxruntime computes it.
            let t = run(&faithful, &image(variant, img));
            let out = t.output_int.as_ref().and_then(|a| a.as_int().map(<[i64]>::to_vec)).unwrap();
            assert_eq!(out, ints("nemo_id_onnxruntime_output_int"), "{variant} {img}: ONNX-faithful output");
            // Per-layer sums for the images without golden text files.
            let layers = numbered_layers(&faithful, &t);
            for (i, (name, values)) in layers.iter().take(8).enumerate() {
                let expected = r["nemo_id_activation_sums"][format!("out_layer{i}")].as_f64().unwrap();
                assert_eq!(values.iter().sum::<f64>(), expected, "{variant} {img} layer {i} ({name}) sum");
            }
        }
    }
}
