//! DORY's other ops (depthwise/pointwise conv, Pad folded into conv, average and global
//! average pooling, residual Add, Gemm without transB, MatMul, old-PyTorch flatten, trailing
//! Softmax/LogSoftmax/Sigmoid), float and NEMO-integer, against onnxruntime's outputs
//! (fixtures made by scripts/make_synthetic_fixtures.py).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_ir::Op;
use frontnet_tests::*;

fn check(name: &str, tolerance: f64) -> frontnet_ir::Graph {
    let graph = load(&fixture(&format!("synthetic/{name}.onnx")), &ImportOptions::default());
    let trace = run(&graph, &fixture(&format!("synthetic/{name}.input.npy")));
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture(&format!("synthetic/{name}.expected.json"))).unwrap())
            .unwrap();
    let expected: Vec<f64> = expected["output"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let out: Vec<f64> = trace.outputs.iter().flat_map(|o| o.to_f64()).collect();
    assert_eq!(out.len(), expected.len(), "{name}");
    for (k, (o, e)) in out.iter().zip(&expected).enumerate() {
        assert!((o - e).abs() <= tolerance, "{name} output {k}: {o} vs onnxruntime {e}");
    }
    graph
}

fn op_names(g: &frontnet_ir::Graph) -> Vec<&'static str> {
    g.nodes.iter().map(|n| n.op.name()).collect()
}

#[test]
fn float_ops_opset13_and_opset9() {
    for name in ["float_ops_opset13", "float_ops_opset9"] {
        let g = check(name, 1e-5);
        let ops = op_names(&g);
        assert!(!ops.contains(&"Pad"), "{name}: Pad should fold into the depthwise conv: {ops:?}");
        let depthwise = g.nodes.iter().find_map(|n| match &n.op {
            Op::Conv(a) if a.group > 1 => Some(a.clone()),
            _ => None,
        });
        assert_eq!(depthwise.map(|a| (a.group, a.pads)), Some((4, [1, 1, 1, 1])), "{name}");
        for op in ["BatchNormalization", "AveragePool", "Add", "GlobalAveragePool", "Linear", "Softmax"] {
            assert!(ops.contains(&op), "{name} lacks {op}: {ops:?}");
        }
    }
}

#[test]
fn integer_ops_match_onnxruntime_exactly() {
    let g = check("integer_ops", 1e-3);
    let ops = op_names(&g);
    // The mean is floored before its requantization here, so pool and requant stay apart.
    let expected = [
        "QConv",
        "QConv",
        "QConv",
        "QAdd",
        "QAvgPool",
        "QRequant",
        "MaxPool",
        "Flatten",
        "QLinear",
        "Dequantize",
        "LogSoftmax",
    ];
    assert_eq!(ops, expected);
    let g = check("integer_gap", 0.0);
    assert_eq!(op_names(&g), ["QConv", "QAvgPool", "Flatten", "QLinear", "Dequantize", "Sigmoid"]);
}

#[test]
fn integer_average_pooling_requantizes_like_pulp_nn() {
    // AveragePool → Mul → Div → Floor → Clip folds into one QAvgPool: floor(Σx·M / n) >> d.
    let g = check("integer_pool_requant", 0.0);
    assert_eq!(op_names(&g), ["QConv", "QAvgPool", "QAvgPool", "Flatten", "QLinear", "Dequantize"]);
}

#[test]
fn integer_linear_layers_with_per_channel_requantization() {
    let g = check("integer_mlp", 0.0);
    assert_eq!(op_names(&g), ["Flatten", "QLinear", "QRequant", "QLinear", "Dequantize"]);
    let requant = g.nodes.iter().find(|n| n.op.name() == "QRequant").unwrap();
    assert_eq!(requant.inputs.len(), 3, "per-channel κ and λ");
    // Numbered as DORY numbers layers: the hidden FC and its requantization are one layer.
    let trace = run(&g, &fixture("synthetic/integer_mlp.input.npy"));
    let layers = numbered_layers(&g, &trace);
    assert_eq!(layers.len(), 2);
}

