//! The C backend: a self-contained folder that runs a DeployPlan — `network.h` (the API),
//! `network.c` (memories, constants, one function per layer issuing the plan's transfers and
//! kernel calls in order), the runtime-gap8 C sources it needs, a host `main`, a Makefile.

use std::fmt::Write;

use frontnet_ir::plan::{DeployPlan, KernelCall, LayerKind, LayerPlan, Level, Step};
use frontnet_ir::{Graph, Op, TensorData};

use crate::{BackendError, Result};

const RUNTIME_H: &str = include_str!("../../runtime-gap8/c/fn_runtime.h");
const KERNELS_C: &str = include_str!("../../runtime-gap8/c/fn_kernels.c");
const HOST_C: &str = include_str!("../../runtime-gap8/c/fn_host.c");

/// The emitted files: (relative path, contents), in a fixed order.
pub fn emit(plan: &DeployPlan) -> Result<Vec<(String, String)>> {
    let g = &plan.graph;
    Ok(vec![
        ("fn_runtime.h".into(), RUNTIME_H.into()),
        ("fn_kernels.c".into(), KERNELS_C.into()),
        ("fn_host.c".into(), HOST_C.into()),
        ("network.h".into(), network_h(plan, g)?),
        ("network.c".into(), network_c(plan, g)?),
        ("main_host.c".into(), MAIN_HOST.into()),
        ("fn_embed.c".into(), EMBED_C.into()),
        ("Makefile".into(), MAKEFILE.into()),
        ("README.md".into(), readme(plan)),
    ])
}

fn level(l: Level) -> &'static str {
    match l {
        Level::L1 => "FN_L1",
        Level::L2 => "FN_L2",
        Level::L3 => "FN_L3",
    }
}

fn c_string(s: &str) -> String {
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

fn node<'g>(g: &'g Graph, name: &str) -> Result<&'g Op> {
    g.nodes
        .iter()
        .find(|n| n.name == name)
        .map(|n| &n.op)
        .ok_or_else(|| BackendError::Plan(format!("node '{name}' is not in the graph")))
}

/// The node whose output a layer writes, for checksums and names.
fn output_node(g: &Graph, lp: &LayerPlan) -> String {
    g.nodes.iter().find(|n| n.outputs.contains(&lp.l2.output_tensor)).map_or(lp.name.clone(), |n| n.name.clone())
}

/// The dequantization of the integer output (scale, offset per element).
fn dequant(g: &Graph, n: usize) -> (Vec<f32>, Vec<f32>) {
    let pick = |v: &[f32], i: usize| if v.len() == 1 { v[0] } else { v.get(i).copied().unwrap_or(0.0) };
    match g.nodes.iter().find_map(|x| match &x.op {
        Op::Dequantize { scale, offset } => Some((scale, offset)),
        _ => None,
    }) {
        Some((s, o)) => ((0..n).map(|i| pick(s, i)).collect(), (0..n).map(|i| pick(o, i)).collect()),
        None => (vec![1.0; n], vec![0.0; n]),
    }
}

fn network_h(plan: &DeployPlan, g: &Graph) -> Result<String> {
    let last = plan.layers.last().ok_or_else(|| BackendError::Plan("the plan has no layers".into()))?;
    let out_t =
        g.tensors.get(&last.l2.output_tensor).ok_or_else(|| BackendError::Plan("output tensor missing".into()))?;
    let in_t = g.tensors.get(&g.inputs[0]).ok_or_else(|| BackendError::Plan("input tensor missing".into()))?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* {} deployed by frontnet-compile (policy {}). Generated: do not edit. */",
        plan.model, plan.policy
    );
    let _ = writeln!(s, "#ifndef NETWORK_H\n#define NETWORK_H\n\n#include <stdint.h>\n");
    let _ = writeln!(s, "#define NETWORK_INPUT_BYTES {}u", in_t.size_bytes());
    let _ = writeln!(s, "#define NETWORK_OUTPUT_COUNT {}u", out_t.elements());
    let _ = writeln!(s, "#define NETWORK_OUTPUT_BYTES {}u", out_t.size_bytes());
    let _ = writeln!(s, "#define NETWORK_OUTPUT_INT32 {}", u8::from(out_t.dtype.size_bytes() == 4));
    let _ = writeln!(s, "#define NETWORK_L1_BYTES {}u", plan.budgets.l1);
    let _ = writeln!(s, "#define NETWORK_L2_BYTES {}u", plan.budgets.l2);
    let _ = writeln!(s, "#define NETWORK_L3_BYTES {}u", plan.used[2].max(4));
    let _ = writeln!(s, "#define NETWORK_LAYERS {}u\n", plan.layers.len());
    let _ = writeln!(
        s,
        "/* Copies the constants to their memories; once before the first run. */\nvoid network_init(void);"
    );
    let _ = writeln!(s, "/* Runs one frame: `input` uint8 HWC, `output` the integer output (little endian). */");
    let _ = writeln!(s, "void network_run(const uint8_t *input, uint8_t *output);");
    let _ = writeln!(
        s,
        "/* output[i] * scale[i] + offset[i]. */\nvoid network_dequantize(const uint8_t *output, float *values);"
    );
    let _ = writeln!(s, "/* Layer i's output checksum after the last run (DORY's byte sum), name and shape. */");
    let _ = writeln!(s, "uint32_t network_layer_byte_sum(unsigned i);\nconst char *network_layer_name(unsigned i);");
    let _ = writeln!(
        s,
        "const uint32_t *network_layer_shape(unsigned i);\nextern const char *const NETWORK_MODEL;\n\n#endif"
    );
    Ok(s)
}

