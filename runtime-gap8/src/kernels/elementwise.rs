//! Element-wise kernels on L1: the residual add and a lone requantization, split in
//! contiguous runs.

use super::arith::{requantize, share};
use crate::args::{AddArgs, RequantArgs};
use crate::shared::SharedL1;

pub fn add(a: &AddArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (lo, hi) = share(a.n, core, team);
    for i in lo as usize..hi as usize {
        let (x, y) = (i64::from(l1.get(a.a as usize + i)), i64::from(l1.get(a.b as usize + i)));
        let mut s = requantize(x * a.mul_a + y * a.mul_b, &a.rq);
        if let Some(t) = &a.then {
            s = requantize(s * t.mul + t.add, &t.rq);
        }
        l1.set(a.out as usize + i, s as u8);
    }
}

pub fn requant(a: &RequantArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (lo, hi) = share(a.n, core, team);
    let f = &a.affine;
    for i in lo as usize..hi as usize {
        l1.set(a.out as usize + i, requantize(i64::from(l1.get(a.input as usize + i)) * f.mul + f.add, &f.rq) as u8);
    }
}
