//! QDQ ONNX (onnxruntime's `quantize_static`, per-tensor and per-channel weight scales, uint8
//! and int8 activations) lowered to the integer IR: every quantized tensor within one output step
//! of onnxruntime's own QDQ execution, the float output within one step of its scale, and the
//! deployed plans equal to the interpreter (the emitted C: tests/c_backend.rs; fixtures made by
//! scripts/make_qdq_fixtures.py).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_tests::*;

const FIXTURES: [&str; 4] = QDQ_FIXTURES;

/// The most a quantized tensor may differ from onnxruntime's, in output steps: the fixed point
/// (16-bit multipliers) and ties rounded up rather than to even move a value by at most one.
const MAX_STEPS: i64 = 1;

fn expected(name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixture(&format!("qdq/{name}.expected.json"))).unwrap()).unwrap()
}

#[test]
fn qdq_networks_stay_within_one_step_of_onnxruntime_at_every_layer() {
    for name in FIXTURES {
        let g = load(&fixture(&format!("qdq/{name}.onnx")), &ImportOptions::default());
        let trace = run(&g, &fixture(&format!("qdq/{name}.input.npy")));
        let e = expected(name);
        let layers = e["layers"].as_object().unwrap();
        let mut compared = 0;
        for l in &trace.layers {
            let Some(reference) = layers.get(&l.output) else { continue };
            let ours = l.value.as_int().unwrap();
            let reference: Vec<i64> = reference.as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
            // A view's tensor is its input's, HWC here and NCHW there: compare as multisets then.
            assert_eq!(ours.len(), reference.len(), "{name} {}", l.output);
            let worst = worst_difference(ours, &reference, &l.value.shape);
            assert!(worst <= MAX_STEPS, "{name}: '{}' differs from onnxruntime by {worst} steps", l.output);
            eprintln!("{name}: {} worst difference {worst} step(s) over {} values", l.output, ours.len());
            compared += 1;
        }
        assert!(compared >= 3, "{name}: only {compared} layers matched onnxruntime's tensors");
        let scale = e["output_scale"].as_f64().unwrap();
        let out = trace.outputs[0].to_f64();
        for (o, r) in out.iter().zip(e["output"].as_array().unwrap()) {
            let r = r.as_f64().unwrap();
            assert!((o - r).abs() <= MAX_STEPS as f64 * scale + 1e-6, "{name}: output {o} vs onnxruntime {r}");
        }
    }
}

/// The largest difference between our HWC tensor and onnxruntime's NCHW one of `shape`.
fn worst_difference(ours: &[i64], reference: &[i64], shape: &[usize]) -> i64 {
    let to_hwc = |k: usize| -> usize {
        match *shape {
            [h, w, c] => {
                let (ch, rest) = (k / (h * w), k % (h * w));
                rest * c + ch
            }
            _ => k,
        }
    };
    reference.iter().enumerate().map(|(k, &r)| (ours[to_hwc(k)] - r).abs()).max().unwrap_or(0)
}

#[test]
fn qdq_plans_equal_the_interpreter() {
    for name in FIXTURES {
        let g = load(&fixture(&format!("qdq/{name}.onnx")), &ImportOptions::default());
        let input = fixture(&format!("qdq/{name}.input.npy"));
        let golden = run(&g, &input).output_int.unwrap();
        let x = frontnet_runtime_host::input::load_input(&input, g.tensor(&g.inputs[0]).unwrap()).unwrap();
        for policy in [Policy::Default, Policy::Dory] {
            for l1 in [None, Some(36_700), Some(20_000)] {
                let opts = PlanOptions { policy, l1_budget: l1, ..Default::default() };
                let plan = build_plan(&g, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
                frontnet_ir::plan_valid::validate(&plan).unwrap();
                let out = frontnet_runtime_host::executor::execute(&plan, &x).unwrap().output;
                assert_eq!(out.values, golden.values, "{name} {policy:?} L1 {l1:?}");
            }
        }
    }
}

/// The reference `import` compares with (the QDQ model as onnxruntime executes it, in our float
/// interpreter) equals onnxruntime on every quantized tensor; against it the lowering stays within
/// one step on the fixtures' frames and on 25 random frames each.
#[test]
fn the_import_comparison_reference_is_onnxruntime_and_the_lowering_stays_within_a_step_of_it() {
    use frontnet_compiler::front::qdq_compare::{compare, default_frame};
    use frontnet_runtime_host::{Activation, Values};
    for name in FIXTURES {
        let path = fixture(&format!("qdq/{name}.onnx"));
        let g = load(&path, &ImportOptions::default());
        let reference = frontnet_compiler::front::load_qdq_reference(&path).unwrap().expect("a QDQ model");
        let e = expected(name);
        let frame = frontnet_runtime_host::input::load_input(
            &fixture(&format!("qdq/{name}.input.npy")),
            g.tensor(&g.inputs[0]).unwrap(),
        )
        .unwrap();
        // Against onnxruntime's own tensors: the same names, no difference.
        let differences = compare(&g, &reference, &frame).unwrap();
        assert!(differences.len() >= 3, "{name}: {differences:?}");
        for d in &differences {
            assert!(e["layers"].get(&d.tensor).is_some(), "{name}: '{}' is not an onnxruntime tensor", d.tensor);
            assert_eq!(d.worst_steps, 0, "{name}: {d:?}");
        }
        let mut frames = vec![default_frame(&g).unwrap()];
        let mut state = 12_345u64;
        for _ in 0..25 {
            let values = (0..frame.len())
                .map(|_| {
                    state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                    (state >> 56) as i64
                })
                .collect();
            frames.push(Activation { values: Values::Int(values), ..frame.clone() });
        }
        let mut worst = 0;
        for f in &frames {
            for d in compare(&g, &reference, f).unwrap() {
                assert!(d.worst_steps <= MAX_STEPS, "{name}: {d:?}");
                worst = worst.max(d.worst_steps);
            }
        }
        eprintln!("{name}: worst difference over {} frames: {worst} step(s)", frames.len());
    }
}
