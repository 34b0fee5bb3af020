//! A DeployPlan lowered once to the runtime's kernel-call values (runtime-gap8's `args`), with
//! the memory images and the output's description. Both backends only print these values: the
//! Rust crate as `static` tables, the C folder as designated initializers of fn_runtime.h's
//! structs — so the two cannot lower a field differently.

use frontnet_ir::plan::{Affine, Kernel, KernelCall, LayerPlan, PostOp, RequantMode, Step};
use frontnet_ir::plan_valid::Valid;
use frontnet_runtime_gap8::args as rt;
use frontnet_runtime_gap8::kernels::conv;

use crate::{BackendError, Result};

pub struct LoweredLayer {
    pub name: String,
    pub shape: Vec<u32>,
    pub cores: u32,
    pub steps: Vec<rt::Step>,
    pub output: rt::Region,
}

pub struct Lowered {
    pub model: String,
    pub l1_bytes: u32,
    pub l2_bytes: u32,
    pub l3_bytes: u32,
    pub l1_constants: Vec<(u32, Vec<u8>)>,
    /// L2's initial bytes (the L2-bound constants at their offsets), `l2_bytes` long.
    pub l2_image: Vec<u8>,
    /// L3's, from offset 0 to the last constant (the flash file; empty without L3 constants).
    pub l3_image: Vec<u8>,
    pub input: rt::Region,
    pub output: rt::Region,
    pub prologue: Vec<rt::Step>,
    pub layers: Vec<LoweredLayer>,
    pub output_count: u32,
    pub output_int32: bool,
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
    pub post: Vec<rt::Post>,
    /// (name, start, count, post).
    pub heads: Vec<(String, u32, u32, Vec<rt::Post>)>,
    pub max_command_bytes: u32,
    pub ram_max_command_bytes: u32,
}

fn level(l: frontnet_ir::plan::Level) -> rt::Level {
    match l {
        frontnet_ir::plan::Level::L1 => rt::Level::L1,
        frontnet_ir::plan::Level::L2 => rt::Level::L2,
        frontnet_ir::plan::Level::L3 => rt::Level::L3,
    }
}

fn addr(a: &frontnet_ir::plan::Addr) -> rt::Addr {
    rt::Addr { level: level(a.level), offset: a.offset }
}

fn requant(r: &frontnet_ir::Requant) -> rt::Requant {
    rt::Requant { shift: r.shift, lo: r.min, hi: r.max }
}

fn affine(a: &Affine) -> rt::Affine {
    rt::Affine { mul: a.mul, add: a.add, rq: requant(&a.requant) }
}

fn posts(ops: &[PostOp], row: u32) -> Vec<rt::Post> {
    ops.iter()
        .map(|o| match o {
            PostOp::Sigmoid => rt::Post::Sigmoid,
            PostOp::Softmax => rt::Post::Softmax { row },
            PostOp::LogSoftmax => rt::Post::LogSoftmax { row },
        })
        .collect()
}

