//! A fully connected layer on L1, split by output neuron: each core reads the whole input and
//! its own weight rows.

use super::arith::{read_int, requantize, share};
use super::dot::dot;
use crate::abi::MAX_EXACT_TERMS;
use crate::args::LinearArgs;

pub fn linear(a: &LinearArgs, team: u32, core: u32, l1: &mut [u8]) {
    let (x, n) = (a.input as usize, a.n_in as usize);
    let (lo, hi) = share(a.out_c, core, team);
    for o in lo as usize..hi as usize {
        let mut acc = match a.bias {
            Some(b) => read_int(l1, b as usize + o * a.param_bytes as usize, a.param_bytes),
            None => 0,
        };
        let row = a.weights as usize + o * n;
        if a.n_in <= MAX_EXACT_TERMS {
            acc += i64::from(dot(&l1[x..x + n], &l1[row..row + n]));
        } else {
            for i in 0..n {
                acc += i64::from(l1[x + i]) * i64::from(l1[row + i] as i8);
            }
        }
        match &a.fused {
            Some(f) => l1[a.out as usize + o] = requantize(acc * f.mul + f.add, &f.rq) as u8,
            None => {
                let at = a.out as usize + 4 * o;
                l1[at..at + 4].copy_from_slice(&(acc as i32).to_le_bytes());
            }
        }
    }
}
