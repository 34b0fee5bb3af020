//! The Rust backend: a self-contained Cargo package that runs a DeployPlan on the no_std
//! runtime-gap8 kernels (copied into `runtime/`). The plan's steps are `static` tables of the
//! runtime's argument types (`src/tables.rs`, the values [`lower::lower`] makes, printed), the
//! L2 image and the L3 flash file are files beside them. A host example and a bare-metal QEMU
//! example run a frame; `staticlib/` exports the C backend's `network.h` over PMSIS, so a
//! gap_sdk application links either backend's network (`network.mk`).

use std::fmt::Write;

use frontnet_ir::plan::{CodeBytes, DeployPlan};
use frontnet_ir::plan_valid::Valid;

use crate::lower::{self, Lowered};
use crate::{Backend, BackendError, Result, c, comment_text};

/// The Rust backend (`--backend rust`).
#[derive(Default)]
pub struct RustBackend;

impl Backend for RustBackend {
    fn name(&self) -> &'static str {
        "rust"
    }

    fn emit(&self, plan: Valid<'_>) -> Result<Vec<(String, Vec<u8>)>> {
        emit(plan)
    }

    /// Not measured: the Rust build's sizes come from cargo, which the compile driver does not
    /// run; the plan keeps the target's code reserve (the README gives both builds' sizes).
    fn measure_code(&self, _plan: Valid<'_>) -> Result<Option<CodeBytes>> {
        Ok(None)
    }

    fn missing_toolchain(&self) -> Option<String> {
        None
    }

    /// The Rust kernels' code has no model yet: the target's figure stands.
    fn estimate_code(&self, _plan: &DeployPlan) -> Option<frontnet_ir::plan::CodeEstimate> {
        None
    }

    fn code_reserve(&self, code_bytes: u64, _plan: &DeployPlan, app_runtime_bytes: u64) -> u64 {
        code_bytes + app_runtime_bytes
    }

    fn optional_files(&self) -> &'static [&'static str] {
        &[c::L3_FILE]
    }
}

/// The package's files copied as they are: (path in the folder, contents).
const FIXED_FILES: &[(&str, &str)] = &[
    ("Cargo.toml", include_str!("../rust/Cargo.toml")),
    (".cargo/config.toml", include_str!("../rust/cargo/config.toml")),
    ("build.rs", include_str!("../rust/build.rs")),
    ("qemu.ld", include_str!("../rust/qemu.ld")),
    ("examples/host.rs", include_str!("../rust/examples/host.rs")),
    ("examples/qemu.rs", include_str!("../rust/examples/qemu.rs")),
    ("staticlib/Cargo.toml", include_str!("../rust/staticlib/Cargo.toml")),
    ("network.mk", include_str!("../rust/network.mk")),
    ("Makefile", include_str!("../rust/Makefile")),
    ("runtime/src/lib.rs", include_str!("../../runtime-gap8/src/lib.rs")),
    ("runtime/src/abi.rs", include_str!("../../runtime-gap8/src/abi.rs")),
    ("runtime/src/args.rs", include_str!("../../runtime-gap8/src/args.rs")),
    ("runtime/src/input.rs", include_str!("../../runtime-gap8/src/input.rs")),
    ("runtime/src/math.rs", include_str!("../../runtime-gap8/src/math.rs")),
    ("runtime/src/network.rs", include_str!("../../runtime-gap8/src/network.rs")),
    ("runtime/src/output.rs", include_str!("../../runtime-gap8/src/output.rs")),
    ("runtime/src/platform.rs", include_str!("../../runtime-gap8/src/platform.rs")),
    ("runtime/src/pmsis.rs", include_str!("../../runtime-gap8/src/pmsis.rs")),
    ("runtime/src/qemu_virt.rs", include_str!("../../runtime-gap8/src/qemu_virt.rs")),
    ("runtime/src/shared.rs", include_str!("../../runtime-gap8/src/shared.rs")),
    ("runtime/src/threads.rs", include_str!("../../runtime-gap8/src/threads.rs")),
    ("runtime/src/kernels/mod.rs", include_str!("../../runtime-gap8/src/kernels/mod.rs")),
    ("runtime/src/kernels/arith.rs", include_str!("../../runtime-gap8/src/kernels/arith.rs")),
    ("runtime/src/kernels/conv.rs", include_str!("../../runtime-gap8/src/kernels/conv.rs")),
    ("runtime/src/kernels/dot.rs", include_str!("../../runtime-gap8/src/kernels/dot.rs")),
    ("runtime/src/kernels/elementwise.rs", include_str!("../../runtime-gap8/src/kernels/elementwise.rs")),
    ("runtime/src/kernels/linear.rs", include_str!("../../runtime-gap8/src/kernels/linear.rs")),
    ("runtime/src/kernels/pool.rs", include_str!("../../runtime-gap8/src/kernels/pool.rs")),
];

