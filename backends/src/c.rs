//! The C backend: a self-contained folder that runs a DeployPlan — `network.h` (the API),
//! `network.c` (memories, constants, one function per layer issuing the plan's transfers and
//! kernel calls in order), the flash file of the L3 constants, the runtime-gap8 C sources, an
//! example `main.c`, network.mk for gap_sdk and a Makefile building it all against a PMSIS shim.

use std::fmt::Write;

use frontnet_ir::plan::{DeployPlan, Level, PostOp};
use frontnet_ir::plan_valid::Valid;

use crate::lower::Lowered;
use crate::{Backend, BackendError, Result, comment_text};
use frontnet_runtime_gap8::args as rt;

pub mod aideck;
pub mod code_model;
mod code_model_fit;
mod code_size;

/// The C backend; it keeps the sizes of objects it compiled, so that a re-plan's measurement
/// recompiles only the sources that changed. With an application (`--app aideck`) the folder
/// also holds it, and its buffers count in the L2 reservation.
#[derive(Default)]
pub struct CBackend {
    objects: std::sync::Mutex<code_size::ObjectCache>,
    app: Option<aideck::AideckApp>,
}

impl CBackend {
    pub fn with_app(app: aideck::AideckApp) -> Self {
        CBackend { objects: Default::default(), app: Some(app) }
    }
}

impl Backend for CBackend {
    fn name(&self) -> &'static str {
        "c"
    }

    fn emit(&self, plan: Valid<'_>) -> Result<Vec<(String, Vec<u8>)>> {
        let mut files = emit(plan)?;
        if let Some(app) = &self.app {
            files.extend(aideck::files(plan.plan(), app)?);
        }
        Ok(files)
    }

    fn measure_code(&self, plan: Valid<'_>) -> Result<Option<frontnet_ir::plan::CodeBytes>> {
        if code_size::toolchain().is_err() {
            return Ok(None);
        }
        let files = emit(plan)?;
        // One folder per measurement: measurements may run at once (tests, threads).
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("frontnet-code-size-{}-{n}", std::process::id()));
        let mut cache = self.objects.lock().map_err(|_| BackendError::CodeSize("a measurement panicked".into()))?;
        let result = code_size::measure(&files, &dir, &mut cache).map_err(BackendError::CodeSize);
        let _ = std::fs::remove_dir_all(&dir);
        result
    }

    fn missing_toolchain(&self) -> Option<String> {
        code_size::toolchain().err()
    }

    fn estimate_code(&self, plan: &DeployPlan) -> Option<frontnet_ir::plan::CodeEstimate> {
        Some(code_model::estimate(plan))
    }

    /// The network's code plus the rest of a PMSIS application. (L1 is allocated at run time,
    /// so it takes no L2.)
    fn code_reserve(&self, code_bytes: u64, plan: &DeployPlan, app_runtime_bytes: u64) -> u64 {
        // An application takes the example main's place: its buffers instead of that share.
        let runtime = match &self.app {
            Some(a) => app_runtime_bytes.saturating_sub(u64::from(a.replaces_bytes)) + aideck::buffer_bytes(plan, a),
            None => app_runtime_bytes,
        };
        code_bytes + runtime
    }

    fn optional_files(&self) -> &'static [&'static str] {
        &[L3_FILE, "aideck.h", "aideck_app.c", "aideck.mk", "Makefile.aideck", "AIDECK.md"]
    }
}

/// A file the C folder holds as it is (the Rust backend's package takes the C side of a
/// gap_sdk application from here).
/// A file of the C folder that does not depend on the plan: copied, or `fn_abi.h`.
pub(crate) fn plan_free_file(path: &str) -> Option<String> {
    if path == "fn_abi.h" {
        return Some(abi_header());
    }
    FIXED_FILES.iter().find(|(p, _)| *p == path).map(|(_, t)| (*t).to_string())
}

/// The files copied as they are: (path in the folder, contents).
const FIXED_FILES: &[(&str, &str)] = &[
    ("fn_runtime.h", include_str!("../../runtime-gap8/c/fn_runtime.h")),
    ("fn_kernels.c", include_str!("../../runtime-gap8/c/fn_kernels.c")),
    ("fn_pmsis.c", include_str!("../../runtime-gap8/c/fn_pmsis.c")),
    ("fn_io.h", include_str!("../c/fn_io.h")),
    ("fn_io.c", include_str!("../c/fn_io.c")),
    ("network_gap8.h", include_str!("../c/network_gap8.h")),
    ("network_gap8.c", include_str!("../c/network_gap8.c")),
    ("main.c", include_str!("../c/main.c")),
    ("fn_embed.c", include_str!("../c/fn_embed.c")),
    ("Makefile", include_str!("../c/Makefile")),
    ("Makefile.gap8", include_str!("../c/Makefile.gap8")),
    ("network.mk", include_str!("../c/network.mk")),
    ("pmsis_shim/pmsis.h", include_str!("../../runtime-gap8/pmsis_shim/pmsis.h")),
    ("pmsis_shim/pmsis_shim.c", include_str!("../../runtime-gap8/pmsis_shim/pmsis_shim.c")),
    ("pmsis_shim/qemu_virt.c", include_str!("../../runtime-gap8/pmsis_shim/qemu_virt.c")),
    ("pmsis_shim/bsp/ram.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/ram.h")),
    ("pmsis_shim/bsp/ram/hyperram.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/ram/hyperram.h")),
    ("pmsis_shim/bsp/flash/hyperflash.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/flash/hyperflash.h")),
    ("pmsis_shim/bsp/fs.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/fs.h")),
    ("pmsis_shim/bsp/fs/readfs.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/fs/readfs.h")),
    ("pmsis_shim/bsp/camera.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/camera.h")),
    ("pmsis_shim/bsp/camera/himax.h", include_str!("../../runtime-gap8/pmsis_shim/bsp/camera/himax.h")),
];

/// The network's sources of a GAP8 application (network.mk's `APP_SRCS`), for the code-size
/// measurement.
pub const NETWORK_SOURCES: [&str; 5] = ["network.c", "network_gap8.c", "fn_kernels.c", "fn_pmsis.c", "fn_io.c"];

