//! The fast host runtime (whole layers, SIMD dot products) against the plan executor and the
//! golden interpreter: every plan layer's byte sum and the integer output, bit for bit, on the
//! shipped models (four frames each), PenguiNet_32, the nanocockpit bundle and the NEMO-family
//! and QDQ fixtures, under both policies, two L1 budgets and an L2 budget that spills
//! activations to L3; with the detected dot product and the portable one.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::PathBuf;

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_runtime_host::fast::{DotImpl, FastNet};
use frontnet_tests::*;

fn configs() -> Vec<(&'static str, PlanOptions)> {
    vec![
        ("default", PlanOptions::default()),
        ("dory", PlanOptions { policy: Policy::Dory, ..Default::default() }),
        ("l1 36700", PlanOptions { l1_budget: Some(36_700), ..Default::default() }),
        ("l1 20000", PlanOptions { l1_budget: Some(20_000), ..Default::default() }),
    ]
}

fn bytes_of(a: &frontnet_runtime_host::Activation) -> Vec<u8> {
    a.as_int().unwrap().iter().map(|&v| v as u8).collect()
}

/// Runs `graph` on `inputs` under `opts` through the executor and the fast runtime, both dot
/// products, and compares everything; the fused convs' own outputs against the golden run.
fn check(graph: &frontnet_ir::Graph, inputs: &[PathBuf], opts: &PlanOptions, what: &str) {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan = build_plan(graph, &target, opts).unwrap_or_else(|e| panic!("{what}: {e}"));
    let nets = [FastNet::new(&plan).unwrap(), FastNet::with_dot(&plan, DotImpl::Portable).unwrap()];
    for path in inputs {
        let tensor = graph.tensor(&graph.inputs[0]).unwrap();
        let input = frontnet_runtime_host::input::load_input(path, tensor).unwrap();
        let trace = frontnet_runtime_host::executor::execute(&plan, &input).unwrap();
        let golden = run(graph, path);
        for net in &nets {
            let what = format!("{what} {} ({})", path.display(), net.dot().name());
            let mut state = net.state();
            let out = net.run(&mut state, &bytes_of(&input)).unwrap();
            assert_eq!(out.values, trace.output.values, "{what}: output");
            assert_eq!(out.shape, trace.output.shape, "{what}: output shape");
            for (i, (node, value)) in trace.layers.iter().enumerate() {
                let k = net.layer_output[i];
                assert_eq!(&net.checked[k].node, node, "{what}: layer {i}");
                assert_eq!(state.sums[k], value.byte_sum(), "{what}: layer {node}");
            }
            for (k, c) in net.checked.iter().enumerate().filter(|(k, _)| !net.layer_output.contains(k)) {
                let g = golden.layers.iter().find(|l| l.node == c.node).unwrap_or_else(|| panic!("{what}: {}", c.node));
                assert_eq!(state.sums[k], g.value.byte_sum(), "{what}: fused conv {}", c.node);
                assert_eq!(c.shape, g.value.shape, "{what}: fused conv {}", c.node);
            }
        }
    }
}

#[test]
fn the_fast_runtime_equals_the_executor_on_the_shipped_models() {
    for v in VARIANTS {
        let graph = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
        let frames: Vec<PathBuf> = IMAGES.iter().map(|i| image(v, i)).collect();
        let mut cs = configs();
        cs.push(("l2 185000 (activations in L3)", PlanOptions { l2_budget: Some(185_000), ..Default::default() }));
        for (config, opts) in &cs {
            check(&graph, &frames, opts, &format!("{v} {config}"));
        }
    }
}