/// The C side of a GAP8 application, as the C backend's folder has it: the fabric controller's
/// API (network_gap8), the platform layer the staticlib calls, the example main and its I/O,
/// and the PMSIS shim the Makefile builds them against off the chip.
const C_FILES: &[&str] = &[
    "fn_runtime.h",
    "fn_abi.h",
    "fn_pmsis.c",
    "fn_io.h",
    "fn_io.c",
    "network_gap8.h",
    "network_gap8.c",
    "main.c",
    "fn_embed.c",
    "pmsis_shim/pmsis.h",
    "pmsis_shim/pmsis_shim.c",
    "pmsis_shim/qemu_virt.c",
    "pmsis_shim/bsp/ram.h",
    "pmsis_shim/bsp/ram/hyperram.h",
    "pmsis_shim/bsp/flash/hyperflash.h",
    "pmsis_shim/bsp/fs.h",
    "pmsis_shim/bsp/fs/readfs.h",
    "pmsis_shim/bsp/camera.h",
    "pmsis_shim/bsp/camera/himax.h",
];

/// The L2 memory image: the L2-bound constants at their offsets, the plan's L2 use long.
pub const L2_FILE: &str = "network_l2.bin";

pub fn emit(valid: Valid<'_>) -> Result<Vec<(String, Vec<u8>)>> {
    let plan = valid.plan();
    c::check_in_flight(plan)?;
    let low = lower::lower(valid)?;
    let rv32 = c::RV32_FLAGS.join(" ");
    let mut files: Vec<(String, Vec<u8>)> =
        FIXED_FILES.iter().map(|(p, t)| ((*p).into(), t.replace("@RV32_FLAGS@", &rv32).into_bytes())).collect();
    files.push(("runtime/Cargo.toml".into(), runtime_manifest()?.into_bytes()));
    for path in C_FILES {
        let text = c::plan_free_file(path).ok_or_else(|| BackendError::Plan(format!("the C backend has no {path}")))?;
        files.push(((*path).into(), text.as_bytes().to_vec()));
    }
    files.push(("src/tables.rs".into(), tables_rs(plan, &low).into_bytes()));
    files.push(("src/lib.rs".into(), lib_rs(plan).into_bytes()));
    files.push(("staticlib/src/lib.rs".into(), staticlib_rs(plan, &low).into_bytes()));
    files.push(("network.h".into(), c::network_h(plan, low.l3_image.len())?.into_bytes()));
    files.push(("README.md".into(), readme(plan).into_bytes()));
    files.push((L2_FILE.into(), low.l2_image.clone()));
    if !low.l3_image.is_empty() {
        files.push((c::L3_FILE.into(), low.l3_image.clone()));
    }
    Ok(files)
}

/// The copied runtime's manifest: this repository's runtime-gap8 features (its `[features]`
/// section, the one list) under a package header that inherits nothing from a workspace.
fn runtime_manifest() -> Result<String> {
    let ours = include_str!("../../runtime-gap8/Cargo.toml");
    let features = ours
        .find("[features]")
        .map(|at| &ours[at..])
        .map(|rest| rest.find("\n[").map_or(rest, |end| &rest[..end]))
        .ok_or_else(|| BackendError::Plan("runtime-gap8/Cargo.toml has no [features]".into()))?;
    Ok(include_str!("../rust/runtime.Cargo.toml").replace("@FEATURES@", features.trim_end()))
}

fn header(plan: &DeployPlan) -> String {
    format!(
        "// {} deployed by frontnet-compile (policy {}). Generated: do not edit.\n",
        comment_text(&plan.model),
        plan.policy.name()
    )
}

/// `items` as a Rust array body, one per line.
fn list<T>(items: &[T], f: impl Fn(&T) -> String) -> String {
    items.iter().map(|i| format!("    {},\n", f(i))).collect()
}

