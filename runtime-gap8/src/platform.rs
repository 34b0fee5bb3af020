//! What differs per target: where the memories are, how transfers move, how a kernel is forked
//! over the cluster cores, and the cycle counter. `Network` runs a plan on any `Platform`:
//! [`InTurn`] (memories the caller owns, cores run one after another: the host, bare metal),
//! [`crate::threads::Threads`] (the host, each core a thread), [`crate::pmsis::Pmsis`] (GAP8,
//! through the C platform layer over PMSIS).

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, Ordering};

use crate::args::{Addr, Copy3d, Level, Transfer};
use crate::shared::SharedL1;

/// A kernel's share on one core: `body(core, l1)`, L1 the view all the call's cores share.
pub type Body<'a> = &'a (dyn Fn(u32, &SharedL1<'_>) + Sync);

pub trait Platform {
    /// The cluster's L1 as the cores address it (at least the plan's bytes).
    fn l1(&mut self) -> &mut [u8];
    /// Runs `body(core, l1)` for cores `0 .. cores` and returns when all have finished.
    fn fork(&mut self, cores: u32, body: Body<'_>);
    /// Starts transfer `t`; `wait(t.id)` returns once it has landed.
    fn start(&mut self, t: &Transfer);
    fn wait(&mut self, id: u32);
    /// Copies between a level and a buffer (the frame, the output, constants, checksums).
    fn store(&mut self, at: Addr, bytes: &[u8]);
    fn load(&mut self, at: Addr, bytes: &mut [u8]);
    /// A free-running cycle count (0 where there is none).
    fn cycles(&self) -> u32;
    /// Bytes of each level the platform holds (L1, L2, L3), checked against the plan.
    fn sizes(&self) -> [usize; 3];
}

/// A level's bytes, as a `static` an emitted crate places (`#[link_section]` where the target's
/// linker script has one) and a platform takes once. Laid out as the bytes alone, so C code
/// can name it (`extern uint8_t fn_l2[]`).
#[repr(C, align(4))]
pub struct Memory<const N: usize> {
    bytes: UnsafeCell<[u8; N]>,
}

/// Whether a `Memory` was taken; apart from it, so the static is the bytes alone.
pub struct Taken(AtomicBool);

impl Taken {
    pub const fn new() -> Taken {
        Taken(AtomicBool::new(false))
    }
}

impl Default for Taken {
    fn default() -> Self {
        Taken::new()
    }
}

// SAFETY: the bytes are reached only through `take`, which hands out one `&mut` for the
// program's life (the `Taken` flag); C code reaching them through the symbol does so from the
// platform layer the Rust side calls, never at the same time.
#[allow(unsafe_code)]
unsafe impl<const N: usize> Sync for Memory<N> {}

impl<const N: usize> Memory<N> {
    pub const fn new(bytes: [u8; N]) -> Memory<N> {
        Memory { bytes: UnsafeCell::new(bytes) }
    }

    /// The bytes, the first time `taken` is asked; None after.
    #[allow(clippy::mut_from_ref)] // the `Taken` flag hands the one `&mut` out once
    pub fn take(&'static self, taken: &'static Taken) -> Option<&'static mut [u8]> {
        #[cfg(target_has_atomic = "8")]
        let first = !taken.0.swap(true, Ordering::AcqRel);
        // Targets without atomic swap (rv32imc, GAP8's cores) run this on one core, before any
        // fork: a load then a store is then the same.
        #[cfg(not(target_has_atomic = "8"))]
        let first = {
            let was = taken.0.load(Ordering::Acquire);
            taken.0.store(true, Ordering::Release);
            !was
        };
        if !first {
            return None;
        }
        // SAFETY: `taken` makes this the only reference to the bytes ever handed out.
        #[allow(unsafe_code)]
        Some(unsafe { &mut *self.bytes.get() })
    }

    /// The address of the bytes (for the C platform layer).
    pub fn as_ptr(&'static self) -> *mut u8 {
        self.bytes.get().cast()
    }
}

/// Memories the caller owns, transfers as immediate copies (a transfer is done when it starts:
/// the plan never touches bytes a transfer in flight uses), the cores one after another.
pub struct InTurn<'m> {
    pub l1: &'m mut [u8],
    pub l2: &'m mut [u8],
    pub l3: &'m mut [u8],
    pub counter: fn() -> u32,
}

/// No cycle counter.
pub fn no_counter() -> u32 {
    0
}

impl InTurn<'_> {
    fn level(&mut self, l: Level) -> &mut [u8] {
        match l {
            Level::L1 => &mut *self.l1,
            Level::L2 => &mut *self.l2,
            Level::L3 => &mut *self.l3,
        }
    }
}

impl Platform for InTurn<'_> {
    fn l1(&mut self) -> &mut [u8] {
        &mut *self.l1
    }

    fn fork(&mut self, cores: u32, body: Body<'_>) {
        let l1 = SharedL1::new(self.l1);
        for core in 0..cores.max(1) {
            body(core, &l1);
        }
    }

    fn start(&mut self, t: &Transfer) {
        let (s, d) = (t.src.level, t.dst.level);
        if s == d {
            copy3d_within(self.level(s), t.src.offset, t.dst.offset, &t.copy);
            return;
        }
        let (src, dst): (&[u8], &mut [u8]) = match (s, d) {
            (Level::L1, Level::L2) => (&*self.l1, &mut *self.l2),
            (Level::L1, Level::L3) => (&*self.l1, &mut *self.l3),
            (Level::L2, Level::L1) => (&*self.l2, &mut *self.l1),
            (Level::L2, Level::L3) => (&*self.l2, &mut *self.l3),
            (Level::L3, Level::L1) => (&*self.l3, &mut *self.l1),
            _ => (&*self.l3, &mut *self.l2),
        };
        copy3d(src, t.src.offset, dst, t.dst.offset, &t.copy);
    }

    fn wait(&mut self, _id: u32) {}

    fn store(&mut self, at: Addr, bytes: &[u8]) {
        let o = at.offset as usize;
        self.level(at.level)[o..o + bytes.len()].copy_from_slice(bytes);
    }

    fn load(&mut self, at: Addr, bytes: &mut [u8]) {
        let o = at.offset as usize;
        let n = bytes.len();
        bytes.copy_from_slice(&self.level(at.level)[o..o + n]);
    }

    fn cycles(&self) -> u32 {
        (self.counter)()
    }

    fn sizes(&self) -> [usize; 3] {
        [self.l1.len(), self.l2.len(), self.l3.len()]
    }
}

/// Run `i` of block `j` of a copy: its source and destination offsets.
fn runs(c: &Copy3d, src: u32, dst: u32) -> impl Iterator<Item = (usize, usize)> + '_ {
    (0..c.n2).flat_map(move |j| {
        (0..c.n1).map(move |i| {
            (
                (src + j * c.src_stride2 + i * c.src_stride1) as usize,
                (dst + j * c.dst_stride2 + i * c.dst_stride1) as usize,
            )
        })
    })
}

fn copy3d(src: &[u8], so: u32, dst: &mut [u8], d0: u32, c: &Copy3d) {
    let n = c.len as usize;
    for (s, d) in runs(c, so, d0) {
        dst[d..d + n].copy_from_slice(&src[s..s + n]);
    }
}

fn copy3d_within(mem: &mut [u8], so: u32, d0: u32, c: &Copy3d) {
    let n = c.len as usize;
    for (s, d) in runs(c, so, d0) {
        mem.copy_within(s..s + n, d);
    }
}
