//! Property tests of the tiler and the plan executor over thousands of random layers and
//! budgets: every plan stays within its budgets and its execution equals the golden
//! interpreter; a refused budget names a smallest budget that does fit.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::target::Target;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::shape::infer_shapes;
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};
use frontnet_runtime_host::executor::execute;
use frontnet_runtime_host::{Activation, Values, run};
use proptest::prelude::*;

/// Deterministic values from a seed.
struct Lcg(u64);

impl Lcg {
    fn int(&mut self, lo: i64, hi: i64) -> i64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        lo + ((self.0 >> 33) as i64).rem_euclid(hi - lo + 1)
    }
    fn vec(&mut self, n: usize, lo: i64, hi: i64) -> Vec<i64> {
        (0..n).map(|_| self.int(lo, hi)).collect()
    }
}

#[derive(Clone, Debug)]
enum Layer {
    Conv { cout: usize, k: usize, stride: usize, pad: usize, depthwise: bool, pool: bool },
    MaxPool { k: usize, stride: usize, pad: usize },
    AvgPool { k: usize, stride: usize, pad: usize, include_pad: bool },
    Add,
    Linear { outs: usize, requant: bool },
}

fn node(name: &str, op: Op, inputs: &[&str]) -> Node {
    Node {
        name: name.into(),
        op,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: vec![format!("{name}_out")],
    }
}

/// A one- or two-layer integer graph around `layer` on an `[h, w, c]` input.
fn graph_of(layer: &Layer, [h, w, c]: [usize; 3], seed: u64) -> Option<Graph> {
    let mut r = Lcg(seed);
    let mut g = Graph { name: "case".into(), inputs: vec!["x".into()], ..Default::default() };
    g.add_tensor(Tensor::activation("x", DType::U8, vec![h, w, c]));
    let req = |shift| Requant { shift, min: 0, max: 255 };
    let conv = |g: &mut Graph, r: &mut Lcg, name: &str, input: &str, cin: usize, cout: usize, a: ConvAttrs| {
        let cin_g = cin / a.group;
        g.add_tensor(Tensor::constant_int(
            format!("{name}.w"),
            DType::I8,
            vec![cout, a.kernel[0], a.kernel[1], cin_g],
            r.vec(cout * a.kernel[0] * a.kernel[1] * cin_g, -20, 20),
        ));
        g.add_tensor(Tensor::constant_int(format!("{name}.k"), DType::I32, vec![cout], r.vec(cout, 1, 6)));
        g.add_tensor(Tensor::constant_int(format!("{name}.l"), DType::I32, vec![cout], r.vec(cout, -400, 800)));
        let (w, k, l) = (format!("{name}.w"), format!("{name}.k"), format!("{name}.l"));
        g.nodes.push(node(name, Op::QConv { conv: a, requant: req(6) }, &[input, &w, &k, &l]));
    };
    let out = match layer {
        Layer::Conv { cout, k, stride, pad, depthwise, pool } => {
            let (group, cout) = if *depthwise { (c, c) } else { (1, *cout) };
            let a = ConvAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4], dilation: [1, 1], group };
            conv(&mut g, &mut r, "conv", "x", c, cout, a);
            if *pool {
                g.nodes.push(node(
                    "pool",
                    Op::MaxPool(PoolAttrs { kernel: [2, 2], stride: [2, 2], pads: [0; 4] }),
                    &["conv_out"],
                ));
                "pool_out"
            } else {
                "conv_out"
            }
        }
        Layer::MaxPool { k, stride, pad } => {
            g.nodes.push(node(
                "pool",
                Op::MaxPool(PoolAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4] }),
                &["x"],
            ));
            "pool_out"
        }
        Layer::AvgPool { k, stride, pad, include_pad } => {
            let pool = PoolAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4] };
            let op = Op::QAvgPool {
                pool,
                count_include_pad: *include_pad,
                mul: r.int(1, 9),
                add: r.int(0, 3),
                requant: req(2),
            };
            g.nodes.push(node("pool", op, &["x"]));
            "pool_out"
        }
        Layer::Add => {
            let a = ConvAttrs { kernel: [1, 1], stride: [1, 1], pads: [0; 4], dilation: [1, 1], group: 1 };
            conv(&mut g, &mut r, "conv", "x", c, c, a);
            g.nodes.push(node(
                "add",
                Op::QAdd { mul_a: r.int(1, 9), mul_b: r.int(1, 9), requant: req(3) },
                &["x", "conv_out"],
            ));
            "add_out"
        }
        Layer::Linear { outs, requant } => {
            g.nodes.push(node("flat", Op::Flatten, &["x"]));
            let n = h * w * c;
            g.add_tensor(Tensor::constant_int("fc.w", DType::I8, vec![*outs, n], r.vec(outs * n, -30, 30)));
            g.add_tensor(Tensor::constant_int("fc.b", DType::I32, vec![*outs], r.vec(*outs, -1000, 1000)));
            g.nodes.push(node("fc", Op::QLinear { requant: None }, &["flat_out", "fc.w", "fc.b"]));
            if *requant {
                g.nodes.push(node(
                    "rq",
                    Op::QRequant { mul: r.int(1, 5), add: r.int(0, 100), requant: req(8) },
                    &["fc_out"],
                ));
                "rq_out"
            } else {
                "fc_out"
            }
        }
    };
    g.outputs.push(out.into());
    infer_shapes(&mut g).ok()?;
    frontnet_ir::validate::validate(&g).ok()?;
    Some(g)
}

