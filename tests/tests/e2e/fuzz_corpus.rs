//! The fuzz targets' checks (`frontnet_tests::fuzzing`) on stable Rust: the committed corpus in
//! `fuzz/corpus/<target>/` (seeds and every input a fuzzer or a test once broke), then a fixed
//! number of structure-aware mutants of it per format. A panic, a broken promise or a case
//! running past 20 s fails the test; the input is written to `target/fuzz-failures/` and named.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use frontnet_tests::fuzzing::{Format, exercise};
use frontnet_tests::mutate::mutate;
use frontnet_tests::project_root;

/// A case taking longer than this is a hang.
const HANG: Duration = Duration::from_secs(20);

fn corpus(format: Format) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = project_root().join("fuzz/corpus").join(format.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("missing fuzz corpus {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "the fuzz corpus {} is empty", dir.display());
    files.into_iter().map(|p| (p.clone(), std::fs::read(&p).unwrap())).collect()
}

/// Runs `cases` (name, bytes) through `format`'s checks on a worker thread under a watchdog.
/// Returns the failures: name, what went wrong, and where the input was saved.
fn run_all(format: Format, cases: Vec<(String, Vec<u8>)>) -> Vec<String> {
    let (tx, rx) = mpsc::channel::<Option<String>>();
    let inputs = cases.clone();
    // An abort (an allocation failure) ends the process: the case it was on stays here.
    let current = project_root().join("target/fuzz-failures").join(format!("{}-in-progress", format.name()));
    std::fs::create_dir_all(current.parent().unwrap()).unwrap();
    std::thread::spawn(move || {
        for (name, bytes) in &inputs {
            std::fs::write(&current, [name.as_bytes(), b"\n", bytes].concat()).unwrap();
            let outcome = match catch_unwind(AssertUnwindSafe(|| exercise(format, bytes))) {
                Ok(Ok(())) => None,
                Ok(Err(broken)) => Some(broken),
                Err(panic) => Some(format!(
                    "panicked: {}",
                    panic
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default()
                )),
            };
            if tx.send(outcome).is_err() {
                return;
            }
        }
    });
    let mut failures = Vec::new();
    for (name, bytes) in &cases {
        let what = match rx.recv_timeout(HANG) {
            Ok(None) => continue,
            Ok(Some(why)) => why,
            Err(_) => format!("still running after {} s", HANG.as_secs()),
        };
        let saved = save_failure(format, name, bytes);
        failures.push(format!("{name} ({}): {what}", saved.display()));
        if what.starts_with("still running") {
            break;
        }
    }
    failures
}

fn save_failure(format: Format, name: &str, bytes: &[u8]) -> PathBuf {
    let dir = project_root().join("target/fuzz-failures").join(format.name());
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name.rsplit('/').next().unwrap_or(name));
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn the_fuzz_corpus_keeps_every_promise() {
    let mut failures = Vec::new();
    for format in Format::ALL {
        let cases = corpus(format).into_iter().map(|(p, b)| (p.display().to_string(), b)).collect();
        failures.extend(run_all(format, cases));
    }
    assert!(failures.is_empty(), "corpus inputs break a promise:\n{}", failures.join("\n"));
}

/// Mutants per format in CI; `FRONTNET_MUTANTS` raises it (e.g. 100000 for an overnight run).
fn mutants() -> usize {
    std::env::var("FRONTNET_MUTANTS").ok().and_then(|s| s.parse().ok()).unwrap_or(5_000)
}

/// `mutants()` structure-aware mutants of `format`'s corpus keep every promise.
fn mutants_keep_every_promise(format: Format) {
    let seeds = corpus(format);
    let cases: Vec<(String, Vec<u8>)> = (0..mutants())
        .map(|i| {
            let (path, bytes) = &seeds[i % seeds.len()];
            let stem = path.file_name().unwrap().to_string_lossy();
            (format!("{}-mutant-{i}-of-{stem}", format.name()), mutate(bytes, i as u64))
        })
        .collect();
    let failures = run_all(format, cases);
    let shown: Vec<&String> = failures.iter().take(20).collect();
    assert!(failures.is_empty(), "{} mutants break a promise:\n{shown:#?}", failures.len());
}

test_per_case! { mutants_keep_every_promise;
    onnx_mutants_keep_every_promise: Format::Onnx,
    model_json_mutants_keep_every_promise: Format::ModelJson,
    plan_json_mutants_keep_every_promise: Format::PlanJson,
    input_file_mutants_keep_every_promise: Format::Input,
    mcap_mutants_keep_every_promise: Format::Mcap,
    image_mutants_keep_every_promise: Format::Image,
    uart_mutants_keep_every_promise: Format::Uart,
    replay_mutants_keep_every_promise: Format::Replay,
}

/// Every format has its mutant test above.
#[test]
fn every_format_has_its_mutant_test() {
    let tests = include_str!("fuzz_corpus.rs");
    for format in Format::ALL {
        assert!(tests.contains(&format!("_mutants_keep_every_promise: Format::{format:?},")), "{format:?}");
    }
}

/// Writes the generated seeds (`seed-*` files; regression inputs are added by hand):
/// `cargo test -p frontnet-tests --test e2e -- --ignored write_the_seed_corpus`.
#[test]
#[ignore]
fn write_the_seed_corpus() {
    use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
    use frontnet_tests::random_graphs::Spec;
    let root = project_root().join("fuzz/corpus");
    let put = |format: Format, name: &str, bytes: &[u8]| {
        let dir = root.join(format.name());
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("seed-{name}")), bytes).unwrap();
    };
    for entry in std::fs::read_dir(project_root().join("tests/fixtures/synthetic")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "onnx") {
            put(Format::Onnx, &path.file_name().unwrap().to_string_lossy(), &std::fs::read(&path).unwrap());
        }
    }
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    // Small networks with many kinds of layer between them.
    let mut written = 0;
    for seed in 0..200 {
        let spec = Spec::random(seed, 4, 8);
        let Some(graph) = spec.graph() else { continue };
        if spec.steps.len() < 2 || written >= 8 {
            continue;
        }
        put(Format::ModelJson, &format!("random-{seed}.json"), frontnet_ir::json::to_json(&graph).unwrap().as_bytes());
        let policy = if written % 2 == 0 { Policy::Default } else { Policy::Dory };
        let opts = PlanOptions { policy, l1_budget: Some(4_000 + 3_000 * written), ..Default::default() };
        if let Ok(plan) = build_plan(&graph, &target, &opts) {
            put(Format::PlanJson, &format!("random-{seed}.json"), frontnet_ir::plan::to_plan_json(&plan).as_bytes());
        }
        written += 1;
    }
    let pixels: Vec<u8> = (0..24u8).map(|i| i * 10).collect();
    put(Format::Input, "frame.bin", &pixels);
    let mut pgm = b"P5\n# a comment\n4 3\n255\n".to_vec();
    pgm.extend_from_slice(&pixels[..12]);
    put(Format::Input, "frame.pgm", &pgm);
    let dory: String =
        "# input (shape [2, 3, 4]),\n".to_string() + &pixels.iter().map(|p| format!("{p}.000,\n")).collect::<String>();
    put(Format::Input, "input.txt", dory.as_bytes());
    let header = "{'descr': '|u1', 'fortran_order': False, 'shape': (1, 2, 3, 4), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    let padded = format!("{header:<width$}\n", width = 117 - 1);
    npy.extend_from_slice(&(padded.len() as u16).to_le_bytes());
    npy.extend_from_slice(padded.as_bytes());
    npy.extend_from_slice(&pixels);
    put(Format::Input, "frame.npy", &npy);
}