/// A Clip with only a lower bound imports with the largest float as its upper bound (a missing
/// bound is no bound), matches onnxruntime, and survives model.json (which holds no infinity).
#[test]
fn a_clip_without_an_upper_bound_round_trips_through_model_json() {
    let g = check("float_clip_min_only", 1e-6);
    let text = frontnet_ir::json::to_json(&g).unwrap();
    let again = frontnet_ir::json::from_json(&text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(frontnet_ir::json::to_json(&again).unwrap(), text);
    let clip = g.nodes.iter().find_map(|n| match n.op {
        Op::Clip { min, max } => Some((min, max)),
        _ => None,
    });
    assert_eq!(clip, Some((-0.25, f32::MAX)));
}

/// NEMO's residual add feeding a conv with no clip after it: imported as DORY's saturating add.
/// In range it equals onnxruntime exactly and warns of nothing; out of range the plan executor
/// agrees with the interpreter's saturation, which is reported naming the layer.
#[test]
fn an_integer_add_without_a_clip_saturates_as_dorys_add_kernel() {
    use frontnet_compiler::tiler::{PlanOptions, build_plan};
    let g = check("integer_residual_in_range", 0.0);
    let add = g.nodes.iter().find(|n| matches!(n.op, Op::QAdd { .. })).unwrap();
    assert!(matches!(&add.op, Op::QAdd { saturate: true, requant, .. } if (requant.min, requant.max) == (0, 255)));
    let input = fixture("synthetic/integer_residual_in_range.input.npy");
    assert!(run(&g, &input).warnings.is_empty());

    let g = load(&fixture("synthetic/integer_residual_saturating.onnx"), &ImportOptions::default());
    let input = fixture("synthetic/integer_residual_saturating.input.npy");
    let trace = run(&g, &input);
    assert_eq!(trace.warnings.len(), 1, "{:?}", trace.warnings);
    assert!(trace.warnings[0].contains(&format!("'{}'", add.name)) && trace.warnings[0].contains("changed"));
    let x = frontnet_runtime_host::input::load_input(&input, g.tensor(&g.inputs[0]).unwrap()).unwrap();
    for l1 in [None, Some(4_000)] {
        let opts = PlanOptions { l1_budget: l1, ..Default::default() };
        let plan = build_plan(&g, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
        let planned = frontnet_runtime_host::executor::execute(&plan, &x).unwrap();
        assert_eq!(Some(&planned.output.values), trace.output_int.as_ref().map(|o| &o.values), "L1 {l1:?}");
    }
}

/// A 1-D network (input [1, C, L]; Conv with kernel_shape [K], a dilated causal conv, a strided
/// conv, a 1-D max-pool) runs as one row: equal to onnxruntime, and the plan executor equal to the
/// interpreter under both policies and a small L1 budget.
#[test]
fn a_one_dimensional_temporal_network_runs_as_one_row() {
    use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
    let g = check("integer_temporal", 0.0);
    assert_eq!(g.tensor(&g.inputs[0]).unwrap().shape, vec![1, 32, 3]);
    let dilated = g.nodes.iter().find_map(|n| match &n.op {
        Op::QConv { conv, .. } if conv.dilation != [1, 1] => Some((conv.dilation, conv.pads)),
        _ => None,
    });
    assert_eq!(dilated, Some(([1, 2], [0, 4, 0, 0])), "the causal dilated conv pads only on the left");
    let input = fixture("synthetic/integer_temporal.input.npy");
    let golden = run(&g, &input).output_int.unwrap();
    let x = frontnet_runtime_host::input::load_input(&input, g.tensor(&g.inputs[0]).unwrap()).unwrap();
    for (policy, l1) in [(Policy::Default, None), (Policy::Dory, Some(2_500)), (Policy::Default, Some(2_000))] {
        let opts = PlanOptions { policy, l1_budget: l1, ..Default::default() };
        let plan = build_plan(&g, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
        let out = frontnet_runtime_host::executor::execute(&plan, &x).unwrap().output;
        assert_eq!(out.values, golden.values, "{policy:?} L1 {l1:?}");
    }
}

/// Requantizations after any integer op, found by dataflow: a per-channel batch-norm after a
/// max-pool (a depthwise 1×1 conv of unit weights on the target) and after a conv's clip, NEMO's
/// two-stage residual add (its first stage up to 1,020, wider than uint8: one add kernel with a
/// second requantization) and a batch-norm after a hidden linear layer (a 1×1 conv with the bias
/// folded into λ). Equal to onnxruntime, and every plan equal to the interpreter.
#[test]
fn requantizations_after_any_integer_op_deploy_bit_exactly() {
    use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
    use frontnet_ir::plan::Kernel;
    let g = check("integer_requant_anywhere", 0.0);
    let ops = op_names(&g);
    assert_eq!(ops.iter().filter(|o| **o == "QRequant").count(), 4, "{ops:?}");
    let add = g.nodes.iter().find_map(|n| match &n.op {
        Op::QAdd { requant, saturate, .. } => Some((requant.shift, requant.min, requant.max, *saturate)),
        _ => None,
    });
    assert_eq!(add, Some((1, 0, 1020, false)), "the first stage's clamp is the sum's own range");
    let input = fixture("synthetic/integer_requant_anywhere.input.npy");
    let golden = run(&g, &input).output_int.unwrap();
    let x = frontnet_runtime_host::input::load_input(&input, g.tensor(&g.inputs[0]).unwrap()).unwrap();
    for policy in [Policy::Default, Policy::Dory] {
        for l1 in [None, Some(36_700), Some(20_000), Some(2_500)] {
            let opts = PlanOptions { policy, l1_budget: l1, ..Default::default() };
            let plan = build_plan(&g, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
            frontnet_ir::plan_valid::validate(&plan).unwrap();
            let kinds: Vec<&str> = plan.layers.iter().map(|l| l.op.as_str()).collect();
            assert!(kinds.contains(&"QAdd+QRequant") && kinds.contains(&"QLinear+QRequant"), "{kinds:?}");
            assert!(plan.layers.iter().any(|l| matches!(&l.kernel, Kernel::Add(a) if a.then.is_some())));
            let out = frontnet_runtime_host::executor::execute(&plan, &x).unwrap().output;
            assert_eq!(out.values, golden.values, "{policy:?} L1 {l1:?}");
        }
    }
}

/// Output heads of one linear layer (PULP-DroNet's steering and collision as `Gather`s with a
/// Sigmoid on one; `Slice` and `Split` heads with Softmax and Sigmoid): each graph output named in
/// `run`'s JSON and equal to onnxruntime's, on the interpreter and on every plan.
#[test]
fn output_heads_are_named_and_equal_onnxruntime_on_every_path() {
    use frontnet_compiler::tiler::{PlanOptions, Policy};
    for name in ["integer_two_heads", "integer_heads_slice_split"] {
        let g = check(name, 1e-6);
        let expected: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(fixture(&format!("synthetic/{name}.expected.json"))).unwrap(),
        )
        .unwrap();
        let expected = expected["outputs"].as_object().unwrap();
        let input = fixture(&format!("synthetic/{name}.input.npy"));
        let golden = frontnet_compiler::run::summarize(&g, &run(&g, &input));
        let mut names: Vec<&String> = golden.outputs.iter().map(|(n, _)| n).collect();
        names.sort();
        assert_eq!(names, expected.keys().collect::<Vec<_>>(), "{name}");
        for policy in [Policy::Default, Policy::Dory] {
            for l1 in [None, Some(36_700), Some(20_000)] {
                let opts = PlanOptions { policy, l1_budget: l1, ..Default::default() };
                let plan = frontnet_compiler::tiler::build_plan(
                    &g,
                    &frontnet_compiler::target::builtin("gap8").unwrap(),
                    &opts,
                )
                .unwrap();
                let planned = frontnet_compiler::run::run_plan(plan, &input).unwrap();
                frontnet_ir::plan_valid::validate(&planned.plan).unwrap();
                assert_eq!(planned.plan.io.heads.len(), expected.len(), "{name}");
                let summary = frontnet_compiler::run::summarize_planned(&planned);
                assert_eq!(summary.output_int, golden.output_int, "{name} {policy:?} {l1:?}");
                for ((n, v), (gn, gv)) in summary.outputs.iter().zip(&golden.outputs) {
                    assert_eq!((n, v), (gn, gv), "{name} {policy:?} {l1:?}");
                    let e: Vec<f64> = expected[n].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                    assert!(
                        v.len() == e.len() && v.iter().zip(&e).all(|(a, b)| (a - b).abs() <= 1e-6),
                        "{n}: {v:?} vs onnxruntime {e:?}"
                    );
                }
            }
        }
    }
}
