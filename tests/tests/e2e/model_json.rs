//! model.json: lossless round trip and byte-identical output, for every importer.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_ir::json::{from_json, to_json};
use frontnet_tests::*;

fn models() -> Vec<std::path::PathBuf> {
    let mut m = Vec::new();
    for v in VARIANTS {
        m.push(reference(&format!("pulp-frontnet/frontnet-{v}.float.onnx")));
        m.push(reference(&format!("pulp-frontnet/frontnet-{v}.nemo-id.onnx")));
    }
    m.push(reference("dory-penguinet32/model_int.onnx"));
    m.push(reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"));
    for f in ["float_ops_opset13", "float_ops_opset9", "integer_ops", "integer_gap"] {
        m.push(fixture(&format!("synthetic/{f}.onnx")));
    }
    m
}

#[test]
fn load_save_load_is_identical() {
    for path in models() {
        let graph = load(&path, &ImportOptions::default());
        let text = to_json(&graph).unwrap();
        let back = from_json(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(back, graph, "{}: round trip changed the graph", path.display());
        assert_eq!(to_json(&back).unwrap(), text, "{}: second save differs", path.display());
    }
}

#[test]
fn frontnet_160x32_model_json_stays_small() {
    for kind in ["float", "nemo-id"] {
        let graph = load(&reference(&format!("pulp-frontnet/frontnet-160x32.{kind}.onnx")), &ImportOptions::default());
        let bytes = to_json(&graph).unwrap().len();
        assert!(bytes < 3_000_000, "160x32 {kind} model.json is {bytes} bytes");
    }
}

#[test]
fn imported_model_json_runs_like_the_onnx() {
    let path = reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx");
    let graph = load(&path, &ImportOptions::default());
    let back = from_json(&to_json(&graph).unwrap()).unwrap();
    let img = image("80x32", "sample-87");
    assert_eq!(run(&graph, &img).output_int, run(&back, &img).output_int);
}

/// An operator given as a number is refused with the node named (serde would take it as the
/// index of an enum variant: `"op": 4` became the fifth operator).
#[test]
fn an_operator_given_as_a_number_is_named() {
    let text = std::fs::read_to_string(project_root().join("examples/frontnet-80x32/model.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["nodes"][0]["op"] = serde_json::json!(4);
    let e = frontnet_ir::json::from_json(&v.to_string()).unwrap_err().to_string();
    assert!(e.contains("node #0 'conv'") && e.contains("'op' must be an operator name"), "{e}");
}
