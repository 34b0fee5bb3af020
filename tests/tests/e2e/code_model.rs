//! The code-size model of the emitted C (backends/src/c/code_model.rs), which planning uses
//! instead of a compiler, against the emitted C compiled for rv32imc -O3: on random networks
//! the fit never saw (tests/src/code_samples.rs), and on the shipped models, the estimate is
//! within its stated bound of the measured size, so that a plan never reserves less L2 than
//! its code takes. The default tier checks `FRONTNET_CODE_MODEL_PLANS` random networks (6
//! unless set); scripts/test-full.sh 200.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_backends::c::code_model::estimate;
use frontnet_tests::code_samples::{CHECK_SEEDS, Sample, measured_bytes, model_samples, random_samples};

/// Each sample's estimate against its measurement; every miss beyond the bound, named.
fn check(samples: &[Sample]) {
    frontnet_tests::require_cross_tools();
    let mut misses = Vec::new();
    let mut worst = 0i64;
    for s in samples {
        let measured = measured_bytes(&s.plan).unwrap().expect("the cross compiler with picolibc measures the code");
        let e = estimate(&s.plan);
        let error = measured as i64 - e.bytes as i64;
        worst = if error.abs() > worst.abs() { error } else { worst };
        if error.unsigned_abs() > e.error_bytes {
            misses.push(format!(
                "{}: measured {measured} B, estimated {} B (bound {} B)",
                s.name, e.bytes, e.error_bytes
            ));
        }
    }
    assert!(misses.is_empty(), "the code model misses its bound (refit: fit-code-model):\n{}", misses.join("\n"));
    eprintln!("{} plans, largest error {worst:+} B", samples.len());
}

#[test]
fn the_code_estimate_is_within_its_bound_on_networks_the_fit_never_saw() {
    let n: u64 = std::env::var("FRONTNET_CODE_MODEL_PLANS").map_or(6, |v| v.parse().expect("a count"));
    let samples = random_samples(CHECK_SEEDS..CHECK_SEEDS + n);
    assert!(samples.len() as u64 >= n / 2, "only {} of {n} random networks planned", samples.len());
    check(&samples);
}

#[test]
fn the_code_estimate_is_within_its_bound_on_the_shipped_models() {
    let samples: Vec<Sample> = model_samples().into_iter().filter(|s| s.name.ends_with("(default)")).collect();
    check(&samples);
}