fn kernel(lp: &LayerPlan, k: &KernelCall) -> Result<rt::Step> {
    let err = |m: &str| BackendError::Layer { layer: lp.name.clone(), message: m.into() };
    let input = *k.in_addr.first().ok_or_else(|| err("a kernel call without an input"))?;
    let (i, o) = (&k.input, &k.out);
    let pool = |kernel: [u32; 2], stride: [u32; 2], average, cip, mul, add, rq| {
        rt::Step::Pool(rt::PoolArgs {
            input,
            out: k.out_addr,
            in_h: i.h,
            in_w: i.w,
            in_c: i.c,
            out_h: o.h,
            out_w: o.w,
            pads: k.pads,
            k_h: kernel[0],
            k_w: kernel[1],
            s_h: stride[0],
            s_w: stride[1],
            average,
            count_include_pad: cip,
            mul,
            add,
            rq,
        })
    };
    Ok(match &lp.kernel {
        Kernel::Conv(a) => {
            let mut args = rt::ConvArgs {
                input,
                out: k.out_addr,
                weights: k.weights_addr.unwrap_or(0),
                kappa: k.kappa_addr.unwrap_or(0),
                lambda: k.lambda_addr.unwrap_or(0),
                scratch: k.scratch_addr.unwrap_or(0),
                im2col: k.im2col_addr.unwrap_or(0),
                im2col_bytes: k.im2col_bytes,
                // Placed below, where the kernel ABI lays the call's buffer out.
                im2col_core_bytes: 0,
                im2col_weights: 0,
                im2col_windows: 0,
                in_h: i.h,
                in_w: i.w,
                in_c: i.c,
                pads: k.pads,
                k_h: a.kernel[0],
                k_w: a.kernel[1],
                s_h: a.stride[0],
                s_w: a.stride[1],
                d_h: a.dilation[0],
                d_w: a.dilation[1],
                cin_g: a.cin_per_group,
                cout_g: a.cout_per_group,
                depthwise: a.depthwise,
                out_c0: o.c0,
                out_c: o.c,
                param_bytes: lp.param_bytes,
                rq: requant(&a.requant),
                requant_mode: match lp.requant {
                    RequantMode::Narrow => rt::RequantMode::Narrow,
                    RequantMode::Window => rt::RequantMode::Window,
                    RequantMode::Split => rt::RequantMode::Split,
                    RequantMode::Wide => rt::RequantMode::Wide,
                },
                split: k.split.core_split(),
                uses_im2col: a.im2col,
                pool: a.pool.map(|p| rt::PoolWindow {
                    k_h: p.kernel[0],
                    k_w: p.kernel[1],
                    s_h: p.stride[0],
                    s_w: p.stride[1],
                }),
                out_h: o.h,
                out_w: o.w,
            };
            let pixels = conv::out_h(&args).saturating_mul(conv::out_w(&args));
            let im2col = args.im2col_layout(lp.cores, pixels);
            args.im2col_core_bytes = im2col.per_core;
            args.im2col_weights = k.im2col_addr.map_or(0, |at| at + im2col.packed_weights);
            args.im2col_windows = k.im2col_addr.map_or(0, |at| at + im2col.windows);
            rt::Step::Conv(args)
        }
        Kernel::MaxPool(p) => pool(p.kernel, p.stride, false, false, 1, 0, rt::Requant { shift: 0, lo: 0, hi: 255 }),
        Kernel::AvgPool(a) => {
            pool(a.window.kernel, a.window.stride, true, a.count_include_pad, a.mul, a.add, requant(&a.requant))
        }
        Kernel::Add(a) => rt::Step::Add(rt::AddArgs {
            a: input,
            b: *k.in_addr.get(1).ok_or_else(|| err("an add kernel call with one input"))?,
            out: k.out_addr,
            n: o.bytes(),
            mul_a: a.mul_a,
            mul_b: a.mul_b,
            rq: requant(&a.requant),
            then: a.then.as_ref().map(affine),
        }),
        Kernel::Requant(r) => rt::Step::Requant(rt::RequantArgs {
            input,
            out: k.out_addr,
            n: o.bytes(),
            affine: rt::Affine { mul: r.mul, add: r.add, rq: requant(&r.requant) },
        }),
        Kernel::Linear(l) => rt::Step::Linear(rt::LinearArgs {
            input,
            out: k.out_addr,
            weights: k.weights_addr.unwrap_or(0),
            bias: k.lambda_addr,
            n_in: i.c,
            out_c: o.c,
            param_bytes: lp.param_bytes,
            fused: l.fused.as_ref().map(affine),
        }),
    })
}

fn steps(lp: Option<&LayerPlan>, steps: &[Step]) -> Result<Vec<rt::Step>> {
    steps
        .iter()
        .map(|s| match s {
            Step::Start(t) => Ok(rt::Step::Start(rt::Transfer {
                id: t.id,
                src: addr(&t.src),
                dst: addr(&t.dst),
                copy: rt::Copy3d {
                    len: t.copy.len,
                    n1: t.copy.n1,
                    src_stride1: t.copy.src_stride1,
                    dst_stride1: t.copy.dst_stride1,
                    n2: t.copy.n2,
                    src_stride2: t.copy.src_stride2,
                    dst_stride2: t.copy.dst_stride2,
                },
            })),
            Step::Wait(id) => Ok(rt::Step::Wait(*id)),
            Step::Kernel(k) => kernel(lp.ok_or_else(|| BackendError::Plan("a kernel call outside a layer".into()))?, k),
        })
        .collect()
}

