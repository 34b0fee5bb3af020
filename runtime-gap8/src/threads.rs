//! Host platforms with each core a thread (feature `std`), on the memories of an [`InTurn`]:
//! - [`Threads`]: a kernel's shares run at once, as on the cluster, each on its own copy of L1
//!   merged back afterwards, so a share that touched another core's bytes is caught by name;
//! - [`Shared`]: the shares run at once on one [`SharedL1`] view of L1, as the chip's cores do
//!   (`pmsis`), so Miri checks that pattern for data races and aliasing.
//!
//! Miri runs both: `cargo +nightly miri test -p frontnet-runtime-gap8 --features std threads`
//! (see the README).

use std::vec::Vec;

use crate::args::{Addr, Transfer};
use crate::platform::{Body, InTurn, Platform};
use crate::shared::SharedL1;

/// Both platforms keep the memories, transfers and counter of their `InTurn`; only the fork
/// differs.
macro_rules! in_turn_memories {
    () => {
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
    };
}

pub struct Threads<'m>(pub InTurn<'m>);

impl Platform for Threads<'_> {
    fn l1(&mut self) -> &mut [u8] {
        self.0.l1()
    }

    /// Each core runs on its own copy of L1, all at once; then every byte a core changed is
    /// written back. No byte is shared mutably between threads, so this is sound by Rust's
    /// rules without a word of `unsafe` — and two cores changing one byte to different values
    /// (a kernel writing another core's share) is caught here, naming the byte.
    #[allow(clippy::panic)] // see the race below
    fn fork(&mut self, cores: u32, body: Body<'_>) {
        let l1 = self.0.l1();
        let before: &[u8] = l1;
        let shares: Vec<std::vec::Vec<u8>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..cores.max(1))
                .map(|core| {
                    s.spawn(move || {
                        let mut mine = before.to_vec();
                        body(core, &SharedL1::new(&mut mine));
                        mine
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
        });
        let mut merged = before.to_vec();
        let mut writer = std::vec![u32::MAX; before.len()];
        for (core, mine) in shares.iter().enumerate() {
            for (i, (&new, &old)) in mine.iter().zip(before).enumerate() {
                if new == old {
                    continue;
                }
                if writer[i] != u32::MAX && merged[i] != new {
                    // A race between the kernel's shares: a bug of the kernels (this platform
                    // runs only validated plans), reported at the byte on the host test platform.
                    panic!("cores {} and {core} both wrote L1[{i}] in one kernel call", writer[i]);
                }
                (merged[i], writer[i]) = (new, core as u32);
            }
        }
        l1.copy_from_slice(&merged);
    }

    in_turn_memories!();
}

/// The cores as threads on one view of L1, as on the chip: what `SharedL1` argues sound.
pub struct Shared<'m>(pub InTurn<'m>);