fn u(x: u32) -> String {
    format!("{x}u")
}

fn requant_c(r: &frontnet_ir::Requant) -> String {
    format!("{{{}u, {}LL, {}LL}}", r.shift, r.min, r.max)
}

/// `{ static const <ty> a = {fields}; <f>(&a); }`
fn call(ty: &str, f: &str, fields: &[String]) -> String {
    format!("{{ static const {ty} a = {{{}}}; {f}(&a); }}", fields.join(", "))
}

/// The C statement of one kernel call.
fn kernel_c(g: &Graph, lp: &LayerPlan, k: &KernelCall) -> Result<String> {
    let err = |m: &str| BackendError::Layer { layer: lp.name.clone(), message: m.into() };
    let addr = |a: Option<u32>| u(a.unwrap_or(0));
    let (i, o) = (&k.input, &k.out);
    let pads: Vec<String> = k.pads.iter().map(|&p| u(p)).collect();
    let pair = |a: [usize; 2]| [u(a[0] as u32), u(a[1] as u32)];
    let ll = |v: i64| format!("{v}LL");
    Ok(match &lp.kind {
        LayerKind::Conv { conv, pool } => {
            let Op::QConv { conv: a, requant } = node(g, conv)? else { return Err(err("not a QConv")) };
            let cin_g = lp.in_shape[2] / a.group as u32;
            let cout = lp.out_shape[2];
            let depthwise = a.group > 1 && cin_g == 1 && cout == a.group as u32;
            let (pk, ps) = match pool.as_deref().map(|p| node(g, p)).transpose()? {
                Some(Op::MaxPool(p)) => (pair(p.kernel), pair(p.stride)),
                Some(_) => return Err(err("fused pool is not a MaxPool")),
                None => (pair([0, 0]), pair([0, 0])),
            };
            let mut f =
                vec![u(k.in_addr[0]), u(k.out_addr), addr(k.weights_addr), addr(k.kappa_addr), addr(k.lambda_addr)];
            f.extend([addr(k.scratch_addr), u(i.h), u(i.w), u(i.c)]);
            f.extend(pads);
            f.extend(pair(a.kernel).into_iter().chain(pair(a.stride)).chain(pair(a.dilation)));
            f.extend([
                u(cin_g),
                u((cout / a.group as u32).max(1)),
                u(depthwise as u32),
                u(o.c0),
                u(o.c),
                u(lp.param_bytes),
            ]);
            f.extend([requant_c(requant), u(pool.is_some() as u32)]);
            f.extend(pk.into_iter().chain(ps).chain([u(o.h), u(o.w)]));
            call("fn_conv_args", "fn_conv", &f)
        }
        LayerKind::MaxPool { node: n } | LayerKind::AvgPool { node: n } => {
            let (p, avg, cip, mul, add, rq) = match node(g, n)? {
                Op::MaxPool(p) => (p, 0, false, 1, 0, frontnet_ir::Requant { shift: 0, min: 0, max: 255 }),
                Op::QAvgPool { pool, count_include_pad, mul, add, requant } => {
                    (pool, 1, *count_include_pad, *mul, *add, requant.clone())
                }
                _ => return Err(err("not a pool")),
            };
            let mut f = vec![u(k.in_addr[0]), u(k.out_addr), u(i.h), u(i.w), u(i.c), u(o.h), u(o.w)];
            f.extend(pads);
            f.extend(pair(p.kernel).into_iter().chain(pair(p.stride)));
            f.extend([u(avg), u(cip as u32), ll(mul), ll(add), requant_c(&rq)]);
            call("fn_pool_args", "fn_pool", &f)
        }
        LayerKind::Add { node: n } => {
            let Op::QAdd { mul_a, mul_b, requant } = node(g, n)? else { return Err(err("not a QAdd")) };
            let f = [
                u(k.in_addr[0]),
                u(k.in_addr[1]),
                u(k.out_addr),
                u(o.bytes()),
                ll(*mul_a),
                ll(*mul_b),
                requant_c(requant),
            ];
            call("fn_add_args", "fn_add", &f)
        }
        LayerKind::Requant { node: n } => {
            let Op::QRequant { mul, add, requant } = node(g, n)? else { return Err(err("not a QRequant")) };
            let f = [u(k.in_addr[0]), u(k.out_addr), u(o.bytes()), ll(*mul), ll(*add), requant_c(requant)];
            call("fn_requant_args", "fn_requantize", &f)
        }
        LayerKind::Linear { node: n, requant } => {
            if !matches!(node(g, n)?, Op::QLinear { requant: None }) {
                return Err(err("a QLinear with its own requantization is not emitted"));
            }
            let (on, mul, add, rq) = match requant.as_deref().map(|r| node(g, r)).transpose()? {
                Some(Op::QRequant { mul, add, requant }) => (1, *mul, *add, requant.clone()),
                Some(_) => return Err(err("fused requant is not a QRequant")),
                None => (0, 1, 0, frontnet_ir::Requant { shift: 0, min: 0, max: 0 }),
            };
            let mut f = vec![u(k.in_addr[0]), u(k.out_addr), addr(k.weights_addr), addr(k.lambda_addr)];
            f.extend([u(k.lambda_addr.is_some() as u32), u(i.c), u(o.c), u(lp.param_bytes), u(on)]);
            f.extend([ll(mul), ll(add), requant_c(&rq)]);
            call("fn_linear_args", "fn_linear", &f)
        }
    })
}

