//! Takes the common power of two out of each `QConv`'s κ, λ and shift.
//!
//! `(κ·acc + λ) >> d` equals `((κ/2^t)·acc + λ/2^t) >> (d − t)` exactly when 2^t divides every
//! κ and λ of the layer and t ≤ d (the shift floors; dividing first by an exact 2^t changes
//! nothing). NEMO's κ are often multiples of 2^11 or more, so the reduced values frequently fit
//! 32-bit arithmetic where the originals need 64 (see `tiler::requant_mode`).

use frontnet_ir::{Graph, Op, TensorData};

use crate::error::Result;

pub fn run(graph: &mut Graph) -> Result<()> {
    let readers: std::collections::BTreeMap<String, usize> =
        graph.consumers().into_iter().map(|(t, c)| (t.to_string(), c.len())).collect();
    for i in 0..graph.nodes.len() {
        let node = &graph.nodes[i];
        let Op::QConv { requant, .. } = &node.op else { continue };
        let [_, _, kappa, lambda] = node.inputs.as_slice() else { continue };
        // Only constants this node alone reads: another reader must see them unchanged.
        let private = |t: &str| readers.get(t) == Some(&1);
        if kappa == lambda || !private(kappa) || !private(lambda) {
            continue;
        }
        let (kappa, lambda) = (kappa.clone(), lambda.clone());
        let common = graph
            .tensor(&kappa)?
            .int_data()?
            .iter()
            .chain(graph.tensor(&lambda)?.int_data()?)
            .fold(u32::MAX, |t, &v| if v == 0 { t } else { t.min(v.trailing_zeros()) });
        let t = common.min(requant.shift);
        if t == 0 || t == u32::MAX {
            continue;
        }
        for name in [&kappa, &lambda] {
            if let Some(TensorData::Int(values)) = &mut graph.tensor_mut(name)?.data {
                *values = values.iter().map(|v| v >> t).collect();
            }
        }
        if let Op::QConv { requant, .. } = &mut graph.nodes[i].op {
            requant.shift -= t;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    /// The identity the pass rests on, over both signs and every shift.
    #[test]
    fn dividing_by_an_exact_power_of_two_before_the_shift_changes_nothing() {
        for k in [3i64 << 11, -(5 << 11), 1 << 11] {
            for l in [7i64 << 11, -(9 << 11), 0] {
                for acc in [-70_000i64, -1, 0, 1, 12_345] {
                    for d in 11..40 {
                        assert_eq!((k * acc + l) >> d, ((k >> 11) * acc + (l >> 11)) >> (d - 11));
                    }
                }
            }
        }
    }
}
