//! What every deployment test checks: an emitted network's JSON result (`output_int`, the float
//! outputs, each layer's byte sum and shape, the output's CRC-32) against the golden
//! interpreter, on the models and plan options both backends are tested with.

use std::path::{Path, PathBuf};

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy};
use frontnet_ir::plan::{ConvKernel, DeployPlan, Kernel};

use crate::*;

/// CRC-32 as zlib computes it (reflected 0xEDB88320), written here independently of the C.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

/// `result` (the JSON an emitted network prints) against the golden run of `graph` on
/// `input_path`.
pub fn assert_matches_golden(
    graph: &frontnet_ir::Graph,
    plan: &DeployPlan,
    input_path: &Path,
    result: &serde_json::Value,
    what: &str,
) {
    let c = result;
    let golden = frontnet_compiler::run::summarize(graph, &run(graph, input_path));
    assert_eq!(c["output_int"], serde_json::json!(golden.output_int), "{what}");
    let close = |o: &serde_json::Value, e: f64| (o.as_f64().unwrap() - e).abs() <= 1e-6 * e.abs().max(1.0);
    assert_eq!(c["output"].as_array().unwrap().len(), golden.output.len(), "{what}");
    for (o, e) in c["output"].as_array().unwrap().iter().zip(&golden.output) {
        assert!(close(o, *e), "{what}: {o} vs {e}");
    }
    // Several outputs: each by name.
    let named = c["outputs"].as_object().map_or(0, |m| m.len());
    assert_eq!(named, golden.outputs.len(), "{what}: named outputs {:?}", c["outputs"]);
    for (name, expected) in &golden.outputs {
        let values = c["outputs"][name].as_array().unwrap_or_else(|| panic!("{what}: no output '{name}'"));
        assert!(
            values.len() == expected.len() && values.iter().zip(expected).all(|(o, e)| close(o, *e)),
            "{what}: {name}"
        );
    }
    let layers = c["layers"].as_array().unwrap();
    let ints = golden.output_int.as_ref().expect("an integer output");
    let last = graph.tensor(plan.buffer_name(plan.layers.last().unwrap().l2.output_buffer)).unwrap();
    let out_bytes: Vec<u8> = if last.dtype.size_bytes() == 4 {
        ints.iter().flat_map(|&v| (v as i32).to_le_bytes()).collect()
    } else {
        ints.iter().map(|&v| v as u8).collect()
    };
    assert_eq!(
        layers.last().unwrap()["crc32"].as_u64().unwrap(),
        u64::from(crc32(&out_bytes)),
        "{what}: output CRC-32"
    );
    assert_eq!(layers.len(), plan.layers.len());
    // Layers both number alike are equal. (The golden interpreter numbers DORY's way — a pool's
    // requantization is part of the pool, a conv and its pool are two — where a plan may fuse a
    // conv with its pool or keep a requantization apart; the output's layer is always shared.)
    for (l, lp) in layers.iter().zip(&plan.layers) {
        let Some(g) = golden.layers.iter().find(|g| l["name"] == g.name.as_str()) else {
            let numbered_apart = matches!(
                lp.kernel,
                Kernel::Conv(ConvKernel { pool: Some(_), .. }) | Kernel::AvgPool(_) | Kernel::MaxPool(_)
            );
            assert!(numbered_apart, "{what}: layer {} is not among the golden layers", l["name"]);
            continue;
        };
        assert_eq!(l["byte_sum"].as_u64().unwrap(), g.byte_sum as u64, "{what}: layer {}", g.name);
        assert_eq!(l["shape"], serde_json::json!(g.shape), "{what}: layer {}", g.name);
    }
    assert_eq!(layers.last().unwrap()["name"], golden.layers.last().unwrap().name.as_str(), "{what}");
}

/// The shipped models, PenguiNet_32 and the nanocockpit bundle, with a frame each.
pub fn deployed_models() -> Vec<(String, frontnet_ir::Graph, PathBuf)> {
    let mut models: Vec<(String, frontnet_ir::Graph, PathBuf)> = VARIANTS
        .iter()
        .map(|v| {
            let graph =
                load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
            (v.to_string(), graph, image(v, "sample-87"))
        })
        .collect();
    models.push((
        "penguinet".into(),
        load(&reference("dory-penguinet32/model_int.onnx"), &ImportOptions::default()),
        reference("dory-penguinet32/input.txt"),
    ));
    models.push((
        "nanocockpit".into(),
        load(&reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"), &ImportOptions::default()),
        reference("nanocockpit-frontnet-160x32-bgaug/bin/inputs.bin"),
    ));
    models
}

/// The default policy, `--policy dory` and L1 budgets of 36,700 and 20,000 B.
pub fn deployment_configs() -> Vec<(&'static str, PlanOptions)> {
    vec![
        ("default", PlanOptions::default()),
        ("dory", PlanOptions { policy: Policy::Dory, ..Default::default() }),
        ("l1 36700", PlanOptions { l1_budget: Some(36_700), ..Default::default() }),
        ("l1 20000", PlanOptions { l1_budget: Some(20_000), ..Default::default() }),
    ]
}