fn steps_c(out: &mut String, g: &Graph, lp: Option<&LayerPlan>, steps: &[Step]) -> Result<()> {
    for s in steps {
        match s {
            Step::Start(t) => {
                let c = &t.copy;
                let _ = writeln!(
                    out,
                    "    {{ static const fn_copy3d c = {{{}u, {}u, {}u, {}u, {}u, {}u, {}u}}; fn_dma_start({}u, {}, {}u, {}, {}u, &c); }}",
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
                let _ = writeln!(out, "    {}", kernel_c(g, lp, k)?);
            }
        }
    }
    Ok(())
}

fn le(v: i64, width: u32) -> Vec<u8> {
    match width {
        1 => vec![v as u8],
        4 => (v as i32).to_le_bytes().to_vec(),
        _ => v.to_le_bytes().to_vec(),
    }
}

fn network_c(plan: &DeployPlan, g: &Graph) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* {} deployed by frontnet-compile (policy {}). Generated: do not edit. */",
        plan.model, plan.policy
    );
    let _ = writeln!(s, "#include <string.h>\n\n#include \"fn_runtime.h\"\n#include \"network.h\"\n");
    let _ = writeln!(s, "const char *const NETWORK_MODEL = {};\n", c_string(&plan.model));
    let _ = writeln!(
        s,
        "FN_L1_DATA uint8_t fn_l1[NETWORK_L1_BYTES];\nFN_L2_DATA uint8_t fn_l2[NETWORK_L2_BYTES];\nuint8_t fn_l3[NETWORK_L3_BYTES];\n"
    );
    // Constants: one blob per preload.
    let mut table = String::new();
    for (n, p) in plan.preloads.iter().enumerate() {
        let t =
            g.tensors.get(&p.tensor).ok_or_else(|| BackendError::Plan(format!("preload '{}' missing", p.tensor)))?;
        let Some(TensorData::Int(v)) = &t.data else {
            return Err(BackendError::Plan(format!("'{}' has no integer data", p.tensor)));
        };
        let bytes: Vec<u8> = v.iter().flat_map(|&x| le(x, p.elem_bytes)).collect();
        let _ = write!(s, "/* {} */\nstatic const uint8_t fn_const_{n}[{}] = {{", p.tensor, bytes.len());
        for (i, b) in bytes.iter().enumerate() {
            if i % 24 == 0 {
                s.push_str("\n    ");
            }
            let _ = write!(s, "{b},");
        }
        s.push_str("\n};\n");
        let _ = writeln!(
            table,
            "    memcpy(fn_memory({}) + {}u, fn_const_{n}, sizeof fn_const_{n});",
            level(p.addr.level),
            p.addr.offset
        );
    }
    let _ = writeln!(s, "\nvoid network_init(void) {{\n{table}}}\n");
    // Layers.
    for (i, lp) in plan.layers.iter().enumerate() {
        let _ = writeln!(
            s,
            "/* layer {i}: {} ({} tiles of {}x{}x{}) */\nstatic void layer_{i}(void) {{",
            lp.name, lp.tiles, lp.tile.h, lp.tile.w, lp.tile.c
        );
        steps_c(&mut s, g, Some(lp), &lp.steps)?;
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
        let _ = write!(names, "{}, ", c_string(&output_node(g, lp)));
        let t = g.tensors.get(&lp.l2.output_tensor).ok_or_else(|| BackendError::Plan("missing tensor".into()))?;
        let mut dims: Vec<String> = t.shape.iter().map(|d| format!("{d}u")).collect();
        dims.resize(4, "0u".into());
        let _ = write!(shapes, "{{{}u, {}}}, ", t.shape.len(), dims[..3].join(", "));
    }
    let _ = writeln!(
        s,
        "static const struct {{ int level; uint32_t offset, bytes; }} fn_outputs[NETWORK_LAYERS] = {{{sums}}};"
    );
    let _ = writeln!(s, "static const char *const fn_names[NETWORK_LAYERS] = {{{names}}};");
    let _ = writeln!(s, "static const uint32_t fn_shapes[NETWORK_LAYERS][4] = {{{shapes}}};");
    let _ = writeln!(s, "static uint32_t fn_sums[NETWORK_LAYERS];\n");
    let _ = writeln!(s, "void network_run(const uint8_t *input, uint8_t *output) {{");
    let _ = writeln!(
        s,
        "    memcpy(fn_memory({}) + {}u, input, NETWORK_INPUT_BYTES);",
        level(plan.input.level),
        plan.input.offset
    );
    steps_c(&mut s, g, None, &plan.prologue)?;
    for i in 0..plan.layers.len() {
        let _ = writeln!(
            s,
            "    layer_{i}();\n    fn_sums[{i}] = fn_byte_sum(fn_memory(fn_outputs[{i}].level) + fn_outputs[{i}].offset, fn_outputs[{i}].bytes);"
        );
    }
    let _ = writeln!(
        s,
        "    memcpy(output, fn_memory({}) + {}u, NETWORK_OUTPUT_BYTES);\n}}\n",
        level(plan.output.level),
        plan.output.offset
    );
    let n = g.tensors.get(&plan.layers[plan.layers.len() - 1].l2.output_tensor).map_or(0, |t| t.elements());
    let (scale, offset) = dequant(g, n);
    let list = |v: &[f32]| v.iter().map(|x| format!("{:e}", *x as f64)).collect::<Vec<_>>().join(", ");
    let _ = writeln!(s, "static const double fn_scale[NETWORK_OUTPUT_COUNT] = {{{}}};", list(&scale));
    let _ = writeln!(s, "static const double fn_offset[NETWORK_OUTPUT_COUNT] = {{{}}};", list(&offset));
    let _ = writeln!(
        s,
        "void network_dequantize(const uint8_t *out, float *values) {{\n    for (unsigned i = 0; i < NETWORK_OUTPUT_COUNT; i++) {{\n#if NETWORK_OUTPUT_INT32\n        int32_t v = (int32_t)((uint32_t)out[4 * i] | (uint32_t)out[4 * i + 1] << 8 | (uint32_t)out[4 * i + 2] << 16 | (uint32_t)out[4 * i + 3] << 24);\n#else\n        int32_t v = out[i];\n#endif\n        values[i] = (float)((double)v * (double)(float)fn_scale[i] + (double)(float)fn_offset[i]);\n    }}\n}}\n"
    );
    let _ =
        writeln!(s, "uint32_t network_layer_byte_sum(unsigned i) {{ return i < NETWORK_LAYERS ? fn_sums[i] : 0; }}");
    let _ =
        writeln!(s, "const char *network_layer_name(unsigned i) {{ return i < NETWORK_LAYERS ? fn_names[i] : \"\"; }}");
    let _ = writeln!(
        s,
        "const uint32_t *network_layer_shape(unsigned i) {{ return fn_shapes[i < NETWORK_LAYERS ? i : 0]; }}"
    );
    Ok(s)
}

