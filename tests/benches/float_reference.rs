//! `cargo bench -p frontnet-tests`: the float reference interpreter on the shipped float
//! Frontnet models, im2col + GEMM (matrixmultiply) against the plain loops, and the integer golden
//! interpreter. Prints the median wall time of one inference over repeated runs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark: a panic is a failed run

use std::time::{Duration, Instant};

use frontnet_compiler::front::{ImportOptions, load_model};
use frontnet_runtime_host::input::load_input;
use frontnet_runtime_host::{FloatKernels, RunOptions, run_with};

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn time(runs: usize, mut f: impl FnMut()) -> Duration {
    f(); // warm-up
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed()
            })
            .collect(),
    )
}

fn main() {
    let root = frontnet_tests::project_root();
    println!("{:<16} {:>14} {:>14} {:>9} {:>14}", "model", "float naive", "float GEMM", "speed-up", "integer golden");
    for v in frontnet_tests::VARIANTS {
        let dir = root.join(format!("examples/frontnet-{v}"));
        let float = load_model(&dir.join("model.float.json"), &ImportOptions::default()).unwrap();
        let int = load_model(&dir.join("model.json"), &ImportOptions::default()).unwrap();
        let img = dir.join("sample-87.pgm");
        let xf = load_input(&img, float.tensor(&float.inputs[0]).unwrap()).unwrap();
        let xi = load_input(&img, int.tensor(&int.inputs[0]).unwrap()).unwrap();
        let runs = 15;
        let naive = time(runs, || {
            run_with(&float, std::slice::from_ref(&xf), RunOptions { float_kernels: FloatKernels::Naive }).unwrap();
        });
        let gemm = time(runs, || {
            run_with(&float, std::slice::from_ref(&xf), RunOptions { float_kernels: FloatKernels::Gemm }).unwrap();
        });
        let golden = time(runs, || {
            run_with(&int, std::slice::from_ref(&xi), RunOptions::default()).unwrap();
        });
        let ms = |d: Duration| format!("{:.2} ms", d.as_secs_f64() * 1e3);
        let speedup = naive.as_secs_f64() / gemm.as_secs_f64();
        println!("frontnet-{v:<7} {:>14} {:>14} {:>8.1}x {:>14}", ms(naive), ms(gemm), speedup, ms(golden));
    }
}
