//! The cost and energy estimate: sane and monotonic cycles, the overlap rules of the schedule,
//! the operating-point sweep, and a power fit that reproduces the stored coefficients.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::cost::estimate::estimate;
use frontnet_compiler::cost::fit::{GAP8_CALIBRATION, fit_power};
use frontnet_compiler::cost::fit_cycles::{GAP8_GVSOC_CYCLES, fit_cycles, residuals};
use frontnet_compiler::cost::operating_point::operating_point;
use frontnet_compiler::cost::sweep::sweep;
use frontnet_compiler::cost::{CostParams, KernelClass, KernelShape, kernel_cycles, simulate};
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::plan::{Addr, Copy3d, Engine, KernelCall, Level, Region, Step, Transfer};
use frontnet_tests::*;

fn call(h: u32, w: u32, c: u32, cin: u32) -> KernelCall {
    KernelCall {
        layer: 0,
        tile: 0,
        out: Region { h0: 0, w0: 0, c0: 0, h, w, c },
        input: Region { h0: 0, w0: 0, c0: 0, h: h + 2, w: w + 2, c: cin },
        pads: [0; 4],
        in_addr: vec![0],
        out_addr: 0,
        weights_addr: None,
        kappa_addr: None,
        lambda_addr: None,
        scratch_addr: None,
        im2col_addr: None,
        im2col_bytes: 0,
        split: Default::default(),
    }
}

#[test]
fn more_macs_never_take_fewer_cycles() {
    let p = CostParams::from_target(&frontnet_compiler::target::builtin("gap8").unwrap()).unwrap();
    let conv = KernelShape {
        kind: KernelClass::Conv,
        cores: 8,
        kernel: [3, 3],
        stride: [1, 1],
        cin_per_group: 32,
        pool: None,
        ..Default::default()
    };
    let mut last = 0.0;
    for (h, w, c) in [(1, 2, 4), (2, 2, 4), (8, 2, 4), (8, 4, 4), (8, 4, 8), (16, 8, 8), (16, 8, 32), (24, 40, 32)] {
        let cycles = kernel_cycles(&p, &conv, &call(h, w, c, 32));
        assert!(cycles >= last, "{h}x{w}x{c}: {cycles} < {last}");
        last = cycles;
    }
    // More input channels per output: more cycles; fewer cores: never faster.
    let more_cin = KernelShape { cin_per_group: 64, ..conv.clone() };
    assert!(kernel_cycles(&p, &more_cin, &call(8, 8, 16, 64)) > kernel_cycles(&p, &conv, &call(8, 8, 16, 32)));
    let four = KernelShape { cores: 4, ..conv.clone() };
    assert!(kernel_cycles(&p, &four, &call(16, 8, 16, 32)) >= kernel_cycles(&p, &conv, &call(16, 8, 16, 32)));
    // Sanity: the 4x2 kernel model stays below the 8-core peak of 32 MAC/cycle.
    let c = call(24, 40, 32, 32);
    let macs = 24.0 * 40.0 * 32.0 * 9.0 * 32.0;
    let mpc = macs / kernel_cycles(&p, &conv, &c);
    assert!(mpc > 8.0 && mpc < 32.0, "{mpc} MAC/cycle");
}

fn transfer(id: u32, bytes: u32) -> Step {
    let a = Addr { level: Level::L2, offset: 0 };
    Step::Start(Transfer {
        id,
        engine: Engine::ClusterDma,
        src: a,
        dst: Addr { level: Level::L1, offset: 0 },
        copy: Copy3d::linear(bytes),
    })
}

