//! The host platform with each core a thread (feature `std`): the memories of an [`InTurn`],
//! a kernel's shares run at once, as on the cluster, so a share that touched another core's
//! bytes would show up as a wrong checksum (or under ThreadSanitizer).

use crate::args::{Addr, Transfer};
use crate::platform::{Body, InTurn, Platform};

pub struct Threads<'m>(pub InTurn<'m>);

/// L1's address and length, sent to the core threads.
#[derive(Clone, Copy)]
struct Area(*mut u8, usize);

// SAFETY: the pointer is L1's, alive for the whole fork (the threads are scoped to it).
#[allow(unsafe_code)]
unsafe impl Send for Area {}

impl Platform for Threads<'_> {
    fn l1(&mut self) -> &mut [u8] {
        self.0.l1()
    }

    fn fork(&mut self, cores: u32, body: Body<'_>) {
        let l1 = self.0.l1();
        let area = Area(l1.as_mut_ptr(), l1.len());
        std::thread::scope(|s| {
            for core in 0..cores.max(1) {
                s.spawn(move || {
                    let a = area;
                    // SAFETY: every core gets a view of the whole L1, as the cluster's cores
                    // share it. The plan's kernels write disjoint bytes per core and read only
                    // bytes no core writes during the fork (the C kernels rely on the same), so
                    // no byte is written through one view and accessed through another.
                    #[allow(unsafe_code)]
                    let l1 = unsafe { core::slice::from_raw_parts_mut(a.0, a.1) };
                    body(core, l1);
                });
            }
        });
    }

    fn start(&mut self, t: &Transfer) {
        self.0.start(t)
    }

    fn wait(&mut self, id: u32) {
        self.0.wait(id)
    }

    fn store(&mut self, at: Addr, bytes: &[u8]) {
        self.0.store(at, bytes)
    }

    fn load(&mut self, at: Addr, bytes: &mut [u8]) {
        self.0.load(at, bytes)
    }

    fn cycles(&self) -> u32 {
        self.0.cycles()
    }

    fn sizes(&self) -> [usize; 3] {
        self.0.sizes()
    }
}
