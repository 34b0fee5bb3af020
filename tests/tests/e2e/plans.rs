//! DeployPlans of the Frontnet models: executed on the simulated memories they equal the golden
//! interpreter bit for bit, at DORY's, GreenWaves' and a tight L1 budget, under both policies;
//! and they are what the issue asks of them (L2 residency, fewer tiles than DORY, determinism).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::report;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::plan::WeightsHome;
use frontnet_runtime_host::executor::execute;
use frontnet_tests::*;

fn shipped(v: &str) -> frontnet_ir::Graph {
    load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default())
}

#[test]
fn plans_execute_bit_exactly_at_every_budget_and_policy() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    for v in VARIANTS {
        let graph = shipped(v);
        for img in ["sample-87", "himax-test0"] {
            let path = image(v, img);
            let golden = run(&graph, &path);
            let input =
                frontnet_runtime_host::input::load_input(&path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
            for policy in [Policy::Default, Policy::Dory] {
                // DORY's policy runs every kernel on all 8 cores: 20,000 B is too small for their
                // im2col buffers, as it is for DORY itself (checked below); its stacks leave
                // 36,700 B of the L1, the most it may plan in.
                let budgets: &[u32] =
                    if policy == Policy::Dory { &[36_700, 30_000] } else { &[36_700, 52_736, 20_000] };
                for &l1 in budgets {
                    let opts = PlanOptions { policy, l1_budget: Some(l1), ..Default::default() };
                    let plan =
                        build_plan(&graph, &target, &opts).unwrap_or_else(|e| panic!("{v} {policy:?} L1 {l1}: {e}"));
                    assert!(
                        plan.used[0] <= l1 && plan.used[1] <= plan.budgets.l2,
                        "{v} {policy:?} L1 {l1}: {:?}",
                        plan.used
                    );
                    let trace = execute(&plan, &input).unwrap_or_else(|e| panic!("{v} {img} {policy:?} L1 {l1}: {e}"));
                    assert_eq!(
                        trace.output.values,
                        golden.output_int.as_ref().unwrap().values,
                        "{v} {img} {policy:?} L1 {l1}"
                    );
                    // Every layer's output in L2 equals the golden activation of the same node.
                    for (node, value) in &trace.layers {
                        let g = golden.layers.iter().find(|l| &l.node == node).unwrap();
                        assert_eq!(value.values, g.value.values, "{v} {img} {policy:?} L1 {l1}: layer {node}");
                    }
                }
            }
        }
    }
}

#[test]
fn frontnet_160x32_keeps_all_weights_in_l2_with_fewer_tiles_than_dory() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = shipped("160x32");
    let plan = build_plan(&graph, &target, &PlanOptions::default()).unwrap();
    assert_eq!(plan.budgets.code_reserve, 80_000);
    assert!(plan.layers.iter().filter(|l| l.weight_bytes > 0).all(|l| l.weights_home == Some(WeightsHome::L2)));
    let peak = plan.budgets.code_reserve + plan.used[1];
    assert!(peak <= 512 * 1024, "peak L2 {peak} B");
    // The conv+pool fusion keeps the 48x80x32 conv output out of L2.
    let activations = plan.buffers.iter().filter(|b| !b.name.ends_with(".weights"));
    assert!(activations.clone().all(|b| b.bytes < 122_880), "{:?}", activations.collect::<Vec<_>>());
    // DORY's own tiling of this network at 36,700 B of L1 has 76 tiles (nanocockpit manifest).
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(reference("nanocockpit-frontnet-160x32-bgaug/manifest.json")).unwrap(),
    )
    .unwrap();
    let dory_tiles = manifest["dory_deployment_facts"]["dory_l1_tiles_total"].as_u64().unwrap();
    let at_dory_budget =
        build_plan(&graph, &target, &PlanOptions { l1_budget: Some(36_700), ..Default::default() }).unwrap();
    let ours: u64 = at_dory_budget.layers.iter().map(|l| l.tiles as u64).sum();
    assert!(ours < dory_tiles, "{ours} tiles, DORY {dory_tiles}");
}

