//! `cargo bench -p frontnet-tests --bench planning`: milliseconds per shipped model of what the
//! main job does without a cross compiler — the tiler (`build_plan`), the plan validator (which
//! the compile driver and `-o` run before a backend reads a plan) and the report of the plan.
//! The median of repeated runs, one thread.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark: a panic is a failed run

use std::time::{Duration, Instant};

use frontnet_compiler::front::{ImportOptions, load_model};
use frontnet_compiler::tiler::{PlanOptions, build_plan};

/// Median milliseconds of `f` over `runs` runs.
fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut v: Vec<Duration> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2].as_secs_f64() * 1e3
}

fn main() {
    // `cargo test --all-targets` runs this too (without `--bench`): then once, as a smoke test.
    let runs = if std::env::args().any(|a| a == "--bench") { 15 } else { 1 };
    let root = frontnet_tests::project_root();
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let op = frontnet_compiler::cost::operating_point::default_point(&target).unwrap();
    println!("{:<16} {:>10} {:>10} {:>10}", "ms", "tiler", "validator", "report");
    for v in frontnet_tests::VARIANTS {
        let graph =
            load_model(&root.join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default()).unwrap();
        let plan = build_plan(&graph, &target, &PlanOptions::default()).unwrap();
        let tiler = median_ms(runs, || drop(build_plan(&graph, &target, &PlanOptions::default()).unwrap()));
        let validator = median_ms(runs, || {
            std::hint::black_box(frontnet_ir::plan_valid::validate(&plan).unwrap());
        });
        let report = median_ms(runs, || drop(frontnet_compiler::report::from_plan(&plan, &op).unwrap()));
        println!("{:<16} {tiler:>10.1} {validator:>10.1} {report:>10.1}", format!("frontnet-{v}"));
    }
}
