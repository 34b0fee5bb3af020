//! Float ONNX exports (as PyTorch writes them) against onnxruntime's outputs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_tests::*;

#[test]
fn float_models_match_onnxruntime_within_1e_4() {
    let refs = reference_outputs();
    for variant in VARIANTS {
        for kind in ["float", "qat-float"] {
            let graph =
                load(&reference(&format!("pulp-frontnet/frontnet-{variant}.{kind}.onnx")), &ImportOptions::default());
            assert!(!graph.is_integer());
            let key = if kind == "float" { "float_onnxruntime" } else { "qat_float_onnxruntime" };
            for img in IMAGES {
                let out = run(&graph, &image(variant, img)).outputs[0].to_f64();
                let expected = refs["outputs"][variant]["images"][img][key].as_array().unwrap();
                assert_eq!(out.len(), 4);
                for (k, (o, e)) in out.iter().zip(expected).enumerate() {
                    let e = e.as_f64().unwrap();
                    assert!((o - e).abs() < 1e-4, "{variant} {kind} {img} output {k}: {o} vs onnxruntime {e}");
                }
            }
        }
    }
}

#[test]
fn gemm_float_kernels_agree_with_the_naive_oracle() {
    use frontnet_runtime_host::{FloatKernels, RunOptions, run_with};
    for variant in VARIANTS {
        let graph =
            load(&reference(&format!("pulp-frontnet/frontnet-{variant}.float.onnx")), &ImportOptions::default());
        let input = frontnet_runtime_host::input::load_input(
            &image(variant, "sample-87"),
            graph.tensor(&graph.inputs[0]).unwrap(),
        )
        .unwrap();
        let fast =
            run_with(&graph, std::slice::from_ref(&input), RunOptions { float_kernels: FloatKernels::Gemm }).unwrap();
        let slow = run_with(&graph, &[input], RunOptions { float_kernels: FloatKernels::Naive }).unwrap();
        assert_eq!(fast.layers.len(), slow.layers.len(), "{variant}");
        for (a, b) in fast.layers.iter().zip(&slow.layers) {
            assert_eq!(a.value.len(), b.value.len(), "{variant} {}", a.node);
            let worst = a.value.to_f64().iter().zip(b.value.to_f64()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-3, "{variant} {}: GEMM and naive differ by {worst}", a.node);
        }
    }
}