#[test]
fn dory_policy_streams_weights_from_l3_without_fusion() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan =
        build_plan(&shipped("160x32"), &target, &PlanOptions { policy: Policy::Dory, ..Default::default() }).unwrap();
    assert_eq!((plan.budgets.l1, plan.budgets.l2, plan.budgets.code_reserve), (36_700, 380_000, 132_000));
    assert_eq!(plan.layers.len(), 9, "no conv+pool fusion");
    assert!(plan.layers.iter().all(|l| l.buffering == 1));
    assert!(plan.layers.iter().filter(|l| l.weight_bytes > 0).all(|l| l.weights_home == Some(WeightsHome::L3)));
    // DORY's weight block sizes: 307,248 B in all (weights + 32-bit κ, λ; FC bias).
    let total: u32 = plan.layers.iter().map(|l| l.weight_bytes).sum();
    assert_eq!(total, 307_232, "weights + κ + λ as 32-bit values");
}

#[test]
fn dory_policy_cannot_fit_20000_bytes_of_l1_and_says_why() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let opts = PlanOptions { policy: Policy::Dory, l1_budget: Some(20_000), ..Default::default() };
    let e = build_plan(&shipped("160x32"), &target, &opts).unwrap_err().to_string();
    assert!(e.contains("im2col buffers") && e.contains("smallest L1 budget that fits"), "{e}");
}

