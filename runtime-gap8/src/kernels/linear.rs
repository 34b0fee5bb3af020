//! A fully connected layer on L1, split by output neuron: each core reads the whole input and
//! its own weight rows.

use super::arith::{requantize, share};
use super::dot::dot;
use super::int_at;
use crate::abi::MAX_EXACT_TERMS;
use crate::args::LinearArgs;
use crate::shared::SharedL1;

pub fn linear(a: &LinearArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (x, n) = (a.input as usize, a.n_in as usize);
    let (lo, hi) = share(a.out_c, core, team);
    for o in lo as usize..hi as usize {
        let mut acc = match a.bias {
            Some(b) => int_at(l1, b as usize + o * a.param_bytes as usize, a.param_bytes),
            None => 0,
        };
        let (input, row) = (l1.read(x, n), l1.read(a.weights as usize + o * n, n));
        if a.n_in <= MAX_EXACT_TERMS {
            acc += i64::from(dot(input, row));
        } else {
            for (&x, &w) in input.iter().zip(row) {
                acc += i64::from(x) * i64::from(w as i8);
            }
        }
        match &a.fused {
            Some(f) => l1.set(a.out as usize + o, requantize(acc * f.mul + f.add, &f.rq) as u8),
            None => {
                l1.write(a.out as usize + 4 * o, 4).copy_from_slice(&(acc as i32).to_le_bytes());
            }
        }
    }
}
