//! Helpers for the end-to-end tests: locating the external references (and failing loudly
//! when they are missing), reading DORY golden files, loading and running models.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

pub mod cbuild;
pub mod code_samples;
pub mod deployed;
pub mod fuzzing;
pub mod layer_join;
pub mod mutate;
pub mod random_graphs;
pub mod random_layers;
pub mod rust_kernels;

use std::path::{Path, PathBuf};

use frontnet_compiler::front::{ImportOptions, load_model};
use frontnet_ir::Graph;
use frontnet_runtime_host::Trace;

/// The project root (the workspace).
pub fn project_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// A file of `../shared/reference`, which must exist: a missing reference fails the test with
/// the path it looked for, it never skips.
pub fn reference(rel: &str) -> PathBuf {
    let path = project_root().join("../shared/reference").join(rel);
    assert!(
        path.exists(),
        "missing reference file {} (the tests read the external references from ../shared/reference relative to the project root)",
        path.display()
    );
    path
}

/// A file of this project's `tests/fixtures`.
pub fn fixture(rel: &str) -> PathBuf {
    let path = project_root().join("tests/fixtures").join(rel);
    assert!(path.exists(), "missing fixture {}", path.display());
    path
}

/// Values of a DORY golden text file (`# name (shape ...),` then `123.000,` lines).
pub fn read_golden(path: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    frontnet_runtime_host::input::read_dory_txt(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub fn reference_outputs() -> serde_json::Value {
    let path = reference("pulp-frontnet/reference-outputs.json");
    serde_json::from_str(&std::fs::read_to_string(&path).expect("readable reference-outputs.json")).expect("valid JSON")
}

pub fn load(path: &Path, opts: &ImportOptions) -> Graph {
    load_model(path, opts).unwrap_or_else(|e| panic!("loading {}: {e}", path.display()))
}

pub fn run(graph: &Graph, input: &Path) -> Trace {
    frontnet_compiler::run::run_file(graph, input)
        .unwrap_or_else(|e| panic!("running {} on {}: {e}", graph.name, input.display()))
}

pub const VARIANTS: [&str; 3] = ["160x32", "160x16", "80x32"];
/// The integer networks of tests/fixtures/synthetic (scripts/make_synthetic_fixtures.py), one
/// per class of NEMO-exported network DORY deploys.
pub const SYNTHETIC_INTEGER: [&str; 10] = [
    "integer_ops",
    "integer_gap",
    "integer_pool_requant",
    "integer_mlp",
    "integer_residual_in_range",
    "integer_residual_saturating",
    "integer_temporal",
    "integer_requant_anywhere",
    "integer_two_heads",
    "integer_heads_slice_split",
];
/// The QDQ networks of tests/fixtures/qdq (scripts/make_qdq_fixtures.py, onnxruntime's
/// quantize_static).
pub const QDQ_FIXTURES: [&str; 4] =
    ["residual_per_channel_u8", "residual_per_tensor_s8", "mlp_per_channel_s8", "mlp_per_tensor_u8"];
pub const IMAGES: [&str; 4] = ["sample-87", "himax-test0", "himax-test13", "himax-test5000"];

/// The sample image of `image` at the input size of `variant`.
pub fn image(variant: &str, image: &str) -> PathBuf {
    let size = if variant == "80x32" { "80x48" } else { "160x96" };
    reference(&format!("pulp-frontnet/images/{image}.{size}.pgm"))
}

/// The numbered layers' values as f64, the way `--dump-dir` numbers them.
pub fn numbered_layers(graph: &Graph, trace: &Trace) -> Vec<(String, Vec<f64>)> {
    frontnet_compiler::run::numbered_layers(graph, trace).into_iter().map(|(name, v)| (name, v.to_f64())).collect()
}

/// Asserts two texts are equal, reporting the first line that differs (not megabytes of both).
pub fn assert_same_text(ours: &str, theirs: &str, what: &str) {
    if ours == theirs {
        return;
    }
    let (a, b): (Vec<&str>, Vec<&str>) = (ours.lines().collect(), theirs.lines().collect());
    let line = a.iter().zip(&b).position(|(x, y)| x != y).unwrap_or(a.len().min(b.len()));
    let cut = |s: Option<&&str>| s.map_or("<end>".to_string(), |s| s.chars().take(200).collect());
    panic!("{what}: line {} differs:\n ours:   {}\n theirs: {}", line + 1, cut(a.get(line)), cut(b.get(line)));
}

/// The folder every scratch folder of this test run lives in: `FRONTNET_TEST_SCRATCH` when set
/// (scripts/test.sh sets it, and removes it when every test passed), else
/// `target/test-scratch/<run>` — one folder per cargo-nextest run (`NEXTEST_RUN_ID`) or per test
/// process — so that nothing piles up in the system's temporary folder.
pub fn scratch_root() -> PathBuf {
    if let Some(dir) = std::env::var_os("FRONTNET_TEST_SCRATCH") {
        return PathBuf::from(dir);
    }
    let run = std::env::var("NEXTEST_RUN_ID").unwrap_or_else(|_| format!("pid-{}", std::process::id()));
    project_root().join("target/test-scratch").join(run)
}

/// A fresh scratch folder `<prefix>-<name>` (of this process) under [`scratch_root`].
pub fn scratch(prefix: &str, name: &str) -> PathBuf {
    let d = scratch_root().join(format!("{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The budget a refused L1 budget's error names ("... the smallest L1 budget that fits is N B").
pub fn smallest_l1_budget(message: &str) -> Option<u32> {
    let (_, rest) = message.rsplit_once("the smallest L1 budget that fits is ")?;
    rest.trim_end_matches(" B").parse().ok()
}

/// Fails naming what to install when the RV32 cross compiler or QEMU is missing.
pub fn require_cross_tools() {
    for tool in ["riscv64-unknown-elf-gcc", "qemu-system-riscv32"] {
        let found = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("command -v {tool}"))
            .output()
            .is_ok_and(|o| o.status.success());
        assert!(
            found,
            "{tool} is missing: install gcc-riscv64-unknown-elf picolibc-riscv64-unknown-elf qemu-system-misc (scripts/test.sh does)"
        );
    }
}

/// `graph` with its model and node names turned into text that would be code if a backend
/// pasted it into C, Rust or make: comment ends, newlines, a preprocessor line, quotes and
/// backslashes.
pub fn with_names_like_code(graph: &Graph) -> Graph {
    let twist = |n: &str| format!("{n} */ int injected; /* \n#error injected\n// \" \\ '");
    let mut g = graph.clone();
    g.name = twist(&g.name);
    for node in &mut g.nodes {
        node.name = twist(&node.name);
    }
    g
}