#[test]
fn too_small_a_budget_names_the_binding_buffer_and_the_smallest_budget() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = shipped("160x32");
    let e = build_plan(&graph, &target, &PlanOptions { l1_budget: Some(6_000), ..Default::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not fit the L1 budget of 6000 B") && e.contains("smallest L1 budget that fits is"), "{e}");
    let smallest = frontnet_tests::smallest_l1_budget(&e).unwrap();
    let layer = e.split('\'').nth(1).unwrap().to_string();
    // That budget is enough for every layer (it is the largest of their smallest).
    let r = build_plan(&graph, &target, &PlanOptions { l1_budget: Some(smallest), ..Default::default() });
    assert!(r.is_ok(), "{layer}: {:?}", r.err().map(|e| e.to_string()));
    let e = build_plan(&graph, &target, &PlanOptions { l2_budget: Some(100_000), ..Default::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("L2 budget is 100000 B"), "{e}");
}

#[test]
fn same_input_gives_byte_identical_plans_and_reports() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    for v in VARIANTS {
        let graph = shipped(v);
        for policy in [Policy::Default, Policy::Dory] {
            let opts = PlanOptions { policy, ..Default::default() };
            let a = serde_json::to_string(&build_plan(&graph, &target, &opts).unwrap()).unwrap();
            let b = serde_json::to_string(&build_plan(&graph, &target, &opts).unwrap()).unwrap();
            assert_eq!(a, b, "{v} {policy:?}");
            let op = frontnet_compiler::cost::operating_point::default_point(&target).unwrap();
            let ra = report::render_text(&report::build_with(&graph, &target, &opts, &op).unwrap());
            let rb = report::render_text(&report::build_with(&graph, &target, &opts, &op).unwrap());
            assert_eq!(ra, rb);
        }
    }
}

#[test]
fn activations_spill_to_l3_when_l2_is_short_and_stay_bit_exact() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = shipped("160x32");
    let path = image("160x32", "sample-87");
    let golden = run(&graph, &path);
    let input = frontnet_runtime_host::input::load_input(&path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
    for l2 in [185_000, 180_000] {
        let plan = build_plan(&graph, &target, &PlanOptions { l2_budget: Some(l2), ..Default::default() }).unwrap();
        assert!(plan.used[1] <= l2);
        let spilled: Vec<_> = plan
            .buffers
            .iter()
            .filter(|b| b.addr.level == frontnet_ir::plan::Level::L3 && !b.name.ends_with(".weights"))
            .collect();
        assert!(!spilled.is_empty(), "L2 {l2}: nothing spilled");
        let trace = execute(&plan, &input).unwrap();
        assert_eq!(trace.output.values, golden.output_int.as_ref().unwrap().values, "L2 {l2}");
        for (node, value) in &trace.layers {
            let g = golden.layers.iter().find(|l| &l.node == node).unwrap();
            assert_eq!(value.values, g.value.values, "L2 {l2}: layer {node}");
        }
    }
}

/// Every engine command the shipped plans imply (runtime-gap8's splitting rule over the plan's
/// transfers and limits) stays off the SDK's slow paths: cluster-DMA commands under 32 KiB,
/// HyperRAM requests whole 4-byte multiples.
#[test]
fn engine_commands_stay_off_the_sdk_slow_paths() {
    use frontnet_ir::plan::{Engine, Level, Step};
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    for v in VARIANTS {
        let graph = shipped(v);
        for policy in [Policy::Default, Policy::Dory] {
            let plan = build_plan(&graph, &target, &PlanOptions { policy, ..Default::default() }).unwrap();
            let (mut dma, mut ram) = (0, 0);
            for step in plan.prologue.iter().chain(plan.layers.iter().flat_map(|l| &l.steps)) {
                let Step::Start(t) = step else { continue };
                // The near side is L1 for the DMA, L2 for the HyperRAM.
                let near_is_dst =
                    matches!((t.engine, t.dst.level), (Engine::ClusterDma, Level::L1) | (Engine::MicroDma, Level::L2));
                let near1 = if near_is_dst { t.copy.dst_stride1 } else { t.copy.src_stride1 };
                let max = if t.engine == Engine::ClusterDma {
                    plan.max_command_bytes()
                } else {
                    plan.ram_max_command_bytes()
                };
                for size in t.copy.command_sizes(max, near1) {
                    match t.engine {
                        Engine::ClusterDma => {
                            assert!(
                                size < 32 * 1024,
                                "{v} {policy:?}: transfer {} issues a {size} B DMA command",
                                t.id
                            );
                            dma += 1;
                        }
                        Engine::MicroDma => {
                            assert!(size % 4 == 0, "{v} {policy:?}: transfer {} issues a {size} B RAM request", t.id);
                            ram += 1;
                        }
                    }
                }
            }
            assert!(dma > 0 && (policy == Policy::Default || ram > 0), "{v} {policy:?}: {dma} DMA, {ram} RAM commands");
        }
    }
}

#[test]
fn command_sizes_follow_the_platform_rule() {
    use frontnet_ir::plan::Copy3d;
    // One contiguous 36,864 B row: two commands under a 32,764 B limit.
    assert_eq!(Copy3d::linear(36_864).command_sizes(32_764, 0), vec![32_764, 4_100]);
    // Rows contiguous on the near side that fit: one 2-D command per block.
    let c = Copy3d { len: 96, n1: 10, src_stride1: 160, dst_stride1: 96, n2: 2, src_stride2: 4000, dst_stride2: 960 };
    assert_eq!(c.command_sizes(32_764, 96), vec![960, 960]);
    // Not contiguous near: a command per row.
    assert_eq!(c.command_sizes(32_764, 100).len(), 20);
}

/// The report's "weights of the next layers" column is what each layer's steps copy from L3 for
/// later layers (started there, waited for in a later layer) — read from the plan, not
/// re-derived from the policy: with `--l2-budget 200000` the 160×32 plan streams each layer's
/// weights itself and prefetches nothing.
#[test]
fn the_reports_next_layer_weights_are_the_plans_prefetches() {
    use frontnet_ir::plan::{Engine, Step};
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let op = frontnet_compiler::cost::operating_point::default_point(&target).unwrap();
    let g = shipped("160x32");
    let mut any_prefetch = false;
    for (l2_budget, policy) in [
        (Some(200_000), Policy::Default),
        (Some(330_000), Policy::Default),
        (None, Policy::Default),
        (None, Policy::Dory),
    ] {
        let o = PlanOptions { policy, l2_budget, ..Default::default() };
        let plan = build_plan(&g, &target, &o).unwrap();
        let r = report::from_plan(&plan, &op).unwrap();
        for (i, (lp, row)) in plan.layers.iter().zip(&r.layers).enumerate() {
            let waited_later: std::collections::BTreeSet<u32> = plan.layers[i + 1..]
                .iter()
                .flat_map(|l| &l.steps)
                .filter_map(|s| if let Step::Wait(id) = s { Some(*id) } else { None })
                .collect();
            let prefetched: u64 = lp
                .steps
                .iter()
                .filter_map(|s| match s {
                    Step::Start(t) if t.engine == Engine::MicroDma && waited_later.contains(&t.id) => {
                        Some(t.copy.bytes())
                    }
                    _ => None,
                })
                .sum();
            any_prefetch |= prefetched > 0;
            let next = row.deploy.as_ref().unwrap().l2_bytes.weights_next;
            assert_eq!(next, prefetched, "{l2_budget:?} {policy:?} layer {i} '{}'", lp.name);
            if l2_budget == Some(200_000) {
                assert_eq!(next, 0, "layer {i}: nothing is prefetched at a 200 kB L2 budget");
            }
        }
    }
    assert!(any_prefetch, "a 330 kB L2 budget prefetches the next layers' weights");
}
