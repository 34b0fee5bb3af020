//! The shipped example models: reproducible from the references by the project's own tools,
//! and correct.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::load::ImportOptions;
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
        assert_eq!(
            frontnet_ir::json::to_json(&q.graph).unwrap(),
            read(dir.join("model.json")),
            "{v}: rerun scripts/make_examples.sh"
        );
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
        assert_eq!(
            ours.trim_end(),
            read(dir.join("expected-output.json")).trim_end(),
            "{v}: expected-output.json is stale"
        );
    }
}

#[test]
fn shipped_float_models_are_the_import_of_the_float_onnx() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let dir = project_root().join(format!("examples/frontnet-{v}"));
        let graph = load(&reference(&format!("pulp-frontnet/frontnet-{v}.float.onnx")), &ImportOptions::default());
        assert_eq!(
            frontnet_ir::json::to_json(&graph).unwrap(),
            read(dir.join("model.float.json")),
            "{v}: rerun scripts/make_examples.sh"
        );
        let shipped = load(&dir.join("model.float.json"), &ImportOptions::default());
        let trace = run(&shipped, &dir.join("sample-87.pgm"));
        let expected = refs["outputs"][v]["images"]["sample-87"]["float_onnxruntime"].as_array().unwrap();
        for (o, e) in trace.outputs[0].to_f64().iter().zip(expected) {
            assert!((o - e.as_f64().unwrap()).abs() < 1e-4, "{v}: {o} vs onnxruntime {e}");
        }
        let summary = frontnet_compiler::run::summarize(&shipped, &trace);
        let ours = serde_json::to_string_pretty(&summary).unwrap();
        assert_eq!(
            ours.trim_end(),
            read(dir.join("expected-output.float.json")).trim_end(),
            "{v}: stale expected output"
        );
    }
}
