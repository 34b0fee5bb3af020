//! The plan validator: whether a DeployPlan (typically read from a plan file) can run as it
//! says, checked without running it. Every address lies inside its level; the I/O block,
//! constants and buffers agree in size; live buffers do not overlap; and the steps, followed
//! in order, start only known transfers of bytes that were written, wait only for transfers in
//! flight, never touch bytes a transfer in flight uses, and give each kernel call inputs that
//! were written, inside L1, with the geometry its layer's kernel computes. It also proves the
//! kernels' preconditions (runtime-gap8's `abi`) from the plan's own bytes: the constants each
//! call reads are followed from their preloads through the transfers, so each requantization
//! mode is checked against the very κ, λ and weights its kernel will see, every clamp against
//! the output type, every scratch buffer against the size its path needs. An error names the
//! place (layer, step, buffer) and the address.

use std::collections::{BTreeMap, BTreeSet};

use frontnet_runtime_gap8::abi;

use crate::DType;
use crate::plan::{
    Addr, DeployPlan, Engine, Kernel, KernelCall, LayerPlan, Level, Region, RequantMode, Step, Transfer, WorkSplit,
};
use crate::ranges::Ranges;

/// A plan the validator accepted. Only [`validate`] makes one, so the backends and the lowering
/// that take it (as naga's backends take the `ModuleInfo` only its validator makes) rely on
/// every precondition above without checking any of their own.
#[derive(Clone, Copy, Debug)]
pub struct Valid<'p>(&'p DeployPlan);

impl<'p> Valid<'p> {
    pub fn plan(self) -> &'p DeployPlan {
        self.0
    }
}

impl std::ops::Deref for Valid<'_> {
    type Target = DeployPlan;

    fn deref(&self) -> &DeployPlan {
        self.0
    }
}

/// A plan the validator refuses: its first inconsistency, as a sentence naming its place
/// (layer, step, address or field) and what was expected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidPlan(pub String);

/// Checks `plan`; the first inconsistency found.
pub fn validate(plan: &DeployPlan) -> Result<Valid<'_>, InvalidPlan> {
    check(plan).map(|()| Valid(plan)).map_err(InvalidPlan)
}

fn check(plan: &DeployPlan) -> Result<(), String> {
    let mut c = Checker::new(plan)?;
    c.io()?;
    c.preloads()?;
    c.buffers()?;
    let cores = target_cores(plan)?;
    for (i, lp) in plan.layers.iter().enumerate() {
        layer(lp, cores).map_err(|e| format!("layer {i} '{}': {e}", lp.name))?;
    }
    c.steps("prologue", None, &plan.prologue)?;
    for (i, lp) in plan.layers.iter().enumerate() {
        c.steps(&format!("layer {i} '{}'", lp.name), Some(i), &lp.steps)?;
    }
    if let Some(f) = c.inflight.first() {
        return Err(format!("transfer {} is started but never waited for", f.id));
    }
    let out = c.span(plan.output, u64::from(plan.output_bytes));
    if let Some(a) = c.written_level(plan.output.level).first_uncovered(&out) {
        return Err(format!("the output at {} is not written by any layer (byte {a})", at(plan.output)));
    }
    Ok(())
}

fn level_name(l: Level) -> &'static str {
    match l {
        Level::L1 => "L1",
        Level::L2 => "L2",
        Level::L3 => "L3",
    }
}

fn at(a: Addr) -> String {
    format!("{}[{}]", level_name(a.level), a.offset)
}

struct InFlight {
    id: u32,
    src: Ranges,
    dst: Ranges,
    /// The bytes it moves and which of them are plan constants, in the order of `dst`'s runs.
    bytes: Vec<u8>,
    constant: Vec<bool>,
    dst_runs: Vec<(u64, u64)>,
}

/// A level's bytes as the validator follows them, in 4 KiB pages made on first write, so that
/// memory follows what a plan touches, not the sizes it claims.
#[derive(Default)]
struct Image {
    pages: BTreeMap<u64, Box<Page>>,
}

const PAGE: u64 = 4096;

struct Page {
    bytes: [u8; PAGE as usize],
    constant: [bool; PAGE as usize],
}

impl Image {
    /// The pieces of `start..end` within one page each: (page, offset in it, length).
    fn pieces(start: u64, end: u64) -> impl Iterator<Item = (u64, usize, usize)> {
        let mut a = start;
        std::iter::from_fn(move || {
            if a >= end {
                return None;
            }
            let (page, o) = (a / PAGE, a % PAGE);
            let n = (PAGE - o).min(end - a);
            a += n;
            Some((page, o as usize, n as usize))
        })
    }

    /// `bytes` at `at`, constants where `constant` says (all of them when None).
    fn write(&mut self, at: u64, bytes: &[u8], constant: Option<&[bool]>) {
        let mut i = 0;
        for (page, o, n) in Image::pieces(at, at + bytes.len() as u64) {
            let p = self
                .pages
                .entry(page)
                .or_insert_with(|| Box::new(Page { bytes: [0; PAGE as usize], constant: [false; PAGE as usize] }));
            p.bytes[o..o + n].copy_from_slice(&bytes[i..i + n]);
            match constant {
                Some(c) => p.constant[o..o + n].copy_from_slice(&c[i..i + n]),
                None => p.constant[o..o + n].fill(true),
            }
            i += n;
        }
    }

    /// Bytes `start..end` and whether each is a constant (untouched bytes: 0, not constant).
    fn read(&self, start: u64, end: u64) -> (Vec<u8>, Vec<bool>) {
        let n = end.saturating_sub(start) as usize;
        let (mut bytes, mut constant) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (page, o, n) in Image::pieces(start, end) {
            match self.pages.get(&page) {
                Some(p) => {
                    bytes.extend_from_slice(&p.bytes[o..o + n]);
                    constant.extend_from_slice(&p.constant[o..o + n]);
                }
                None => {
                    bytes.resize(bytes.len() + n, 0);
                    constant.resize(constant.len() + n, false);
                }
            }
        }
        (bytes, constant)
    }

