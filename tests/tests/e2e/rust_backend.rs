//! The Rust backend: the runtime-gap8 kernels run the plan's tables (the values the emitted
//! crate holds) bit-exactly with the golden interpreter, in this process, on the models and plan
//! options the C backend is tested with, the cores in turn and as threads; tables with any
//! argument changed are refused by `Network::new` or run without a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::Path;

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, build_plan};
use frontnet_ir::plan::Level;
use frontnet_runtime_gap8::network::Network;
use frontnet_runtime_gap8::output::{dequantize, value_count, write_json};
use frontnet_runtime_gap8::platform::{InTurn, Platform, no_counter};
use frontnet_runtime_gap8::threads::Threads;
use frontnet_tests::deployed::*;
use frontnet_tests::*;

/// Runs `plan` on the frame `bytes`, the cores in turn or as threads; the result as the
/// emitted examples print it.
fn run_in_process(plan: &frontnet_ir::plan::DeployPlan, bytes: &[u8], threads: bool) -> serde_json::Value {
    let lowered = frontnet_backends::lower::lower(frontnet_ir::plan_valid::validate(plan).unwrap()).unwrap();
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
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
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
    let plan = build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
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

/// Every numeric argument of every kernel call of a plan, set to values around and far from its
/// own: `Network::new` refuses the tables or the run completes, never a panic (in this test
/// build, arithmetic overflow panics too).
#[test]
fn mutated_tables_are_refused_or_run_without_a_panic() {
    use frontnet_runtime_gap8::args::{NetworkDesc, Step};
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan =
        build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
    let lowered = frontnet_backends::lower::lower(frontnet_ir::plan_valid::validate(&plan).unwrap()).unwrap();
    let (l1_len, l2, mut l3) = (lowered.l1_bytes as usize, lowered.l2_image.clone(), lowered.l3_image.clone());
    l3.resize(lowered.l3_bytes as usize, 0);
    let desc: &'static NetworkDesc = lowered.into_desc();
    let frame = vec![77u8; desc.input.bytes as usize];
    let mut refused = 0;
    let mut ran = 0;
    let mut try_desc = |d: &'static NetworkDesc| {
        let (mut l1, mut l2, mut l3) = (vec![0u8; l1_len], l2.clone(), l3.clone());
        let memories = InTurn { l1: &mut l1, l2: &mut l2, l3: &mut l3, counter: no_counter };
        let outcome =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match Network::<_, 64>::new(d, memories) {
                Ok(mut net) => {
                    let mut out = vec![0u8; d.output.bytes as usize];
                    net.run(&frame, &mut out).unwrap();
                    true
                }
                Err(_) => false,
            }));
        match outcome {
            Ok(true) => ran += 1,
            Ok(false) => refused += 1,
            Err(_) => panic!("a mutated table panicked"),
        }
    };
    // Sets one field of a call, returning its old value (None: not this kind of call).
    type Setter = Box<dyn Fn(&mut Step, u32) -> Option<u32>>;
    let values = |v: u32| [0, 1, v.wrapping_sub(1), v + 1, v.saturating_mul(2), 1 << 20, u32::MAX / 2];
    for (li, layer) in desc.layers.iter().enumerate() {
        for (si, step) in layer.steps.iter().enumerate() {
            // The fields of the call, each as a setter.
            let fields: Vec<Setter> = match step {
                Step::Conv(_) => (0..26)
                    .map(|f| {
                        Box::new(move |s: &mut Step, v: u32| {
                            let Step::Conv(a) = s else { return None };
                            let [p0, p1, p2, p3] = &mut a.pads;
                            let slot = [
                                &mut a.input,
                                &mut a.out,
                                &mut a.weights,
                                &mut a.kappa,
                                &mut a.lambda,
                                &mut a.scratch,
                                &mut a.im2col,
                                &mut a.im2col_bytes,
                                &mut a.in_h,
                                &mut a.in_w,
                                &mut a.in_c,
                                p0,
                                p1,
                                p2,
                                p3,
                                &mut a.k_h,
                                &mut a.k_w,
                                &mut a.s_h,
                                &mut a.s_w,
                                &mut a.d_h,
                                &mut a.d_w,
                                &mut a.cin_g,
                                &mut a.cout_g,
                                &mut a.out_c,
                                &mut a.out_h,
                                &mut a.out_w,
                            ];
                            let old = *slot[f];
                            *slot.into_iter().nth(f)? = v;
                            Some(old)
                        }) as Setter
                    })
                    .collect(),
                Step::Pool(_) => (0..9)
                    .map(|f| {
                        Box::new(move |s: &mut Step, v: u32| {
                            let Step::Pool(a) = s else { return None };
                            let slot = [
                                &mut a.input,
                                &mut a.out,
                                &mut a.in_h,
                                &mut a.in_w,
                                &mut a.in_c,
                                &mut a.out_h,
                                &mut a.out_w,
                                &mut a.k_h,
                                &mut a.s_h,
                            ];
                            let old = *slot[f];
                            *slot.into_iter().nth(f)? = v;
                            Some(old)
                        }) as Setter
                    })
                    .collect(),
                Step::Linear(_) => (0..5)
                    .map(|f| {
                        Box::new(move |s: &mut Step, v: u32| {
                            let Step::Linear(a) = s else { return None };
                            let slot = [&mut a.input, &mut a.out, &mut a.weights, &mut a.n_in, &mut a.out_c];
                            let old = *slot[f];
                            *slot.into_iter().nth(f)? = v;
                            Some(old)
                        }) as Setter
                    })
                    .collect(),
                _ => Vec::new(),
            };
            for set in &fields {
                let mut probe = *step;
                let Some(old) = set(&mut probe, 0) else { continue };
                for v in values(old) {
                    let mut steps = layer.steps.to_vec();
                    set(&mut steps[si], v);
                    let mut layers = desc.layers.to_vec();
                    layers[li].steps = Vec::leak(steps);
                    try_desc(Box::leak(Box::new(NetworkDesc { layers: Vec::leak(layers), ..*desc })));
                }
            }
        }
    }
    assert!(refused > 100 && ran > 10, "refused {refused}, ran {ran}");
}
