//! The Rust backend's emitted package, built with cargo as a user would: the host example
//! (cores in turn, as threads, and with the XpulpV2 dot product's emulation) and the bare-metal
//! rv32imc example under QEMU print the golden interpreter's outputs and layer byte sums, the
//! QEMU build passes its per-layer CRC-32 self-check, and every layer's CRC-32 equals the C
//! backend's build of the same plan; the staticlib linked with the C example main gives the C
//! build's JSON byte for byte. Builds are warning-free (`-D warnings`) and clippy-clean.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, build_plan};
use frontnet_ir::plan::DeployPlan;
use frontnet_tests::deployed::*;
use frontnet_tests::*;

fn scratch(name: &str) -> PathBuf {
    frontnet_tests::scratch("rust", name)
}

/// `cargo` in the emitted package, offline, warnings as errors; the output if it succeeded.
fn cargo(dir: &Path, args: &[&str], env: &[(&str, &Path)]) -> std::process::Output {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    // --offline after the subcommand, before any `--`: the package has no dependencies to fetch.
    c.arg(args[0]).arg("--offline").args(&args[1..]).current_dir(dir).env("RUSTFLAGS", "-D warnings");
    // The test's own cargo settings are not the package's (nor CI's clippy-driver wrapper:
    // the package is linted by the clippy test itself).
    for (k, _) in std::env::vars() {
        if (k.starts_with("CARGO_") && k != "CARGO_HOME") || k == "RUSTC_WORKSPACE_WRAPPER" || k == "CLIPPY_ARGS" {
            c.env_remove(k);
        }
    }
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().expect("cargo");
    assert!(
        out.status.success(),
        "cargo {args:?} failed in {}:\n{}{}",
        dir.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json_in(text: &str) -> serde_json::Value {
    let start = text.find('{').unwrap_or_else(|| panic!("no JSON: {text}"));
    let end = text.rfind('}').unwrap_or_else(|| panic!("no JSON: {text}")) + 1;
    serde_json::from_str(&text[start..end]).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn host_example(dir: &Path, input: &Path, extra: &[&str]) -> serde_json::Value {
    json_in(&host_example_text(dir, input, extra))
}

fn host_example_text(dir: &Path, input: &Path, extra: &[&str]) -> String {
    let mut args = vec!["run", "-q", "--release"];
    args.extend_from_slice(extra);
    args.extend(["--example", "host", "--"]);
    let input = input.to_str().unwrap();
    args.push(input);
    let out = cargo(dir, &args, &[]);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The JSON object of a run's output, its cycle counts (which each build measures its own
/// way) as 0: what the C and the Rust builds must print byte for byte.
fn without_cycles(text: &str) -> String {
    let start = text.find('{').unwrap_or_else(|| panic!("no JSON: {text}"));
    let end = text.rfind('}').unwrap_or_else(|| panic!("no JSON: {text}")) + 1;
    let mut out = String::new();
    let mut rest = &text[start..end];
    while let Some(at) = rest.find("cycles\": ") {
        let (head, tail) = rest.split_at(at + "cycles\": ".len());
        out.push_str(head);
        out.push('0');
        rest = tail.trim_start_matches(|c: char| c.is_ascii_digit());
    }
    out.push_str(rest);
    out
}

/// The bare-metal example on QEMU, its per-layer CRC-32 self-check passed.
fn qemu_example(dir: &Path, input: &Path) -> serde_json::Value {
    require_cross_tools();
    let args = ["run", "-q", "--release", "--target", "riscv32imc-unknown-none-elf", "--example", "qemu"];
    let out = cargo(dir, &args, &[("FN_INPUT", input)]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.contains("crc32 check: all"), "the RV32 build's CRC-32 self-check did not pass: {text}");
    let v = json_in(&text);
    let (run, network) = (v["cluster_cycles"].as_u64().unwrap(), v["network_cycles"].as_u64().unwrap());
    let layers: u64 = v["layers"].as_array().unwrap().iter().map(|l| l["cycles"].as_u64().unwrap()).sum();
    assert!(layers <= network && network < run, "layers {layers}, network {network}, run {run}: {text}");
    v
}

fn crcs(v: &serde_json::Value) -> Vec<u64> {
    v["layers"].as_array().unwrap().iter().map(|l| l["crc32"].as_u64().unwrap()).collect()
}

struct Case {
    graph: frontnet_ir::Graph,
    plan: DeployPlan,
    input_path: PathBuf,
    /// The frame as raw bytes, in the package's folder.
    frame: PathBuf,
    dir: PathBuf,
}

fn case(graph: frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, what: &str) -> Case {
    case_in(graph, input_path, opts, scratch(&what.replace([' ', '/'], "-")))
}

/// The case's package written into `dir`, over whatever package is there (the files that did
/// not change keep their timestamps, as `-o` leaves them, so cargo rebuilds only the tables).
fn case_in(graph: frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, dir: PathBuf) -> Case {
    let plan = build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), opts).unwrap();
    frontnet_compiler::emit::write_folder(&frontnet_backends::rust::RustBackend, &plan, &dir).unwrap();
    let input = frontnet_runtime_host::input::load_input(input_path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
    let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
    let frame = dir.join("input.bin");
    std::fs::write(&frame, bytes).unwrap();
    Case { graph, plan, input_path: input_path.to_path_buf(), frame, dir }
}

/// The host example against the golden run; with `qemu`, the QEMU example too, and the two
/// against each other.
fn check(c: &Case, what: &str, qemu: bool) -> (serde_json::Value, String) {
    let text = host_example_text(&c.dir, &c.frame, &[]);
    let host = json_in(&text);
    assert_matches_golden(&c.graph, &c.plan, &c.input_path, &host, &format!("{what} (host example)"));
    if qemu {
        let rv = qemu_example(&c.dir, &c.frame);
        assert_matches_golden(&c.graph, &c.plan, &c.input_path, &rv, &format!("{what} (QEMU example)"));
        assert_eq!(crcs(&host), crcs(&rv), "{what}: host and QEMU CRC-32s");
    }
    (host, text)
}

/// The C backend's host build of the same plan: its JSON.
fn c_build(plan: &DeployPlan, frame: &Path, what: &str) -> String {
    let dir = scratch(&format!("{}-c", what.replace([' ', '/'], "-")));
    frontnet_compiler::emit::write_folder(&frontnet_backends::c::CBackend::default(), plan, &dir).unwrap();
    let build = frontnet_tests::cbuild::host(&dir, None).unwrap_or_else(|e| panic!("{e}"));
    let run = Command::new(build.join("network_host")).arg(frame).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    String::from_utf8(run.stdout).unwrap()
}

/// One model of `deployed_models` under every `deployment_configs` option set: the host
/// example and the C build always, the QEMU example under the default options (`all_qemu`:
/// under every option set, the `--ignored` run).
fn check_model(model: &str, all_qemu: bool) {
    let (name, graph, input) = deployed_models().into_iter().find(|m| m.0 == model).expect("a deployed model");
    // One folder for the model's plans, each emitted over the last as a user re-running `-o`
    // would: the runtime's build is reused. Its own folder when every plan runs under QEMU
    // (that test may run beside these).
    let dir = scratch(&format!("{}{name}", if all_qemu { "all-" } else { "" }));
    for (config, opts) in deployment_configs() {
        let what = format!("{}{name} {config}", if all_qemu { "all " } else { "" });
        let c = case_in(graph.clone(), &input, &opts, dir.clone());
        let (host, text) = check(&c, &what, all_qemu || config == "default");
        // The C backend runs the same plan to the same bits, layer by layer, and prints the
        // same JSON byte for byte (floats as C's %.9g).
        let c_json = c_build(&c.plan, &c.frame, &what);
        assert_eq!(crcs(&host), crcs(&json_in(&c_json)), "{what}: Rust and C CRC-32s");
        assert_eq!(without_cycles(&text), without_cycles(&c_json), "{what}: the Rust and C builds' JSON");
    }
    // Passed: the build (tens of MB) is not kept.
    let _ = std::fs::remove_dir_all(dir.join("target"));
}

// One test per model, so that the harness builds and runs them two at a time.
#[test]
fn the_160x32_crate_runs_bit_exactly_on_the_host_and_under_qemu() {
    check_model("160x32", false);
}

#[test]
#[ignore = "full tier (scripts/test-full.sh, which also runs every option set); CI runs the 160x32 crate"]
fn the_160x16_crate_runs_bit_exactly_on_the_host_and_under_qemu() {
    check_model("160x16", false);
}

#[test]
#[ignore = "full tier (scripts/test-full.sh, which also runs every option set); CI runs the 160x32 crate"]
fn the_80x32_crate_runs_bit_exactly_on_the_host_and_under_qemu() {
    check_model("80x32", false);
}

#[test]
#[ignore = "full tier (scripts/test-full.sh, which also runs every option set); CI runs the 160x32 and nanocockpit crates"]
fn the_penguinet_crate_runs_bit_exactly_on_the_host_and_under_qemu() {
    check_model("penguinet", false);
}

#[test]
fn the_nanocockpit_crate_runs_bit_exactly_on_the_host_and_under_qemu() {
    check_model("nanocockpit", false);
}

/// The QEMU example under every option set of every model (about a minute more than the above).
#[test]
#[ignore]
fn every_plan_s_crate_runs_bit_exactly_under_qemu() {
    for (name, _, _) in deployed_models() {
        check_model(&name, true);
    }
}

#[test]
fn spilled_activations_run_bit_exactly_from_the_crate() {
    let graph = load(&project_root().join("examples/frontnet-160x32/model.json"), &ImportOptions::default());
    let opts = PlanOptions { l2_budget: Some(185_000), ..Default::default() };
    let c = case(graph, &image("160x32", "sample-87"), &opts, "160x32 l2 185000");
    assert!(
        c.plan.buffers.iter().any(|b| b.addr.level == frontnet_ir::plan::Level::L3 && !b.name.ends_with(".weights")),
        "no spill"
    );
    assert!(c.dir.join("network_l3.bin").exists());
    let (host, _) = check(&c, "160x32 l2 185000", true);
    assert_eq!(crcs(&host), crcs(&json_in(&c_build(&c.plan, &c.frame, "160x32 l2 185000"))));
}

/// The cores as threads and the XpulpV2 dot product's emulation give the same bits; the
/// staticlib with the C example main prints the C build's JSON byte for byte; the package is
/// clippy-clean on the host and for rv32imc.
#[test]
fn the_crate_s_variants_staticlib_and_lints() {
    let graph = load(&project_root().join("examples/frontnet-160x32/model.json"), &ImportOptions::default());
    let c = case(graph, &image("160x32", "sample-87"), &PlanOptions::default(), "160x32 variants");
    let plain = host_example(&c.dir, &c.frame, &[]);
    assert_eq!(host_example(&c.dir, &c.frame, &["--features", "xpulpv2"]), plain, "xpulpv2 emulation");
    // The plain build's binary (host_example built it), with --threads.
    let mut threads = Command::new(c.dir.join("target/release/examples/host"));
    let threads = threads.arg(&c.frame).arg("--threads").output().unwrap();
    assert!(threads.status.success());
    assert_eq!(json_in(&String::from_utf8_lossy(&threads.stdout)), plain, "--threads");
    // The staticlib behind network.h, linked with main.c against the PMSIS shim.
    let make = Command::new("make").args(["-s", "host-c"]).current_dir(&c.dir).output().unwrap();
    assert!(make.status.success(), "{}", String::from_utf8_lossy(&make.stderr));
    let run = Command::new(c.dir.join("network_host_c")).arg(&c.frame).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(String::from_utf8(run.stdout).unwrap(), c_build(&c.plan, &c.frame, "160x32 variants"), "staticlib");
    cargo(&c.dir, &["clippy", "-q", "--release", "--workspace", "--all-targets", "--", "-D", "warnings"], &[]);
    let rv =
        ["clippy", "-q", "--release", "--workspace", "--target", "riscv32imc-unknown-none-elf", "--lib", "--examples"];
    let mut rv = rv.to_vec();
    rv.extend(["--", "-D", "warnings"]);
    cargo(&c.dir, &rv, &[]);
}

#[test]
fn emitting_the_crate_twice_gives_identical_files() {
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan =
        build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
    let a = frontnet_backends::rust::emit(frontnet_ir::plan_valid::validate(&plan).unwrap()).unwrap();
    let b = frontnet_backends::rust::emit(frontnet_ir::plan_valid::validate(&plan).unwrap()).unwrap();
    assert_eq!(a, b);
    // Self-contained: the runtime's sources are in the package, and nothing names this repository.
    for (path, text) in &a {
        let text = String::from_utf8_lossy(text);
        assert!(!text.contains("frontnet-compile/runtime-gap8") && !text.contains("../../runtime-gap8"), "{path}");
    }
    assert!(a.iter().any(|(p, _)| p == "runtime/src/kernels/conv.rs"));
}

/// Names are data: the model with its names turned into comment ends, newlines and quotes gives
/// a package that builds warning-free (its build script included) and runs to the plain
/// model's bits.
#[test]
fn names_that_look_like_code_stay_data_in_the_crate() {
    let plain = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let img = image("80x32", "sample-87");
    let run = |graph: frontnet_ir::Graph, what: &str| {
        let c = case(graph, &img, &PlanOptions::default(), what);
        let v = host_example(&c.dir, &c.frame, &[]);
        (v["output_int"].clone(), crcs(&v))
    };
    assert_eq!(run(with_names_like_code(&plain), "names like code"), run(plain, "names plain"));
}
