//! `cargo bench -p frontnet-tests --bench fast_runtime`: frames per second of the integer
//! network on the host for the shipped models — the golden interpreter, the plan executor, and
//! the fast runtime with every dot product this CPU runs (portable, AVX2, AVX-VNNI). One
//! thread; the median of repeated runs over the four sample frames.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark: a panic is a failed run

use std::time::{Duration, Instant};

use frontnet_compiler::front::{ImportOptions, load_model};
use frontnet_compiler::tiler::{PlanOptions, build_plan};
use frontnet_runtime_host::fast::{DotImpl, FastNet};
use frontnet_runtime_host::input::load_input;

/// Median seconds per call of `f` over `runs` timed batches of `batch` calls.
fn per_call(runs: usize, batch: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut v: Vec<Duration> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..batch {
                f();
            }
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2].as_secs_f64() / batch as f64
}

fn main() {
    // `cargo test --all-targets` runs this too (without `--bench`): then once, as a smoke test.
    let timed = std::env::args().any(|a| a == "--bench");
    let (runs, batch) = if timed { (9, 200) } else { (1, 1) };
    let (slow_runs, slow_batch) = if timed { (5, 4) } else { (1, 1) };
    let root = frontnet_tests::project_root();
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    println!("{:<16} {:>10} {:>14} fast runtime per dot product", "frames/s", "golden", "plan executor");
    for v in frontnet_tests::VARIANTS {
        let dir = root.join(format!("examples/frontnet-{v}"));
        let graph = load_model(&dir.join("model.json"), &ImportOptions::default()).unwrap();
        let plan = build_plan(&graph, &target, &PlanOptions::default()).unwrap();
        let tensor = graph.tensor(&graph.inputs[0]).unwrap();
        let frames: Vec<_> =
            frontnet_tests::IMAGES.iter().map(|i| load_input(&frontnet_tests::image(v, i), tensor).unwrap()).collect();
        let bytes: Vec<Vec<u8>> =
            frames.iter().map(|a| a.as_int().unwrap().iter().map(|&x| x as u8).collect()).collect();
        let mut k = 0;
        let golden = per_call(slow_runs, slow_batch, || {
            k = (k + 1) % frames.len();
            frontnet_runtime_host::run(&graph, std::slice::from_ref(&frames[k])).unwrap();
        });
        let executor = per_call(slow_runs, slow_batch, || {
            k = (k + 1) % frames.len();
            frontnet_runtime_host::executor::execute(&plan, &frames[k]).unwrap();
        });
        let mut fast = |dot| {
            let net = FastNet::with_dot(&plan, dot).unwrap();
            let mut state = net.state();
            per_call(runs, batch, || {
                k = (k + 1) % bytes.len();
                net.run(&mut state, &bytes[k]).unwrap();
            })
        };
        let fps = |s: f64| format!("{:.0}", 1.0 / s);
        let timed: Vec<(DotImpl, f64)> = DotImpl::available().into_iter().map(|d| (d, fast(d))).collect();
        let best = timed.iter().map(|t| t.1).fold(f64::INFINITY, f64::min);
        let fast_cols: Vec<String> = timed.iter().map(|(d, t)| format!("{} {}", d.name(), fps(*t))).collect();
        println!(
            "frontnet-{v:<7} {:>10} {:>14} {}   {:.0}x the golden",
            fps(golden),
            fps(executor),
            fast_cols.join("  "),
            golden / best
        );
    }
}
