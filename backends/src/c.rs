//! The C backend: a self-contained folder that runs a DeployPlan — `network.h` (the API),
//! `network.c` (memories, constants, one function per layer issuing the plan's transfers and
//! kernel calls in order), the flash file of the L3 constants, the runtime-gap8 C sources, an
//! example `main.c`, network.mk for gap_sdk and a Makefile building it all against a PMSIS shim.

use std::fmt::Write;

use frontnet_ir::plan::{
    Affine, DeployPlan, Kernel, KernelCall, LayerPlan, Level, PoolWindow, PostOp, RequantMode, Step, WorkSplit,
};

use crate::{Backend, BackendError, Result, comment_text};

pub mod aideck;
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

    fn emit(&self, plan: &DeployPlan) -> Result<Vec<(String, Vec<u8>)>> {
        let mut files = emit(plan)?;
        if let Some(app) = &self.app {
            files.extend(aideck::files(plan, app)?);
        }
        Ok(files)
    }

    fn measure_code(&self, plan: &DeployPlan) -> Result<Option<frontnet_ir::plan::CodeBytes>> {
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

    /// The network objects' code and data as measured, less the L2 array (the plan's own), plus
    /// the rest of a PMSIS application. (L1 is allocated at run time, so it takes no L2.)
    fn code_reserve(&self, code: &frontnet_ir::plan::CodeBytes, plan: &DeployPlan, app_runtime_bytes: u64) -> u64 {
        let arrays = u64::from(array_bytes(plan)[1]);
        // An application takes the example main's place: its buffers instead of that share.
        let runtime = match &self.app {
            Some(a) => app_runtime_bytes.saturating_sub(u64::from(a.replaces_bytes)) + aideck::buffer_bytes(plan, a),
            None => app_runtime_bytes,
        };
        (code.text + code.data + code.bss).saturating_sub(arrays) + runtime
    }

    fn optional_files(&self) -> &'static [&'static str] {
        &[L3_FILE, "aideck.h", "aideck_app.c", "aideck.mk", "Makefile.aideck", "AIDECK.md"]
    }
}

/// A file the C folder holds as it is (the Rust backend's package takes the C side of a
/// gap_sdk application from here).
pub(crate) fn fixed_file(path: &str) -> Option<&'static str> {
    FIXED_FILES.iter().find(|(p, _)| *p == path).map(|(_, t)| *t)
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
/// The platform layer's transfer slots: `FN_MAX_IN_FLIGHT` as fn_runtime.h defines it (the one
/// place the number is written; network.c also checks it when it compiles).
pub fn runtime_max_in_flight() -> Result<usize> {
    let header = FIXED_FILES.iter().find(|(p, _)| *p == "fn_runtime.h").map_or("", |(_, t)| t);
    header
        .lines()
        .find_map(|l| l.trim().strip_prefix("#define FN_MAX_IN_FLIGHT "))
        .and_then(|v| v.trim().trim_end_matches('u').parse().ok())
        .ok_or_else(|| BackendError::Plan("fn_runtime.h defines no FN_MAX_IN_FLIGHT".into()))
}

pub fn emit(plan: &DeployPlan) -> Result<Vec<(String, Vec<u8>)>> {
    let slots = runtime_max_in_flight()?;
    if plan.max_in_flight() > slots {
        return Err(BackendError::Plan(format!(
            "the plan keeps {} transfers in flight at once; the runtime holds {slots}",
            plan.max_in_flight()
        )));
    }
    // The Makefiles take the network's sources and the RV32 flags from the one list here.
    let (sources, rv32) = (NETWORK_SOURCES.join(" "), RV32_FLAGS.join(" "));
    let fill = |t: &str| t.replace("@NETWORK_SOURCES@", &sources).replace("@RV32_FLAGS@", &rv32).into_bytes();
    let mut files: Vec<(String, Vec<u8>)> = FIXED_FILES.iter().map(|(p, t)| ((*p).into(), fill(t))).collect();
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
    files.push(("network.c".into(), network_c(plan, &images, &post)?.into_bytes()));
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
    let _ = writeln!(s, "#define NETWORK_MAX_COMMAND_BYTES {}u", plan.max_command_bytes);
    let _ = writeln!(s, "#define NETWORK_RAM_MAX_COMMAND_BYTES {}u", plan.ram_max_command_bytes);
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
fn requant_mode_c(m: RequantMode) -> &'static str {
    match m {
        RequantMode::Narrow => "FN_RQ_NARROW",
        RequantMode::Window => "FN_RQ_WINDOW",
        RequantMode::Split => "FN_RQ_SPLIT",
        RequantMode::Wide => "FN_RQ_WIDE",
    }
}