    /// Bytes `start..end` no longer hold constants.
    fn clobber(&mut self, start: u64, end: u64) {
        for (page, o, n) in Image::pieces(start, end) {
            if let Some(p) = self.pages.get_mut(&page) {
                p.constant[o..o + n].fill(false);
            }
        }
    }
}

/// The cluster cores of the plan's target (its embedded target's `cores`, a whole number by type).
fn target_cores(plan: &DeployPlan) -> Result<u32, String> {
    match plan.target_file.figures.cores {
        0 => Err("target_file: 'cores' is 0; a target has at least one core".into()),
        n => Ok(n),
    }
}

struct Checker<'p> {
    plan: &'p DeployPlan,
    /// Bytes of L1, L2, L3 a plan may address.
    sizes: [u64; 3],
    written: [Ranges; 3],
    /// Each level's bytes as far as the plan determines them (its constants), and which bytes
    /// hold constants (preloads, and copies of them not since overwritten by a kernel).
    image: [Image; 3],
    inflight: Vec<InFlight>,
    started: BTreeSet<u32>,
}

fn index(l: Level) -> usize {
    match l {
        Level::L1 => 0,
        Level::L2 => 1,
        Level::L3 => 2,
    }
}

impl<'p> Checker<'p> {
    fn new(plan: &'p DeployPlan) -> Result<Checker<'p>, String> {
        let b = plan.budgets;
        if plan.layers.is_empty() {
            return Err("the plan has no layers".into());
        }
        for (name, v) in [
            ("cluster_dma_max_command_bytes", plan.max_command_bytes()),
            ("ram_max_command_bytes", plan.ram_max_command_bytes()),
        ] {
            if v == 0 || v % 4 != 0 {
                return Err(format!("target_file: {name} {v} is not a positive multiple of 4"));
            }
        }
        // The emitted code allocates `used` bytes of each level: everything must lie inside.
        let sizes = plan.used.map(u64::from);
        for (k, (used, budget)) in plan.used.iter().zip([b.l1, b.l2, b.l3]).enumerate() {
            if *used > budget {
                return Err(format!("uses {used} B of {}, more than its {budget} B budget", ["L1", "L2", "L3"][k]));
            }
        }
        let empty = |l| Ranges::new(l, Vec::new());
        Ok(Checker {
            plan,
            sizes,
            written: [empty(Level::L1), empty(Level::L2), empty(Level::L3)],
            image: [Image::default(), Image::default(), Image::default()],
            inflight: Vec::new(),
            started: BTreeSet::new(),
        })
    }

    fn span(&self, a: Addr, bytes: u64) -> Ranges {
        let start = u64::from(a.offset);
        Ranges::new(a.level, vec![(start, start + bytes)])
    }

    fn inside(&self, r: &Ranges, what: &str) -> Result<(), String> {
        let level = r.level.unwrap_or(Level::L1);
        let size = self.sizes[index(level)];
        if r.end() > size {
            return Err(format!(
                "{what} reaches {}[{}], beyond the {size} B the plan uses of it (`used`)",
                level_name(level),
                r.end() - 1
            ));
        }
        Ok(())
    }

    fn written_level(&self, l: Level) -> &Ranges {
        &self.written[index(l)]
    }

    fn write(&mut self, r: &Ranges) {
        let k = index(r.level.unwrap_or(Level::L1));
        self.written[k] = self.written[k].union(r);
    }

    /// A kernel's (or the caller's) write: whatever constants were there are gone.
    fn clobber(&mut self, r: &Ranges) {
        let k = index(r.level.unwrap_or(Level::L1));
        for &(s, e) in &r.spans {
            self.image[k].clobber(s, e);
        }
    }

    /// `count` little-endian signed values of `width` bytes at L1 `at`, all plan constants.
    fn constants(&self, what: &str, at: u32, count: u32, width: u32) -> Result<Vec<i64>, String> {
        let (start, end) = (u64::from(at), u64::from(at) + u64::from(count) * u64::from(width));
        let (bytes, constant) = self.image[0].read(start, end);
        if let Some(off) = constant.iter().position(|c| !c) {
            return Err(format!(
                "its {what} at L1[{}] is not a constant of the plan (no preload reaches it)",
                start + off as u64
            ));
        }
        Ok(bytes
            .chunks_exact(width as usize)
            .map(|b| {
                let mut v = [if b[b.len() - 1] & 0x80 != 0 { 0xff } else { 0 }; 8];
                v[..b.len()].copy_from_slice(b);
                i64::from_le_bytes(v)
            })
            .collect())
    }

    fn io(&mut self) -> Result<(), String> {
        let (p, io) = (self.plan, &self.plan.io);
        let count = |s: &[u32]| s.iter().fold(1u64, |n, &d| n.saturating_mul(u64::from(d)));
        if io.input_dtype.size_bytes() != 1 || u64::from(io.input_bytes) != count(&io.input_shape) {
            return Err(format!(
                "io: the input is {} B of {}, its shape {:?} holds {} one-byte values",
                io.input_bytes,
                io.input_dtype,
                io.input_shape,
                count(&io.input_shape)
            ));
        }
        let elem = io.output_dtype.size_bytes() as u64;
        if !matches!(elem, 1 | 4) || u64::from(io.output_count) != count(&io.output_shape) {
            return Err(format!(
                "io: {} outputs of {} do not fit shape {:?}",
                io.output_count, io.output_dtype, io.output_shape
            ));
        }
        if u64::from(p.output_bytes) != u64::from(io.output_count) * elem {
            return Err(format!("output_bytes {} is not {} outputs of {elem} B", p.output_bytes, io.output_count));
        }
        if let Some(d) = &io.dequantize {
            let last = io.output_shape.last().copied().unwrap_or(1) as usize;
            for (name, v) in [("scale", &d.scale), ("offset", &d.offset)] {
                if !(v.len() == 1 || v.len() == last) || v.iter().any(|x| !x.is_finite()) {
                    return Err(format!("io: dequantize {name} needs 1 or {last} finite values, has {}", v.len()));
                }
            }
        }
        if !io.heads.is_empty() {
            if !io.post.is_empty() || io.output_shape.len() != 1 {
                return Err(format!(
                    "io: output heads split a vector output (shape {:?}) and carry the post-processing ({} whole-output steps)",
                    io.output_shape,
                    io.post.len()
                ));
            }
            let mut names = BTreeSet::new();
            for h in &io.heads {
                if h.count == 0 || u64::from(h.start) + u64::from(h.count) > u64::from(io.output_count) {
                    return Err(format!(
                        "io: output '{}' takes values {}..{} of {}",
                        h.name,
                        h.start,
                        u64::from(h.start) + u64::from(h.count),
                        io.output_count
                    ));
                }
                if !names.insert(h.name.as_str()) {
                    return Err(format!("io: two outputs are named '{}'", h.name));
                }
            }
        }
        for (what, a, bytes) in [("input", p.input, io.input_bytes), ("output", p.output, p.output_bytes)] {
            if a.level == Level::L1 {
                return Err(format!("io: the {what} is in L1; it must be in L2 or L3"));
            }
            self.inside(&self.span(a, u64::from(bytes)), &format!("io: the {what} at {}", at(a)))?;
        }
        let input = self.span(p.input, u64::from(io.input_bytes));
        self.write(&input);
        Ok(())
    }

    fn preloads(&mut self) -> Result<(), String> {
        let mut placed: Vec<(Ranges, &str)> = Vec::new();
        for pre in &self.plan.preloads {
            let what = format!("preload '{}' at {}", pre.tensor, at(pre.addr));
            if !matches!(pre.elem_bytes, 1 | 4 | 8) || pre.bytes.len() % pre.elem_bytes as usize != 0 {
                return Err(format!("{what}: {} B are not whole {}-byte elements", pre.bytes.len(), pre.elem_bytes));
            }
            let r = self.span(pre.addr, pre.bytes.len() as u64);
            self.inside(&r, &what)?;
            if let Some((_, other)) = placed.iter().find(|(o, _)| o.overlap(&r).is_some()) {
                return Err(format!("{what} overlaps preload '{other}'"));
            }
            self.write(&r);
            let (k, start) = (index(pre.addr.level), pre.addr.offset as usize);
            self.image[k].write(start as u64, &pre.bytes, None);
            placed.push((r, &pre.tensor));
        }
        // A buffer of constants is copied whole: the few bytes that align each preload's end to
        // a word are its zero padding. A larger gap is bytes nothing wrote (a missing preload).
        for buf in &self.plan.buffers {
            let r = self.span(buf.addr, u64::from(buf.bytes));
            if !placed.iter().any(|(p, _)| p.overlap(&r).is_some()) {
                continue;
            }
            let k = index(buf.addr.level);
            for (p, _) in &placed {
                let end = p.end();
                let pad_end = end.next_multiple_of(4).min(r.end());
                if p.level == r.level && end >= r.spans[0].0 && end < pad_end {
                    // Only the padding no preload holds.
                    let pad = Ranges::new(buf.addr.level, vec![(end, pad_end)]).subtract(&self.written[k]);
                    for &(s, e) in &pad.spans {
                        self.image[k].write(s, &vec![0; (e - s) as usize], None);
                    }
                    self.write(&pad);
                }
            }
        }
        Ok(())
    }

    /// Buffers lie inside their level, and two that are live at once do not share a byte.
    fn buffers(&self) -> Result<(), String> {
        let plan = self.plan;
        let n = plan.layers.len();
        // Live layers of an activation: from the layer writing it (the input: before the first)
        // to the last reading it (the output: to the end). Weight blocks: always.
        for lp in &plan.layers {
            for (what, &b) in lp
                .l2
                .input_buffers
                .iter()
                .map(|b| ("input_buffers", b))
                .chain([("output_buffer", &lp.l2.output_buffer)])
            {
                if plan.buffer(b).is_none() {
                    return Err(format!(
                        "layer '{}': {what} names buffer {b}; the plan has {} buffers",
                        lp.name,
                        plan.buffers.len()
                    ));
                }
            }
        }
        let mut live: BTreeMap<u32, (usize, usize)> = BTreeMap::new();
        for (i, lp) in plan.layers.iter().enumerate() {
            for &b in &lp.l2.input_buffers {
                live.entry(b).and_modify(|r| r.1 = r.1.max(i + 1)).or_insert((0, i + 1));
            }
            live.entry(lp.l2.output_buffer).and_modify(|r| r.1 = r.1.max(i + 1)).or_insert((i + 1, i + 1));
        }
        if let Some(last) = plan.layers.last() {
            live.entry(last.l2.output_buffer).and_modify(|r| r.1 = n + 1);
        }
        let mut names = BTreeSet::new();
        let mut spans = Vec::new();
        for (index, b) in plan.buffers.iter().enumerate() {
            if !names.insert(b.name.as_str()) {
                return Err(format!("buffer '{}' is listed twice", b.name));
            }
            let r = self.span(b.addr, u64::from(b.bytes));
            self.inside(&r, &format!("buffer '{}' at {}", b.name, at(b.addr)))?;
            spans.push((b, r, live.get(&(index as u32)).copied().unwrap_or((0, n + 1))));
        }
        for (i, (a, ra, la)) in spans.iter().enumerate() {
            for (b, rb, lb) in &spans[i + 1..] {
                if la.0 <= lb.1
                    && lb.0 <= la.1
                    && let Some(x) = ra.overlap(rb)
                {
                    return Err(format!(
                        "buffers '{}' and '{}' share {}[{x}] while both are live",
                        a.name,
                        b.name,
                        level_name(a.addr.level)
                    ));
                }
            }
        }
        // Each layer's output buffer holds exactly its output (the checksums are taken over it),
        // and the network's output is the last layer's buffer, as every reader takes it.
        for lp in &plan.layers {
            let count = lp.output.shape.iter().fold(1u64, |n, &d| n.saturating_mul(u64::from(d)));
            let bytes = count.saturating_mul(lp.output.dtype.size_bytes() as u64);
            if let Some(b) = plan.buffer(lp.l2.output_buffer)
                && u64::from(b.bytes) != bytes
            {
                return Err(format!(
                    "layer '{}': its output buffer '{}' holds {} B, the output {:?} of {} is {bytes} B",
                    lp.name, b.name, b.bytes, lp.output.shape, lp.output.dtype
                ));
            }
        }
        if let Some(last) = plan.layers.last()
            && let Some(b) = plan.buffer(last.l2.output_buffer)
            && (b.addr != plan.output || b.bytes != plan.output_bytes)
        {
            return Err(format!(
                "the output at {} ({} B) is not the last layer's buffer '{}' at {} ({} B)",
                at(plan.output),
                plan.output_bytes,
                b.name,
                at(b.addr),
                b.bytes
            ));
        }
        let input = plan.buffers.iter().position(|b| b.name == plan.io.input_name).map(|i| i as u32);
        // Each layer reads the network's input or what an earlier layer wrote.
        for (i, lp) in plan.layers.iter().enumerate() {
            for &b in &lp.l2.input_buffers {
                if Some(b) != input && !plan.layers[..i].iter().any(|p| p.l2.output_buffer == b) {
                    return Err(format!(
                        "layer '{}' reads buffer {b} ('{}'), which is neither the input nor an earlier layer's output",
                        lp.name,
                        plan.buffer_name(b)
                    ));
                }
            }
        }
        if let Some(b) = input.and_then(|i| plan.buffer(i))
            && (b.addr != plan.input || b.bytes != plan.io.input_bytes)
        {
            return Err(format!(
                "the input at {} ({} B) is not its buffer '{}' at {} ({} B)",
                at(plan.input),
                plan.io.input_bytes,
                b.name,
                at(b.addr),
                b.bytes
            ));
        }
        Ok(())
    }

    fn steps(&mut self, place: &str, layer: Option<usize>, steps: &[Step]) -> Result<(), String> {
        for (k, s) in steps.iter().enumerate() {
            let r = match s {
                Step::Start(t) => self.start(t),
                Step::Wait(id) => self.wait(*id),
                Step::Kernel(call) => match layer {
                    Some(i) => self.kernel(i, call),
                    None => Err("a kernel call outside a layer".into()),
                },
            };
            r.map_err(|e| format!("{place}, step {k}: {e}"))?;
        }
        Ok(())
    }

    fn start(&mut self, t: &Transfer) -> Result<(), String> {
        let what = format!("transfer {}", t.id);
        if !self.started.insert(t.id) {
            return Err(format!("{what} is started twice (ids are unique within a plan)"));
        }
        match (t.engine, t.src.level, t.dst.level) {
            (Engine::ClusterDma, Level::L2, Level::L1)
            | (Engine::ClusterDma, Level::L1, Level::L2)
            | (Engine::MicroDma, Level::L3, Level::L2)
            | (Engine::MicroDma, Level::L2, Level::L3) => {}
            (e, s, d) => return Err(format!("{what}: the {e:?} cannot copy {} to {}", level_name(s), level_name(d))),
        }
        let c = &t.copy;
        if c.n1 == 0 || c.n2 == 0 || c.len == 0 {
            return Err(format!("{what}: a copy of {} × {} runs of {} B", c.n1, c.n2, c.len));
        }
        // Bounds first, in arithmetic: the runs' list is only built for a copy that fits.
        for (a, side) in [(t.src, true), (t.dst, false)] {
            let (s1, s2) = if side { (c.src_stride1, c.src_stride2) } else { (c.dst_stride1, c.dst_stride2) };
            let last = u64::from(a.offset)
                + u64::from(c.n2 - 1) * u64::from(s2)
                + u64::from(c.n1 - 1) * u64::from(s1)
                + u64::from(c.len);
            let size = self.sizes[index(a.level)];
            if last > size || c.bytes() > size {
                let dir = if side { "from" } else { "to" };
                return Err(format!(
                    "{what} {dir} {}: {} B in {} × {} runs reach {}[{}], beyond the {size} B the plan uses of it (`used`)",
                    at(a),
                    c.bytes(),
                    c.n1,
                    c.n2,
                    level_name(a.level),
                    last.max(c.bytes()) - 1
                ));
            }
        }
        let src = Ranges::of_copy(t.src, c, true);
        let dst = Ranges::of_copy(t.dst, c, false);
        self.inside(&src, &format!("{what} from {}", at(t.src)))?;
        self.inside(&dst, &format!("{what} to {}", at(t.dst)))?;
        if src.spans.iter().map(|s| s.1 - s.0).sum::<u64>() != c.bytes()
            || dst.spans.iter().map(|s| s.1 - s.0).sum::<u64>() != c.bytes()
        {
            return Err(format!("{what}: its runs overlap each other"));
        }
        if let Some(a) = self.written_level(t.src.level).first_uncovered(&src) {
            return Err(format!("{what} reads {}[{a}], which nothing has written", level_name(t.src.level)));
        }
        for f in &self.inflight {
            if let Some(a) = dst.overlap(&f.dst).or(dst.overlap(&f.src)).or(src.overlap(&f.dst)) {
                return Err(format!(
                    "{what} touches {}[{a}] while transfer {} is in flight",
                    level_name(dst.level.unwrap_or(Level::L1)),
                    f.id
                ));
            }
        }
        // The bytes as they are now (nothing may write them while in flight), run by run.
        let runs = |a: Addr, src_side: bool| {
            let (s1, s2) = if src_side { (c.src_stride1, c.src_stride2) } else { (c.dst_stride1, c.dst_stride2) };
            let base = u64::from(a.offset);
            (0..u64::from(c.n2))
                .flat_map(move |j| (0..u64::from(c.n1)).map(move |i| base + j * u64::from(s2) + i * u64::from(s1)))
                .map(|start| (start, start + u64::from(c.len)))
                .collect::<Vec<_>>()
        };
        let k = index(t.src.level);
        let (mut bytes, mut constant) = (Vec::with_capacity(c.bytes() as usize), Vec::new());
        for (s, e) in runs(t.src, true) {
            let (b, c) = self.image[k].read(s, e);
            bytes.extend_from_slice(&b);
            constant.extend_from_slice(&c);
        }
        let dst_runs = runs(t.dst, false);
        self.inflight.push(InFlight { id: t.id, src, dst, bytes, constant, dst_runs });
        Ok(())
    }

    fn wait(&mut self, id: u32) -> Result<(), String> {
        let pos = self
            .inflight
            .iter()
            .position(|f| f.id == id)
            .ok_or_else(|| format!("waits for transfer {id}, which is not in flight"))?;
        let f = self.inflight.remove(pos);
        self.write(&f.dst);
        let k = index(f.dst.level.unwrap_or(Level::L1));
        let mut at = 0usize;
        for (s, e) in &f.dst_runs {
            let (s, n) = (*s as usize, (e - s) as usize);
            self.image[k].write(s as u64, &f.bytes[at..at + n], Some(&f.constant[at..at + n]));
            at += n;
        }
        Ok(())
    }

    fn kernel(&mut self, i: usize, call: &KernelCall) -> Result<(), String> {
        let lp = &self.plan.layers[i];
        let tile = format!("tile {}", call.tile);
        if call.layer as usize != i {
            return Err(format!("{tile}: a kernel call of layer {} inside layer {i}", call.layer));
        }
        geometry(lp, call).map_err(|e| format!("{tile}: {e}"))?;
        let span = |a: u32, n: u64| Ranges::new(Level::L1, vec![(u64::from(a), u64::from(a) + n)]);
        let out_elem = lp.output.dtype.size_bytes() as u64;
        let mut reads: Vec<(&str, Ranges)> =
            call.in_addr.iter().map(|&a| ("input", span(a, u64::from(call.input.bytes())))).collect();
        let wpc = match &lp.kernel {
            Kernel::Conv(c) => c.weights_per_channel,
            Kernel::Linear(l) => l.inputs,
            _ => 0,
        };
        let params = u64::from(call.out.c) * u64::from(lp.param_bytes);
        // What the kernel reads must be there: a conv's weights, κ and λ, a linear layer's weights.
        let needed: &[(&str, Option<u32>)] = match &lp.kernel {
            Kernel::Conv(_) => {
                &[("weights", call.weights_addr), ("kappa", call.kappa_addr), ("lambda", call.lambda_addr)]
            }
            Kernel::Linear(_) => &[("weights", call.weights_addr)],
            _ => &[],
        };
        if let Some((name, _)) = needed.iter().find(|(_, a)| a.is_none()) {
            return Err(format!("{tile}: the kernel reads its {name}, and the call gives it no L1 address"));
        }
        for (name, a, n) in [
            ("weights", call.weights_addr, u64::from(call.out.c) * u64::from(wpc)),
            ("kappa", call.kappa_addr, params),
            ("lambda", call.lambda_addr, params),
        ] {
            if let Some(a) = a {
                reads.push((name, span(a, n)));
            }
        }
        let mut writes = vec![("output", span(call.out_addr, u64::from(call.out.bytes()) * out_elem))];
        if let Some(a) = call.scratch_addr {
            let k = &lp.kernel;
            let (p, r) = (call.pads, call.input);
            let bytes = k
                .conv_extent(0, r.h, p[0].saturating_add(p[2]))
                .saturating_mul(k.conv_extent(1, r.w, p[1].saturating_add(p[3])))
                .saturating_mul(call.out.c);
            writes.push(("scratch", span(a, u64::from(bytes))));
        }
        if let Some(a) = call.im2col_addr {
            writes.push(("im2col", span(a, u64::from(call.im2col_bytes))));
        }
        for (name, r) in reads.iter().chain(&writes) {
            self.inside(r, &format!("{tile}: its {name}"))?;
        }
        for f in &self.inflight {
            for (name, r) in &reads {
                if let Some(a) = r.overlap(&f.dst) {
                    return Err(format!(
                        "{tile}: the kernel reads its {name} at L1[{a}] before transfer {} lands",
                        f.id
                    ));
                }
            }
            for (name, w) in &writes {
                if let Some(a) = w.overlap(&f.dst).or(w.overlap(&f.src)) {
                    return Err(format!(
                        "{tile}: the kernel writes its {name} at L1[{a}] while transfer {} uses it",
                        f.id
                    ));
                }
            }
        }
        for (name, r) in &reads {
            if let Some(a) = self.written[0].first_uncovered(r) {
                return Err(format!("{tile}: the kernel reads its {name} at L1[{a}], which nothing has written"));
            }
        }
        // The kernels write as they go: a write into bytes the call reads would change its own
        // operands (the cores' order would decide the result).
        for (i, (w_name, w)) in writes.iter().enumerate() {
            for (r_name, r) in reads.iter().chain(&writes[i + 1..]) {
                if let Some(a) = w.overlap(r) {
                    return Err(format!("{tile}: the kernel writes its {w_name} over its {r_name} at L1[{a}]"));
                }
            }
        }
        self.preconditions(lp, call).map_err(|e| format!("{tile}: {e}"))?;
        for (name, w) in &writes {
            self.clobber(w);
            if *name == "output" {
                self.write(w);
            } else {
                // Scratch (im2col columns, a fused pool's conv tile) is the kernel's own: what
                // it holds afterwards depends on the build's path, so nothing may read it.
                self.written[0] = self.written[0].subtract(w);
            }
        }
        Ok(())
    }

    /// The kernel ABI's preconditions of one call, proved on the constants it reads: the
    /// requantization mode the plan chose computes every output exactly, the accumulators
    /// stay within what the kernels hold, the im2col path applies and has its buffer.
    fn preconditions(&self, lp: &LayerPlan, call: &KernelCall) -> Result<(), String> {
        // The kernels read activations as unsigned bytes.
        let (x_lo, x_hi) = (0i64, 255i64);
        let (oc, pb) = (call.out.c, lp.param_bytes);
        let at = |a: Option<u32>| a.unwrap_or(0);
        match &lp.kernel {
            Kernel::Conv(c) => {
                let taps = c.weights_per_channel;
                let weights = self.constants("weights", at(call.weights_addr), oc.saturating_mul(taps), 1)?;
                let kappa = self.constants("kappa", at(call.kappa_addr), oc, pb)?;
                let lambda = self.constants("lambda", at(call.lambda_addr), oc, pb)?;
                let (r, mode) = (&c.requant, lp.requant);
                let (words, halves) = (pb == 4, abi::shift_in_halves(r.shift));
                let mode_ok = match mode {
                    RequantMode::Narrow => words,
                    RequantMode::Split => words && halves,
                    RequantMode::Window => words && halves && c.im2col,
                    RequantMode::Wide => true,
                };
                if !mode_ok {
                    return Err(format!(
                        "the {mode:?} requantization needs 4-byte κ and λ{}, the layer has {pb}-byte ones, shift {}{}",
                        if matches!(mode, RequantMode::Narrow) { "" } else { ", a shift of 1 to 31" },
                        r.shift,
                        if matches!(mode, RequantMode::Window) && !c.im2col { " and no im2col path" } else { "" }
                    ));
                }
                for co in 0..oc as usize {
                    let row = &weights[co * taps as usize..(co + 1) * taps as usize];
                    let acc = abi::accumulator_range(row.iter().copied(), x_lo, x_hi);
                    let (k, l) = (kappa[co], lambda[co]);
                    let exact = match mode {
                        RequantMode::Narrow => abi::affine_fits_i32(k, l, acc),
                        RequantMode::Window => abi::window_fits(k, l, r.min, r.max, r.shift),
                        RequantMode::Split | RequantMode::Wide => abi::affine_fits_i64(k, l, acc),
                    };
                    if !exact {
                        return Err(format!(
                            "output channel {}: κ {k}, λ {l} (accumulator {}..={}, shift {}, clamp [{}, {}]) are outside what the {mode:?} requantization computes exactly",
                            u64::from(call.out.c0) + co as u64,
                            acc.0,
                            acc.1,
                            r.shift,
                            r.min,
                            r.max
                        ));
                    }
                }
                if c.im2col {
                    if !abi::im2col_applies(c.groups, taps) {
                        return Err(format!(
                            "the im2col path needs one group and at most {} taps, the conv has {} groups of {taps}",
                            abi::MAX_EXACT_TERMS,
                            c.groups
                        ));
                    }
                    let each = c.im2col_columns();
                    if call.split == WorkSplit::Grid && !abi::grid_applies(each) {
                        return Err(format!(
                            "a Grid split shares pixel pairs' columns; the fused pool's cores gather {each} columns each"
                        ));
                    }
                    let (i, p) = (&call.input, call.pads);
                    let pixels = lp
                        .kernel
                        .conv_extent(0, i.h, p[0].saturating_add(p[2]))
                        .saturating_mul(lp.kernel.conv_extent(1, i.w, p[1].saturating_add(p[3])));
                    let columns = abi::columns_of(call.split.core_split(), lp.cores, each, pixels);
                    let need = abi::im2col_layout(taps, columns, oc, mode == RequantMode::Window).bytes;
                    if call.im2col_addr.is_none() || call.im2col_bytes < need {
                        let whose = match columns {
                            abi::Columns::Shared { pixels } => format!("shared by {pixels} pixels"),
                            abi::Columns::PerCore { cores, .. } => format!("on {cores} cores"),
                        };
                        return Err(format!(
                            "its im2col buffer holds {} B; the im2col path of {oc} channels {whose} needs {need} B",
                            call.im2col_bytes
                        ));
                    }
                }
            }
            Kernel::Linear(l) => {
                let n = l.inputs;
                let weights = self.constants("weights", at(call.weights_addr), oc.saturating_mul(n), 1)?;
                let bias = match call.lambda_addr {
                    Some(a) => self.constants("bias", a, oc, pb)?,
                    None => vec![0; oc as usize],
                };
                for (o, b) in bias.iter().enumerate() {
                    let row = &weights[o * n as usize..(o + 1) * n as usize];
                    let acc = abi::accumulator_range(row.iter().copied(), x_lo, x_hi);
                    if !abi::affine_fits_i32(1, *b, acc) {
                        return Err(format!(
                            "output {}: the accumulator {}..={} plus bias {b} leaves int32",
                            u64::from(call.out.c0) + o as u64,
                            acc.0,
                            acc.1
                        ));
                    }
                    let acc = (acc.0 + i128::from(*b), acc.1 + i128::from(*b));
                    if let Some(f) = &l.fused
                        && !abi::affine_fits_i64(f.mul, f.add, acc)
                    {
                        return Err(format!(
                            "output {}: the fused requantization's {}·acc + {} overflows 64 bits",
                            u64::from(call.out.c0) + o as u64,
                            f.mul,
                            f.add
                        ));
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// A layer's own consistency: its kernel's attributes against its shapes and the target.
fn layer(lp: &LayerPlan, target_cores: u32) -> Result<(), String> {
    let [_, _, cin] = lp.in_shape;
    let cout = lp.out_shape[2];
    if lp.tiles == 0 || lp.cores == 0 || lp.tile.h == 0 || lp.tile.w == 0 || lp.tile.c == 0 {
        return Err(format!("{} tiles of {:?} on {} cores", lp.tiles, lp.tile, lp.cores));
    }
    if lp.cores > target_cores {
        return Err(format!("runs on {} cores; the target has {target_cores}", lp.cores));
    }
    // One name per layer: every reader (report, executor, emitted code) names it by `name`,
    // and the golden interpreter names its output by `output.node`.
    if lp.name != lp.output.node || lp.nodes.last() != Some(&lp.name) {
        return Err(format!(
            "its name is not its output's node '{}', the last of its nodes {:?} (one name per layer)",
            lp.output.node, lp.nodes
        ));
    }
    // What the kernel writes: bytes clamped into the output type, or a linear layer's int32.
    let int32_out = matches!(&lp.kernel, Kernel::Linear(l) if l.fused.is_none());
    let out_ok =
        if int32_out { lp.output.dtype == DType::I32 } else { matches!(lp.output.dtype, DType::U8 | DType::I8) };
    if !out_ok {
        return Err(format!(
            "its kernel writes {}, the output is {}",
            if int32_out { "int32 (a linear layer without a fused requantization)" } else { "bytes" },
            lp.output.dtype
        ));
    }
    // κ, λ and biases are int32 or int64 (the tiler never plans narrower ones).
    if !matches!(lp.param_bytes, 4 | 8) {
        return Err(format!("param_bytes {} is not 4 or 8", lp.param_bytes));
    }
    let count = |s: &[u32]| s.iter().fold(1u64, |n, &d| n.saturating_mul(u64::from(d)));
    if count(&lp.output.shape) != count(&lp.out_shape) {
        return Err(format!(
            "output shape {:?} does not hold the {:?} the layer writes",
            lp.output.shape, lp.out_shape
        ));
    }
    let inputs = if matches!(lp.kernel, Kernel::Add(_)) { 2 } else { 1 };
    if lp.l2.input_buffers.len() != inputs {
        return Err(format!("{} input buffers for a kernel of {inputs}", lp.l2.input_buffers.len()));
    }
    let requants: Vec<&crate::Requant> = match &lp.kernel {
        Kernel::Conv(c) => {
            let dims = c.kernel.iter().chain(&c.stride).chain(&c.dilation);
            if dims.clone().any(|&d| d == 0) || c.groups == 0 {
                return Err(format!(
                    "conv kernel {:?} stride {:?} dilation {:?} groups {}",
                    c.kernel, c.stride, c.dilation, c.groups
                ));
            }
            let wide = |a: u32, b: u32| u64::from(a) * u64::from(b);
            if wide(c.cin_per_group, c.groups) != u64::from(cin) || wide(c.cout_per_group, c.groups) != u64::from(cout)
            {
                return Err(format!(
                    "{} groups of {} → {} channels do not make {cin} → {cout}",
                    c.groups, c.cin_per_group, c.cout_per_group
                ));
            }
            if u64::from(c.weights_per_channel) != wide(c.kernel[0], c.kernel[1]) * u64::from(c.cin_per_group) {
                return Err(format!(
                    "{} weights per channel for a {:?} window of {} channels",
                    c.weights_per_channel, c.kernel, c.cin_per_group
                ));
            }
            if c.depthwise && (c.cin_per_group != 1 || c.groups != cout) || c.im2col && c.groups != 1 {
                return Err("a depthwise or im2col flag that its groups contradict".into());
            }
            if let Some(p) = &c.pool
                && p.kernel.iter().chain(&p.stride).any(|&d| d == 0)
            {
                return Err(format!("fused pool window {:?} stride {:?}", p.kernel, p.stride));
            }
            vec![&c.requant]
        }
        Kernel::MaxPool(p) => {
            if p.kernel.iter().chain(&p.stride).any(|&d| d == 0) || cin != cout {
                return Err(format!("pool window {:?} stride {:?} over {cin} → {cout} channels", p.kernel, p.stride));
            }
            vec![]
        }
        Kernel::AvgPool(a) => {
            let p = &a.window;
            if p.kernel.iter().chain(&p.stride).any(|&d| d == 0) || cin != cout {
                return Err(format!("pool window {:?} stride {:?} over {cin} → {cout} channels", p.kernel, p.stride));
            }
            let taps = i128::from(p.kernel[0]) * i128::from(p.kernel[1]);
            if 255 * taps * i128::from(a.mul).abs() + i128::from(a.add).abs() > i128::from(i64::MAX) {
                return Err(format!("average pool mul {} add {} overflows 64 bits", a.mul, a.add));
            }
            vec![&a.requant]
        }
        Kernel::Add(a) => {
            // The kernels compute in 64 bits: each stage's extremes must fit.
            let sum = 255 * (i128::from(a.mul_a).abs() + i128::from(a.mul_b).abs());
            let first = i128::from(a.requant.min).abs().max(i128::from(a.requant.max).abs());
            let second = a.then.as_ref().map_or(0, |t| first * i128::from(t.mul).abs() + i128::from(t.add).abs());
            if sum > i128::from(i64::MAX) || second > i128::from(i64::MAX) {
                return Err(format!(
                    "add multipliers {} and {} (then {:?}) overflow 64 bits",
                    a.mul_a, a.mul_b, a.then
                ));
            }
            std::iter::once(&a.requant).chain(a.then.iter().map(|t| &t.requant)).collect()
        }
        Kernel::Requant(r) => {
            if 255 * i128::from(r.mul).abs() + i128::from(r.add).abs() > i128::from(i64::MAX) {
                return Err(format!("requantization mul {} add {} overflows 64 bits", r.mul, r.add));
            }
            vec![&r.requant]
        }
        Kernel::Linear(l) => {
            if Some(l.inputs) != lp.in_shape.iter().try_fold(1u32, |n, &d| n.checked_mul(d)) {
                return Err(format!("{} inputs for an input of {:?}", l.inputs, lp.in_shape));
            }
            l.fused.iter().map(|f| &f.requant).collect()
        }
    };
    for r in &requants {
        if r.shift > 63 || r.min > r.max {
            return Err(format!("requantization shift {} to [{}, {}]", r.shift, r.min, r.max));
        }
    }
    // The last requantization writes the output byte: its clamp must lie in the output type.
    if let (Some(last), Some((lo, hi))) = (requants.last(), lp.output.dtype.int_range())
        && !int32_out
        && (last.min < lo || last.max > hi)
    {
        return Err(format!(
            "clamp [{}, {}] leaves the output's {} range [{lo}, {hi}]",
            last.min, last.max, lp.output.dtype
        ));
    }
    Ok(())
}

fn within(r: &Region, shape: [u32; 3]) -> bool {
    let fits = |o: u32, n: u32, total: u32| u64::from(o) + u64::from(n) <= u64::from(total) && n > 0;
    fits(r.h0, r.h, shape[0]) && fits(r.w0, r.w, shape[1]) && fits(r.c0, r.c, shape[2])
}

/// A kernel call's regions against the layer's shapes and what its kernel computes.
fn geometry(lp: &LayerPlan, call: &KernelCall) -> Result<(), String> {
    let (o, x, p) = (&call.out, &call.input, call.pads);
    if !within(o, lp.out_shape) {
        return Err(format!("output region {o:?} leaves the layer's {:?}", lp.out_shape));
    }
    if !within(x, lp.in_shape) {
        return Err(format!("input region {x:?} leaves the layer's {:?}", lp.in_shape));
    }
    let inputs = if matches!(lp.kernel, Kernel::Add(_)) { 2 } else { 1 };
    if call.in_addr.len() != inputs {
        return Err(format!("{} input addresses for a kernel of {inputs}", call.in_addr.len()));
    }
    let window =
        |n: u32, pad: u32, k: u32, s: u32| n.saturating_add(pad).checked_sub(k).map_or(0, |v| v / s.max(1) + 1);
    let (h, w) = match &lp.kernel {
        Kernel::Conv(c) => {
            let (ho, wo) = (
                lp.kernel.conv_extent(0, x.h, p[0].saturating_add(p[2])),
                lp.kernel.conv_extent(1, x.w, p[1].saturating_add(p[3])),
            );
            match &c.pool {
                Some(q) => (window(ho, 0, q.kernel[0], q.stride[0]), window(wo, 0, q.kernel[1], q.stride[1])),
                None => (ho, wo),
            }
        }
        Kernel::MaxPool(q) | Kernel::AvgPool(crate::plan::AvgPoolKernel { window: q, .. }) => (
            window(x.h, p[0].saturating_add(p[2]), q.kernel[0], q.stride[0]),
            window(x.w, p[1].saturating_add(p[3]), q.kernel[1], q.stride[1]),
        ),
        Kernel::Add(_) | Kernel::Requant(_) => (x.h, x.w),
        Kernel::Linear(_) => (1, 1),
    };
    if (h, w) != (o.h, o.w) {
        return Err(format!(
            "its input {}x{} (pads {p:?}) gives {h}x{w} outputs, the call writes {}x{}",
            x.h, x.w, o.h, o.w
        ));
    }
    // The input channels each output channel reads: its own (element-wise, pools, depthwise),
    // its groups' (a grouped conv), or all of them (a dense conv, a linear layer).
    let (c0, c) = match &lp.kernel {
        Kernel::Add(_) | Kernel::Requant(_) | Kernel::MaxPool(_) | Kernel::AvgPool(_) => (o.c0, o.c),
        Kernel::Conv(k) if k.depthwise => (o.c0, o.c),
        Kernel::Conv(k) => {
            let per = k.cout_per_group.max(1);
            let (g0, g1) = (o.c0 / per, o.c0.saturating_add(o.c).div_ceil(per));
            (g0.saturating_mul(k.cin_per_group), (g1 - g0).saturating_mul(k.cin_per_group))
        }
        Kernel::Linear(_) => (0, lp.in_shape[2]),
    };
    if (x.c0, x.c) != (c0, c) {
        return Err(format!(
            "output channels {}..{} read input channels {c0}..{}, the call reads {}..{}",
            o.c0,
            o.c0.saturating_add(o.c),
            c0.saturating_add(c),
            x.c0,
            x.c0.saturating_add(x.c)
        ));
    }
    Ok(())
}
