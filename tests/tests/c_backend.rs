//! The C backend: the emitted folder builds with `-Wall -Wextra -Werror` on the host, runs a
//! frame, and gives the golden interpreter's output and per-layer byte sums, for the shipped
//! models, PenguiNet_32 and the nanocockpit bundle, under both policies and several L1 budgets.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

use frontnet_compiler::load::ImportOptions;
use frontnet_compiler::target::Target;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_tests::*;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("frontnet-c-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn emit(plan: &frontnet_ir::plan::DeployPlan, dir: &Path) {
    for (name, text) in frontnet_backends::c::emit(plan).unwrap() {
        std::fs::write(dir.join(name), text).unwrap();
    }
}

/// Builds the emitted folder and runs it on `input` (raw uint8 bytes).
fn build_and_run(dir: &Path, input: &[u8]) -> serde_json::Value {
    let out = Command::new("make").arg("-s").arg("host").current_dir(dir).output().expect("make");
    assert!(out.status.success(), "build failed in {}: {}", dir.display(), String::from_utf8_lossy(&out.stderr));
    std::fs::write(dir.join("input.bin"), input).unwrap();
    let run = Command::new(dir.join("network_host")).arg(dir.join("input.bin")).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    serde_json::from_slice(&run.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&run.stdout)))
}

/// Builds the bare-metal RV32 image with `input` embedded and runs it under QEMU.
fn build_and_run_qemu(dir: &Path, input: &[u8]) -> serde_json::Value {
    for tool in ["riscv64-unknown-elf-gcc", "qemu-system-riscv32"] {
        let found =
            Command::new("sh").arg("-c").arg(format!("command -v {tool}")).output().is_ok_and(|o| o.status.success());
        assert!(
            found,
            "{tool} is missing: install gcc-riscv64-unknown-elf picolibc-riscv64-unknown-elf qemu-system-misc (scripts/test.sh does)"
        );
    }
    std::fs::write(dir.join("input.bin"), input).unwrap();
    let out =
        Command::new("make").args(["-s", "qemu", "INPUT=input.bin"]).current_dir(dir).output().expect("make qemu");
    assert!(
        out.status.success(),
        "qemu build/run failed in {}: {}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let json = &text[text.find('{').unwrap_or_else(|| panic!("no JSON from QEMU: {text}"))..];
    serde_json::from_str(json).unwrap_or_else(|e| panic!("{e}: {json}"))
}

fn check(graph: &frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, what: &str) {
    check_on(graph, input_path, opts, what, false);
}

fn check_on(graph: &frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, what: &str, qemu: bool) {
    let target = Target::builtin("gap8").unwrap();
    let plan = build_plan(graph, &target, opts).unwrap();
    let dir = scratch(&what.replace([' ', '/'], "-"));
    emit(&plan, &dir);
    let input = frontnet_runtime_host::input::load_input(input_path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
    let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
    let c = if qemu { build_and_run_qemu(&dir, &bytes) } else { build_and_run(&dir, &bytes) };
    let golden = frontnet_compiler::run::summarize(graph, &run(graph, input_path));
    assert_eq!(c["output_int"], serde_json::json!(golden.output_int), "{what}");
    for (o, e) in c["output"].as_array().unwrap().iter().zip(&golden.output) {
        assert!((o.as_f64().unwrap() - e).abs() <= 1e-6 * e.abs().max(1.0), "{what}: {o} vs {e}");
    }
    let layers = c["layers"].as_array().unwrap();
    assert_eq!(layers.len(), plan.layers.len());
    for l in layers {
        let g = golden.layers.iter().find(|x| x.name == l["name"].as_str().unwrap()).unwrap();
        assert_eq!(l["byte_sum"].as_u64().unwrap(), g.byte_sum as u64, "{what}: layer {}", g.name);
        assert_eq!(l["shape"], serde_json::json!(g.shape), "{what}: layer {}", g.name);
    }
}

#[test]
fn shipped_models_run_bit_exactly_from_the_emitted_c() {
    for v in VARIANTS {
        let graph = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
        let img = image(v, "sample-87");
        check(&graph, &img, &PlanOptions::default(), &format!("{v} default"));
        check(&graph, &img, &PlanOptions { policy: Policy::Dory, ..Default::default() }, &format!("{v} dory"));
        for l1 in [36_700, 20_000] {
            check(&graph, &img, &PlanOptions { l1_budget: Some(l1), ..Default::default() }, &format!("{v} l1 {l1}"));
        }
    }
}

#[test]
fn dory_references_run_bit_exactly_from_the_emitted_c() {
    let penguin = load(&reference("dory-penguinet32/model_int.onnx"), &ImportOptions::default());
    check(&penguin, &reference("dory-penguinet32/input.txt"), &PlanOptions::default(), "penguinet");
    let bundle = load(&reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"), &ImportOptions::default());
    check(
        &bundle,
        &reference("nanocockpit-frontnet-160x32-bgaug/bin/inputs.bin"),
        &PlanOptions { policy: Policy::Dory, ..Default::default() },
        "nanocockpit",
    );
}

#[test]
fn the_same_c_runs_bit_exactly_on_rv32_under_qemu() {
    for v in VARIANTS {
        let graph = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
        let img = image(v, "sample-87");
        check_on(&graph, &img, &PlanOptions::default(), &format!("qemu {v} default"), true);
        check_on(
            &graph,
            &img,
            &PlanOptions { policy: Policy::Dory, ..Default::default() },
            &format!("qemu {v} dory"),
            true,
        );
        check_on(
            &graph,
            &img,
            &PlanOptions { l1_budget: Some(20_000), ..Default::default() },
            &format!("qemu {v} l1 20000"),
            true,
        );
    }
    let penguin = load(&reference("dory-penguinet32/model_int.onnx"), &ImportOptions::default());
    check_on(&penguin, &reference("dory-penguinet32/input.txt"), &PlanOptions::default(), "qemu penguinet", true);
    let bundle = load(&reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"), &ImportOptions::default());
    let opts = PlanOptions { l1_budget: Some(36_700), ..Default::default() };
    check_on(&bundle, &reference("nanocockpit-frontnet-160x32-bgaug/bin/inputs.bin"), &opts, "qemu nanocockpit", true);
}

#[test]
fn emitting_twice_gives_identical_files() {
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan = build_plan(&graph, &Target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
    assert_eq!(frontnet_backends::c::emit(&plan).unwrap(), frontnet_backends::c::emit(&plan).unwrap());
}