fn requant_c(r: &frontnet_ir::Requant) -> String {
    format!("{{.shift = {}u, .lo = {}LL, .hi = {}LL}}", r.shift, r.min, r.max)
}

/// `{ static const <ty> a = {.field = value, ...}; <f>(&a); }`: designated initializers, so a
/// field this emitter and fn_runtime.h disagree on is a compile error, not a silent shift.
fn call(ty: &str, f: &str, fields: &[(&str, String)]) -> String {
    let body: Vec<String> = fields.iter().map(|(name, value)| format!(".{name} = {value}")).collect();
    format!("{{ static const {ty} a = {{{}}}; {f}(&a); }}", body.join(", "))
}

/// The C statement of one kernel call.
fn kernel_c(lp: &LayerPlan, k: &KernelCall) -> Result<String> {
    let err = |m: &str| BackendError::Layer { layer: lp.name.clone(), message: m.into() };
    let addr = |a: Option<u32>| u(a.unwrap_or(0));
    let (i, o) = (&k.input, &k.out);
    let [pad_t, pad_l, pad_b, pad_r] = k.pads.map(u);
    let ll = |v: i64| format!("{v}LL");
    let flag = |b: bool| u(u32::from(b));
    Ok(match &lp.kernel {
        Kernel::Conv(a) => {
            let (pk, ps) = a.pool.map_or(([0, 0], [0, 0]), |p| (p.kernel, p.stride));
            let f = [
                ("in", u(k.in_addr[0])),
                ("out", u(k.out_addr)),
                ("weights", addr(k.weights_addr)),
                ("kappa", addr(k.kappa_addr)),
                ("lambda", addr(k.lambda_addr)),
                ("scratch", addr(k.scratch_addr)),
                ("im2col", addr(k.im2col_addr)),
                ("im2col_bytes", u(k.im2col_bytes)),
                ("in_h", u(i.h)),
                ("in_w", u(i.w)),
                ("in_c", u(i.c)),
                ("pad_t", pad_t),
                ("pad_l", pad_l),
                ("pad_b", pad_b),
                ("pad_r", pad_r),
                ("k_h", u(a.kernel[0])),
                ("k_w", u(a.kernel[1])),
                ("s_h", u(a.stride[0])),
                ("s_w", u(a.stride[1])),
                ("d_h", u(a.dilation[0])),
                ("d_w", u(a.dilation[1])),
                ("cin_g", u(a.cin_per_group)),
                ("cout_g", u(a.cout_per_group)),
                ("depthwise", flag(a.depthwise)),
                ("out_c0", u(o.c0)),
                ("out_c", u(o.c)),
                ("param_bytes", u(lp.param_bytes)),
                ("rq", requant_c(&a.requant)),
                ("requant_mode", requant_mode_c(lp.requant).into()),
                ("split_channels", flag(k.split == WorkSplit::Channels)),
                ("pool", flag(a.pool.is_some())),
                ("pool_k_h", u(pk[0])),
                ("pool_k_w", u(pk[1])),
                ("pool_s_h", u(ps[0])),
                ("pool_s_w", u(ps[1])),
                ("out_h", u(o.h)),
                ("out_w", u(o.w)),
            ];
            call("fn_conv_args", "fn_conv", &f)
        }
        Kernel::MaxPool(_) | Kernel::AvgPool(_) => {
            let max_rq = frontnet_ir::Requant { shift: 0, min: 0, max: 255 };
            let (p, avg, cip, mul, add, rq): (&PoolWindow, _, _, _, _, _) = match &lp.kernel {
                Kernel::AvgPool(a) => (&a.window, true, a.count_include_pad, a.mul, a.add, a.requant.clone()),
                Kernel::MaxPool(p) => (p, false, false, 1, 0, max_rq),
                _ => return Err(err("not a pool")),
            };
            let f = [
                ("in", u(k.in_addr[0])),
                ("out", u(k.out_addr)),
                ("in_h", u(i.h)),
                ("in_w", u(i.w)),
                ("in_c", u(i.c)),
                ("out_h", u(o.h)),
                ("out_w", u(o.w)),
                ("pad_t", pad_t),
                ("pad_l", pad_l),
                ("pad_b", pad_b),
                ("pad_r", pad_r),
                ("k_h", u(p.kernel[0])),
                ("k_w", u(p.kernel[1])),
                ("s_h", u(p.stride[0])),
                ("s_w", u(p.stride[1])),
                ("average", flag(avg)),
                ("count_include_pad", flag(cip)),
                ("mul", ll(mul)),
                ("add", ll(add)),
                ("rq", requant_c(&rq)),
            ];
            call("fn_pool_args", "fn_pool", &f)
        }
        Kernel::Add(a) => {
            let in_b = k.in_addr.get(1).copied().ok_or_else(|| err("an add kernel call with one input"))?;
            let f = [
                ("a", u(k.in_addr[0])),
                ("b", u(in_b)),
                ("out", u(k.out_addr)),
                ("n", u(o.bytes())),
                ("mul_a", ll(a.mul_a)),
                ("mul_b", ll(a.mul_b)),
                ("rq", requant_c(&a.requant)),
            ];
            let mut f = f.to_vec();
            if let Some(t) = &a.then {
                f.extend([("second", u(1)), ("mul", ll(t.mul)), ("add", ll(t.add)), ("rq2", requant_c(&t.requant))]);
            }
            call("fn_add_args", "fn_add", &f)
        }
        Kernel::Requant(r) => {
            let f = [
                ("in", u(k.in_addr[0])),
                ("out", u(k.out_addr)),
                ("n", u(o.bytes())),
                ("mul", ll(r.mul)),
                ("add", ll(r.add)),
                ("rq", requant_c(&r.requant)),
            ];
            call("fn_requant_args", "fn_requantize", &f)
        }
        Kernel::Linear(l) => {
            let (on, mul, add, rq) = match &l.fused {
                Some(Affine { mul, add, requant }) => (true, *mul, *add, requant.clone()),
                None => (false, 1, 0, frontnet_ir::Requant { shift: 0, min: 0, max: 0 }),
            };
            let f = [
                ("in", u(k.in_addr[0])),
                ("out", u(k.out_addr)),
                ("weights", addr(k.weights_addr)),
                ("bias", addr(k.lambda_addr)),
                ("has_bias", flag(k.lambda_addr.is_some())),
                ("n_in", u(i.c)),
                ("out_c", u(o.c)),
                ("param_bytes", u(lp.param_bytes)),
                ("requant", flag(on)),
                ("mul", ll(mul)),
                ("add", ll(add)),
                ("rq", requant_c(&rq)),
            ];
            call("fn_linear_args", "fn_linear", &f)
        }
    })
}