fn readme(plan: &DeployPlan) -> String {
    format!(
        "# {} for GAP8 (generated by frontnet-compile, policy {})\n\n\
         `network.h` is the API: `network_init()` once, then `network_run(input, output)` per frame\n\
         (input uint8 HWC, {} B), `network_dequantize(output, values)` for the float outputs.\n\
         `network.c` holds the memories, the constants and one function per layer issuing the plan's\n\
         transfers and kernel calls; `fn_*.c` is the runtime (portable C kernels).\n\n\
         Host build and run (prints the same JSON as `frontnet-compile run --format json`):\n\n\
         ```\nmake host\n./network_host input.pgm   # or a raw .bin of {} bytes\n```\n\n\
         The GAP8 platform layer (PMSIS cluster DMA and team fork in place of `fn_host.c`) is not\n\
         emitted yet.\n",
        plan.model,
        plan.policy,
        plan.graph.tensors.get(&plan.graph.inputs[0]).map_or(0, |t| t.size_bytes()),
        plan.graph.tensors.get(&plan.graph.inputs[0]).map_or(0, |t| t.size_bytes()),
    )
}

const MAKEFILE: &str = r#"# Generated by frontnet-compile.
#   make host && ./network_host INPUT     the host build (INPUT: a .pgm or raw .bin frame)
#   make qemu INPUT=frame.pgm             32-bit RISC-V bare metal under QEMU, INPUT in the image
CC ?= cc
CFLAGS ?= -O2 -std=c99 -Wall -Wextra -Werror
RV_CC ?= riscv64-unknown-elf-gcc
RV_SIZE ?= riscv64-unknown-elf-size
QEMU ?= qemu-system-riscv32
RV_FLAGS = -march=rv32imac -mabi=ilp32 -O2 -std=c99 -Wall -Wextra -Werror \
  --specs=picolibc.specs --oslib=semihost --crt0=semihost \
  -Wl,--defsym=__flash=0x80000000 -Wl,--defsym=__flash_size=0x400000 \
  -Wl,--defsym=__ram=0x80400000 -Wl,--defsym=__ram_size=0x400000