#[test]
fn overlapped_transfers_cost_the_max_blocking_ones_add() {
    let p = CostParams::from_target(&frontnet_compiler::target::builtin("gap8").unwrap()).unwrap();
    let k = |_: &KernelCall| 10_000.0;
    let dma = p.transfer_cycles(Engine::ClusterDma, &Copy3d::linear(40_000));
    let c = call(1, 1, 1, 1);
    let (issue, wait) = (p.dma_start_sw_cycles, p.dma_wait_sw_cycles);
    // Start a transfer, compute meanwhile, then wait: the transfer hides behind the compute.
    let overlapped = simulate(&p, &[transfer(1, 40_000), Step::Kernel(c.clone()), Step::Wait(1)], k);
    let compute = 10_000.0;
    let expected = (issue + compute + wait).max(issue + dma);
    assert!((overlapped.cycles - expected).abs() < 1e-6, "{overlapped:?} vs {expected}");
    // Wait first, then compute: the transfer and the compute add up.
    let blocking = simulate(&p, &[transfer(1, 40_000), Step::Wait(1), Step::Kernel(c)], k);
    let expected = (issue + wait).max(issue + dma) + compute;
    assert!((blocking.cycles - expected).abs() < 1e-6, "{blocking:?} vs {expected}");
    assert!(blocking.cycles > overlapped.cycles);
    assert!((blocking.wait_cycles - (dma - wait)).abs() < 1e-6);
    // The µDMA runs on the FC clock: a slower FC makes it longer in cluster cycles.
    let fast = p.clone().at(&frontnet_compiler::cost::operating_point::OperatingPoint {
        fc_mhz: 250.0,
        cl_mhz: 175.0,
        vdd_mv: 1200,
    });
    let slow =
        p.at(&frontnet_compiler::cost::operating_point::OperatingPoint { fc_mhz: 50.0, cl_mhz: 175.0, vdd_mv: 1200 });
    let copy = Copy3d::linear(100_000);
    assert!(slow.transfer_cycles(Engine::MicroDma, &copy) > 4.9 * fast.transfer_cycles(Engine::MicroDma, &copy));
}

#[test]
fn halving_the_cluster_clock_never_speeds_up_a_compute_bound_layer() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    for v in VARIANTS {
        let graph = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
        for policy in [Policy::Default, Policy::Dory] {
            let plan = build_plan(&graph, &target, &PlanOptions { policy, ..Default::default() }).unwrap();
            let full = estimate(&plan, &operating_point(&target, 250.0, 175.0).unwrap()).unwrap();
            let half = estimate(&plan, &operating_point(&target, 250.0, 87.5).unwrap()).unwrap();
            for (a, b) in full.layers.iter().zip(&half.layers) {
                if a.timeline.compute_cycles >= a.timeline.wait_cycles {
                    assert!(b.timeline.cycles / 87.5 >= a.timeline.cycles / 175.0 - 1e-9);
                }
            }
            assert!(half.latency_ms > full.latency_ms);
            assert!(full.energy.fc_uj > 0.0 && full.energy.cl_uj > 0.0);
        }
    }
}

#[test]
fn the_sweep_covers_the_grid_and_marks_its_points() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan = build_plan(&graph, &target, &PlanOptions { policy: Policy::Dory, ..Default::default() }).unwrap();
    let s = sweep(&plan, 25.0).unwrap();
    assert_eq!(s.points.len(), 10 * 7, "FC 25..=250, cluster 25..=175");
    assert!(s.points.iter().all(|p| p.vdd_mv >= 1000 && p.vdd_mv <= 1200 && p.vdd_mv % 50 == 0));
    assert_eq!((s.peak_throughput.fc_mhz, s.peak_throughput.cl_mhz), (250.0, 175.0));
    assert!(s.points.iter().all(|p| p.energy_mj >= s.best_energy.energy_mj && p.power_mw >= s.min_power.power_mw));
    let json = serde_json::to_value(&s).unwrap();
    for key in ["fc_mhz", "cl_mhz", "vdd_mv", "fps", "power_mw", "energy_mj"] {
        assert!(json["points"][0].get(key).is_some() && json["best_energy"].get(key).is_some(), "{key}");
    }
}

