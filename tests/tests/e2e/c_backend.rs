//! The C backend: the emitted folder builds with `-Wall -Wextra -Werror` on the host, runs a
//! frame, and gives the golden interpreter's output and per-layer byte sums, for the shipped
//! models, PenguiNet_32 and the nanocockpit bundle, under both policies and several L1 budgets.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::plan::Level;
use frontnet_tests::cbuild;
use frontnet_tests::deployed::*;
use frontnet_tests::*;

fn scratch(name: &str) -> PathBuf {
    frontnet_tests::scratch("c", name)
}

fn emit(plan: &frontnet_ir::plan::DeployPlan, dir: &Path) {
    frontnet_compiler::emit::write_folder(&frontnet_backends::c::CBackend::default(), plan, dir).unwrap();
}

/// Builds the emitted folder and runs it on `input` (raw uint8 bytes), with `make host` as a
/// user does.
fn build_and_run(dir: &Path, input: &[u8]) -> serde_json::Value {
    let out = Command::new("make").args(["-s", "host"]).current_dir(dir).output().expect("make");
    assert!(out.status.success(), "build failed in {}: {}", dir.display(), String::from_utf8_lossy(&out.stderr));
    std::fs::write(dir.join("input.bin"), input).unwrap();
    run_host(dir, &dir.join("input.bin"))
}

/// The folder's host build (once per run, with the runtime objects shared; `cflags` replacing
/// the Makefile's CFLAGS) run on `input`.
fn build_and_run_with(dir: &Path, input: &[u8], cflags: Option<&str>) -> serde_json::Value {
    let build = cbuild::host(dir, cflags).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("input.bin"), input).unwrap();
    run_host(&build, &dir.join("input.bin"))
}

/// `network_host` of the built folder `dir` on the frame file `input_path`.
fn run_host(dir: &Path, input_path: &Path) -> serde_json::Value {
    let mut run = Command::new(dir.join("network_host")).arg(input_path).output().unwrap();
    if String::from_utf8_lossy(&run.stderr).contains("unexpected memory mapping") {
        // ThreadSanitizer cannot map its shadow under some kernels' address randomisation: the
        // usual remedy is to run without it.
        run = Command::new("setarch")
            .args([std::env::consts::ARCH, "-R"])
            .arg(dir.join("network_host"))
            .arg(input_path)
            .output()
            .unwrap();
    }
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    serde_json::from_slice(&run.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&run.stdout)))
}

/// Builds the bare-metal RV32 image (the GAP8 sources against the PMSIS shim) with `input`
/// embedded and runs it under QEMU; it also checks its layers' CRC-32s against the host build's.
/// `make qemu` as a user runs it when `plain`, else once per run with the objects shared.
fn build_and_run_qemu(dir: &Path, input: &[u8], plain: bool) -> serde_json::Value {
    require_cross_tools();
    let text = if plain {
        std::fs::write(dir.join("input.bin"), input).unwrap();
        let out = Command::new("make").args(["-s", "qemu", "INPUT=input.bin"]).current_dir(dir).output().expect("make");
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "qemu build/run failed in {}: {text}{err}", dir.display());
        text
    } else {
        cbuild::qemu(dir, input).unwrap_or_else(|e| panic!("{e}"))
    };
    assert!(text.contains("crc32 check: all"), "the RV32 build's CRC-32 self-check did not pass: {text}");
    let start = text.find('{').unwrap_or_else(|| panic!("no JSON from QEMU: {text}"));
    let end = text.rfind('}').unwrap_or_else(|| panic!("no JSON from QEMU: {text}")) + 1;
    let v: serde_json::Value = serde_json::from_str(&text[start..end]).unwrap_or_else(|e| panic!("{e}: {text}"));
    // The checksums run outside every timed region: the layers' cycles add up to at most the
    // network's, which is the run's less the (counted) checksum work.
    let (cluster, network) = (v["cluster_cycles"].as_u64().unwrap(), v["network_cycles"].as_u64().unwrap());
    let layers: u64 = v["layers"].as_array().unwrap().iter().map(|l| l["cycles"].as_u64().unwrap()).sum();
    assert!(layers <= network && network < cluster, "layers {layers}, network {network}, run {cluster}: {text}");
    v
}