SOURCES = main_host.c network.c fn_kernels.c fn_host.c

host: network_host

network_host: $(SOURCES) network.h fn_runtime.h
	$(CC) $(CFLAGS) -o $@ $(SOURCES)

run-host: network_host
	./network_host $(INPUT)

fn_embed: fn_embed.c
	$(CC) $(CFLAGS) -o $@ fn_embed.c

input_data.c: fn_embed $(INPUT)
	@test -n "$(INPUT)" || { echo "make qemu needs INPUT=frame.pgm (or a raw .bin)"; exit 1; }
	./fn_embed $(INPUT) > $@

network_qemu.elf: $(SOURCES) input_data.c network.h fn_runtime.h
	$(RV_CC) $(RV_FLAGS) -DFN_EMBEDDED_INPUT -o $@ $(SOURCES) input_data.c
	$(RV_SIZE) $@

# Semihosting writes the frame's JSON to this process's standard output.
qemu: network_qemu.elf
	$(QEMU) -machine virt -bios none -display none -monitor none -serial none \
	  -chardev stdio,id=fn0 -semihosting-config enable=on,target=native,chardev=fn0 \
	  -kernel network_qemu.elf

clean:
	rm -f network_host fn_embed input_data.c network_qemu.elf

.PHONY: host run-host qemu clean
"#;

