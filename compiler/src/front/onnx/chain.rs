//! Folding NEMO's requantization chains into one integer requantization.
//!
//! After an integer layer, NEMO writes element-wise ops with constant operands, e.g.
//! `Mul(κ) → Add(λ) → Cast → Mul(M) → Div(D) → Cast → Clip(0, 255)`. Whatever their order,
//! `Mul` and `Add` before the `Div` compose into one affine map `v·mul + add` (exact in
//! integers), the `Div` becomes an arithmetic shift by `round(log2 D)` (DORY's rule), `Cast`
//! and `Floor` are the integer semantics of that shift, and `Clip` (or `Relu`) closes the chain.
//! A chain ends at its last `Div`, `Cast`, `Floor` or `Clip`; anything after its last closing op is
//! left for the next layer (e.g. the `Mul` that scales an input of an integer `Add`).

use frontnet_ir::Requant;

use super::{Const, Importer};
use crate::error::Result;

#[derive(Clone, Debug)]
pub(super) struct Chain {
    /// ONNX node indices folded into the chain.
    pub nodes: Vec<usize>,
    /// Per-channel (or single) multiplier and offset applied before the shift.
    pub mul: Vec<i128>,
    pub add: Vec<i128>,
    pub shift: Option<u32>,
    pub clip: Option<(i64, i64)>,
    /// The ONNX value at the end of the chain.
    pub end: String,
}

impl Chain {
    pub fn is_requant(&self) -> bool {
        !self.nodes.is_empty()
    }

    /// Only Cast/Floor: the integer values pass unchanged.
    pub fn is_identity(&self) -> bool {
        self.mul == [1] && self.add == [0] && self.shift.is_none() && self.clip.is_none()
    }

    pub fn requant(&self) -> Requant {
        let (min, max) = self.clip.unwrap_or((i32::MIN as i64, i32::MAX as i64));
        Requant { shift: self.shift.unwrap_or(0), min, max }
    }

    /// κ and λ per channel for a layer whose accumulator gets `bias` first:
    /// `mul·(acc + b) + add = mul·acc + (mul·b + add)`.
    pub fn per_channel_affine(
        &self,
        channels: usize,
        bias: Option<&[i64]>,
    ) -> std::result::Result<(Vec<i64>, Vec<i64>), String> {
        if let Some(b) = bias
            && b.len() != channels
        {
            return Err(format!("the bias has {} values for {channels} channels", b.len()));
        }
        for (what, v) in [("multiplier", &self.mul), ("offset", &self.add)] {
            if v.len() != 1 && v.len() != channels {
                return Err(format!("the requantization {what} has {} values for {channels} channels", v.len()));
            }
        }
        let pick = |v: &[i128], c: usize| if v.len() == 1 { v[0] } else { v[c] };
        let mut kappa = Vec::with_capacity(channels);
        let mut lambda = Vec::with_capacity(channels);
        for c in 0..channels {
            let k = pick(&self.mul, c);
            let l = pick(&self.add, c) + k * bias.map_or(0, |b| b[c] as i128);
            kappa.push(
                i64::try_from(k)
                    .map_err(|_| format!("requantization multiplier {k} of channel {c} overflows 64 bits"))?,
            );
            lambda.push(
                i64::try_from(l).map_err(|_| format!("requantization offset {l} of channel {c} overflows 64 bits"))?,
            );
        }
        Ok((kappa, lambda))
    }

    /// The multiplier and offset when they are the same for every channel.
    pub(crate) fn scalar_affine(&self) -> std::result::Result<(i64, i64), String> {
        let single = |v: &[i128], what: &str| -> std::result::Result<i64, String> {
            if v.iter().any(|&x| x != v[0]) {
                return Err(format!("per-channel {what} after this layer is not supported (only a single value)"));
            }
            i64::try_from(v[0]).map_err(|_| format!("{what} {} overflows 64 bits", v[0]))
        };
        Ok((single(&self.mul, "multiplier")?, single(&self.add, "offset")?))
    }
}

/// Element-wise `a ∘ b` with a length-1 side broadcast.
fn combine(a: &[i128], b: &[i128], f: impl Fn(i128, i128) -> Option<i128>) -> Option<Vec<i128>> {
    let n = a.len().max(b.len());
    (0..n).map(|i| f(a[if a.len() == 1 { 0 } else { i }], b[if b.len() == 1 { 0 } else { i }])).collect()
}

/// A constant as one value or one value per channel, all integers.
fn channel_values(c: &Const, channels: usize) -> std::result::Result<Vec<i128>, String> {
    let vals = c.nums.to_f64();
    // One per channel of NC (vectors), NCL (1-D) or NCHW (2-D) activations.
    let per_channel_dims =
        matches!(c.dims.as_slice(), [n] | [1, n] | [n, 1] | [1, n, 1] | [n, 1, 1] | [1, n, 1, 1] if *n == channels);
    if vals.len() != 1 && !(vals.len() == channels && per_channel_dims) {
        return Err(format!(
            "constant of dims {:?} is neither a scalar nor one value per channel ({channels})",
            c.dims
        ));
    }
    vals.iter()
        .map(|&v| {
            if v.fract() == 0.0 && v.abs() < 9.0e15 {
                Ok(v as i128)
            } else {
                Err(format!("value {v} is not an integer"))
            }
        })
        .collect()
}

