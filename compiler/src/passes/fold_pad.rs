//! Folds a zero `Pad` into the convolution or pooling that reads it.
//!
//! Legal when the Pad's output has that one reader and the padding value is what the reader
//! pads with itself: zero for convolutions; for max-pooling only on unsigned integer tensors
//! (a zero border never beats a value ≥ 0); for average pooling only when the pool has no pads
//! of its own (the zeros then count, so `count_include_pad` becomes true).

use frontnet_ir::{DType, Graph, Op};

use crate::error::Result;

pub fn run(graph: &mut Graph) -> Result<()> {
    loop {
        let consumers = graph.consumers();
        let mut fold = None;
        for (pi, pad) in graph.nodes.iter().enumerate() {
            let Op::Pad { pads, value } = &pad.op else {
                continue;
            };
            let out = &pad.outputs[0];
            if graph.outputs.contains(out) || *value != 0.0 {
                continue;
            }
            let Some(&[ri]) = consumers.get(out.as_str()).map(Vec::as_slice) else {
                continue;
            };
            let reader = &graph.nodes[ri];
            if reader.inputs.first() != Some(out) {
                continue;
            }
            let unsigned = graph.tensors.get(out).is_some_and(|t| t.dtype == DType::U8);
            let ok = match &reader.op {
                Op::Conv(_) | Op::QConv { .. } => true,
                Op::MaxPool(p) => unsigned && fits(p, pads),
                Op::AveragePool { pool, .. } | Op::QAvgPool { pool, .. } => pool.pads == [0; 4] && fits(pool, pads),
                _ => false,
            };
            if ok {
                fold = Some((pi, ri, *pads));
                break;
            }
        }
        let Some((pi, ri, pads)) = fold else {
            return Ok(());
        };
        let source = graph.nodes[pi].inputs[0].clone();
        let reader = &mut graph.nodes[ri];
        let add = |p: &mut [usize; 4]| p.iter_mut().zip(pads).for_each(|(a, b)| *a += b);
        match &mut reader.op {
            Op::Conv(a) | Op::QConv { conv: a, .. } => add(&mut a.pads),
            Op::MaxPool(p) => add(&mut p.pads),
            Op::AveragePool { pool, count_include_pad } | Op::QAvgPool { pool, count_include_pad, .. } => {
                add(&mut pool.pads);
                *count_include_pad = true;
            }
            _ => {}
        }
        reader.inputs[0] = source;
        graph.nodes.remove(pi);
        graph.remove_unused_tensors();
    }
}

/// A pool's padding must stay smaller than its window.
fn fits(p: &frontnet_ir::PoolAttrs, extra: &[usize; 4]) -> bool {
    let k = [p.kernel[0], p.kernel[1], p.kernel[0], p.kernel[1]];
    (0..4).all(|i| p.pads[i] + extra[i] < k[i])
}
