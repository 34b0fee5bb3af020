//! Differential testing at scale: random valid integer networks (chains and residual adds of
//! convolutions of every grouping and dilations 1 and 2, pools, requantizations, saturating adds
//! and linear layers; random shapes, strides, pads, L1 budgets and both policies) give the same bits on the golden interpreter,
//! the plan executor, the Rust backend's kernels (in process) and the emitted C on the host, and
//! on a sample under QEMU. A failing case
//! is shrunk to a smallest failing network and printed as a model.json.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::DType;
use frontnet_ir::plan::DeployPlan;
use frontnet_runtime_host::executor::execute;
use frontnet_runtime_host::{Activation, Values, run};
use frontnet_tests::cbuild;
use frontnet_tests::random_graphs::Spec;
use frontnet_tests::random_layers::Lcg;

/// Where a case runs besides the golden interpreter and the plan executor.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Emitted {
    None,
    Host,
    Qemu,
}

/// The planning options of case `seed`: either policy, the default L1 or a random smaller one
/// (up to what the policy's stacks leave of the L1: a larger budget is refused).
fn options(seed: u64) -> PlanOptions {
    let mut r = Lcg(seed ^ 0xB0D6E7);
    let policy = if r.int(0, 1) == 0 { Policy::Default } else { Policy::Dory };
    let most = if policy == Policy::Dory { 36_700 } else { 40_000 };
    let l1_budget = (r.int(0, 2) > 0).then(|| r.int(1_500, most) as u32);
    PlanOptions { policy, l1_budget, ..Default::default() }
}

fn scratch(name: &str) -> PathBuf {
    frontnet_tests::scratch("diff", name)
}

/// Plans `spec` under `opts` (raised to the smallest L1 budget that fits when the tiler names one).
fn plan(spec: &Spec, opts: &PlanOptions) -> Result<DeployPlan, String> {
    let graph = spec.graph().ok_or("the spec gives no valid graph")?;
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    match build_plan(&graph, &target, opts) {
        Ok(p) => Ok(p),
        Err(e) => {
            let msg = e.to_string();
            let smallest = frontnet_tests::smallest_l1_budget(&msg);
            match (smallest, opts.l1_budget) {
                (Some(s), Some(l1)) if s > l1 => {
                    build_plan(&graph, &target, &PlanOptions { l1_budget: Some(s), ..opts.clone() })
                        .map_err(|e| format!("the smallest L1 budget named, {s} B, does not fit: {e}"))
                }
                _ => Err(format!("not deployed: {msg}")),
            }
        }
    }
}

