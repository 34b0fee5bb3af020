//! GAP8 through PMSIS (feature `pmsis`): the platform calls the C platform layer
//! `c/fn_pmsis.c` over FFI, which issues `pi_cl_dma_cmd` / `pi_cl_dma_cmd_2d` for L2↔L1,
//! `pi_cl_ram_read` / `pi_cl_ram_write` for L3↔L2, `pi_cl_team_fork` over the cores and reads
//! the cycle counter. The same layer the C backend's network runs on, so both backends move
//! data the same way; `network_gap8.c` opens the cluster, allocates L1 and the HyperRAM area.

use core::ffi::c_void;

use crate::args::{Addr, Copy3d, Transfer};
use crate::platform::{Body, Platform};
use crate::shared::SharedL1;

// SAFETY: the declarations match c/fn_runtime.h and c/fn_pmsis.c (fn_copy3d is `Copy3d`,
// repr(C)); `abort` is the C library's.
#[allow(unsafe_code)]
unsafe extern "C" {
    fn fn_memory(level: i32) -> *mut u8;
    fn fn_dma_start(id: u32, src_level: i32, src: u32, dst_level: i32, dst: u32, copy: *const Copy3d);
    fn fn_dma_wait(id: u32);
    fn fn_store(level: i32, offset: u32, src: *const c_void, bytes: u32);
    fn fn_load(level: i32, offset: u32, dst: *mut c_void, bytes: u32);
    fn fn_parallel(cores: u32, body: extern "C" fn(*mut c_void), arg: *mut c_void);
    fn fn_core_id() -> u32;
    fn fn_cycles() -> u32;
    #[cfg(target_os = "none")]
    fn abort() -> !;
}

/// The cluster as PMSIS has it: L1 the area network_gap8.c allocated (`l1_bytes` of it).
pub struct Pmsis {
    l1: *mut u8,
    l1_bytes: usize,
    l2_bytes: usize,
    l3_bytes: usize,
}

impl Pmsis {
    /// From cluster core 0, once the cluster is open and L1 allocated; the sizes are the plan's.
    pub fn new(l1_bytes: usize, l2_bytes: usize, l3_bytes: usize) -> Pmsis {
        // SAFETY: fn_memory returns the allocated L1 area (it stops the program if there is none).
        #[allow(unsafe_code)]
        let l1 = unsafe { fn_memory(0) };
        Pmsis { l1, l1_bytes, l2_bytes, l3_bytes }
    }
}

/// What a forked core needs: the body and the view of L1 every core of the call shares.
struct Fork<'a> {
    body: Body<'a>,
    l1: SharedL1<'a>,
}

