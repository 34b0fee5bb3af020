//! The Rust backend: the runtime-gap8 kernels run the plan's tables (the values the emitted
//! crate holds) bit-exactly with the golden interpreter, in this process, on the models and plan
//! options the C backend is tested with; with the cores in turn and as threads, portable and
//! with the XpulpV2 dot product's emulation.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::Path;

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::target::Target;
use frontnet_compiler::tiler::{PlanOptions, build_plan};
use frontnet_ir::plan::Level;
use frontnet_runtime_gap8::network::Network;
use frontnet_runtime_gap8::output::{dequantize, value_count, write_json};
use frontnet_runtime_gap8::platform::{InTurn, Platform, no_counter};
use frontnet_runtime_gap8::threads::Threads;
use frontnet_tests::deployed::*;
use frontnet_tests::*;

/// Runs `plan` on the frame `bytes` on the platform `make` builds from the memories; the
/// result as the emitted examples print it.
fn run_in_process(plan: &frontnet_ir::plan::DeployPlan, bytes: &[u8], threads: bool) -> serde_json::Value {
    let lowered = frontnet_backends::rust::lower::lower(plan).unwrap();
    let mut l1 = vec![0u8; lowered.l1_bytes as usize];
    let mut l2 = lowered.l2_image.clone();
    let mut l3 = lowered.l3_image.clone();
    l3.resize(lowered.l3_bytes as usize, 0);
    let desc = lowered.into_desc();
    let memories = InTurn { l1: &mut l1, l2: &mut l2, l3: &mut l3, counter: no_counter };
    let mut text = String::new();
    let mut output = vec![0u8; desc.output.bytes as usize];
    let mut values = vec![0f32; value_count(&desc.output_desc)];
    fn go<P: Platform>(
        desc: &'static frontnet_runtime_gap8::args::NetworkDesc,
        platform: P,
        bytes: &[u8],
        output: &mut [u8],
        values: &mut [f32],
        text: &mut String,
    ) {
        // Room for every plan here; the emitted crate's is its layer count.
        let mut net = Network::<P, 64>::new(desc, platform).unwrap();
        net.run(bytes, output).unwrap();
        dequantize(&desc.output_desc, output, values);
        write_json(text, &net, output, values, 0).unwrap();
    }
    if threads {
        go(desc, Threads(memories), bytes, &mut output, &mut values, &mut text);
    } else {
        go(desc, memories, bytes, &mut output, &mut values, &mut text);
    }
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn check(graph: &frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, what: &str, threads: bool) {
    let target = Target::builtin("gap8").unwrap();
    let plan = build_plan(graph, &target, opts).unwrap();
    let input = frontnet_runtime_host::input::load_input(input_path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
    let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
    let result = run_in_process(&plan, &bytes, threads);
    assert_matches_golden(graph, &plan, input_path, &result, what);
}

#[test]
fn the_rust_kernels_run_the_plans_bit_exactly() {
    for (name, graph, input) in &deployed_models() {
        for (config, opts) in &deployment_configs() {
            check(graph, input, opts, &format!("rust {name} {config}"), false);
        }
    }
}

#[test]
fn the_cores_as_threads_give_the_same_bits() {
    for (name, graph, input) in &deployed_models() {
        check(graph, input, &PlanOptions::default(), &format!("rust threads {name}"), true);
    }
}

#[test]
fn spilled_activations_and_the_nemo_family_fixtures_run_bit_exactly() {
    let graph = load(&project_root().join("examples/frontnet-160x32/model.json"), &ImportOptions::default());
    let opts = PlanOptions { l2_budget: Some(185_000), ..Default::default() };
    let plan = build_plan(&graph, &Target::builtin("gap8").unwrap(), &opts).unwrap();
    assert!(plan.buffers.iter().any(|b| b.addr.level == Level::L3 && !b.name.ends_with(".weights")), "no spill");
    check(&graph, &image("160x32", "sample-87"), &opts, "rust 160x32 l2 185000", false);
    let synthetic = SYNTHETIC_INTEGER.iter().map(|n| format!("synthetic/{n}"));
    for name in synthetic.chain(QDQ_FIXTURES.iter().map(|n| format!("qdq/{n}"))) {
        let graph = load(&fixture(&format!("{name}.onnx")), &ImportOptions::default());
        let input = fixture(&format!("{name}.input.npy"));
        for (config, opts) in &deployment_configs() {
            check(&graph, &input, opts, &format!("rust {name} {config}"), false);
        }
    }
}
