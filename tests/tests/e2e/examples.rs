//! The shipped example models: reproducible from the references by the project's own tools,
//! and correct.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::quantize::{params::from_qat_file, quantize};
use frontnet_tests::*;

fn read(path: std::path::PathBuf) -> String {
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn shipped_integer_models_are_the_quantizers_output_and_give_nemos_pose() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let dir = project_root().join(format!("examples/frontnet-{v}"));
        let float = load(&reference(&format!("pulp-frontnet/frontnet-{v}.qat-float.onnx")), &ImportOptions::default());
        let params = from_qat_file(&reference(&format!("pulp-frontnet/frontnet-{v}.qat.json"))).unwrap();
        let q = quantize(&float, &params, true).unwrap();
        let what = format!("{v} model.json (rerun scripts/make_examples.sh)");
        assert_same_text(&frontnet_ir::json::to_json(&q.graph).unwrap(), &read(dir.join("model.json")), &what);
        let shipped = load(&dir.join("model.json"), &ImportOptions::default());
        let trace = run(&shipped, &dir.join("sample-87.pgm"));
        let summary = frontnet_compiler::run::summarize(&shipped, &trace);
        let r = &refs["outputs"][v]["images"]["sample-87"];
        let acc: Vec<i64> =
            r["nemo_id_fc_int_accumulator"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
        assert_eq!(summary.output_int.as_ref(), Some(&acc), "{v}");
        for (o, e) in summary.output.iter().zip(r["nemo_id_dequantized"].as_array().unwrap()) {
            assert!((o - e.as_f64().unwrap()).abs() < 1e-5, "{v}: {o} vs {e}");
        }
        let ours = serde_json::to_string_pretty(&summary).unwrap();
        assert_same_text(
            ours.trim_end(),
            read(dir.join("expected-output.json")).trim_end(),
            &format!("{v} expected-output.json"),
        );
    }
}

#[test]
fn shipped_float_models_are_the_import_of_the_float_onnx() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let dir = project_root().join(format!("examples/frontnet-{v}"));
        let graph = load(&reference(&format!("pulp-frontnet/frontnet-{v}.float.onnx")), &ImportOptions::default());
        let what = format!("{v} model.float.json (rerun scripts/make_examples.sh)");
        assert_same_text(&frontnet_ir::json::to_json(&graph).unwrap(), &read(dir.join("model.float.json")), &what);
        let shipped = load(&dir.join("model.float.json"), &ImportOptions::default());
        let out = run(&shipped, &dir.join("sample-87.pgm")).outputs[0].to_f64();
        let onnxruntime = refs["outputs"][v]["images"]["sample-87"]["float_onnxruntime"].as_array().unwrap();
        // Float results depend on summation order (the GEMM picks SIMD kernels per CPU): compare
        // numbers, not bytes.
        let expected: serde_json::Value = serde_json::from_str(&read(dir.join("expected-output.float.json"))).unwrap();
        let expected = expected["output"].as_array().unwrap();
        for ((o, e), shipped) in out.iter().zip(onnxruntime).zip(expected) {
            assert!((o - e.as_f64().unwrap()).abs() < 1e-4, "{v}: {o} vs onnxruntime {e}");
            assert!((o - shipped.as_f64().unwrap()).abs() < 1e-4, "{v}: {o} vs expected-output.float.json {shipped}");
        }
    }
}