extern "C" fn on_core(arg: *mut c_void) {
    // SAFETY: `arg` is the `Fork` `fork` passes, alive until fn_parallel returns, and only read.
    #[allow(unsafe_code)]
    let f = unsafe { &*(arg as *const Fork<'_>) };
    // SAFETY: reads the core's id.
    #[allow(unsafe_code)]
    let core = unsafe { fn_core_id() };
    (f.body)(core, &f.l1);
}

#[allow(unsafe_code)]
impl Platform for Pmsis {
    fn l1(&mut self) -> &mut [u8] {
        // SAFETY: the L1 area of `l1_bytes`, used by this core alone outside forks.
        unsafe { core::slice::from_raw_parts_mut(self.l1, self.l1_bytes) }
    }

    fn fork(&mut self, cores: u32, body: Body<'_>) {
        // SAFETY: the L1 area of `l1_bytes`, reached only through this view until the fork ends
        // (`&mut self`); the cores share it as `shared` argues.
        let l1 = unsafe { SharedL1::from_raw(self.l1, self.l1_bytes) };
        let f = Fork { body, l1 };
        // SAFETY: fn_parallel runs on_core on each core with `f` and returns when all are done.
        unsafe { fn_parallel(cores.max(1), on_core, &f as *const Fork<'_> as *mut c_void) }
    }

    fn start(&mut self, t: &Transfer) {
        // SAFETY: the transfer was checked inside its levels when the network was made.
        unsafe {
            fn_dma_start(t.id, t.src.level as i32, t.src.offset, t.dst.level as i32, t.dst.offset, &t.copy);
        }
    }

    fn wait(&mut self, id: u32) {
        // SAFETY: waits for a transfer started above (or none).
        unsafe { fn_dma_wait(id) }
    }

    fn store(&mut self, at: Addr, bytes: &[u8]) {
        // SAFETY: a region checked inside its level; `bytes` is valid for its length.
        unsafe { fn_store(at.level as i32, at.offset, bytes.as_ptr().cast(), bytes.len() as u32) }
    }

    fn load(&mut self, at: Addr, bytes: &mut [u8]) {
        // SAFETY: as for store.
        unsafe { fn_load(at.level as i32, at.offset, bytes.as_mut_ptr().cast(), bytes.len() as u32) }
    }

    fn cycles(&self) -> u32 {
        // SAFETY: reads the cluster core's performance counter.
        unsafe { fn_cycles() }
    }

    fn sizes(&self) -> [usize; 3] {
        [self.l1_bytes, self.l2_bytes, self.l3_bytes]
    }
}

/// On the chip a panic (a plan the checks let through) stops the program.
#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    // SAFETY: the C library's abort ends the program.
    #[allow(unsafe_code)]
    unsafe {
        abort()
    }
}

/// The network a C ABI keeps between calls (network_init, network_run, ...), reached from
/// cluster core 0 only, as network.h says.
pub struct Slot<T>(core::cell::UnsafeCell<Option<T>>);

// SAFETY: network.h's functions are called from one core (cluster core 0) at a time.
#[allow(unsafe_code)]
unsafe impl<T> Sync for Slot<T> {}

impl<T> Slot<T> {
    pub const fn new() -> Slot<T> {
        Slot(core::cell::UnsafeCell::new(None))
    }

    pub fn set(&'static self, value: T) {
        // SAFETY: one caller at a time (above); no reference into the slot outlives a call.
        #[allow(unsafe_code)]
        unsafe {
            *self.0.get() = Some(value);
        }
    }

    /// `f` on the value, if one was set.
    pub fn with<R>(&'static self, f: impl FnOnce(&mut T) -> R) -> Option<R> {
        // SAFETY: as for set.
        #[allow(unsafe_code)]
        unsafe {
            (*self.0.get()).as_mut().map(f)
        }
    }
}

impl<T> Default for Slot<T> {
    fn default() -> Self {
        Slot::new()
    }
}

/// A C string's address as a `static` C code reads (`const char *const`).
#[repr(transparent)]
pub struct CText(pub *const core::ffi::c_char);

// SAFETY: it points at a `'static` C string literal, never written.
#[allow(unsafe_code)]
unsafe impl Sync for CText {}

impl CText {
    pub const fn of(s: &'static core::ffi::CStr) -> CText {
        CText(s.as_ptr())
    }
}

/// The `N` bytes a C caller passes at `p` (network.h gives the sizes), or None for NULL.
pub fn c_bytes<'a, const N: usize>(p: *const u8) -> Option<&'a [u8; N]> {
    // SAFETY: network.h makes the caller pass N readable bytes, alive for the call.
    #[allow(unsafe_code)]
    unsafe {
        p.cast::<[u8; N]>().as_ref()
    }
}

/// The same for an output the C caller lends.
pub fn c_bytes_mut<'a, T, const N: usize>(p: *mut T) -> Option<&'a mut [T; N]> {
    // SAFETY: network.h makes the caller pass N writable elements, not aliased during the call.
    #[allow(unsafe_code)]
    unsafe {
        p.cast::<[T; N]>().as_mut()
    }
}
