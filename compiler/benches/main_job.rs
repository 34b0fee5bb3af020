//! `cargo bench -p frontnet-compiler --bench main_job`: wall milliseconds of the commands users
//! run most, as they run them (the release binary, a fresh process each time), per shipped
//! model: the report (`frontnet-compile MODEL --target gap8`), `-o DIR` and `sweep`. The
//! median of repeated runs; no compiler runs while planning, so the figures do not depend on
//! which cross compiler is installed.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark: a panic is a failed run

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Median milliseconds of running the binary with `args` (`runs` times, after a warm-up).
fn median_ms(runs: usize, args: &[&str]) -> f64 {
    let once = || {
        let t = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_frontnet-compile")).args(args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        t.elapsed()
    };
    once();
    let mut v: Vec<Duration> = (0..runs).map(|_| once()).collect();
    v.sort();
    v[v.len() / 2].as_secs_f64() * 1e3
}

fn main() {
    // `cargo test --all-targets` runs this too (without `--bench`): then once, as a smoke test.
    let runs = if std::env::args().any(|a| a == "--bench") { 21 } else { 1 };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out: PathBuf = std::env::temp_dir().join(format!("frontnet-main-job-{}", std::process::id()));
    println!("{:<16} {:>10} {:>10} {:>10}", "ms (wall)", "report", "-o DIR", "sweep");
    for v in ["160x32", "160x16", "80x32"] {
        let model = root.join(format!("examples/frontnet-{v}/model.json"));
        let m = model.to_str().unwrap();
        let report = median_ms(runs, &[m, "--target", "gap8"]);
        let emit = median_ms(runs, &[m, "--target", "gap8", "-o", out.to_str().unwrap()]);
        let sweep = median_ms(runs, &["sweep", m]);
        println!("{:<16} {report:>10.1} {emit:>10.1} {sweep:>10.1}", format!("frontnet-{v}"));
    }
    let _ = std::fs::remove_dir_all(&out);
}
