//! A plan's network on a platform: checked once when made (every kernel call's and transfer's
//! bytes inside the memories the platform has), then run frame after frame with no allocation
//! and nothing on the run path that can fail. Each layer's output byte sum, CRC-32 and cycles
//! are kept for the last frame.

use crate::abi;
use crate::args::{Addr, ConvArgs, Level, NetworkDesc, PoolArgs, Region, RequantMode, Step};
use crate::kernels::{conv, elementwise, linear, pool};
use crate::platform::Platform;

/// What is wrong with a plan or a call, by layer (None: outside the layers) and field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanError {
    pub layer: Option<usize>,
    pub what: &'static str,
}

impl core::fmt::Display for PlanError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.layer {
            Some(i) => write!(f, "layer {i}: {}", self.what),
            None => write!(f, "{}", self.what),
        }
    }
}

/// `LAYERS`: room for the per-layer results (the emitted crate's is its layer count; a tool
/// running plans of several sizes may give more).
pub struct Network<P: Platform, const LAYERS: usize> {
    desc: &'static NetworkDesc,
    platform: P,
    sums: [u32; LAYERS],
    crcs: [u32; LAYERS],
    cycles: [u32; LAYERS],
    check_cycles: u32,
}

impl<P: Platform, const LAYERS: usize> Network<P, LAYERS> {
    /// The network on `platform`, its plan checked against the platform's memories; the L1
    /// constants stored (the L2 and L3 ones are the memories' initial images).
    pub fn new(desc: &'static NetworkDesc, mut platform: P) -> Result<Self, PlanError> {
        if desc.layers.len() > LAYERS {
            return Err(PlanError { layer: None, what: "the network has more layers than the results have room for" });
        }
        check(desc, platform.sizes())?;
        for &(offset, bytes) in desc.l1_constants {
            platform.store(Addr { level: Level::L1, offset }, bytes);
        }
        Ok(Network { desc, platform, sums: [0; LAYERS], crcs: [0; LAYERS], cycles: [0; LAYERS], check_cycles: 0 })
    }