/// How the off-chip RV32 build compiles (the Makefile's `RV_FLAGS` start with these), for the
/// code-size measurement.
/// rv32imc: GAP8's cores have no A extension, so the off-chip build must not use it either.
pub const RV32_FLAGS: [&str; 5] = ["-march=rv32imc", "-mabi=ilp32", "-O3", "-std=c99", "--specs=picolibc.specs"];

/// The bytes of the L1 area (allocated at run time) and of the emitted L2 array (`fn_l2`): what
/// the plan uses of each (at least a word, so an unused level still has a valid area).
pub fn array_bytes(plan: &DeployPlan) -> [u32; 2] {
    [plan.used[0].max(4), plan.used[1].max(4)]
}

/// The flash file holding the L3-bound constants, as laid out in L3 from offset 0.
pub const L3_FILE: &str = "network_l3.bin";

/// The emitted files: (relative path, contents), in a fixed order.
/// The kernel ABI's constants as the C kernels include them (`fn_abi.h`), from their one
/// definition in runtime-gap8's `abi` module.
pub fn abi_header() -> String {
    let mut s = String::from(
        "/* The kernel ABI of frontnet-compile's runtime: written by the C backend from\n * runtime-gap8/src/abi.rs, where each is defined once. */\n#ifndef FN_ABI_H\n#define FN_ABI_H\n\n",
    );
    for (name, value, what) in frontnet_runtime_gap8::abi::c_header_lines() {
        let _ = writeln!(s, "/* {what} */\n#define {name} {value}u");
    }
    s.push_str("\n#endif\n");
    s
}

/// Refuses a plan that keeps more transfers in flight than the platform layers track.
pub(crate) fn check_in_flight(plan: &DeployPlan) -> Result<()> {
    let slots = frontnet_runtime_gap8::abi::MAX_IN_FLIGHT as usize;
    if plan.max_in_flight() > slots {
        return Err(BackendError::Plan(format!(
            "the plan keeps {} transfers in flight at once; the platform layer holds {slots}",
            plan.max_in_flight()
        )));
    }
    Ok(())
}

pub fn emit(valid: Valid<'_>) -> Result<Vec<(String, Vec<u8>)>> {
    let plan = valid.plan();
    check_in_flight(plan)?;
    // The Makefiles take the network's sources and the RV32 flags from the one list here.
    let (sources, rv32) = (NETWORK_SOURCES.join(" "), RV32_FLAGS.join(" "));
    let fill = |t: &str| t.replace("@NETWORK_SOURCES@", &sources).replace("@RV32_FLAGS@", &rv32).into_bytes();
    let mut files: Vec<(String, Vec<u8>)> = FIXED_FILES.iter().map(|(p, t)| ((*p).into(), fill(t))).collect();
    files.push(("fn_abi.h".into(), abi_header().into_bytes()));
    let images = constant_images(plan);
    // Every post-processing step, of the whole output or of its heads.
    let post: Vec<PostOp> = plan.io.post.iter().chain(plan.io.heads.iter().flat_map(|h| &h.post)).copied().collect();
    if !post.is_empty() {
        // The post-processing calls exp/log: link the maths library.
        for (name, text) in &mut files {
            if name == "network.mk" {
                text.extend_from_slice(b"APP_LDFLAGS += -lm\n");
            }
        }
    }
    files.push(("network.h".into(), network_h(plan, images.l3.len())?.into_bytes()));
    let lowered = crate::lower::lower(valid)?;
    files.push(("network.c".into(), network_c(plan, &lowered, &images, &post)?.into_bytes()));
    files.push(("README.md".into(), readme(plan).into_bytes()));
    if !images.l3.is_empty() {
        files.push((L3_FILE.into(), images.l3));
    }
    Ok(files)
}

/// The constants as memory images: L2's and L3's from offset 0 (the L2 array's initial value and
/// the flash file), L1's as blobs network_init stores.
pub(crate) struct ConstantImages {
    pub(crate) l2: Vec<u8>,
    pub(crate) l3: Vec<u8>,
    pub(crate) l1: Vec<(String, u32, Vec<u8>)>,
}

fn place(image: &mut Vec<u8>, at: usize, bytes: &[u8]) {
    if image.len() < at + bytes.len() {
        image.resize(at + bytes.len(), 0);
    }
    image[at..at + bytes.len()].copy_from_slice(bytes);
}

pub(crate) fn constant_images(plan: &DeployPlan) -> ConstantImages {
    let mut images = ConstantImages { l2: Vec::new(), l3: Vec::new(), l1: Vec::new() };
    for p in &plan.preloads {
        match p.addr.level {
            Level::L2 => place(&mut images.l2, p.addr.offset as usize, &p.bytes),
            Level::L3 => place(&mut images.l3, p.addr.offset as usize, &p.bytes),
            Level::L1 => images.l1.push((p.tensor.clone(), p.addr.offset, p.bytes.clone())),
        }
    }
    images
}

fn level(l: Level) -> &'static str {
    match l {
        Level::L1 => "FN_L1",
        Level::L2 => "FN_L2",
        Level::L3 => "FN_L3",
    }
}

/// `name` as the upper-case tail of a C identifier (other characters as `_`).
fn c_identifier(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_uppercase() } else { '_' }).collect()
}

pub(crate) fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for ch in s.chars() {
        match ch {
            '"' | '\\' => {
                out.push('\\');
                out.push(ch);
            }
            c if c.is_ascii_graphic() || c == ' ' => out.push(c),
            _ => out.push('?'),
        }
    }
    out.push('"');
    out
}

/// The dequantization of the integer output: scales and offsets as the model gives them — one
/// value, or one per position on the output's last axis (element i takes entry i % len).
fn dequant(plan: &DeployPlan) -> (Vec<f32>, Vec<f32>) {
    match &plan.io.dequantize {
        Some(d) => (d.scale.clone(), d.offset.clone()),
        None => (vec![1.0], vec![0.0]),
    }
}

