//! L1 as the cluster's cores share it during a kernel call: one view all cores hold at once,
//! each access a short-lived slice of exactly the bytes it touches. Handing every core a
//! `&mut [u8]` over the whole of L1 would alias mutable references (undefined behaviour by
//! Rust's rules, however disjoint the bytes written); this view never makes a reference wider
//! than one access.
//!
//! # Why the accesses are sound (the argument, once)
//! A kernel call runs on a validated plan (`Network::new` checked every call's regions inside
//! L1, and the compiler's validator proved the plan's calls never write over their own
//! operands). Within one call, core `c`'s share of the kernel (`kernels::*`):
//! - **writes** only bytes of its own share — its output pixels or channels (`arith::share`),
//!   its own im2col columns (`abi::im2col_layout`'s per-core part), its channels of the padded
//!   weights and window table — which no other core reads or writes during the call;
//! - **reads** its own share's bytes, or operands (input tile, weights, κ, λ, bias, the other
//!   fork's prepared weights) that no core writes during the call.
//!
//! So a slice from [`SharedL1::read`] covers bytes no other core writes while it lives, a slice
//! from [`SharedL1::write`] covers bytes no other core touches, and a kernel holds at most one
//! write slice and disjoint read slices at once (each helper's slices end with the access). The
//! host's `Threads` platform checks the disjointness at run time (each core on its own copy,
//! a byte two cores change reported) and Miri runs the shared view over real threads
//! (`threads::Shared`), checking for data races and aliasing.

use core::marker::PhantomData;

/// One kernel call's L1, shared by the cores that run it.
pub struct SharedL1<'a> {
    base: *mut u8,
    len: usize,
    _bytes: PhantomData<&'a mut [u8]>,
}

// SAFETY: the view hands out slices under the disjointness argument of the module: no byte is
// written by one core while another core reads or writes it.
#[allow(unsafe_code)]
unsafe impl Sync for SharedL1<'_> {}

impl<'a> SharedL1<'a> {
    /// The view of L1 held mutably by the caller for the call's duration.
    pub fn new(l1: &'a mut [u8]) -> SharedL1<'a> {
        SharedL1 { base: l1.as_mut_ptr(), len: l1.len(), _bytes: PhantomData }
    }

    /// The view of `len` bytes at `base` (L1 as the cluster addresses it).
    ///
    /// # Safety
    /// `base .. base + len` must be valid, writable memory nothing else reaches while the view
    /// lives, except through views of the same call.
    #[allow(unsafe_code)]
    pub unsafe fn from_raw(base: *mut u8, len: usize) -> SharedL1<'a> {
        SharedL1 { base, len, _bytes: PhantomData }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes `at .. at + n`, which no other core writes during the call. Out of L1 panics.
    #[inline(always)]
    pub fn read(&self, at: usize, n: usize) -> &[u8] {
        let end = self.end(at, n);
        // SAFETY: inside L1 (`end`); no other core writes these bytes during the call (module
        // argument), and this core holds no write slice over them while this one lives.
        #[allow(unsafe_code)]
        unsafe {
            core::slice::from_raw_parts(self.base.add(at), end - at)
        }
    }

    /// Bytes `at .. at + n` of this core's share, which no other core touches during the call.
    /// Out of L1 panics.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)] // disjoint by the module's argument, one slice at a time
    pub fn write(&self, at: usize, n: usize) -> &mut [u8] {
        let end = self.end(at, n);
        // SAFETY: inside L1 (`end`); this core's own bytes (module argument), with no other slice
        // over them alive in this core.
        #[allow(unsafe_code)]
        unsafe {
            core::slice::from_raw_parts_mut(self.base.add(at), end - at)
        }
    }

    /// The byte at `at`.
    #[inline(always)]
    pub fn get(&self, at: usize) -> u8 {
        self.read(at, 1)[0]
    }

    /// Sets this core's byte at `at`.
    #[inline(always)]
    pub fn set(&self, at: usize, value: u8) {
        self.write(at, 1)[0] = value;
    }

    /// `n` operand bytes from `src` to this core's `dst` (the regions never overlap).
    #[inline(always)]
    pub fn copy(&self, src: usize, dst: usize, n: usize) {
        let from = self.read(src, n);
        self.write(dst, n).copy_from_slice(from);
    }

    #[inline(always)]
    #[allow(clippy::panic)] // an index past L1: what slice indexing does; Network::new rules it out
    fn end(&self, at: usize, n: usize) -> usize {
        match at.checked_add(n) {
            Some(end) if end <= self.len => end,
            _ => panic!("an L1 access past the plan's L1"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_writes_reach_the_callers_bytes() {
        let mut bytes = [1u8, 2, 3, 4, 0, 0];
        let l1 = SharedL1::new(&mut bytes);
        l1.copy(0, 4, 2);
        l1.set(0, 9);
        assert_eq!((l1.get(0), l1.read(4, 2)), (9, &[1u8, 2][..]));
        assert_eq!(bytes, [9, 2, 3, 4, 1, 2]);
    }

    #[test]
    #[should_panic(expected = "past the plan's L1")]
    fn an_access_past_l1_panics() {
        let mut bytes = [0u8; 4];
        SharedL1::new(&mut bytes).read(3, 2);
    }
}