    pub fn desc(&self) -> &'static NetworkDesc {
        self.desc
    }

    pub fn platform(&mut self) -> &mut P {
        &mut self.platform
    }

    /// One frame: `input` uint8 HWC, `output` the integer output (int32 little endian or
    /// uint8). Slices of other sizes are refused before anything runs.
    pub fn run(&mut self, input: &[u8], output: &mut [u8]) -> Result<(), PlanError> {
        if input.len() != self.desc.input.bytes as usize {
            return Err(PlanError { layer: None, what: "the input is not the network's input size" });
        }
        if output.len() != self.desc.output.bytes as usize {
            return Err(PlanError { layer: None, what: "the output buffer is not the network's output size" });
        }
        self.check_cycles = 0;
        self.platform.store(self.desc.input.addr, input);
        for s in self.desc.prologue {
            self.step(s, 1);
        }
        for (i, layer) in self.desc.layers.iter().enumerate() {
            let t0 = self.platform.cycles();
            for s in layer.steps {
                self.step(s, layer.cores.max(1));
            }
            let t1 = self.platform.cycles();
            self.cycles[i] = t1.wrapping_sub(t0);
            if cfg!(not(feature = "no-checksums")) {
                let (sum, crc) = self.checksums(layer.output);
                self.sums[i] = sum;
                self.crcs[i] = crc;
                self.check_cycles = self.check_cycles.wrapping_add(self.platform.cycles().wrapping_sub(t1));
            }
        }
        self.platform.load(self.desc.output.addr, output);
        Ok(())
    }

    fn checksums(&mut self, r: Region) -> (u32, u32) {
        let mut chunk = [0u8; 256];
        let (mut sum, mut crc) = (0u32, !0u32);
        let mut at = 0;
        while at < r.bytes {
            let n = (r.bytes - at).min(256) as usize;
            let part = &mut chunk[..n];
            self.platform.load(Addr { level: r.addr.level, offset: r.addr.offset + at }, part);
            sum = sum.wrapping_add(crate::byte_sum(part));
            crc = crate::crc32_update(crc, part);
            at += n as u32;
        }
        (sum, !crc)
    }

    fn step(&mut self, s: &Step, team: u32) {
        let p = &mut self.platform;
        match s {
            Step::Start(t) => p.start(t),
            Step::Wait(id) => p.wait(*id),
            Step::Conv(a) => {
                let pool_after = |p: &mut P| {
                    if let Some(pa) = conv::pool_of(a) {
                        p.fork(team, &|core, l1| pool::pool(&pa, team, core, l1));
                    }
                };
                match conv::path(a) {
                    conv::ConvPath::Im2col { prepare } => {
                        if prepare {
                            p.fork(team, &|core, l1| conv::prepare(a, team, core, l1));
                        }
                        p.fork(team, &|core, l1| conv::im2col(a, team, core, l1));
                        pool_after(p);
                    }
                    conv::ConvPath::FusedPool { prepare } => {
                        if prepare {
                            p.fork(team, &|core, l1| conv::prepare(a, team, core, l1));
                        }
                        p.fork(team, &|core, l1| conv::fused_pool(a, team, core, l1));
                    }
                    conv::ConvPath::Rows => {
                        p.fork(team, &|core, l1| conv::rows(a, team, core, l1));
                        pool_after(p);
                    }
                }
            }
            Step::Pool(a) => p.fork(team, &|core, l1| pool::pool(a, team, core, l1)),
            Step::Add(a) => p.fork(team, &|core, l1| elementwise::add(a, team, core, l1)),
            Step::Requant(a) => p.fork(team, &|core, l1| elementwise::requant(a, team, core, l1)),
            Step::Linear(a) => p.fork(team, &|core, l1| linear::linear(a, team, core, l1)),
        }
    }

    /// Layer `i`'s output byte sum (DORY's checksum) after the last run.
    pub fn layer_byte_sum(&self, i: usize) -> u32 {
        self.sums.get(i).copied().unwrap_or(0)
    }

    /// Layer `i`'s output CRC-32 (zlib's) after the last run.
    pub fn layer_crc32(&self, i: usize) -> u32 {
        self.crcs.get(i).copied().unwrap_or(0)
    }

    /// The cycles layer `i` took in the last run (0 where the platform has no counter).
    pub fn layer_cycles(&self, i: usize) -> u32 {
        self.cycles.get(i).copied().unwrap_or(0)
    }

    /// Cycles the last run spent on the per-layer checksums (counted apart).
    pub fn check_cycles(&self) -> u32 {
        self.check_cycles
    }
}

fn fail(layer: Option<usize>, what: &'static str) -> Result<(), PlanError> {
    Err(PlanError { layer, what })
}

/// `bytes` from `offset` lie inside a level of `size` bytes.
fn inside(offset: u64, bytes: u64, size: usize) -> bool {
    offset.checked_add(bytes).is_some_and(|end| end <= size as u64)
}

fn region_ok(r: &Region, sizes: [usize; 3]) -> bool {
    inside(u64::from(r.addr.offset), u64::from(r.bytes), sizes[r.addr.level as usize])
}

/// The whole plan against the platform's memory sizes.
pub fn check(desc: &NetworkDesc, sizes: [usize; 3]) -> Result<(), PlanError> {
    let plan = [desc.l1_bytes, desc.l2_bytes, desc.l3_bytes];
    if plan.iter().zip(sizes).any(|(&p, s)| p as usize > s) {
        return fail(None, "the platform's memories are smaller than the plan's");
    }
    if !region_ok(&desc.input, sizes) || !region_ok(&desc.output, sizes) {
        return fail(None, "the network's input or output leaves its level");
    }
    let elem = if desc.output_desc.int32 { 4 } else { 1 };
    if u64::from(desc.output_desc.count) * elem != u64::from(desc.output.bytes) {
        return fail(None, "the output's count and bytes disagree");
    }
    for &(offset, bytes) in desc.l1_constants {
        if !inside(u64::from(offset), bytes.len() as u64, sizes[0]) {
            return fail(None, "an L1 constant leaves L1");
        }
    }
    for s in desc.prologue {
        check_step(s, 1, sizes).or_else(|what| fail(None, what))?;
    }
    for (i, l) in desc.layers.iter().enumerate() {
        if !region_ok(&l.output, sizes) {
            return fail(Some(i), "the layer's output leaves its level");
        }
        for s in l.steps {
            check_step(s, l.cores.max(1), sizes).or_else(|what| fail(Some(i), what))?;
        }
    }
    Ok(())
}