#[test]
fn refitting_reproduces_the_stored_power_coefficients() {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let fit = fit_power(&target, GAP8_CALIBRATION, &project_root().join("examples")).unwrap();
    for (key, value) in [
        ("fc_dynamic_mw_per_mhz_v2", fit.fc_dynamic),
        ("fc_leakage_mw_at_1v", fit.fc_leakage),
        ("cl_dynamic_mw_per_mhz_v2", fit.cl_dynamic),
        ("cl_leakage_mw_at_1v", fit.cl_leakage),
    ] {
        let stored = target.figures.value(key).unwrap();
        assert!((stored - value).abs() <= 1e-6 + 1e-6 * value.abs(), "{key}: stored {stored}, refit {value}");
        assert!(value >= 0.0, "{key} is negative");
    }
    // Every calibration measurement has a residual; the power model is within 10 %.
    assert_eq!(fit.power.len(), 6);
    assert!(fit.power.iter().all(|r| r.relative().abs() < 0.10), "{:?}", fit.power);
    assert_eq!(fit.timing.len(), 4);
}

/// The cycle estimate against the GVSoC measurements of the emitted code (three Frontnet models,
/// PenguiNet_32 and the nanocockpit bundle, both policies, two L1 budgets): every layer within
/// ±20 % and every frame within ±10 % of the simulator, each run planned as it was measured.
#[test]
fn the_cycle_estimate_agrees_with_the_gvsoc_measurements() {
    // The measurements name PenguiNet_32 and the nanocockpit bundle in ../shared/reference.
    reference("dory-penguinet32/model_int.onnx");
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let (layers, frames) = residuals(&target, GAP8_GVSOC_CYCLES, &project_root()).unwrap();
    assert!(layers.len() >= 100 && frames.len() >= 14, "{} layers, {} frames", layers.len(), frames.len());
    for r in &layers {
        assert!(r.relative().abs() <= 0.20, "{}: measured {}, estimated {:.0}", r.what, r.measured, r.predicted);
    }
    for r in &frames {
        assert!(r.relative().abs() <= 0.10, "{}: measured {}, estimated {:.0}", r.what, r.measured, r.predicted);
    }
}

/// The stored cycle coefficients are what `fit-cycles` gives on the stored measurements.
#[test]
fn the_cycle_fit_reproduces_the_stored_coefficients() {
    reference("dory-penguinet32/model_int.onnx");
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let fit = fit_cycles(&target, GAP8_GVSOC_CYCLES, &project_root()).unwrap();
    for (key, value) in &fit.values {
        let stored = target.figures.value(key).unwrap();
        assert!((stored - value).abs() <= 1e-3 + 1e-4 * value.abs(), "{key}: stored {stored}, refit {value}");
    }
}

/// The traced simulation (timeline.svg's) records the same times as the estimate's: its compute
/// and wait intervals add up to the timeline's, the transfer lies where the engine moved it.
#[test]
fn the_traced_simulation_is_the_estimates() {
    use frontnet_compiler::cost::cycles::{Lane, Simulator};
    let p = CostParams::from_target(&frontnet_compiler::target::builtin("gap8").unwrap()).unwrap();
    let k = |_: &KernelCall| 10_000.0;
    let steps = [transfer(1, 40_000), Step::Wait(1), Step::Kernel(call(1, 1, 1, 1))];
    let mut sim = Simulator::traced();
    let t = sim.run(&p, &steps, k);
    let spans = sim.take_trace();
    let sum = |lane: Lane| spans.iter().filter(|s| s.lane == lane).map(|s| s.end - s.begin).sum::<f64>();
    assert!((sum(Lane::Compute) - t.compute_cycles).abs() < 1e-6, "{spans:?} vs {t:?}");
    assert!((sum(Lane::DmaWait) - t.wait_cycles).abs() < 1e-6, "{spans:?} vs {t:?}");
    let dma = p.transfer_cycles(Engine::ClusterDma, &Copy3d::linear(40_000));
    assert!((sum(Lane::ClusterDma) - dma).abs() < 1e-6);
    assert_eq!(simulate(&p, &steps, k), t, "tracing changes nothing");
    assert!(Simulator::default().take_trace().is_empty());
}