/// The helpers the post-processing steps `ops` call.
fn post_helpers_c(ops: &[PostOp]) -> String {
    post_ops_c(ops, 1, "values", "NETWORK_OUTPUT_COUNT").0
}

/// C statements applying the post-processing to the `count` floats at `values`, and the helpers
/// they call.
fn post_ops_c(ops: &[PostOp], row: usize, values: &str, count: &str) -> (String, String) {
    let (mut helpers, mut calls) = (String::new(), String::new());
    if ops.contains(&PostOp::Sigmoid) {
        helpers.push_str(
            "static void fn_sigmoid(float *v, unsigned n) {
    for (unsigned i = 0; i < n; i++) v[i] = (float)(1.0 / (1.0 + exp(-(double)v[i])));
}
",
        );
    }
    if ops.iter().any(|o| *o != PostOp::Sigmoid) {
        helpers.push_str(
            "/* Over rows of `row` values, in double as the golden interpreter does. */
static void fn_softmax(float *v, unsigned n, unsigned row, int take_log) {
    for (unsigned r = 0; r + row <= n; r += row) {
        double max = -HUGE_VAL, sum = 0.0;
        for (unsigned i = r; i < r + row; i++) max = (double)v[i] > max ? (double)v[i] : max;
        for (unsigned i = r; i < r + row; i++) sum += exp((double)v[i] - max);
        for (unsigned i = r; i < r + row; i++) {
            double z = (double)v[i] - max;
            v[i] = (float)(take_log ? z - log(sum) : exp(z) / sum);
        }
    }
}
",
        );
    }
    for op in ops {
        let _ = writeln!(
            calls,
            "    {}",
            match op {
                PostOp::Sigmoid => format!("fn_sigmoid({values}, {count});"),
                PostOp::Softmax => format!("fn_softmax({values}, {count}, {row}u, 0);"),
                PostOp::LogSoftmax => format!("fn_softmax({values}, {count}, {row}u, 1);"),
            }
        );
    }
    (helpers, calls)
}

/// The API header, for a plan whose L3 flash file has `l3_file_bytes` (the Rust backend's
/// staticlib declares itself with the same one).
pub(crate) fn network_h(plan: &DeployPlan, l3_file_bytes: usize) -> Result<String> {
    if plan.layers.is_empty() {
        return Err(BackendError::Plan("the plan has no layers".into()));
    }
    let io = &plan.io;
    let out_elem = io.output_dtype.size_bytes() as u32;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* {} deployed by frontnet-compile (policy {}). Generated: do not edit. */",
        comment_text(&plan.model),
        plan.policy.name()
    );
    let _ = writeln!(s, "#ifndef NETWORK_H\n#define NETWORK_H\n\n#include <stdint.h>\n");
    let _ = writeln!(s, "#define NETWORK_INPUT_BYTES {}u", io.input_bytes);
    let _ = writeln!(s, "#define NETWORK_OUTPUT_COUNT {}u", io.output_count);
    let _ = writeln!(s, "#define NETWORK_OUTPUT_BYTES {}u", io.output_count * out_elem);
    let _ = writeln!(s, "#define NETWORK_OUTPUT_INT32 {}", u8::from(out_elem == 4));
    let values: u32 = if io.heads.is_empty() { io.output_count } else { io.heads.iter().map(|h| h.count).sum() };
    let _ = writeln!(s, "/* The floats network_dequantize writes. */\n#define NETWORK_VALUE_COUNT {values}u");
    if !io.heads.is_empty() {
        let _ = writeln!(s, "/* The model's outputs: runs of those floats, in order. */");
        let _ = writeln!(s, "#define NETWORK_OUTPUTS {}u", io.heads.len());
        let mut at = 0u32;
        let mut seen = std::collections::BTreeSet::new();
        for (i, h) in io.heads.iter().enumerate() {
            let id = c_identifier(&h.name);
            let _ = writeln!(s, "#define NETWORK_OUTPUT_{i}_OFFSET {at}u /* {} */", comment_text(&h.name));
            let _ = writeln!(s, "#define NETWORK_OUTPUT_{i}_COUNT {}u", h.count);
            // By name too, where the name makes a distinct identifier.
            if seen.insert(id.clone()) {
                let _ = writeln!(s, "#define NETWORK_OUTPUT_{id}_OFFSET {at}u");
                let _ = writeln!(s, "#define NETWORK_OUTPUT_{id}_COUNT {}u", h.count);
            }
            at += h.count;
        }
        let _ = writeln!(
            s,
            "extern const char *const network_output_names[NETWORK_OUTPUTS];\nextern const uint32_t network_output_offsets[NETWORK_OUTPUTS];\nextern const uint32_t network_output_counts[NETWORK_OUTPUTS];"
        );
    }
    let _ = writeln!(
        s,
        "#define NETWORK_L1_BYTES {}u /* used of the {} B budget */",
        array_bytes(plan)[0],
        plan.budgets.l1
    );
    let _ = writeln!(
        s,
        "#define NETWORK_L2_BYTES {}u /* used of the {} B budget */",
        array_bytes(plan)[1],
        plan.budgets.l2
    );
    let _ = writeln!(s, "#define NETWORK_L3_BYTES {}u", plan.used[2].max(4));
    let _ = writeln!(s, "#define NETWORK_L3_USED {}", u8::from(plan.used[2] > 0));
    let _ = writeln!(s, "/* The L3-bound constants: a flash file, L3's bytes from offset 0 (network_open_l3). */");
    let _ = writeln!(s, "#define NETWORK_L3_FILE \"{L3_FILE}\"");
    let _ = writeln!(s, "#define NETWORK_L3_FILE_BYTES {l3_file_bytes}u");
    let _ = writeln!(s, "#define NETWORK_LAYERS {}u", plan.layers.len());
    let _ = writeln!(s, "/* Transfers in flight at once, at most; the bytes one engine command may move. */");
    let _ = writeln!(s, "#define NETWORK_MAX_IN_FLIGHT {}u", plan.max_in_flight().max(1));
    let _ = writeln!(s, "#define NETWORK_MAX_COMMAND_BYTES {}u", plan.max_command_bytes());
    let _ = writeln!(s, "#define NETWORK_RAM_MAX_COMMAND_BYTES {}u", plan.ram_max_command_bytes());
    let _ = writeln!(s, "/* The cluster stacks the plan's L1 budget leaves room for: master core, each worker. */");
    let _ = writeln!(s, "#define NETWORK_MASTER_STACK_BYTES {}u", plan.budgets.master_stack);
    let _ = writeln!(s, "#define NETWORK_SLAVE_STACK_BYTES {}u\n", plan.budgets.slave_stack);
    let _ = writeln!(
        s,
        "/* Copies the constants to their memories; once before the first run. */\nvoid network_init(void);"
    );
    let _ = writeln!(s, "/* Runs one frame: `input` uint8 HWC, `output` the integer output (little endian). */");
    let _ = writeln!(s, "void network_run(const uint8_t *input, uint8_t *output);");
    let _ = writeln!(
        s,
        "/* The NETWORK_VALUE_COUNT float outputs: output[i] * scale[i] + offset[i], then the model's\n * trailing Sigmoid / Softmax / LogSoftmax if it has them (per output when it has several). */\nvoid network_dequantize(const uint8_t *output, float *values);"
    );
    let _ = writeln!(
        s,
        "/* Layer i after the last run: its output's checksums (DORY's byte sum; CRC-32 as zlib's), the\n * cycles it took (0 where the platform has no counter), its name and shape. */"
    );
    let _ = writeln!(
        s,
        "uint32_t network_layer_byte_sum(unsigned i);\nuint32_t network_layer_crc32(unsigned i);\nuint32_t network_layer_cycles(unsigned i);\nconst char *network_layer_name(unsigned i);\n/* Cycles the last run spent on the per-layer checksums (0 under FN_NO_CHECKSUMS): the\n * network alone took the run's cycles less these. */\nuint32_t network_check_cycles(void);"
    );
    let _ = writeln!(
        s,
        "const uint32_t *network_layer_shape(unsigned i);\nextern const char *const NETWORK_MODEL;\n\n#endif"
    );
    Ok(s)
}