/// The replay target's seeds (not its regression inputs) replay, so its mutants start from
/// recordings that reach the network and the writer, not from errors: every seed's output reads back.
#[test]
fn the_replay_seeds_replay_and_read_back() {
    let seeds = corpus(Format::Replay)
        .into_iter()
        .filter(|(p, _)| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("seed-")));
    for (path, bytes) in seeds {
        let name = path.display().to_string();
        assert_eq!(exercise(Format::Replay, &bytes), Ok(()), "{name}");
        let out = std::env::temp_dir().join(format!("frontnet-replay-seed-{}.mcap", std::process::id()));
        let target = frontnet_compiler::target::builtin("gap8").unwrap();
        let graph = frontnet_tests::random_graphs::Spec {
            input: [12, 16, 1],
            steps: vec![frontnet_tests::random_graphs::Step::Linear { outs: 4, requant: true }],
            seed: 16,
        }
        .graph()
        .unwrap();
        let opts = frontnet_compiler::replay::ReplayOptions { frame_id: "drone".into(), ..Default::default() };
        let s = frontnet_compiler::replay::replay(
            frontnet_compiler::front::Loaded::Model(graph),
            &path,
            &out,
            &opts,
            &target,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.frames > 0, "{name}: no frame replayed");
        let _ = std::fs::remove_file(&out);
    }
}