fn check_step(s: &Step, team: u32, sizes: [usize; 3]) -> Result<(), &'static str> {
    let l1 = sizes[0];
    let ok = |cond: bool, what: &'static str| if cond { Ok(()) } else { Err(what) };
    let in_l1 = |offset: u32, bytes: u64| inside(u64::from(offset), bytes, l1);
    match s {
        Step::Start(t) => {
            let src = inside(u64::from(t.src.offset), t.copy.extent(true), sizes[t.src.level as usize]);
            let dst = inside(u64::from(t.dst.offset), t.copy.extent(false), sizes[t.dst.level as usize]);
            ok(src && dst, "a transfer leaves its memory")
        }
        Step::Wait(_) => Ok(()),
        Step::Conv(a) => check_conv(a, team, l1),
        Step::Pool(a) => check_pool(a, l1),
        Step::Add(a) => ok(
            in_l1(a.a, a.n.into()) && in_l1(a.b, a.n.into()) && in_l1(a.out, a.n.into()),
            "an add's operands leave L1",
        ),
        Step::Requant(a) => {
            ok(in_l1(a.input, a.n.into()) && in_l1(a.out, a.n.into()), "a requantization's operands leave L1")
        }
        Step::Linear(a) => {
            ok(matches!(a.param_bytes, 1 | 4 | 8), "a linear layer's parameter width is not 1, 4 or 8")?;
            let (n, oc) = (u64::from(a.n_in), u64::from(a.out_c));
            let out = if a.fused.is_some() { oc } else { 4 * oc };
            let bias = a.bias.is_none_or(|b| in_l1(b, oc * u64::from(a.param_bytes)));
            ok(
                in_l1(a.input, n) && in_l1(a.weights, n * oc) && in_l1(a.out, out) && bias,
                "a linear layer's operands leave L1",
            )
        }
    }
}