#[derive(Clone, Copy)]
enum Build {
    Host,
    /// The host build with these CFLAGS.
    HostWith(&'static str),
    Qemu,
    /// `make qemu` run in the folder as a user runs it.
    PlainQemu,
}

fn check_on(graph: &frontnet_ir::Graph, input_path: &Path, opts: &PlanOptions, what: &str, build: Build) {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan = build_plan(graph, &target, opts).unwrap();
    let dir = scratch(&what.replace([' ', '/'], "-"));
    emit(&plan, &dir);
    let input = frontnet_runtime_host::input::load_input(input_path, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
    let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
    let c = match build {
        Build::Host => build_and_run_with(&dir, &bytes, None),
        Build::HostWith(flags) => build_and_run_with(&dir, &bytes, Some(flags)),
        Build::Qemu => build_and_run_qemu(&dir, &bytes, false),
        Build::PlainQemu => build_and_run_qemu(&dir, &bytes, true),
    };
    assert_matches_golden(graph, &plan, input_path, &c, what);
}

/// `model` of [`deployed_models`] (a shipped model, PenguiNet_32 or the nanocockpit bundle)
/// under the default policy, `--policy dory` and L1 budgets of 36,700 and 20,000 B, built as
/// `build`.
fn check_model_under(build: Build, prefix: &str, model: &str) {
    let (name, graph, input) = deployed_models().into_iter().find(|m| m.0 == model).expect("a deployed model");
    for (config, opts) in &deployment_configs() {
        check_on(&graph, &input, opts, &format!("{prefix} {name} {config}"), build);
    }
}

// The emitted C runs bit-exactly on the host.
test_per_case! { |m| check_model_under(Build::Host, "host", m);
    host_160x32: "160x32", host_160x16: "160x16", host_80x32: "80x32",
    host_penguinet: "penguinet", host_nanocockpit: "nanocockpit",
}

// The same C runs bit-exactly on RV32 under QEMU.
test_per_case! { |m| check_model_under(Build::Qemu, "qemu", m);
    qemu_160x32: "160x32", qemu_160x16: "160x16", qemu_80x32: "80x32",
    qemu_penguinet: "penguinet", qemu_nanocockpit: "nanocockpit",
}

#[test]
fn spilled_activations_go_through_the_hyperram_requests() {
    let graph = load(&project_root().join("examples/frontnet-160x32/model.json"), &ImportOptions::default());
    let opts = PlanOptions { l2_budget: Some(185_000), ..Default::default() };
    let plan = build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
    assert!(plan.buffers.iter().any(|b| b.addr.level == Level::L3 && !b.name.ends_with(".weights")), "no spill");
    check_on(&graph, &image("160x32", "sample-87"), &opts, "host 160x32 l2 185000", Build::Host);
    // The Makefile's own qemu target, as a user runs it.
    check_on(&graph, &image("160x32", "sample-87"), &opts, "qemu 160x32 l2 185000", Build::PlainQemu);
}

#[test]
fn emitting_twice_gives_identical_files() {
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan =
        build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
    let files = frontnet_backends::c::emit(frontnet_ir::plan_valid::validate(&plan).unwrap()).unwrap();
    assert_eq!(files, frontnet_backends::c::emit(frontnet_ir::plan_valid::validate(&plan).unwrap()).unwrap());
    for (name, bytes) in &files {
        let text = String::from_utf8_lossy(bytes);
        assert!(!text.contains("@NETWORK_") && !text.contains("@RV32_"), "{name} keeps a template placeholder");
    }
}

#[test]
fn l3_constants_are_a_flash_file_and_a_missing_or_short_file_is_named() {
    let graph = load(&project_root().join("examples/frontnet-160x16/model.json"), &ImportOptions::default());
    let opts = PlanOptions { policy: Policy::Dory, ..Default::default() };
    let plan = build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &opts).unwrap();
    let dir = scratch("l3-file");
    emit(&plan, &dir);
    // The file is L3 from offset 0 to the last constant's end; nothing of it is in network.c.
    let end = plan
        .preloads
        .iter()
        .filter(|p| p.addr.level == Level::L3)
        .map(|p| p.addr.offset as usize + graph.tensor(&p.tensor).unwrap().elements() * p.elem_bytes as usize)
        .max()
        .expect("the dory policy keeps weights in L3");
    let file = std::fs::read(dir.join("network_l3.bin")).unwrap();
    assert_eq!(file.len(), end);
    let header = std::fs::read_to_string(dir.join("network.h")).unwrap();
    assert!(header.contains(&format!("#define NETWORK_L3_FILE_BYTES {end}u")), "{header}");
    assert!(std::fs::metadata(dir.join("network.c")).unwrap().len() < file.len() as u64);
    let mk = std::fs::read_to_string(dir.join("network.mk")).unwrap();
    assert!(mk.contains("READFS_FILES += $(NETWORK_L3_FILE)") && mk.contains("FLASH_FILES += $(NETWORK_L3_FILE)"));

    let input = frontnet_runtime_host::input::load_input(
        &image("160x16", "sample-87"),
        graph.tensor(&graph.inputs[0]).unwrap(),
    )
    .unwrap();
    let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
    build_and_run(&dir, &bytes);
    let run = |what: &str| {
        let out = Command::new(dir.join("network_host")).arg(dir.join("input.bin")).output().unwrap();
        assert!(!out.status.success(), "{what}: the run should fail");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    std::fs::write(dir.join("network_l3.bin"), &file[..file.len() - 1]).unwrap();
    let short = run("a short file");
    assert!(short.contains(&format!("network_l3.bin ends at {} B, the network needs {end} B", end - 1)), "{short}");
    std::fs::remove_file(dir.join("network_l3.bin")).unwrap();
    let missing = run("no file");
    assert!(missing.contains("network_l3.bin is not in the flash's file system"), "{missing}");
}

/// Random single layers with the shapes the kernels' edge cases need (odd widths, channel counts
/// not a multiple of 4, 1-channel inputs, padding, strides, depthwise, fused pools), tiled by a
/// small L1 budget, against the golden interpreter; the DORY-op fixtures besides.
#[test]
fn kernels_edge_cases_run_bit_exactly_from_the_emitted_c() {
    use frontnet_tests::random_layers::{Layer, Lcg, graph_of};
    let conv = |cout, k, stride, pad, depthwise, pool| Layer::Conv { cout, k, stride, pad, depthwise, pool };
    let cases: Vec<(Layer, [usize; 3])> = vec![
        (conv(5, 3, 1, 1, false, false), [7, 9, 3]),
        (conv(13, 5, 2, 2, false, false), [11, 13, 1]),
        (conv(8, 1, 1, 0, false, false), [5, 7, 7]),
        (conv(3, 3, 2, 0, false, true), [13, 15, 4]),
        (conv(6, 3, 1, 1, true, false), [9, 11, 6]),
        (conv(4, 5, 1, 2, true, true), [12, 10, 5]),
        (conv(17, 3, 1, 1, false, true), [10, 12, 9]),
        (Layer::MaxPool { k: 3, stride: 2, pad: 1 }, [9, 11, 5]),
        (Layer::AvgPool { k: 2, stride: 2, pad: 0, include_pad: false }, [8, 10, 3]),
        (Layer::Add, [6, 7, 5]),
        (Layer::Linear { outs: 7, requant: false }, [3, 5, 3]),
        (Layer::Linear { outs: 6, requant: true }, [2, 3, 5]),
    ];
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    for (i, (layer, shape)) in cases.into_iter().enumerate() {
        let seed = 1000 + i as u64;
        let graph = graph_of(&layer, shape, seed).unwrap_or_else(|| panic!("case {i}: {layer:?} {shape:?} is invalid"));
        let input: Vec<u8> = Lcg(seed ^ 7).vec(shape.iter().product(), 0, 255).iter().map(|&v| v as u8).collect();
        let dir = scratch(&format!("edge-{i}"));
        let input_path = dir.join("frame.bin");
        std::fs::write(&input_path, &input).unwrap();
        // A budget small enough to tile; raised to the smallest that fits when the tiler says so.
        let mut opts = PlanOptions { l1_budget: Some(2_000), ..Default::default() };
        if let Err(e) = build_plan(&graph, &target, &opts) {
            let msg = e.to_string();
            opts.l1_budget = Some(smallest_l1_budget(&msg).unwrap_or_else(|| panic!("case {i}: {msg}")));
        }
        let what = format!("edge {i} {layer:?} {shape:?}");
        check_on(&graph, &input_path, &opts, &what, Build::Host);
        if i % 3 == 0 {
            check_on(&graph, &input_path, &opts, &format!("qemu {what}"), Build::Qemu);
        }
    }
    for name in
        ["integer_ops", "integer_gap", "integer_pool_requant", "integer_residual_saturating", "integer_temporal"]
    {
        let graph = load(&fixture(&format!("synthetic/{name}.onnx")), &ImportOptions::default());
        check_on(&graph, &fixture(&format!("synthetic/{name}.input.npy")), &PlanOptions::default(), name, Build::Host);
    }
}

// The host build's CFLAGS of the cores as threads, the bounds checks and the SIMD path.
const THREADS: &str = "-O1 -g -std=c99 -Wall -Wextra -Werror -DPI_SHIM_THREADS -pthread -fsanitize=thread";
const BOUNDS: &str = "-O1 -g -std=c99 -Wall -Wextra -Werror -fsanitize=address,undefined -fno-sanitize-recover=all";
const SIMD: &str = "-O2 -std=c99 -Wall -Wextra -Werror -DFN_XPULPV2";

/// The cluster's cores as threads at once under ThreadSanitizer (a core reading what another has
/// not finished writing is a reported race and a failed run), every access inside its array under
/// AddressSanitizer and UBSan (the L1 array is only as large as the plan's L1 use), and the XpulpV2
/// SIMD path with the shim's emulation of its builtin: all bit-exact.
fn threads_sanitizers_and_simd(v: &str) {
    let graph = load(&project_root().join(format!("examples/frontnet-{v}/model.json")), &ImportOptions::default());
    let img = image(v, "sample-87");
    check_on(&graph, &img, &PlanOptions::default(), &format!("threads {v}"), Build::HostWith(THREADS));
    let small = PlanOptions { l1_budget: Some(20_000), ..Default::default() };
    check_on(&graph, &img, &small, &format!("simd {v} l1 20000"), Build::HostWith(SIMD));
    let dory = PlanOptions { policy: Policy::Dory, ..Default::default() };
    check_on(&graph, &img, &dory, &format!("sanitized {v} dory"), Build::HostWith(BOUNDS));
    check_on(&graph, &img, &small, &format!("sanitized {v} l1 20000"), Build::HostWith(BOUNDS));
}

test_per_case! { threads_sanitizers_and_simd;
    #[ignore = "full tier (scripts/test-full.sh); CI runs 160x16"]
    threads_sanitizers_and_simd_160x32: "160x32",
    threads_sanitizers_and_simd_160x16: "160x16",
    #[ignore = "full tier (scripts/test-full.sh); CI runs 160x16"]
    threads_sanitizers_and_simd_80x32: "80x32",
}

#[test]
fn the_cores_run_as_threads_and_the_simd_path_is_bit_exact_on_a_nemo_fixture() {
    let graph = load(&fixture("synthetic/integer_ops.onnx"), &ImportOptions::default());
    let input = fixture("synthetic/integer_ops.input.npy");
    check_on(&graph, &input, &PlanOptions::default(), "threads integer_ops", Build::HostWith(THREADS));
    check_on(&graph, &input, &PlanOptions::default(), "simd integer_ops", Build::HostWith(SIMD));
}

/// A first conv whose 2x2 max-pool is fused on the accumulators, with channels whose kappa is
/// negative (their requantization falls, so the pool takes the smallest accumulator), whole
/// 4-channel blocks of them and blocks of both: the SIMD path (its max/min kernel) and the plain
/// C path are bit-exact. (On GVSoC the same graph's every layer CRC matched the host.)
#[test]
fn a_fused_pool_over_falling_channels_is_bit_exact_in_the_simd_path() {
    use frontnet_ir::tensor::TensorData;
    let mut graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let edit = |graph: &mut frontnet_ir::Graph, name: &str, f: &dyn Fn(usize, i64) -> i64| {
        let t = graph.tensors.get_mut(name).unwrap();
        let Some(TensorData::Int(v)) = &t.data else { panic!("{name} is not an integer constant") };
        let edited: Vec<i64> = v.iter().enumerate().map(|(c, &x)| f(c, x)).collect();
        t.data = Some(TensorData::Int(edited.into()));
    };
    let falling = |c: usize| [1, 6, 12, 13, 14, 15, 21, 30].contains(&c);
    edit(&mut graph, "conv.kappa", &|c, k| if falling(c) { -k } else { k });
    edit(&mut graph, "conv.lambda", &|c, l| if falling(c) { 100 << 24 } else { l });
    let img = image("80x32", "sample-87");
    check_on(&graph, &img, &PlanOptions::default(), "falling channels simd", Build::HostWith(SIMD));
    check_on(&graph, &img, &PlanOptions::default(), "falling channels", Build::Host);
}

/// The emitted app reads its frame as `run` does: a PGM of the network's size or the raw frame
/// byte for byte; a PGM of another size, a text file (DORY's input.txt) or a file of another length
/// is an error naming what was expected, never a confident result.
#[test]
fn the_emitted_app_takes_a_right_sized_frame_and_names_anything_else() {
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan =
        build_plan(&graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
    let dir = scratch("frame-inputs");
    emit(&plan, &dir);
    let pgm = std::fs::read(image("80x32", "sample-87")).unwrap();
    let from_pgm = build_and_run(&dir, &pgm);
    // The same pixels as a raw frame give the same result.
    let raw = pgm[pgm.len() - 3840..].to_vec();
    assert_eq!(build_and_run(&dir, &raw)["output_int"], from_pgm["output_int"]);
    let wrong: Vec<(&str, Vec<u8>, &str)> = vec![
        ("a PGM of the 160x96 model", std::fs::read(image("160x32", "sample-87")).unwrap(), "longer than a frame"),
        ("DORY's input.txt", std::fs::read(reference("dory-penguinet32/input.txt")).unwrap(), "longer than a frame"),
        ("a short raw frame", raw[..3000].to_vec(), "not a raw frame of 3840 bytes"),
        (
            "a PGM header with other sizes",
            b"P5\n40 24\n255\n".iter().copied().chain(raw.iter().copied()).collect(),
            "the PGM is 40x24",
        ),
    ];
    for (what, bytes, needle) in wrong {
        std::fs::write(dir.join("input.bin"), &bytes).unwrap();
        let run = Command::new(dir.join("network_host")).arg(dir.join("input.bin")).output().unwrap();
        let said = format!("{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
        assert_eq!(run.status.code(), Some(1), "{what}: {said}");
        assert!(said.contains(needle), "{what}: {said}");
    }
}

/// The NEMO/DORY family's synthetic networks (depthwise and grouped convs, pooling, residual
/// adds with and without clip or a second stage, per-channel requantization anywhere, 1-D
/// temporal convs, linear heads, output heads) and the QDQ fixtures: the emitted C equals the golden interpreter on the host under
/// both policies and L1 36,700 / 20,000 B, and under QEMU at the default plan.
fn nemo_family_fixture(name: &str) {
    let graph = load(&fixture(&format!("{name}.onnx")), &ImportOptions::default());
    let input = fixture(&format!("{name}.input.npy"));
    for (config, opts) in &deployment_configs() {
        check_on(&graph, &input, opts, &format!("host {name} {config}"), Build::Host);
    }
    check_on(&graph, &input, &PlanOptions::default(), &format!("qemu {name}"), Build::Qemu);
}

test_per_case! { nemo_family_fixture;
    nemo_integer_ops: "synthetic/integer_ops",
    nemo_integer_gap: "synthetic/integer_gap",
    nemo_integer_pool_requant: "synthetic/integer_pool_requant",
    nemo_integer_mlp: "synthetic/integer_mlp",
    nemo_integer_residual_in_range: "synthetic/integer_residual_in_range",
    nemo_integer_residual_saturating: "synthetic/integer_residual_saturating",
    nemo_integer_temporal: "synthetic/integer_temporal",
    nemo_integer_requant_anywhere: "synthetic/integer_requant_anywhere",
    nemo_integer_two_heads: "synthetic/integer_two_heads",
    nemo_integer_heads_slice_split: "synthetic/integer_heads_slice_split",
    qdq_residual_per_channel_u8: "qdq/residual_per_channel_u8",
    qdq_residual_per_tensor_s8: "qdq/residual_per_tensor_s8",
    qdq_mlp_per_channel_s8: "qdq/mlp_per_channel_s8",
    qdq_mlp_per_tensor_u8: "qdq/mlp_per_tensor_u8",
}

/// Every NEMO-family and QDQ fixture has its test above.
#[test]
fn every_fixture_has_its_c_test() {
    let named = include_str!("c_backend.rs");
    for name in SYNTHETIC_INTEGER
        .iter()
        .map(|n| format!("synthetic/{n}"))
        .chain(QDQ_FIXTURES.iter().map(|n| format!("qdq/{n}")))
    {
        assert!(named.contains(&format!(": \"{name}\",")), "no C test of the fixture {name}");
    }
}

/// Names are data: the model with its names turned into comment ends, newlines, a preprocessor
/// line and quotes emits C that builds warning-free and runs to the plain model's bits.
#[test]
fn names_that_look_like_code_stay_data_in_the_c() {
    let plain = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let twisted = with_names_like_code(&plain);
    let img = image("80x32", "sample-87");
    let run = |graph: &frontnet_ir::Graph, what: &str| {
        let plan =
            build_plan(graph, &frontnet_compiler::target::builtin("gap8").unwrap(), &PlanOptions::default()).unwrap();
        let dir = scratch(what);
        emit(&plan, &dir);
        let input = frontnet_runtime_host::input::load_input(&img, graph.tensor(&graph.inputs[0]).unwrap()).unwrap();
        let bytes: Vec<u8> = input.as_int().unwrap().iter().map(|&v| v as u8).collect();
        let v = build_and_run_with(&dir, &bytes, None);
        let layers: Vec<_> =
            v["layers"].as_array().unwrap().iter().map(|l| (l["byte_sum"].clone(), l["crc32"].clone())).collect();
        (v["output_int"].clone(), layers, v["model"].clone())
    };
    let (a, b) = (run(&plain, "names-plain"), run(&twisted, "names-like-code"));
    assert_eq!((&a.0, &a.1), (&b.0, &b.1), "the same bits");
    assert!(b.2.as_str().unwrap().contains("*/ int injected;"), "the name is kept as data: {}", b.2);
}
