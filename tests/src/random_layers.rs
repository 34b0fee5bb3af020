//! Small random integer graphs around one layer (conv, depthwise, conv+pool, max/avg pool,
//! residual add, linear), deterministic from a seed: the property and differential tests' cases.

use frontnet_ir::shape::infer_shapes;
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};

/// Deterministic values from a seed.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn int(&mut self, lo: i64, hi: i64) -> i64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        lo + ((self.0 >> 33) as i64).rem_euclid(hi - lo + 1)
    }
    pub fn vec(&mut self, n: usize, lo: i64, hi: i64) -> Vec<i64> {
        (0..n).map(|_| self.int(lo, hi)).collect()
    }
}

#[derive(Clone, Debug)]
pub enum Layer {
    Conv { cout: usize, k: usize, stride: usize, pad: usize, depthwise: bool, pool: bool },
    MaxPool { k: usize, stride: usize, pad: usize },
    AvgPool { k: usize, stride: usize, pad: usize, include_pad: bool },
    Add,
    Linear { outs: usize, requant: bool },
}

fn node(name: &str, op: Op, inputs: &[&str]) -> Node {
    Node {
        name: name.into(),
        op,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: vec![format!("{name}_out")],
    }
}

/// A one- or two-layer integer graph around `layer` on an `[h, w, c]` input.
pub fn graph_of(layer: &Layer, [h, w, c]: [usize; 3], seed: u64) -> Option<Graph> {
    let mut r = Lcg(seed);
    let mut g = Graph { name: "case".into(), inputs: vec!["x".into()], ..Default::default() };
    g.add_tensor(Tensor::activation("x", DType::U8, vec![h, w, c]));
    let req = |shift| Requant { shift, min: 0, max: 255 };
    let conv = |g: &mut Graph, r: &mut Lcg, name: &str, input: &str, cin: usize, cout: usize, a: ConvAttrs| {
        let cin_g = cin / a.group;
        g.add_tensor(Tensor::constant_int(
            format!("{name}.w"),
            DType::I8,
            vec![cout, a.kernel[0], a.kernel[1], cin_g],
            r.vec(cout * a.kernel[0] * a.kernel[1] * cin_g, -20, 20),
        ));
        g.add_tensor(Tensor::constant_int(format!("{name}.k"), DType::I32, vec![cout], r.vec(cout, 1, 6)));
        g.add_tensor(Tensor::constant_int(format!("{name}.l"), DType::I32, vec![cout], r.vec(cout, -400, 800)));
        let (w, k, l) = (format!("{name}.w"), format!("{name}.k"), format!("{name}.l"));
        g.nodes.push(node(name, Op::QConv { conv: a, requant: req(6) }, &[input, &w, &k, &l]));
    };
    let out = match layer {
        Layer::Conv { cout, k, stride, pad, depthwise, pool } => {
            let (group, cout) = if *depthwise { (c, c) } else { (1, *cout) };
            let a = ConvAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4], dilation: [1, 1], group };
            conv(&mut g, &mut r, "conv", "x", c, cout, a);
            if *pool {
                g.nodes.push(node(
                    "pool",
                    Op::MaxPool(PoolAttrs { kernel: [2, 2], stride: [2, 2], pads: [0; 4] }),
                    &["conv_out"],
                ));
                "pool_out"
            } else {
                "conv_out"
            }
        }
        Layer::MaxPool { k, stride, pad } => {
            g.nodes.push(node(
                "pool",
                Op::MaxPool(PoolAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4] }),
                &["x"],
            ));
            "pool_out"
        }
        Layer::AvgPool { k, stride, pad, include_pad } => {
            let pool = PoolAttrs { kernel: [*k; 2], stride: [*stride; 2], pads: [*pad; 4] };
            let op = Op::QAvgPool {
                pool,
                count_include_pad: *include_pad,
                mul: r.int(1, 9),
                add: r.int(0, 3),
                requant: req(2),
            };
            g.nodes.push(node("pool", op, &["x"]));
            "pool_out"
        }
        Layer::Add => {
            let a = ConvAttrs { kernel: [1, 1], stride: [1, 1], pads: [0; 4], dilation: [1, 1], group: 1 };
            conv(&mut g, &mut r, "conv", "x", c, c, a);
            g.nodes.push(node(
                "add",
                Op::QAdd { mul_a: r.int(1, 9), mul_b: r.int(1, 9), requant: req(3), saturate: false },
                &["x", "conv_out"],
            ));
            "add_out"
        }
        Layer::Linear { outs, requant } => {
            g.nodes.push(node("flat", Op::Flatten, &["x"]));
            let n = h * w * c;
            g.add_tensor(Tensor::constant_int("fc.w", DType::I8, vec![*outs, n], r.vec(outs * n, -30, 30)));
            g.add_tensor(Tensor::constant_int("fc.b", DType::I32, vec![*outs], r.vec(*outs, -1000, 1000)));
            g.nodes.push(node("fc", Op::QLinear { requant: None }, &["flat_out", "fc.w", "fc.b"]));
            if *requant {
                g.nodes.push(node(
                    "rq",
                    Op::QRequant { mul: r.int(1, 5), add: r.int(0, 100), requant: req(8) },
                    &["fc_out"],
                ));
                "rq_out"
            } else {
                "fc_out"
            }
        }
    };
    g.outputs.push(out.into());
    infer_shapes(&mut g).ok()?;
    frontnet_ir::validate::validate(&g).ok()?;
    Some(g)
}