const EMBED_C: &str = r#"/* Writes a file as a C array (the frame embedded in bare-metal images). */
#include <stdio.h>

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: %s FILE\n", argv[0]); return 2; }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { fprintf(stderr, "error: cannot open %s\n", argv[1]); return 1; }
    printf("const unsigned char fn_input_data[] = {");
    int c;
    unsigned long n = 0;
    while ((c = fgetc(f)) != EOF) printf("%s%d,", (n++ % 24) ? "" : "\n", c);
    printf("\n};\nconst unsigned long fn_input_size = %luUL;\n", n);
    fclose(f);
    return 0;
}
"#;

const MAIN_HOST: &str = r#"/* Runs one frame on the host and prints it as `frontnet-compile run --format json` does. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "network.h"

static uint8_t input[NETWORK_INPUT_BYTES];
static uint8_t output[NETWORK_OUTPUT_BYTES];

/* A binary PGM (P5, comments allowed) or a raw file of exactly NETWORK_INPUT_BYTES bytes. */
#ifdef FN_EMBEDDED_INPUT
/* Bare-metal builds (QEMU) carry the frame in the image: see fn_embed.c and the Makefile. */
extern const unsigned char fn_input_data[];
extern const unsigned long fn_input_size;
#endif

static int read_input(const char *path) {
#ifdef FN_EMBEDDED_INPUT
    (void)path;
    const uint8_t *buf = fn_input_data;
    size_t n = fn_input_size;
#else
    FILE *f = fopen(path, "rb");
    if (!f) { fprintf(stderr, "error: cannot open %s\n", path); return 1; }
    static uint8_t buf[NETWORK_INPUT_BYTES + 4096];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
#endif
    size_t at = 0;
    if (n > 2 && buf[0] == 'P' && buf[1] == '5') {
        int fields = 0;
        at = 2;
        while (fields < 3 && at < n) {
            while (at < n && (buf[at] == ' ' || buf[at] == '\t' || buf[at] == '\r' || buf[at] == '\n')) at++;
            if (at < n && buf[at] == '#') { while (at < n && buf[at] != '\n') at++; continue; }
            while (at < n && buf[at] >= '0' && buf[at] <= '9') at++;
            fields++;
        }
        at++; /* the single whitespace after maxval */
    }
    if (n - at < NETWORK_INPUT_BYTES) {
        fprintf(stderr, "error: %s holds %lu pixel bytes, the network needs %u\n", path, (unsigned long)(n - at), NETWORK_INPUT_BYTES);
        return 1;
    }
    memcpy(input, buf + at, NETWORK_INPUT_BYTES);
    return 0;
}

int main(int argc, char **argv) {
#ifdef FN_EMBEDDED_INPUT
    (void)argc;
    (void)argv;
    if (read_input("embedded")) return 1;
#else
    if (argc != 2) { fprintf(stderr, "usage: %s INPUT.pgm|INPUT.bin\n", argv[0]); return 2; }
    if (read_input(argv[1])) return 1;
#endif
    network_init();
    network_run(input, output);
    float values[NETWORK_OUTPUT_COUNT];
    network_dequantize(output, values);
    printf("{\n  \"model\": \"%s\",\n  \"output_int\": [", NETWORK_MODEL);
    for (unsigned i = 0; i < NETWORK_OUTPUT_COUNT; i++) {
#if NETWORK_OUTPUT_INT32
        int32_t v = (int32_t)((uint32_t)output[4 * i] | (uint32_t)output[4 * i + 1] << 8 | (uint32_t)output[4 * i + 2] << 16 | (uint32_t)output[4 * i + 3] << 24);
#else
        int32_t v = output[i];
#endif
        printf("%s%ld", i ? ", " : "", (long)v);
    }
    printf("],\n  \"output\": [");
    for (unsigned i = 0; i < NETWORK_OUTPUT_COUNT; i++) printf("%s%.9g", i ? ", " : "", (double)values[i]);
    printf("],\n  \"layers\": [");
    for (unsigned i = 0; i < NETWORK_LAYERS; i++) {
        const uint32_t *s = network_layer_shape(i);
        printf("%s\n    {\"name\": \"%s\", \"shape\": [", i ? "," : "", network_layer_name(i));
        for (uint32_t d = 0; d < s[0]; d++) printf("%s%u", d ? ", " : "", (unsigned)s[1 + d]);
        printf("], \"byte_sum\": %u}", (unsigned)network_layer_byte_sum(i));
    }
    printf("\n  ]\n}\n");
    return 0;
}
"#;