fn check(
    layer: Layer,
    shape: [usize; 3],
    l1: u32,
    l2: Option<u32>,
    policy: Policy,
    seed: u64,
) -> Result<(), TestCaseError> {
    let graph = graph_of(&layer, shape, seed);
    // Geometry that does not fit the input is rejected (proptest fails if that happens too often).
    prop_assume!(graph.is_some());
    let graph = graph.unwrap();
    let target = Target::builtin("gap8").unwrap();
    let x = Activation {
        dtype: DType::U8,
        shape: shape.to_vec(),
        values: Values::Int(Lcg(seed ^ 7).vec(shape.iter().product(), 0, 255)),
    };
    let golden = run(&graph, std::slice::from_ref(&x)).unwrap();
    let opts = PlanOptions { policy, l1_budget: Some(l1), l2_budget: l2, ..Default::default() };
    let plan = match build_plan(&graph, &target, &opts) {
        Ok(p) => p,
        Err(e) => {
            let msg = e.to_string();
            if l2.is_some() && msg.contains("the L2 budget is") {
                return Ok(()); // a deliberately tiny L2: refused with the bytes it needs
            }
            prop_assert!(msg.contains("smallest L1 budget that fits is"), "{layer:?} {shape:?} L1 {l1}: {msg}");
            let smallest: u32 = msg.rsplit("fits is ").next().unwrap().trim_end_matches(" B").parse().unwrap();
            prop_assert!(smallest > l1);
            // The budget the error names really is enough.
            return check(layer, shape, smallest.max(l1 + 1), l2, policy, seed);
        }
    };
    prop_assert!(plan.used[0] <= plan.budgets.l1, "L1 {:?} over {:?}", plan.used, plan.budgets);
    prop_assert!(plan.used[1] <= plan.budgets.l2);
    prop_assert!(l2.is_none_or(|l2| plan.budgets.l2 == l2));
    for lp in &plan.layers {
        prop_assert!(lp.l1_bytes <= l1);
    }
    let trace =
        execute(&plan, &x).map_err(|e| TestCaseError::fail(format!("{layer:?} {shape:?} L1 {l1} {policy:?}: {e}")))?;
    let expected = run(&graph, std::slice::from_ref(&x)).unwrap().outputs[0].values.clone();
    prop_assert_eq!(&trace.output.values, &expected, "{:?} {:?} L1 {} {:?}", layer, shape, l1, policy);
    for (name, v) in &trace.layers {
        let g = golden.layers.iter().find(|l| &l.node == name).unwrap();
        prop_assert_eq!(&v.values, &g.value.values, "layer {}", name);
    }
    Ok(())
}

fn policy() -> impl Strategy<Value = Policy> {
    prop_oneof![Just(Policy::Default), Just(Policy::Dory)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    #[test]
    fn random_convolutions(h in 1usize..14, w in 1usize..14, c in 1usize..12, cout in 1usize..20, k in 1usize..4,
                           stride in 1usize..3, pad in 0usize..2, depthwise in any::<bool>(), pool in any::<bool>(),
                           l1 in 600u32..20_000, l2 in proptest::option::of(200u32..3_000), policy in policy(), seed in any::<u64>()) {
        // A small L2 budget spills activations to L3.
        check(Layer::Conv { cout, k, stride, pad: pad.min(k - 1), depthwise, pool }, [h, w, c], l1, l2, policy, seed)?;
    }

    #[test]
    fn random_pools_and_adds(h in 1usize..16, w in 1usize..16, c in 1usize..20, k in 1usize..4, stride in 1usize..3,
                             pad in 0usize..2, kind in 0u8..3, include_pad in any::<bool>(),
                             l1 in 100u32..8_000, l2 in proptest::option::of(100u32..2_000), policy in policy(), seed in any::<u64>()) {
        let pad = pad.min(k - 1);
        let layer = match kind {
            0 => Layer::MaxPool { k, stride, pad },
            1 => Layer::AvgPool { k, stride, pad, include_pad },
            _ => Layer::Add,
        };
        check(layer, [h, w, c], l1, l2, policy, seed)?;
    }

    #[test]
    fn random_linear_layers(h in 1usize..6, w in 1usize..6, c in 1usize..16, outs in 1usize..24, requant in any::<bool>(),
                            l1 in 200u32..6_000, policy in policy(), seed in any::<u64>()) {
        check(Layer::Linear { outs, requant }, [h, w, c], l1, None, policy, seed)?;
    }
}