fn u(x: u32) -> String {
    format!("{x}u")
}

/// fn_runtime.h's FN_RQ_* constant of a requantization mode.
fn requant_mode_c(m: rt::RequantMode) -> &'static str {
    match m {
        rt::RequantMode::Narrow => "FN_RQ_NARROW",
        rt::RequantMode::Window => "FN_RQ_WINDOW",
        rt::RequantMode::Split => "FN_RQ_SPLIT",
        rt::RequantMode::Wide => "FN_RQ_WIDE",
    }
}

fn split_c(s: rt::CoreSplit) -> &'static str {
    match s {
        rt::CoreSplit::Pixels => "FN_SPLIT_PIXELS",
        rt::CoreSplit::Channels => "FN_SPLIT_CHANNELS",
        rt::CoreSplit::Grid => "FN_SPLIT_GRID",
    }
}

fn requant_c(r: &rt::Requant) -> String {
    format!("{{.shift = {}u, .lo = {}LL, .hi = {}LL}}", r.shift, r.lo, r.hi)
}

/// `{ static const <ty> a = {.field = value, ...}; <f>(&a); }`: designated initializers, so a
/// field this emitter and fn_runtime.h disagree on is a compile error, not a silent shift.
fn call(ty: &str, f: &str, fields: &[(&str, String)]) -> String {
    let body: Vec<String> = fields.iter().map(|(name, value)| format!(".{name} = {value}")).collect();
    format!("{{ static const {ty} a = {{{}}}; {f}(&a); }}", body.join(", "))
}

fn ll(v: i64) -> String {
    format!("{v}LL")
}

fn flag(b: bool) -> String {
    u(u32::from(b))
}