impl Platform for Shared<'_> {
    fn l1(&mut self) -> &mut [u8] {
        self.0.l1()
    }

    fn fork(&mut self, cores: u32, body: Body<'_>) {
        let l1 = SharedL1::new(self.0.l1());
        let l1 = &l1;
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..cores.max(1)).map(|core| s.spawn(move || body(core, l1))).collect();
            for h in handles {
                h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            }
        });
    }

    in_turn_memories!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::no_counter;

    fn with_threads(l1: &mut [u8], f: impl FnOnce(&mut Threads<'_>)) {
        let (mut l2, mut l3) = ([0u8; 4], [0u8; 4]);
        let mut t = Threads(InTurn { l1, l2: &mut l2, l3: &mut l3, counter: no_counter });
        f(&mut t);
    }

    /// Shares that read everything and write their own bytes merge into what the cores in
    /// turn give.
    #[test]
    fn disjoint_shares_merge_into_the_in_turn_result() {
        let body = |core: u32, l1: &SharedL1<'_>| {
            let sum: u32 = l1.read(0, 8).iter().map(|&b| u32::from(b)).sum();
            l1.set(8 + core as usize, (sum as u8).wrapping_add(core as u8));
        };
        let mut threaded = [1u8; 16];
        with_threads(&mut threaded, |t| t.fork(4, &body));
        let mut shared = [1u8; 16];
        let (mut l2, mut l3) = ([0u8; 4], [0u8; 4]);
        Shared(InTurn { l1: &mut shared, l2: &mut l2, l3: &mut l3, counter: no_counter }).fork(4, &body);
        let mut in_turn = [1u8; 16];
        let view = SharedL1::new(&mut in_turn);
        for core in 0..4 {
            body(core, &view);
        }
        assert_eq!(threaded, in_turn);
        assert_eq!(shared, in_turn);
        assert_eq!(threaded[8..12], [8, 9, 10, 11]);
    }

    mod conv_net {
        use crate::abi;
        use crate::args::*;

        const fn l1(offset: u32) -> Addr {
            Addr { level: Level::L1, offset }
        }

        const fn l2(offset: u32) -> Addr {
            Addr { level: Level::L2, offset }
        }

        const fn copy(id: u32, src: Addr, dst: Addr, len: u32) -> Step {
            let copy = Copy3d { len, n1: 1, src_stride1: 0, dst_stride1: 0, n2: 1, src_stride2: 0, dst_stride2: 0 };
            Step::Start(Transfer { id, src, dst, copy })
        }

        /// The conv on two cores, `split` as given: its im2col buffer as the ABI lays it out.
        const fn conv(split: CoreSplit) -> ConvArgs {
            let columns = abi::columns_of(split, 2, abi::PIXEL_BLOCK, 4);
            let layout = abi::im2col_layout(36, columns, 8, false);
            ConvArgs {
                im2col_bytes: layout.bytes,
                im2col_core_bytes: layout.per_core,
                im2col_weights: 512 + layout.packed_weights,
                im2col_windows: 512 + layout.windows,
                split,
                ..CONV
            }
        }

        const CONV: ConvArgs = ConvArgs {
            input: 0,
            out: 448,
            weights: 64,
            kappa: 352,
            lambda: 384,
            scratch: 0,
            im2col: 512,
            im2col_bytes: 0,
            im2col_core_bytes: 0,
            im2col_weights: 0,
            im2col_windows: 0,
            in_h: 4,
            in_w: 4,
            in_c: 4,
            pads: [0; 4],
            k_h: 3,
            k_w: 3,
            s_h: 1,
            s_w: 1,
            d_h: 1,
            d_w: 1,
            cin_g: 4,
            cout_g: 8,
            depthwise: false,
            out_c0: 0,
            out_c: 8,
            param_bytes: 4,
            rq: Requant { shift: 9, lo: 0, hi: 255 },
            requant_mode: RequantMode::Split,
            split: CoreSplit::Pixels,
            uses_im2col: true,
            pool: None,
            out_h: 2,
            out_w: 2,
        };

        const fn steps(split: CoreSplit) -> [Step; 9] {
            [
                copy(1, l2(0), l1(0), 64),
                copy(2, l2(64), l1(64), 288),
                copy(3, l2(352), l1(352), 64),
                Step::Wait(1),
                Step::Wait(2),
                Step::Wait(3),
                Step::Conv(conv(split)),
                copy(4, l1(448), l2(416), 32),
                Step::Wait(4),
            ]
        }

        static PAIR_STEPS: [Step; 9] = steps(CoreSplit::Pixels);
        static GRID_STEPS: [Step; 9] = steps(CoreSplit::Grid);

        const fn layers(steps: &'static [Step]) -> [Layer; 1] {
            [Layer { name: "conv", shape: &[2, 2, 8], cores: 2, steps, output: Region { addr: l2(416), bytes: 32 } }]
        }

        static PAIR_LAYERS: [Layer; 1] = layers(&PAIR_STEPS);
        static GRID_LAYERS: [Layer; 1] = layers(&GRID_STEPS);

        /// The network with the cores' pixel pairs, and with the columns shared (the grid).
        pub static DESC: NetworkDesc = desc(&PAIR_LAYERS);
        pub static GRID_DESC: NetworkDesc = desc(&GRID_LAYERS);

        const fn desc(layers: &'static [Layer]) -> NetworkDesc {
            NetworkDesc {
                model: "conv",
                l1_bytes: 1024,
                l2_bytes: 448,
                l3_bytes: 4,
                l1_constants: &[],
                input: Region { addr: l2(0), bytes: 64 },
                output: Region { addr: l2(416), bytes: 32 },
                prologue: &[],
                layers,
                output_desc: OutputDesc {
                    count: 32,
                    int32: false,
                    scale: &[1.0],
                    offset: &[0.0],
                    post: &[],
                    heads: &[],
                },
                max_command_bytes: 32764,
                ram_max_command_bytes: 65532,
            }
        }
    }

    /// A 3x3 conv of 4 → 8 channels on the im2col path (the 4x2 kernel, 32-bit sums, split
    /// requantization), its pixel pairs on two cores, and the same with the columns shared (the
    /// grid: one core's columns read by the other): the threaded runs (copies merged, and one
    /// shared view as on the chip) equal the one in turn, and the two splits agree. Small enough
    /// for Miri, which checks the whole kernel path for undefined behaviour and the shared view
    /// for data races.
    #[test]
    fn a_conv_runs_the_same_on_threads_and_in_turn() {
        let pairs = conv_on_three_platforms(&conv_net::DESC);
        assert_eq!(conv_on_three_platforms(&conv_net::GRID_DESC), pairs);
    }

    fn conv_on_three_platforms(desc: &'static crate::args::NetworkDesc) -> [u8; 32] {
        use crate::network::Network;
        // Weights, then κ and λ (little-endian int32) after them; the frame.
        let mut constants = [0u8; 448];
        for (i, w) in constants[64..352].iter_mut().enumerate() {
            *w = (i as u8).wrapping_mul(37).wrapping_add(11) % 17;
        }
        for c in 0..8usize {
            constants[352 + 4 * c..356 + 4 * c].copy_from_slice(&(3 + c as i32).to_le_bytes());
            constants[384 + 4 * c..388 + 4 * c].copy_from_slice(&(-(c as i32) * 50).to_le_bytes());
        }
        let frame: std::vec::Vec<u8> = (0..64u32).map(|i| (i * 29 % 256) as u8).collect();
        let run = |platform: u8| {
            let (mut l1, mut l2, mut l3) = (std::vec![0u8; 1024], constants.to_vec(), std::vec![0u8; 4]);
            let mem = InTurn { l1: &mut l1, l2: &mut l2, l3: &mut l3, counter: no_counter };
            let mut out = [0u8; 32];
            match platform {
                0 => Network::<_, 1>::new(desc, mem).unwrap().run(&frame, &mut out).unwrap(),
                1 => Network::<_, 1>::new(desc, Threads(mem)).unwrap().run(&frame, &mut out).unwrap(),
                _ => Network::<_, 1>::new(desc, Shared(mem)).unwrap().run(&frame, &mut out).unwrap(),
            }
            out
        };
        let (in_turn, threaded, shared) = (run(0), run(1), run(2));
        assert_eq!(threaded, in_turn);
        assert_eq!(shared, in_turn);
        assert!(threaded.iter().any(|&b| b != 0 && b != 255), "a test with outputs inside the clamp: {threaded:?}");
        in_turn
    }

    #[test]
    #[should_panic(expected = "both wrote L1[3]")]
    fn two_cores_writing_one_byte_are_caught() {
        let mut l1 = [0u8; 8];
        with_threads(&mut l1, |t| t.fork(2, &|core, l1: &SharedL1<'_>| l1.set(3, core as u8 + 1)));
    }
}