fn steps_c(out: &mut String, lp: Option<&LayerPlan>, steps: &[Step]) -> Result<()> {
    for s in steps {
        match s {
            Step::Start(t) => {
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
                    level(t.src.level),
                    t.src.offset,
                    level(t.dst.level),
                    t.dst.offset
                );
            }
            Step::Wait(id) => {
                let _ = writeln!(out, "    fn_dma_wait({id}u);");
            }
            Step::Kernel(k) => {
                let lp = lp.ok_or_else(|| BackendError::Plan("a kernel call outside a layer".into()))?;
                let _ = writeln!(out, "    {}", kernel_c(lp, k)?);
            }
        }
    }
    Ok(())
}

/// `b0,b1,...` in lines of 24 (an initializer's body).
fn byte_list(out: &mut String, bytes: &[u8]) {
    for (i, b) in bytes.iter().enumerate() {
        if i % 24 == 0 {
            out.push_str("\n    ");
        }
        let _ = write!(out, "{b},");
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

fn network_c(plan: &DeployPlan, images: &ConstantImages, post: &[PostOp]) -> Result<String> {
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
        steps_c(&mut s, Some(lp), &lp.steps)?;
        s.push_str("}\n\n");
    }
    // Layer outputs, for checksums.
    let mut sums = String::new();
    let mut names = String::new();
    let mut shapes = String::new();
    for lp in &plan.layers {
        let b = plan
            .buffers
            .iter()
            .find(|b| b.name == lp.l2.output_tensor)
            .ok_or_else(|| BackendError::Plan(format!("no buffer for '{}'", lp.l2.output_tensor)))?;
        let _ = write!(sums, "{{{}, {}u, {}u}}, ", level(b.addr.level), b.addr.offset, b.bytes);
        let _ = write!(names, "{}, ", c_string(&lp.output.node));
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
    steps_c(&mut s, None, &plan.prologue)?;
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
    #[test]
    fn the_slot_count_is_read_from_the_runtime_header() {
        assert!(super::runtime_max_in_flight().unwrap() >= 2);
    }
}