/// Runs one case on every path; `Err` says which path disagreed and how.
fn check(spec: &Spec, opts: &PlanOptions, emitted: Emitted) -> Result<(), String> {
    let graph = spec.graph().ok_or("the spec gives no valid graph")?;
    let frame = spec.frame();
    let x = Activation { dtype: DType::U8, shape: spec.input.to_vec(), values: Values::Int(frame.clone()) };
    let golden = run(&graph, std::slice::from_ref(&x)).map_err(|e| format!("golden interpreter: {e}"))?;
    let expected = golden.outputs[0].values.clone();
    let plan = plan(spec, opts)?;
    let trace = execute(&plan, &x).map_err(|e| format!("plan executor: {e}"))?;
    if trace.output.values != expected {
        return Err(format!("plan executor output {:?} != golden {:?}", trace.output.values, expected));
    }
    for (name, v) in &trace.layers {
        let g =
            golden.layers.iter().find(|l| &l.node == name).ok_or(format!("layer {name} not in the golden trace"))?;
        if v.values != g.value.values {
            return Err(format!("plan executor layer {name} differs from the golden interpreter"));
        }
    }
    rust_kernels(&plan, &frame, &expected, &trace)?;
    if emitted == Emitted::None {
        return Ok(());
    }
    let dir = scratch(&format!("{}-{:?}", spec.seed, opts.policy));
    frontnet_compiler::emit::write_folder(&frontnet_backends::c::CBackend::default(), &plan, &dir)
        .map_err(|e| format!("emit: {e}"))?;
    let bytes: Vec<u8> = frame.iter().map(|&v| v as u8).collect();
    let c_output = match emitted {
        Emitted::Host => {
            let build = cbuild::host(&dir, Some(CFLAGS))?;
            std::fs::write(dir.join("input.bin"), &bytes).unwrap();
            let out = Command::new(build.join("network_host")).arg(dir.join("input.bin")).output().unwrap();
            if !out.status.success() {
                return Err(format!("emitted C failed: {}", String::from_utf8_lossy(&out.stderr)));
            }
            String::from_utf8_lossy(&out.stdout).into_owned()
        }
        _ => {
            let text = cbuild::qemu(&dir, &bytes)?;
            if !text.contains("crc32 check: all") {
                return Err(format!("QEMU run failed: {text}"));
            }
            text[text.find('{').unwrap_or(0)..text.rfind('}').map_or(0, |e| e + 1)].to_string()
        }
    };
    let v: serde_json::Value =
        serde_json::from_str(&c_output).map_err(|e| format!("emitted C printed no JSON ({e}): {c_output}"))?;
    let Values::Int(ints) = &expected else { return Err("a float golden output".into()) };
    if v["output_int"] != serde_json::json!(ints) {
        return Err(format!("emitted C ({emitted:?}) output {} != golden {ints:?}", v["output_int"]));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// The plan on the Rust backend's tables and the runtime-gap8 kernels: the output and every
/// layer's byte sum as the plan executor has them.
fn rust_kernels(
    plan: &DeployPlan,
    frame: &[i64],
    expected: &Values,
    trace: &frontnet_runtime_host::executor::PlanTrace,
) -> Result<(), String> {
    let bytes: Vec<u8> = frame.iter().map(|&v| v as u8).collect();
    let ran = frontnet_tests::rust_kernels::run(plan, &bytes)?;
    if Values::Int(ran.output.clone()) != *expected {
        return Err(format!("Rust kernels output {:?} != golden {expected:?}", ran.output));
    }
    frontnet_tests::rust_kernels::check_layers(&ran, trace)
}

/// The host build's flags (-O1: the optimiser's view of the kernels beside the Makefile's -O2).
const CFLAGS: &str = "-O1 -std=c99 -Wall -Wextra -Werror";

/// The smallest variant of a failing `spec` that still fails, with its failure.
fn shrink(mut spec: Spec, opts: &PlanOptions, emitted: Emitted, mut why: String) -> (Spec, String) {
    'smaller: loop {
        for candidate in spec.shrunk() {
            if let Err(e) = check(&candidate, opts, emitted) {
                (spec, why) = (candidate, e);
                continue 'smaller;
            }
        }
        return (spec, why);
    }
}

/// The first case's seed: 0, or `FRONTNET_DIFF_SEED` to explore other cases.
fn first_seed() -> u64 {
    std::env::var("FRONTNET_DIFF_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0)
}

/// Runs cases `cases` on `workers` threads; every `host_every`-th on the emitted C on the host
/// and every `qemu_every`-th under QEMU. Panics with the shrunk failures.
fn run_cases(cases: std::ops::Range<usize>, host_every: usize, qemu_every: usize, workers: usize) {
    let count = cases.len();
    if qemu_every > 0 {
        frontnet_tests::require_cross_tools();
    }
    let next = AtomicUsize::new(cases.start);
    let failures = Mutex::new(Vec::<String>::new());
    let (deployed, emitted_runs) = (AtomicUsize::new(0), AtomicUsize::new(0));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= cases.end {
                        return;
                    }
                    let seed = first_seed() + i as u64;
                    let spec = Spec::random(seed, 6, 20);
                    let opts = options(seed);
                    let emitted = if qemu_every > 0 && i.is_multiple_of(qemu_every) {
                        Emitted::Qemu
                    } else if host_every > 0 && i.is_multiple_of(host_every) {
                        Emitted::Host
                    } else {
                        Emitted::None
                    };
                    match check(&spec, &opts, emitted) {
                        Ok(()) => {
                            deployed.fetch_add(1, Ordering::Relaxed);
                            if emitted != Emitted::None {
                                emitted_runs.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        Err(first) => {
                            let (small, why) = shrink(spec, &opts, emitted, first.clone());
                            let model = small.graph().map(|g| frontnet_ir::json::to_json(&g).unwrap()).unwrap_or_default();
                            failures.lock().unwrap().push(format!(
                                "case {i} ({opts:?}, {emitted:?}), failing with\n  {}\nshrunk to {small:?}:\n  {why}\nmodel.json:\n{model}",
                                first.chars().take(2_000).collect::<String>()
                            ));
                        }
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    let shown: String = failures.iter().take(3).map(|f| f.chars().take(20_000).collect::<String>() + "\n\n").collect();
    assert!(failures.is_empty(), "{} of {count} random networks disagree:\n{shown}", failures.len());
    eprintln!(
        "{count} random networks agree on every path ({} through the emitted C)",
        emitted_runs.load(Ordering::Relaxed)
    );
}

/// Cases per test of the sample: four tests, which the test runner spreads over the cores.
const CHUNK: usize = 125;

/// The sample's share through the emitted C on the host: every eighth case (about 60 builds; five
/// under QEMU). Every case runs on the Rust kernels, the same algorithm as the C's; the C
/// adds its compiler's view of it, which an eighth of the shapes and options keeps exercising
/// (the ten-thousand run builds 2,000).
const HOST_EVERY: usize = 8;

/// Chunk `k` of the sample.
fn sample_chunk(k: usize) {
    run_cases(k * CHUNK..(k + 1) * CHUNK, HOST_EVERY, 100, 1);
}

// Five hundred random networks agree on every path (the full tier runs ten thousand).
test_per_case! { sample_chunk;
    random_networks_0_to_124: 0, random_networks_125_to_249: 1, random_networks_250_to_374: 2,
    random_networks_375_to_499: 3,
}

/// Ten thousand, the emitted C on every fifth and QEMU on every 500th:
/// `cargo test --release -p frontnet-tests --test e2e -- --ignored differential`.
#[test]
#[ignore]
fn ten_thousand_random_networks_agree_on_every_path() {
    run_cases(0..10_000, 5, 500, std::thread::available_parallelism().map_or(2, |n| n.get()));
}

/// Found by the ten-thousand run (case 9107): a linear layer whose weight rows cannot be
/// double-buffered in the default L1 budget (10 outputs of 5,382 inputs) is single-buffered,
/// deploys, and agrees on every path.
#[test]
fn a_linear_layer_too_wide_to_double_buffer_deploys_single_buffered() {
    let spec = Spec::random(9107, 6, 20);
    let opts = options(9107);
    assert_eq!((opts.policy, opts.l1_budget), (Policy::Default, None), "the case as found");
    check(&spec, &opts, Emitted::Host).unwrap();
}

/// The generator covers what it claims: every kind of step occurs in the first thousand cases.
#[test]
fn the_generator_covers_every_kind_of_layer() {
    use frontnet_tests::random_graphs::{Grouping, Step};
    let mut seen = [false; 10];
    for seed in 0..1_000 {
        for step in Spec::random(seed, 6, 20).steps {
            let kind = match step {
                Step::Conv { dilation: 2.., .. } => 9,
                Step::Conv { grouping: Grouping::Dense, pool: None, .. } => 0,
                Step::Conv { grouping: Grouping::Depthwise, .. } => 1,
                Step::Conv { grouping: Grouping::Groups(_), .. } => 2,
                Step::Conv { pool: Some(_), .. } => 3,
                Step::MaxPool(_) => 4,
                Step::AvgPool { .. } | Step::GlobalAvgPool => 5,
                Step::Residual { .. } => 6,
                Step::Requant => 7,
                Step::Linear { .. } => 8,
            };
            seen[kind] = true;
        }
    }
    assert_eq!(seen, [true; 10]);
}
