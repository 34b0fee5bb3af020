//! Property tests of the tiler and the plan executor over thousands of random layers and
//! budgets: every plan stays within its budgets and its execution equals the golden
//! interpreter; a refused budget names a smallest budget that does fit.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::DType;
use frontnet_runtime_host::executor::execute;
use frontnet_runtime_host::{Activation, Values, run};
use frontnet_tests::random_layers::{Layer, Lcg, graph_of};
use proptest::prelude::*;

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
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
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
            if let Some(l2) = l2
                && msg.contains("the L2 budget is")
            {
                // A deliberately tiny L2, refused with the bytes it needs: the claim must hold.
                // "needs W B of L2 for weights ... and S B of staging ... the L2 budget is L B"
                let after = |key: &str| -> Option<u64> {
                    let rest = &msg[msg.find(key)? + key.len()..];
                    rest.split_whitespace().next()?.parse().ok()
                };
                let (Some(weights), Some(staging), Some(budget)) =
                    (after("needs "), after("and "), after("the L2 budget is "))
                else {
                    return Err(TestCaseError::fail(format!("no byte counts in: {msg}")));
                };
                prop_assert_eq!(budget, u64::from(l2), "{}", msg);
                prop_assert!(
                    weights + staging > u64::from(l2),
                    "refused although {} + {} B fit {} B: {}",
                    weights,
                    staging,
                    l2,
                    msg
                );
                return Ok(());
            }
            prop_assert!(msg.contains("smallest L1 budget that fits is"), "{layer:?} {shape:?} L1 {l1}: {msg}");
            let smallest = frontnet_tests::smallest_l1_budget(&msg).unwrap();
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