impl Importer<'_> {
    /// The constant operand of a binary node whose other operand is `cur`.
    fn other_constant(&self, n: usize, cur: &str) -> Option<&Const> {
        let node = &self.nodes[n];
        if node.inputs.len() != 2 {
            return None;
        }
        let other = if node.inputs[0] == cur { &node.inputs[1] } else { &node.inputs[0] };
        self.consts.get(other)
    }

    /// Follows the requantization chain that starts at ONNX value `start`.
    pub(super) fn fold_chain(&mut self, start: &str, channels: usize) -> Result<Chain> {
        self.fold_chain_at(start, channels, None)
    }

    /// The chain from `start` whose first node is `first` (a value with other readers, such as a
    /// residual branch, may still start a chain in one of them), or `start`'s only reader.
    pub(super) fn fold_chain_at(&mut self, start: &str, channels: usize, first: Option<usize>) -> Result<Chain> {
        let mut chain =
            Chain { nodes: vec![], mul: vec![1], add: vec![0], shift: None, clip: None, end: start.to_string() };
        let mut committed = chain.clone();
        let mut cur = start.to_string();
        let mut inexact_div = None;
        // A malformed graph may loop back onto the chain: each value is followed once.
        let mut seen = std::collections::BTreeSet::new();
        loop {
            if !seen.insert(cur.clone()) {
                break;
            }
            let users = self.consumers.get(&cur).cloned().unwrap_or_default();
            let n = match (first.filter(|_| cur == start), users.as_slice()) {
                (Some(n), _) => n,
                (None, &[n]) => n,
                _ => break,
            };
            if self.absorbed.contains(&n) || self.output_names.contains(&cur) {
                break;
            }
            let node = &self.nodes[n];
            let op = node.op_type.as_str();
            let mut closes = false;
            match op {
                "Mul" | "Add" | "Div" => {
                    let Some(c) = self.other_constant(n, &cur) else {
                        break;
                    };
                    if chain.shift.is_some() {
                        break; // a second affine stage belongs to the next layer
                    }
                    let name = node.inputs.iter().find(|x| **x != cur).map_or("", String::as_str);
                    let v = channel_values(c, channels).map_err(|m| self.err(n, format!("constant '{name}': {m}")))?;
                    let overflow = || self.err(n, "requantization constants overflow 128 bits");
                    match op {
                        "Mul" => {
                            chain.mul = combine(&chain.mul, &v, i128::checked_mul).ok_or_else(overflow)?;
                            chain.add = combine(&chain.add, &v, i128::checked_mul).ok_or_else(overflow)?;
                        }
                        "Add" => chain.add = combine(&chain.add, &v, i128::checked_add).ok_or_else(overflow)?,
                        _ => {
                            if self.nodes[n].inputs[0] != cur || v.len() != 1 || v[0] <= 0 {
                                return Err(self.err(n, "Div must divide by one positive integer constant"));
                            }
                            let d = v[0] as f64;
                            let shift = d.log2().round() as u32;
                            if (1i128 << shift) != v[0] {
                                inexact_div = Some((v[0], shift));
                            }
                            chain.shift = Some(shift);
                            closes = true;
                        }
                    }
                }
                // Idempotent on integers: a chain may end here.
                "Cast" | "Floor" => closes = true,
                "Clip" | "Relu" => {
                    let (lo, hi) = if op == "Relu" { (0.0, i32::MAX as f64) } else { self.clip_bounds(n)? };
                    let lo = if lo.is_finite() { lo.ceil() as i64 } else { i32::MIN as i64 };
                    let hi = if hi.is_finite() { hi.floor() as i64 } else { i32::MAX as i64 };
                    chain.clip = Some((lo, hi));
                    chain.nodes.push(n);
                    chain.end = self.nodes[n].outputs.first().cloned().unwrap_or_default();
                    committed = chain.clone();
                    break;
                }
                _ => break,
            }
            chain.nodes.push(n);
            cur = self.nodes[n].outputs.first().cloned().unwrap_or_default();
            chain.end = cur.clone();
            if closes {
                committed = chain.clone();
            }
        }
        if let Some((d, shift)) = inexact_div.filter(|_| committed.shift.is_some()) {
            self.notes
                .push(format!("Div by {d} (not a power of two) is taken as >> {shift}, as DORY does (round(log2 D))"));
        }
        Ok(committed)
    }

    pub(super) fn absorb(&mut self, chain: &Chain) {
        self.absorbed.extend(chain.nodes.iter().copied());
    }
}
