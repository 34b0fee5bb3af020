//! Max and average pool tiles on L1, split by output rows.

use super::arith::{floor_div_pos, requantize, share};
use crate::args::PoolArgs;
use crate::shared::SharedL1;

pub fn pool(a: &PoolArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (x, out) = (a.input as usize, a.out as usize);
    let (lo, hi) = share(a.out_h, core, team);
    let c = a.in_c as usize;
    if !a.average && a.pads == [0; 4] {
        // Every window inside the tile: no per-tap bounds tests.
        let row = (a.in_w * a.in_c) as usize;
        for oy in lo..hi {
            for ox in 0..a.out_w {
                let win = x + (oy * a.s_h) as usize * row + (ox * a.s_w) as usize * c;
                let o = out + ((oy * a.out_w + ox) as usize) * c;
                for ch in 0..c {
                    let mut m = 0u8;
                    for ky in 0..a.k_h as usize {
                        for kx in 0..a.k_w as usize {
                            m = m.max(l1.get(win + ky * row + kx * c + ch));
                        }
                    }
                    l1.set(o + ch, m);
                }
            }
        }
        return;
    }
    for oy in lo..hi {
        for ox in 0..a.out_w {
            for ch in 0..a.in_c {
                // 32-bit window arithmetic: a tile's coordinates and a window's byte sum fit.
                let (mut best, mut sum, mut taps) = (0u32, 0u32, 0u32);
                for ky in 0..a.k_h {
                    let r = (oy * a.s_h + ky) as i32 - a.pads[0] as i32;
                    if r < 0 || r >= a.in_h as i32 {
                        continue;
                    }
                    for kx in 0..a.k_w {
                        let cx = (ox * a.s_w + kx) as i32 - a.pads[1] as i32;
                        if cx < 0 || cx >= a.in_w as i32 {
                            continue;
                        }
                        let v = u32::from(l1.get(x + ((r as u32 * a.in_w + cx as u32) * a.in_c + ch) as usize));
                        best = best.max(v);
                        sum = sum.wrapping_add(v);
                        taps += 1;
                    }
                }
                let mut y = i64::from(best);
                if a.average {
                    let n = if a.count_include_pad { i64::from(a.k_h * a.k_w) } else { i64::from(taps) }.max(1);
                    y = requantize(floor_div_pos(i64::from(sum) * a.mul, n) + a.add, &a.rq);
                }
                l1.set(out + ((oy * a.out_w + ox) * a.in_c + ch) as usize, y as u8);
            }
        }
    }
}