/// A kernel call in C: its argument struct, the function, the fields' names and values.
type CCall = (&'static str, &'static str, Vec<(&'static str, String)>);

/// The C struct, function and fields of one lowered kernel call: every field of the runtime's
/// argument value, destructured so that a field added there and not printed here does not
/// compile (and `the_printed_fields_are_fn_runtime_h_s` keeps the C structs equal).
fn kernel_fields(step: &rt::Step) -> Option<CCall> {
    Some(match *step {
        rt::Step::Conv(rt::ConvArgs {
            input,
            out,
            weights,
            kappa,
            lambda,
            scratch,
            im2col,
            im2col_bytes,
            im2col_core_bytes,
            im2col_weights,
            im2col_windows,
            in_h,
            in_w,
            in_c,
            pads: [pad_t, pad_l, pad_b, pad_r],
            k_h,
            k_w,
            s_h,
            s_w,
            d_h,
            d_w,
            cin_g,
            cout_g,
            depthwise,
            out_c0,
            out_c,
            param_bytes,
            ref rq,
            requant_mode,
            split,
            uses_im2col,
            pool,
            out_h,
            out_w,
        }) => {
            let p = pool.unwrap_or(rt::PoolWindow { k_h: 0, k_w: 0, s_h: 0, s_w: 0 });
            let f = vec![
                ("in", u(input)),
                ("out", u(out)),
                ("weights", u(weights)),
                ("kappa", u(kappa)),
                ("lambda", u(lambda)),
                ("scratch", u(scratch)),
                ("im2col", u(im2col)),
                ("im2col_bytes", u(im2col_bytes)),
                ("im2col_core_bytes", u(im2col_core_bytes)),
                ("im2col_weights", u(im2col_weights)),
                ("im2col_windows", u(im2col_windows)),
                ("in_h", u(in_h)),
                ("in_w", u(in_w)),
                ("in_c", u(in_c)),
                ("pad_t", u(pad_t)),
                ("pad_l", u(pad_l)),
                ("pad_b", u(pad_b)),
                ("pad_r", u(pad_r)),
                ("k_h", u(k_h)),
                ("k_w", u(k_w)),
                ("s_h", u(s_h)),
                ("s_w", u(s_w)),
                ("d_h", u(d_h)),
                ("d_w", u(d_w)),
                ("cin_g", u(cin_g)),
                ("cout_g", u(cout_g)),
                ("depthwise", flag(depthwise)),
                ("out_c0", u(out_c0)),
                ("out_c", u(out_c)),
                ("param_bytes", u(param_bytes)),
                ("rq", requant_c(rq)),
                ("requant_mode", requant_mode_c(requant_mode).into()),
                ("split", split_c(split).into()),
                ("uses_im2col", flag(uses_im2col)),
                ("pool", flag(pool.is_some())),
                ("pool_k_h", u(p.k_h)),
                ("pool_k_w", u(p.k_w)),
                ("pool_s_h", u(p.s_h)),
                ("pool_s_w", u(p.s_w)),
                ("out_h", u(out_h)),
                ("out_w", u(out_w)),
            ];
            ("fn_conv_args", "fn_conv", f)
        }
        rt::Step::Pool(rt::PoolArgs {
            input,
            out,
            in_h,
            in_w,
            in_c,
            out_h,
            out_w,
            pads: [pad_t, pad_l, pad_b, pad_r],
            k_h,
            k_w,
            s_h,
            s_w,
            average,
            count_include_pad,
            mul,
            add,
            ref rq,
        }) => {
            let f = vec![
                ("in", u(input)),
                ("out", u(out)),
                ("in_h", u(in_h)),
                ("in_w", u(in_w)),
                ("in_c", u(in_c)),
                ("out_h", u(out_h)),
                ("out_w", u(out_w)),
                ("pad_t", u(pad_t)),
                ("pad_l", u(pad_l)),
                ("pad_b", u(pad_b)),
                ("pad_r", u(pad_r)),
                ("k_h", u(k_h)),
                ("k_w", u(k_w)),
                ("s_h", u(s_h)),
                ("s_w", u(s_w)),
                ("average", flag(average)),
                ("count_include_pad", flag(count_include_pad)),
                ("mul", ll(mul)),
                ("add", ll(add)),
                ("rq", requant_c(rq)),
            ];
            ("fn_pool_args", "fn_pool", f)
        }
        rt::Step::Add(rt::AddArgs { a, b, out, n, mul_a, mul_b, ref rq, then }) => {
            let mut f = vec![
                ("a", u(a)),
                ("b", u(b)),
                ("out", u(out)),
                ("n", u(n)),
                ("mul_a", ll(mul_a)),
                ("mul_b", ll(mul_b)),
                ("rq", requant_c(rq)),
            ];
            if let Some(t) = then {
                f.extend([("second", u(1)), ("mul", ll(t.mul)), ("add", ll(t.add)), ("rq2", requant_c(&t.rq))]);
            }
            ("fn_add_args", "fn_add", f)
        }
        rt::Step::Requant(rt::RequantArgs { input, out, n, ref affine }) => {
            let f = vec![
                ("in", u(input)),
                ("out", u(out)),
                ("n", u(n)),
                ("mul", ll(affine.mul)),
                ("add", ll(affine.add)),
                ("rq", requant_c(&affine.rq)),
            ];
            ("fn_requant_args", "fn_requantize", f)
        }
        rt::Step::Linear(rt::LinearArgs { input, out, weights, bias, n_in, out_c, param_bytes, fused }) => {
            let fused_or_none =
                fused.unwrap_or(rt::Affine { mul: 1, add: 0, rq: rt::Requant { shift: 0, lo: 0, hi: 0 } });
            let f = vec![
                ("in", u(input)),
                ("out", u(out)),
                ("weights", u(weights)),
                ("bias", u(bias.unwrap_or(0))),
                ("has_bias", flag(bias.is_some())),
                ("n_in", u(n_in)),
                ("out_c", u(out_c)),
                ("param_bytes", u(param_bytes)),
                ("requant", flag(fused.is_some())),
                ("mul", ll(fused_or_none.mul)),
                ("add", ll(fused_or_none.add)),
                ("rq", requant_c(&fused_or_none.rq)),
            ];
            ("fn_linear_args", "fn_linear", f)
        }
        rt::Step::Start(_) | rt::Step::Wait(_) => return None,
    })
}

/// The C statements of lowered steps: transfers, waits and kernel calls.
fn steps_c(out: &mut String, steps: &[rt::Step]) {
    for s in steps {
        match s {
            rt::Step::Start(t) => {
                let c = &t.copy;
                let _ = writeln!(
                    out,
                    "    {{ static const fn_copy3d c = {{.len = {}u, .n1 = {}u, .src_stride1 = {}u, .dst_stride1 = {}u, .n2 = {}u, .src_stride2 = {}u, .dst_stride2 = {}u}}; fn_dma_start({}u, {}, {}u, {}, {}u, &c); }}",
                    c.len,
                    c.n1,
                    c.src_stride1,
                    c.dst_stride1,
                    c.n2,
                    c.src_stride2,
                    c.dst_stride2,
                    t.id,
                    rt_level(t.src.level),
                    t.src.offset,
                    rt_level(t.dst.level),
                    t.dst.offset
                );
            }
            rt::Step::Wait(id) => {
                let _ = writeln!(out, "    fn_dma_wait({id}u);");
            }
            kernel => {
                if let Some((ty, f, fields)) = kernel_fields(kernel) {
                    let _ = writeln!(out, "    {}", call(ty, f, &fields));
                }
            }
        }
    }
}

fn rt_level(l: rt::Level) -> &'static str {
    match l {
        rt::Level::L1 => "FN_L1",
        rt::Level::L2 => "FN_L2",
        rt::Level::L3 => "FN_L3",
    }
}

/// `b0,b1,...` in lines of 24 (an initializer's body).
fn byte_list(out: &mut String, bytes: &[u8]) {
    // Hundreds of kilobytes of weights: each byte's decimal text from a table, not a format.
    static DECIMAL: std::sync::LazyLock<Vec<String>> =
        std::sync::LazyLock::new(|| (0..=255u8).map(|b| format!("{b},")).collect());
    out.reserve(bytes.len() * 4 + bytes.len() / 4);
    for (i, b) in bytes.iter().enumerate() {
        if i % 24 == 0 {
            out.push_str("\n    ");
        }
        out.push_str(&DECIMAL[usize::from(*b)]);
    }
}

/// The dequantization's destination and the statements after it: without heads the values in
/// place and the output's post-processing; with heads a local array, each head's run copied to
/// its place in `values` and post-processed there (their tables appended to `s`).
fn heads_c(plan: &DeployPlan, s: &mut String) -> (String, String) {
    let io = &plan.io;
    if io.heads.is_empty() {
        let row = io.output_shape.last().copied().unwrap_or(1).max(1) as usize;
        return (
            "    float *dequantized = values;\n".into(),
            post_ops_c(&io.post, row, "values", "NETWORK_OUTPUT_COUNT").1,
        );
    }
    let names: Vec<String> = io.heads.iter().map(|h| c_string(&h.name)).collect();
    let list = |f: &dyn Fn(&frontnet_ir::plan::Head, u32) -> u32| {
        io.heads
            .iter()
            .scan(0u32, |at, h| {
                let v = f(h, *at);
                *at += h.count;
                Some(format!("{v}u"))
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(s, "const char *const network_output_names[NETWORK_OUTPUTS] = {{{}}};", names.join(", "));
    let _ = writeln!(s, "const uint32_t network_output_offsets[NETWORK_OUTPUTS] = {{{}}};", list(&|_, at| at));
    let _ = writeln!(s, "const uint32_t network_output_counts[NETWORK_OUTPUTS] = {{{}}};", list(&|h, _| h.count));
    let mut after = String::new();
    let mut at = 0u32;
    for h in &io.heads {
        let _ = writeln!(
            after,
            "    for (unsigned j = 0; j < {}u; j++) values[{at}u + j] = dequantized[{}u + j]; /* {} */",
            h.count,
            h.start,
            comment_text(&h.name)
        );
        let values = format!("values + {at}");
        after.push_str(&post_ops_c(&h.post, h.count as usize, &values, &format!("{}u", h.count)).1);
        at += h.count;
    }
    ("    float dequantized[NETWORK_OUTPUT_COUNT];\n".into(), after)
}

fn network_c(plan: &DeployPlan, lowered: &Lowered, images: &ConstantImages, post: &[PostOp]) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* {} deployed by frontnet-compile (policy {}). Generated: do not edit. */",
        comment_text(&plan.model),
        plan.policy.name()
    );
    if !post.is_empty() {
        let _ = writeln!(s, "#include <math.h>");
    }
    let _ = writeln!(s, "#include \"fn_runtime.h\"\n#include \"network.h\"\n");
    let _ = writeln!(s, "const char *const NETWORK_MODEL = {};", c_string(&plan.model));
    let _ = writeln!(s, "const uint32_t fn_max_command_bytes = NETWORK_MAX_COMMAND_BYTES;");
    let _ = writeln!(s, "const uint32_t fn_ram_max_command_bytes = NETWORK_RAM_MAX_COMMAND_BYTES;");
    let _ = writeln!(
        s,
        "/* The platform layer's transfer slots hold the plan's. */\ntypedef char fn_in_flight_fits[NETWORK_MAX_IN_FLIGHT <= FN_MAX_IN_FLIGHT ? 1 : -1];\n"
    );
    // Constants bound for L2 are the initial image of the L2 array itself, so the chip holds
    // them once (its L2 is 512 KB); L3's are a flash file (network_gap8.c), L1's are blobs
    // network_init stores. L1 itself is allocated when the cluster is open (network_gap8.c):
    // a static L1 array would also keep its image in L2.
    let _ = write!(
        s,
        "/* The weights kept in L2 ({} B at offset 0 on). */\nFN_L2_DATA uint8_t fn_l2[NETWORK_L2_BYTES] = {{",
        images.l2.len()
    );
    byte_list(&mut s, if images.l2.is_empty() { &[0] } else { &images.l2 });
    s.push_str("\n};\n\n");
    let mut table = String::new();
    for (n, (tensor, offset, bytes)) in images.l1.iter().enumerate() {
        let _ = write!(s, "/* {tensor} */\nstatic const uint8_t fn_const_{n}[{}] = {{", bytes.len());
        byte_list(&mut s, bytes);
        s.push_str("\n};\n");
        let _ = writeln!(table, "    fn_store(FN_L1, {offset}u, fn_const_{n}, sizeof fn_const_{n});");
    }
    let _ = writeln!(s, "\nvoid network_init(void) {{\n{table}}}\n");
    // Layers.
    for (i, lp) in plan.layers.iter().enumerate() {
        let _ = writeln!(
            s,
            "/* layer {i}: {} ({} tiles of {}x{}x{}) */\nstatic void layer_{i}(void) {{\n    fn_set_cores({}u);",
            comment_text(&lp.name),
            lp.tiles,
            lp.tile.h,
            lp.tile.w,
            lp.tile.c,
            lp.cores
        );
        steps_c(&mut s, &lowered.layers[i].steps);
        s.push_str("}\n\n");
    }
    // Layer outputs, for checksums.
    let mut sums = String::new();
    let mut names = String::new();
    let mut shapes = String::new();
    // The lowering found each layer's output buffer once; its region is read here.
    for (lp, low) in plan.layers.iter().zip(&lowered.layers) {
        let b = low.output;
        let _ = write!(sums, "{{{}, {}u, {}u}}, ", rt_level(b.addr.level), b.addr.offset, b.bytes);
        let _ = write!(names, "{}, ", c_string(&lp.name));
        let shape = &lp.output.shape;
        let mut dims: Vec<String> = shape.iter().map(|d| format!("{d}u")).collect();
        dims.resize(4, "0u".into());
        let _ = write!(shapes, "{{{}u, {}}}, ", shape.len(), dims[..3].join(", "));
    }
    let _ = writeln!(
        s,
        "static const struct {{ int level; uint32_t offset, bytes; }} fn_outputs[NETWORK_LAYERS] = {{{sums}}};"
    );
    let _ = writeln!(s, "static const char *const fn_names[NETWORK_LAYERS] = {{{names}}};");
    let _ = writeln!(s, "static const uint32_t fn_shapes[NETWORK_LAYERS][4] = {{{shapes}}};");
    let _ = writeln!(
        s,
        "static uint32_t fn_sums[NETWORK_LAYERS], fn_crcs[NETWORK_LAYERS], fn_cycles_of[NETWORK_LAYERS], fn_check_cycles;\n"
    );
    let _ = writeln!(
        s,
        "/* Layer i's checksums, outside its cycle count and counted apart (FN_NO_CHECKSUMS leaves them\n * out). */\nstatic void check_layer(unsigned i) {{\n#ifndef FN_NO_CHECKSUMS\n    uint32_t t0 = fn_cycles();\n    fn_sums[i] = fn_level_byte_sum(fn_outputs[i].level, fn_outputs[i].offset, fn_outputs[i].bytes);\n    fn_crcs[i] = fn_level_crc32(fn_outputs[i].level, fn_outputs[i].offset, fn_outputs[i].bytes);\n    fn_check_cycles += fn_cycles() - t0;\n#else\n    (void)i;\n#endif\n}}\n"
    );
    let _ = writeln!(s, "void network_run(const uint8_t *input, uint8_t *output) {{\n    fn_check_cycles = 0;");
    let _ =
        writeln!(s, "    fn_store({}, {}u, input, NETWORK_INPUT_BYTES);", level(plan.input.level), plan.input.offset);
    steps_c(&mut s, &lowered.prologue);
    let _ = writeln!(s, "    uint32_t t0;");
    for i in 0..plan.layers.len() {
        let _ = writeln!(
            s,
            "    t0 = fn_cycles();\n    layer_{i}();\n    fn_cycles_of[{i}] = fn_cycles() - t0;\n    check_layer({i});"
        );
    }
    let _ = writeln!(
        s,
        "    fn_load({}, {}u, output, NETWORK_OUTPUT_BYTES);\n}}\n",
        level(plan.output.level),
        plan.output.offset
    );
    let (scale, offset) = dequant(plan);
    s.push_str(&post_helpers_c(post));
    let (into, post) = heads_c(plan, &mut s);
    let list = |v: &[f32]| v.iter().map(|x| format!("{:e}", *x as f64)).collect::<Vec<_>>().join(", ");
    let _ = writeln!(s, "/* Per position on the output's last axis (or one for all). */");
    let _ = writeln!(s, "static const double fn_scale[{}] = {{{}}};", scale.len().max(1), list(&scale));
    let _ = writeln!(s, "static const double fn_offset[{}] = {{{}}};", offset.len().max(1), list(&offset));
    let _ = writeln!(
        s,
        "void network_dequantize(const uint8_t *out, float *values) {{\n{into}    for (unsigned i = 0; i < NETWORK_OUTPUT_COUNT; i++) {{\n#if NETWORK_OUTPUT_INT32\n        int32_t v = (int32_t)((uint32_t)out[4 * i] | (uint32_t)out[4 * i + 1] << 8 | (uint32_t)out[4 * i + 2] << 16 | (uint32_t)out[4 * i + 3] << 24);\n#else\n        int32_t v = out[i];\n#endif\n        double scale = fn_scale[i % (sizeof fn_scale / sizeof fn_scale[0])];
        double offset = fn_offset[i % (sizeof fn_offset / sizeof fn_offset[0])];
        dequantized[i] = (float)((double)v * (double)(float)scale + (double)(float)offset);\n    }}\n{post}}}\n"
    );
    let _ =
        writeln!(s, "uint32_t network_layer_byte_sum(unsigned i) {{ return i < NETWORK_LAYERS ? fn_sums[i] : 0; }}");
    let _ = writeln!(s, "uint32_t network_layer_crc32(unsigned i) {{ return i < NETWORK_LAYERS ? fn_crcs[i] : 0; }}");
    let _ =
        writeln!(s, "uint32_t network_layer_cycles(unsigned i) {{ return i < NETWORK_LAYERS ? fn_cycles_of[i] : 0; }}");
    let _ = writeln!(s, "uint32_t network_check_cycles(void) {{ return fn_check_cycles; }}");
    let _ =
        writeln!(s, "const char *network_layer_name(unsigned i) {{ return i < NETWORK_LAYERS ? fn_names[i] : \"\"; }}");
    let _ = writeln!(
        s,
        "const uint32_t *network_layer_shape(unsigned i) {{ return fn_shapes[i < NETWORK_LAYERS ? i : 0]; }}"
    );
    Ok(s)
}

