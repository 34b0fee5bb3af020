//! The shipped example models: reproducible from the references, and correct.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::load::ImportOptions;
use frontnet_tests::*;

#[test]
fn shipped_examples_are_the_import_of_nemos_onnx_and_give_nemos_pose() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let dir = project_root().join(format!("examples/frontnet-{v}"));
        let shipped = std::fs::read_to_string(dir.join("model.json")).expect("shipped model.json");
        let opts = ImportOptions {
            dequant_file: Some(reference(&format!("pulp-frontnet/nemo-id/{v}/output_dequant.txt"))),
            nemo_fc_bias: true,
        };
        let graph = load(&reference(&format!("pulp-frontnet/frontnet-{v}.nemo-id.onnx")), &opts);
        assert_eq!(frontnet_ir::json::to_json(&graph).unwrap(), shipped, "{v}: rerun scripts/make_examples.sh");
        let shipped_graph = load(&dir.join("model.json"), &ImportOptions::default());
        let trace = run(&shipped_graph, &dir.join("sample-87.pgm"));
        let summary = frontnet_compiler::run::summarize(&shipped_graph, &trace);
        let r = &refs["outputs"][v]["images"]["sample-87"];
        let acc: Vec<i64> =
            r["nemo_id_fc_int_accumulator"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
        assert_eq!(summary.output_int.as_ref(), Some(&acc), "{v}");
        for (o, e) in summary.output.iter().zip(r["nemo_id_dequantized"].as_array().unwrap()) {
            assert!((o - e.as_f64().unwrap()).abs() < 1e-5, "{v}: {o} vs {e}");
        }
        let expected = std::fs::read_to_string(dir.join("expected-output.json")).unwrap();
        let ours = serde_json::to_string_pretty(&summary).unwrap();
        assert_eq!(ours.trim_end(), expected.trim_end(), "{v}: expected-output.json is stale");
    }
}