/// The network's data: sizes, the memory images, and the plan's steps as the runtime's tables
/// (the `Debug` forms of the runtime's types are their Rust expressions, with the enum
/// variants imported). build.rs includes it too, to run the network on the host.
fn tables_rs(plan: &DeployPlan, low: &Lowered) -> String {
    let mut s = header(plan);
    s.push_str(
        "// The plan's steps as the runtime's tables, the memory images and the sizes.\n\
         // (Every variant and type is imported; a network uses some.)\n\n\
         #[allow(unused_imports)]\n\
         use frontnet_runtime_gap8::args::Level::{L1, L2, L3};\n\
         #[allow(unused_imports)]\n\
         use frontnet_runtime_gap8::args::Post::{LogSoftmax, Sigmoid, Softmax};\n\
         #[allow(unused_imports)]\n\
         use frontnet_runtime_gap8::args::RequantMode::{Narrow, Split, Wide, Window};\n\
         #[allow(unused_imports)]\n\
         use frontnet_runtime_gap8::args::CoreSplit::{Channels, Grid, Pixels};\n\
         #[allow(unused_imports)]\n\
         use frontnet_runtime_gap8::args::{\n    \
         Addr, Affine, AddArgs, ConvArgs, Copy3d, Head, Layer, LinearArgs, NetworkDesc, OutputDesc, PoolArgs,\n    \
         PoolWindow, Region, Requant, RequantArgs, Step, Transfer,\n};\n\n",
    );
    let value_count: u32 = if low.heads.is_empty() { low.output_count } else { low.heads.iter().map(|h| h.2).sum() };
    let consts = [
        ("INPUT_BYTES", "The frame's bytes (uint8 HWC).", low.input.bytes),
        ("OUTPUT_BYTES", "The integer output's bytes.", low.output.bytes),
        ("OUTPUT_COUNT", "The integer output's elements.", low.output_count),
        ("VALUE_COUNT", "The floats `dequantize` writes.", value_count),
        ("LAYERS", "The layers (each with its checksums and cycles after a run).", low.layers.len() as u32),
        ("L1_BYTES", "L1 the plan uses (the cluster's scratchpad).", low.l1_bytes),
        ("L2_BYTES", "L2 the plan uses.", low.l2_bytes),
        ("L3_BYTES", "L3 (HyperRAM) the plan uses, at least a word.", low.l3_bytes),
    ];
    let _ = writeln!(s, "pub const MODEL: &str = {:?};", low.model);
    for (name, doc, v) in consts {
        let _ = writeln!(s, "/// {doc}\npub const {name}: usize = {v};");
    }
    let _ = writeln!(s, "/// Whether the output is int32 (little endian) rather than uint8.");
    let _ = writeln!(s, "pub const OUTPUT_INT32: bool = {};", low.output_int32);
    let _ = writeln!(s, "/// The L2 memory's initial bytes: the L2-bound constants at their offsets.");
    let _ = writeln!(s, "pub const L2_IMAGE: &[u8; L2_BYTES] = include_bytes!(\"../{L2_FILE}\");");
    let _ = writeln!(s, "/// L3's bytes from offset 0: the L3-bound constants, the flash file `{}`.", c::L3_FILE);
    if low.l3_image.is_empty() {
        let _ = writeln!(s, "pub const L3_IMAGE: &[u8] = &[];");
    } else {
        let _ = writeln!(s, "pub const L3_IMAGE: &[u8] = include_bytes!(\"../{}\");", c::L3_FILE);
    }
    let _ = writeln!(s, "/// Each layer's name (the graph node whose output it checks) and output shape.");
    let _ =
        write!(s, "pub const LAYER_NAMES: [&str; LAYERS] = [\n{}];\n", list(&low.layers, |l| format!("{:?}", l.name)));
    let _ = write!(
        s,
        "pub const LAYER_SHAPES: [&[u32]; LAYERS] = [\n{}];\n\n",
        list(&low.layers, |l| format!("&{:?}", l.shape))
    );
    for (n, (_, bytes)) in low.l1_constants.iter().enumerate() {
        let _ = writeln!(s, "static L1_CONSTANT_{n}: [u8; {}] = *b\"{}\";", bytes.len(), byte_string(bytes));
    }
    let steps = |steps: &[frontnet_runtime_gap8::args::Step]| list(steps, |st| format!("Step::{st:?}"));
    let _ = write!(s, "\nstatic PROLOGUE: [Step; {}] = [\n{}];\n", low.prologue.len(), steps(&low.prologue));
    for (i, l) in low.layers.iter().enumerate() {
        let _ = write!(
            s,
            "// layer {i}: {}\nstatic LAYER_{i}: [Step; {}] = [\n{}];\n",
            comment_text(&l.name),
            l.steps.len(),
            steps(&l.steps)
        );
    }
    let layers = list(&low.layers.iter().enumerate().collect::<Vec<_>>(), |(i, l)| {
        format!(
            "Layer {{ name: LAYER_NAMES[{i}], shape: LAYER_SHAPES[{i}], cores: {}, steps: &LAYER_{i}, output: {:?} }}",
            l.cores, l.output
        )
    });
    let _ = write!(s, "\nstatic LAYER_TABLE: [Layer; LAYERS] = [\n{layers}];\n");
    let heads = list(&low.heads, |(name, start, count, post)| {
        format!("Head {{ name: {name:?}, start: {start}, count: {count}, post: &{post:?} }}")
    });
    let l1 = list(&(0..low.l1_constants.len()).collect::<Vec<_>>(), |n| {
        format!("({}, &L1_CONSTANT_{n})", low.l1_constants[*n].0)
    });
    let _ = write!(
        s,
        "\n/// The whole network as the runtime runs it.\npub static NETWORK: NetworkDesc = NetworkDesc {{\n    \
         model: MODEL,\n    l1_bytes: {},\n    l2_bytes: {},\n    l3_bytes: {},\n    l1_constants: &[\n{l1}    ],\n    \
         input: {:?},\n    output: {:?},\n    prologue: &PROLOGUE,\n    layers: &LAYER_TABLE,\n    \
         output_desc: OutputDesc {{\n        count: OUTPUT_COUNT as u32,\n        int32: OUTPUT_INT32,\n        \
         scale: &{:?},\n        offset: &{:?},\n        post: &{:?},\n        heads: &[\n{heads}        ],\n    }},\n    \
         max_command_bytes: {},\n    ram_max_command_bytes: {},\n}};\n",
        low.l1_bytes,
        low.l2_bytes,
        low.l3_bytes,
        low.input,
        low.output,
        low.scale,
        low.offset,
        low.post,
        low.max_command_bytes,
        low.ram_max_command_bytes,
    );
    s
}