pub fn lower(valid: Valid<'_>) -> Result<Lowered> {
    let plan = valid.plan();
    if plan.layers.is_empty() {
        return Err(BackendError::Plan("the plan has no layers".into()));
    }
    let [l1_bytes, l2_bytes] = crate::c::array_bytes(plan);
    // The same memory images as the C backend's (its L2 array, flash file and L1 blobs).
    let images = crate::c::constant_images(plan);
    let (mut l2_image, l3_image) = (images.l2, images.l3);
    let l1_constants: Vec<(u32, Vec<u8>)> = images.l1.into_iter().map(|(_, offset, bytes)| (offset, bytes)).collect();
    if l2_image.len() > l2_bytes as usize {
        return Err(BackendError::Plan("an L2 constant lies past the plan's L2 use".into()));
    }
    l2_image.resize(l2_bytes as usize, 0);
    let mut layers = Vec::new();
    for lp in &plan.layers {
        let b = plan
            .buffer(lp.l2.output_buffer)
            .ok_or_else(|| BackendError::Plan(format!("layer '{}': no buffer {}", lp.name, lp.l2.output_buffer)))?;
        layers.push(LoweredLayer {
            name: lp.name.clone(),
            shape: lp.output.shape.clone(),
            cores: lp.cores,
            steps: steps(Some(lp), &lp.steps)?,
            output: rt::Region { addr: addr(&b.addr), bytes: b.bytes },
        });
    }
    let io = &plan.io;
    let (scale, offset) = match &io.dequantize {
        Some(d) => (d.scale.clone(), d.offset.clone()),
        None => (vec![1.0], vec![0.0]),
    };
    let row = io.output_shape.last().copied().unwrap_or(1).max(1);
    let int32 = io.output_dtype.size_bytes() == 4;
    Ok(Lowered {
        model: plan.model.clone(),
        l1_bytes,
        l2_bytes,
        l3_bytes: plan.used[2].max(4),
        l1_constants,
        l2_image,
        l3_image,
        input: rt::Region { addr: addr(&plan.input), bytes: io.input_bytes },
        output: rt::Region { addr: addr(&plan.output), bytes: io.output_count * if int32 { 4 } else { 1 } },
        prologue: steps(None, &plan.prologue)?,
        layers,
        output_count: io.output_count,
        output_int32: int32,
        scale,
        offset,
        post: posts(&io.post, row),
        heads: io.heads.iter().map(|h| (h.name.clone(), h.start, h.count, posts(&h.post, h.count))).collect(),
        max_command_bytes: plan.max_command_bytes(),
        ram_max_command_bytes: plan.ram_max_command_bytes(),
    })
}

fn leak<T>(v: Vec<T>) -> &'static [T] {
    Vec::leak(v)
}

impl Lowered {
    /// The tables as the runtime's `NetworkDesc`, for running a plan in this process (tests,
    /// tools): the tables are leaked, as the emitted crate's are `static`.
    pub fn into_desc(self) -> &'static rt::NetworkDesc {
        let layers = self
            .layers
            .into_iter()
            .map(|l| rt::Layer {
                name: String::leak(l.name),
                shape: leak(l.shape),
                cores: l.cores,
                steps: leak(l.steps),
                output: l.output,
            })
            .collect();
        let heads = self
            .heads
            .into_iter()
            .map(|(name, start, count, post)| rt::Head { name: String::leak(name), start, count, post: leak(post) })
            .collect();
        let consts = self.l1_constants.into_iter().map(|(o, b)| (o, leak(b))).collect();
        Box::leak(Box::new(rt::NetworkDesc {
            model: String::leak(self.model),
            l1_bytes: self.l1_bytes,
            l2_bytes: self.l2_bytes,
            l3_bytes: self.l3_bytes,
            l1_constants: leak(consts),
            input: self.input,
            output: self.output,
            prologue: leak(self.prologue),
            layers: leak(layers),
            output_desc: rt::OutputDesc {
                count: self.output_count,
                int32: self.output_int32,
                scale: leak(self.scale),
                offset: leak(self.offset),
                post: leak(self.post),
                heads: leak(heads),
            },
            max_command_bytes: self.max_command_bytes,
            ram_max_command_bytes: self.ram_max_command_bytes,
        }))
    }
}