fn check_conv(a: &ConvArgs, team: u32, l1: usize) -> Result<(), &'static str> {
    let ok = |cond: bool, what: &'static str| if cond { Ok(()) } else { Err(what) };
    let in_l1 = |offset: u32, bytes: u64| inside(u64::from(offset), bytes, l1);
    let w64 = u64::from;
    ok(
        [a.k_h, a.k_w, a.s_h, a.s_w, a.d_h, a.d_w, a.cin_g, a.cout_g, a.in_h, a.in_w, a.in_c].iter().all(|&v| v > 0),
        "a conv's kernel, stride, dilation, channels or input size is zero",
    )?;
    ok(matches!(a.param_bytes, 1 | 4 | 8), "a conv's parameter width is not 1, 4 or 8")?;
    ok(a.rq.shift <= 63 && a.rq.lo <= a.rq.hi, "a conv's requantization is not a shift of at most 63 into lo..hi")?;
    let span_h = w64(a.k_h - 1) * w64(a.d_h) + 1;
    let span_w = w64(a.k_w - 1) * w64(a.d_w) + 1;
    let (eh, ew) = (w64(a.in_h) + w64(a.pads[0]) + w64(a.pads[2]), w64(a.in_w) + w64(a.pads[1]) + w64(a.pads[3]));
    ok(eh >= span_h && ew >= span_w, "a conv's window is larger than its padded input")?;
    let (ho, wo) = ((eh - span_h) / w64(a.s_h) + 1, (ew - span_w) / w64(a.s_w) + 1);
    let oc = w64(a.out_c);
    let taps = w64(a.k_h) * w64(a.k_w) * w64(a.cin_g);
    ok(in_l1(a.input, w64(a.in_h) * w64(a.in_w) * w64(a.in_c)), "a conv's input tile leaves L1")?;
    ok(in_l1(a.weights, oc * taps), "a conv's weights leave L1")?;
    let pb = w64(a.param_bytes);
    ok(in_l1(a.kappa, oc * pb) && in_l1(a.lambda, oc * pb), "a conv's kappa or lambda leaves L1")?;
    let last_group = (w64(a.out_c0) + oc.max(1) - 1) / w64(a.cout_g);
    let channels_ok =
        if a.depthwise { oc + w64(a.cin_g) - 1 <= w64(a.in_c) } else { (last_group + 1) * w64(a.cin_g) <= w64(a.in_c) };
    ok(channels_ok, "a conv's groups read past the input channels")?;
    match a.pool {
        Some(p) => {
            ok(p.k_h > 0 && p.k_w > 0 && p.s_h > 0 && p.s_w > 0, "a fused pool's window or stride is zero")?;
            let fits = |o: u32, k: u32, s: u32, n: u64| o == 0 || w64(o - 1) * w64(s) + w64(k) <= n;
            ok(
                fits(a.out_h, p.k_h, p.s_h, ho) && fits(a.out_w, p.k_w, p.s_w, wo),
                "a fused pool's output is larger than its conv tile",
            )?;
            ok(in_l1(a.scratch, ho * wo * oc), "a fused pool's conv tile leaves L1")?;
        }
        None => ok(w64(a.out_h) == ho && w64(a.out_w) == wo, "a conv's output size is not its input's")?,
    }
    ok(in_l1(a.out, w64(a.out_h) * w64(a.out_w) * oc), "a conv's output tile leaves L1")?;
    // The plan's path and requantization mode, obeyed by the kernels: their preconditions.
    let taps32 = u32::try_from(taps).unwrap_or(u32::MAX);
    if a.uses_im2col {
        let groups = if a.cin_g == a.in_c && !a.depthwise { 1 } else { 0 };
        ok(abi::im2col_applies(groups, taps32), "an im2col conv is grouped or has more taps than 32-bit sums hold")?;
        ok(
            a.split != abi::CoreSplit::Grid || abi::grid_applies(a.im2col_columns()),
            "a grid split on a conv whose cores gather a fused pool's columns",
        )?;
        let layout = a.im2col_layout(team, u32::try_from(ho * wo).unwrap_or(u32::MAX));
        ok(a.im2col_bytes >= layout.bytes, "a conv's im2col buffer is smaller than its path needs")?;
        let parts =
            (a.im2col_core_bytes, a.im2col_weights.wrapping_sub(a.im2col), a.im2col_windows.wrapping_sub(a.im2col));
        ok(
            parts == (layout.per_core, layout.packed_weights, layout.windows),
            "a conv's im2col parts are not where the kernel ABI places them",
        )?;
        ok(in_l1(a.im2col, a.im2col_bytes.into()), "a conv's im2col buffer leaves L1")?;
    }
    let narrow32 = a.param_bytes == 4;
    match a.requant_mode {
        RequantMode::Narrow => ok(narrow32, "a narrow requantization without 32-bit parameters")?,
        RequantMode::Split => {
            ok(narrow32 && abi::shift_in_halves(a.rq.shift), "a split requantization outside its shifts")?
        }
        RequantMode::Window => ok(
            narrow32 && a.uses_im2col && abi::shift_in_halves(a.rq.shift),
            "a window requantization off the im2col path or outside its shifts",
        )?,
        RequantMode::Wide => {}
    }
    Ok(())
}

fn check_pool(a: &PoolArgs, l1: usize) -> Result<(), &'static str> {
    let ok = |cond: bool, what: &'static str| if cond { Ok(()) } else { Err(what) };
    let w64 = u64::from;
    ok(a.k_h > 0 && a.k_w > 0 && a.s_h > 0 && a.s_w > 0, "a pool's window or stride is zero")?;
    ok(a.rq.shift <= 63 && a.rq.lo <= a.rq.hi, "a pool's requantization is not a shift of at most 63 into lo..hi")?;
    let c = w64(a.in_c);
    ok(inside(w64(a.input), w64(a.in_h) * w64(a.in_w) * c, l1), "a pool's input tile leaves L1")?;
    ok(inside(w64(a.out), w64(a.out_h) * w64(a.out_w) * c, l1), "a pool's output tile leaves L1")?;
    // Without padding the windows are read without bounds tests: they must lie inside.
    let fits = |o: u32, k: u32, s: u32, n: u32| o == 0 || w64(o - 1) * w64(s) + w64(k) <= w64(n);
    let unpadded = !a.average && a.pads == [0; 4];
    ok(
        !unpadded || (fits(a.out_h, a.k_h, a.s_h, a.in_h) && fits(a.out_w, a.k_w, a.s_w, a.in_w)),
        "a pool's windows leave its input tile",
    )?;
    Ok(())
}