/// Bytes as the body of a Rust byte-string literal.
fn byte_string(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 4);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 && i % 32 == 0 {
            s.push_str("\\\n");
        }
        let _ = write!(s, "\\x{b:02x}");
    }
    s
}

fn lib_rs(plan: &DeployPlan) -> String {
    let mut s = header(plan);
    s.push_str(include_str!("../rust/lib.rs"));
    s
}

/// `name` as a C string literal (an interior NUL, which C cannot hold, as `?`).
fn c_literal(name: &str) -> String {
    format!("c{:?}", name.replace('\0', "?"))
}

fn staticlib_rs(plan: &DeployPlan, low: &Lowered) -> String {
    let mut s = header(plan);
    s.push_str(include_str!("../rust/staticlib.rs"));
    let names = list(&low.layers, |l| format!("CText::of({})", c_literal(&l.name)));
    let shapes = list(&low.layers, |l| {
        let mut d = l.shape.clone();
        d.resize(3, 0);
        format!("[{}, {}, {}, {}]", l.shape.len().min(3), d[0], d[1], d[2])
    });
    let _ = write!(s, "\nstatic NAMES: [CText; LAYERS] = [\n{names}];\n");
    let _ = write!(s, "static SHAPES: [[u32; 4]; LAYERS] = [\n{shapes}];\n");
    let _ =
        writeln!(s, "\n#[unsafe(no_mangle)]\npub static NETWORK_MODEL: CText = CText::of({});", c_literal(&low.model));
    if !low.heads.is_empty() {
        let n = low.heads.len();
        let names = list(&low.heads, |h| format!("CText::of({})", c_literal(&h.0)));
        let mut at = 0;
        let offsets: Vec<u32> = low
            .heads
            .iter()
            .map(|h| {
                let o = at;
                at += h.2;
                o
            })
            .collect();
        let counts: Vec<u32> = low.heads.iter().map(|h| h.2).collect();
        let _ = write!(
            s,
            "\n// The model's outputs (network.h's NETWORK_OUTPUTS).\n#[unsafe(no_mangle)]\npub static network_output_names: [CText; {n}] = [\n{names}];\n\
             #[unsafe(no_mangle)]\npub static network_output_offsets: [u32; {n}] = {offsets:?};\n\
             #[unsafe(no_mangle)]\npub static network_output_counts: [u32; {n}] = {counts:?};\n"
        );
    }
    s
}

fn readme(plan: &DeployPlan) -> String {
    let l3 = if plan.used[2] > 0 {
        format!(
            "This plan uses {} B of L3 (HyperRAM); its L3-bound constants are `{}`, which the examples\n\
             embed and, on the chip, `network_open_l3` copies from the flash's file system (network.mk).\n",
            plan.used[2],
            c::L3_FILE
        )
    } else {
        "This plan does not use L3.\n".into()
    };
    include_str!("../rust/README.md")
        .replace("@MODEL@", &comment_text(&plan.model))
        .replace("@POLICY@", plan.policy.name())
        .replace("@INPUT_BYTES@", &plan.io.input_bytes.to_string())
        .replace("@L3@", &l3)
}