fn readme(plan: &DeployPlan) -> String {
    let input = plan.io.input_bytes;
    let l3 = if plan.used[2] > 0 {
        format!(
            "This plan uses {} B of L3 (HyperRAM). Its L3-bound constants are `{L3_FILE}`, a file of\n\
             the HyperFlash's read-only file system (network.mk adds it to `FLASH_FILES` and\n\
             `READFS_FILES`, so `make all` flashes it); call `network_open_l3(&ram)` once from the fabric\n\
             controller before the first frame: it opens the HyperRAM, allocates the network's area\n\
             and copies the file into it.\n\n",
            plan.used[2]
        )
    } else {
        "This plan does not use L3: no HyperRAM, no flash file.\n\n".into()
    };
    format!(
        "# {model} for GAP8 (generated by frontnet-compile, policy {policy})\n\n\
         ## Files\n\n\
         - `network.h`: the API. `network_init()` once, `network_run(input, output)` per frame (input\n\
           uint8 HWC, {input} B; from cluster core 0), `network_dequantize(output, values)` for the float\n\
           outputs, each layer's byte sum / CRC-32 / cycles after a run; sizes as `NETWORK_*` macros.\n\
         - `network_gap8.h`: the fabric controller's side: `network_open_l3`, `network_run_async` (a\n\
           PMSIS task pushed when the frame is done) and `network_run_on_cluster` (blocking).\n\
         - `network.c`: the memories (the L2 weights are the L2 array's initial value), one function\n\
           per layer issuing the plan's transfers and kernel calls in order.\n\
         - `fn_kernels.c`, `fn_pmsis.c`, `fn_runtime.h`: the runtime (integer kernels split over the\n\
           layer's cluster cores; cluster DMA, HyperRAM requests and the team fork on PMSIS).\n\
         - `main.c`, `fn_io.c`: an example application running one frame.\n\
         - `pmsis_shim/`: NOT the GAP SDK: a shim of exactly the PMSIS calls above, so the same\n\
           sources build on the host and for bare-metal RISC-V.\n\n\
         {l3}\
         ## In your gap_sdk / AI-deck application\n\n\
         ```make\ninclude path/to/this/folder/network.mk   # before pmsis_rules.mk\n```\n\n\
         Then, on the fabric controller: open the cluster, `network_open_l3` if `NETWORK_L3_USED`,\n\
         and per camera frame fill a `network_job` (`init = 1` for the first) and call\n\
         `network_run_async(&cluster, &job, &task, &done)`; the FC is free until `done` is pushed.\n\
         `main.c` does exactly that.\n\n\
         ## Try it\n\n\
         ```\nmake host && ./network_host frame.pgm   # or a raw .bin of {input} B; prints the result as JSON\n\
         make qemu INPUT=frame.pgm                # rv32imc under QEMU, CRC-32s checked against the host\n\
         make gap8-inputs INPUT=frame.pgm         # input_data.c + expected_crc.h for the chip\n\
         make -f Makefile.gap8 clean all run      # with the GAP SDK sourced: the same check on GAP8\n```\n",
        model = comment_text(&plan.model),
        policy = plan.policy.name(),
    )
}