#[test]
fn the_fast_runtime_equals_the_executor_on_dory_deployments() {
    let models = [
        (
            load(&reference("dory-penguinet32/model_int.onnx"), &ImportOptions::default()),
            reference("dory-penguinet32/input.txt"),
        ),
        (
            load(&reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"), &ImportOptions::default()),
            reference("nanocockpit-frontnet-160x32-bgaug/bin/inputs.bin"),
        ),
    ];
    for (graph, input) in &models {
        for (config, opts) in &configs() {
            check(graph, std::slice::from_ref(input), opts, &format!("{} {config}", graph.name));
        }
    }
}

#[test]
fn the_fast_runtime_equals_the_executor_on_the_nemo_family_and_qdq_fixtures() {
    let synthetic = SYNTHETIC_INTEGER.iter().map(|n| format!("synthetic/{n}"));
    for name in synthetic.chain(QDQ_FIXTURES.iter().map(|n| format!("qdq/{n}"))) {
        let graph = load(&fixture(&format!("{name}.onnx")), &ImportOptions::default());
        let input = fixture(&format!("{name}.input.npy"));
        for (config, opts) in &configs() {
            check(&graph, std::slice::from_ref(&input), opts, &format!("{name} {config}"));
        }
    }
}

/// Plans with inconsistent layers (as a hand-edited or corrupted plan file may have) are
/// refused (by the plan validator or the runtime) or run without a panic: every number of every
/// layer of a plan but its steps, one at a time, set to 0, 1, a large value or changed by one.
#[test]
fn corrupted_plans_are_refused_or_run_without_panicking() {
    let graph = load(&project_root().join("examples/frontnet-160x16/model.json"), &ImportOptions::default());
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan = build_plan(&graph, &target, &PlanOptions::default()).unwrap();
    let value = serde_json::to_value(&plan).unwrap();
    // Every number of the layers but their (long) step lists: the fast runtime reads the rest.
    let mut stepless = value.clone();
    for l in stepless["layers"].as_array_mut().unwrap() {
        l["steps"] = serde_json::json!([]);
    }
    let input = vec![7u8; plan.io.input_bytes as usize];
    fn numbers(v: &serde_json::Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            serde_json::Value::Number(_) => out.push(path.clone()),
            serde_json::Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| {
                path.push(i.to_string());
                numbers(x, path, out);
                path.pop();
            }),
            serde_json::Value::Object(o) => o.iter().for_each(|(k, x)| {
                path.push(k.clone());
                numbers(x, path, out);
                path.pop();
            }),
            _ => {}
        }
    }
    let mut paths = Vec::new();
    numbers(&stepless["layers"], &mut vec![], &mut paths);
    let (mut refused, mut ran) = (0, 0);
    for p in &paths {
        for change in [0i64, 1, 100_000, -1] {
            let mut v = value.clone();
            let mut at = &mut v["layers"];
            for k in p {
                at = if let Ok(i) = k.parse::<usize>() { &mut at[i] } else { &mut at[k.as_str()] };
            }
            let old = at.as_i64().unwrap_or(0);
            *at = serde_json::json!(if change == -1 { old + 1 } else { change });
            let Ok(mutant) = serde_json::from_value::<frontnet_ir::plan::DeployPlan>(v) else { continue };
            let outcome = std::panic::catch_unwind(|| match FastNet::new(&mutant) {
                Err(_) => false,
                Ok(net) => {
                    let _ = net.run(&mut net.state(), &input);
                    true
                }
            });
            match outcome {
                Ok(true) => ran += 1,
                Ok(false) => refused += 1,
                Err(_) => panic!("layers.{} = {change}: the fast runtime panicked", p.join(".")),
            }
        }
    }
    assert!(refused > 100 && ran > 100, "{refused} refused, {ran} ran");
}

/// A state made for one network, handed to another, is remade rather than misread.
#[test]
fn a_state_from_another_network_is_remade() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan = |v: &str| {
        let g = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
        build_plan(&g, &target, &PlanOptions::default()).unwrap()
    };
    let (small, big) = (FastNet::new(&plan("80x32")).unwrap(), FastNet::new(&plan("160x32")).unwrap());
    let input = vec![100u8; 160 * 96];
    let mut state = small.state();
    let out = big.run(&mut state, &input).unwrap();
    assert_eq!(out.values, big.run(&mut big.state(), &input).unwrap().values);
}