#[cfg(test)]
mod tests {
    use super::rt;

    /// The fields of each `typedef struct { ... } name;` of a C header.
    fn c_structs(header: &str) -> Vec<(String, Vec<String>)> {
        let mut out = Vec::new();
        for part in header.split("typedef struct {").skip(1) {
            let Some((body, rest)) = part.split_once('}') else { continue };
            let name = rest.trim_start().split(';').next().unwrap_or("").trim().to_string();
            let body: String = body.lines().map(|l| l.split("/*").next().unwrap_or("")).collect::<Vec<_>>().join(" ");
            let mut fields = Vec::new();
            for decl in body.split(';').map(str::trim).filter(|d| !d.is_empty()) {
                let mut words = decl.splitn(2, ' ');
                let _ty = words.next();
                fields.extend(words.next().unwrap_or("").split(',').map(|f| f.trim().to_string()));
            }
            out.push((name, fields));
        }
        out
    }

    /// What the C printer writes for each kind of kernel call is exactly its struct in
    /// fn_runtime.h: no field the runtime has is left to zero-initialisation.
    #[test]
    fn the_printed_fields_are_fn_runtime_h_s() {
        let rq = rt::Requant { shift: 1, lo: 0, hi: 255 };
        let affine = rt::Affine { mul: 2, add: 3, rq };
        let conv = rt::ConvArgs {
            input: 0,
            out: 0,
            weights: 0,
            kappa: 0,
            lambda: 0,
            scratch: 0,
            im2col: 0,
            im2col_bytes: 0,
            im2col_core_bytes: 0,
            im2col_weights: 0,
            im2col_windows: 0,
            in_h: 1,
            in_w: 1,
            in_c: 1,
            pads: [0; 4],
            k_h: 1,
            k_w: 1,
            s_h: 1,
            s_w: 1,
            d_h: 1,
            d_w: 1,
            cin_g: 1,
            cout_g: 1,
            depthwise: false,
            out_c0: 0,
            out_c: 1,
            param_bytes: 4,
            rq,
            requant_mode: rt::RequantMode::Wide,
            split: rt::CoreSplit::Pixels,
            uses_im2col: false,
            pool: Some(rt::PoolWindow { k_h: 2, k_w: 2, s_h: 2, s_w: 2 }),
            out_h: 1,
            out_w: 1,
        };
        let pool = rt::PoolArgs {
            input: 0,
            out: 0,
            in_h: 1,
            in_w: 1,
            in_c: 1,
            out_h: 1,
            out_w: 1,
            pads: [0; 4],
            k_h: 1,
            k_w: 1,
            s_h: 1,
            s_w: 1,
            average: true,
            count_include_pad: false,
            mul: 1,
            add: 0,
            rq,
        };
        let steps = [
            rt::Step::Conv(conv),
            rt::Step::Pool(pool),
            rt::Step::Add(rt::AddArgs { a: 0, b: 0, out: 0, n: 1, mul_a: 1, mul_b: 1, rq, then: Some(affine) }),
            rt::Step::Requant(rt::RequantArgs { input: 0, out: 0, n: 1, affine }),
            rt::Step::Linear(rt::LinearArgs {
                input: 0,
                out: 0,
                weights: 0,
                bias: Some(0),
                n_in: 1,
                out_c: 1,
                param_bytes: 4,
                fused: Some(affine),
            }),
        ];
        let header = super::plan_free_file("fn_runtime.h").unwrap();
        let structs = c_structs(&header);
        for step in &steps {
            let (ty, _, fields) = super::kernel_fields(step).unwrap();
            let printed: Vec<&str> = fields.iter().map(|(n, _)| *n).collect();
            let declared = structs.iter().find(|(n, _)| n == ty).map(|(_, f)| f).unwrap_or_else(|| panic!("{ty}"));
            assert_eq!(&printed, declared, "{ty}: printed fields against fn_runtime.h's");
        }
    }
    /// Every ABI constant the C kernels use comes from the generated header, none from a
    /// literal of their own.
    #[test]
    fn the_c_runtime_takes_the_abi_constants_from_the_generated_header() {
        let header = super::abi_header();
        for (name, value, _) in frontnet_runtime_gap8::abi::c_header_lines() {
            assert!(header.contains(&format!("#define {name} {value}u")), "{name}");
            for (path, text) in super::FIXED_FILES {
                assert!(!text.contains(&format!("#define {name} ")), "{path} defines {name} again");
            }
        }
    }
}
