//! Random valid integer networks for differential testing: chains of convolutions (plain,
//! pointwise, depthwise, grouped, with or without a fused max-pool), max and average pools
//! (global too), residual adds around a convolution, standalone requantizations and linear
//! layers, on random shapes with random strides and asymmetric pads — deterministic from a seed,
//! and described by a [`Spec`] small enough to shrink and to print.

use frontnet_ir::shape::infer_shapes;
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};

use crate::random_layers::Lcg;

/// How a convolution groups its channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Grouping {
    Dense,
    /// One group per input channel, as many outputs as inputs.
    Depthwise,
    /// This many groups (dividing the input and output channels).
    Groups(usize),
}

/// A square window with a stride and `[top, left, bottom, right]` pads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub k: usize,
    pub stride: usize,
    pub pads: [usize; 4],
}

impl Window {
    fn output(&self, [h, w]: [usize; 2]) -> Option<[usize; 2]> {
        let ph = h + self.pads[0] + self.pads[2];
        let pw = w + self.pads[1] + self.pads[3];
        (ph >= self.k && pw >= self.k).then(|| [(ph - self.k) / self.stride + 1, (pw - self.k) / self.stride + 1])
    }
}

/// One layer of a chain.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// `dilation` spreads the window's taps (its span is `(k − 1)·dilation + 1`).
    Conv {
        cout: usize,
        window: Window,
        dilation: usize,
        grouping: Grouping,
        pool: Option<Window>,
    },
    MaxPool(Window),
    AvgPool {
        window: Window,
        include_pad: bool,
    },
    GlobalAvgPool,
    /// `x + conv(x)` with a shape-preserving `k×k` convolution.
    Residual {
        k: usize,
    },
    Requant,
    Linear {
        outs: usize,
        requant: bool,
    },
}

/// A network: its `[h, w, c]` input, its layers in order, and the seed of its constants.
#[derive(Clone, Debug, PartialEq)]
pub struct Spec {
    pub input: [usize; 3],
    pub steps: Vec<Step>,
    pub seed: u64,
}

fn pads(r: &mut Lcg, most: usize) -> [usize; 4] {
    let most = most as i64;
    [r.int(0, most) as usize, r.int(0, most) as usize, r.int(0, most) as usize, r.int(0, most) as usize]
}

/// A `k×k` window of random stride (1 or 2) and pads that fits `hw`.
fn window(r: &mut Lcg, k: usize, hw: [usize; 2]) -> Option<Window> {
    let stride = r.int(1, 2) as usize;
    let w = Window { k, stride, pads: pads(r, (k - 1).min(2)) };
    w.output(hw).map(|_| w)
}

impl Spec {
    /// A random chain of one to `max_steps` layers on an input of at most `max_side`² pixels.
    pub fn random(seed: u64, max_steps: usize, max_side: usize) -> Spec {
        let mut r = Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5EED);
        let input = [r.int(1, max_side as i64) as usize, r.int(1, max_side as i64) as usize, r.int(1, 12) as usize];
        let mut spec = Spec { input, steps: Vec::new(), seed };
        let n = r.int(1, max_steps as i64) as usize;
        let mut tries = 0;
        while spec.steps.len() < n && tries < 50 {
            tries += 1;
            let Some(shape) = spec.shapes().last().copied().flatten() else { break };
            if let Some(step) = random_step(&mut r, shape)
                && spec.then(step.clone()).valid()
            {
                spec.steps.push(step);
            }
        }
        spec
    }

    fn then(&self, step: Step) -> Spec {
        let mut s = self.clone();
        s.steps.push(step);
        s
    }

    /// Each step's input shape and then the output's: `[h, w, c]`, a flat `[n, 1, 1]` after a
    /// linear layer; `None` from the first step that does not fit its input.
    pub fn shapes(&self) -> Vec<Option<[usize; 3]>> {
        let mut out = vec![Some(self.input)];
        let mut cur = Some(self.input);
        let mut flat = false;
        for step in &self.steps {
            cur = cur.and_then(|s| step_output(step, s, flat));
            flat |= matches!(step, Step::Linear { .. });
            out.push(cur);
        }
        out
    }

    /// At least one step, every step fits its input, nothing but a linear layer or a requantization follows a
    /// linear layer, and only a requantization reads a linear layer's int32 accumulator (the
    /// deployed layers read 8-bit activations).
    pub fn valid(&self) -> bool {
        let (mut flat, mut wide) = (false, false);
        for step in &self.steps {
            if (flat && !matches!(step, Step::Linear { .. } | Step::Requant)) || (wide && *step != Step::Requant) {
                return false;
            }
            flat |= matches!(step, Step::Linear { .. });
            wide = matches!(step, Step::Linear { requant: false, .. });
        }
        !self.steps.is_empty() && self.shapes().iter().all(Option::is_some)
    }

    /// Smaller variants of this network, simplest first: a step dropped, a smaller input, fewer
    /// output channels or features.
    pub fn shrunk(&self) -> Vec<Spec> {
        let mut out = Vec::new();
        for i in 0..self.steps.len() {
            let mut s = self.clone();
            s.steps.remove(i);
            out.push(s);
        }
        for axis in 0..3 {
            for smaller in [1, self.input[axis] / 2, self.input[axis].saturating_sub(1)] {
                if smaller >= 1 && smaller < self.input[axis] {
                    let mut s = self.clone();
                    s.input[axis] = smaller;
                    out.push(s);
                }
            }
        }
        for i in 0..self.steps.len() {
            let mut s = self.clone();
            match &mut s.steps[i] {
                Step::Conv { cout, grouping, .. } if *cout > 1 && *grouping == Grouping::Dense => {
                    *cout = (*cout).div_ceil(2)
                }
                Step::Linear { outs, .. } if *outs > 1 => *outs = (*outs).div_ceil(2),
                Step::Conv { pool, .. } if pool.is_some() => *pool = None,
                _ => continue,
            }
            out.push(s);
        }
        out.retain(Spec::valid);
        out
    }

    /// The integer graph (u8 activations, i8 weights) this spec describes.
    pub fn graph(&self) -> Option<Graph> {
        if !self.valid() {
            return None;
        }
        let mut r = Lcg(self.seed ^ 0xC0FFEE);
        let mut g = Graph { name: format!("random_{}", self.seed), inputs: vec!["x".into()], ..Default::default() };
        g.add_tensor(Tensor::activation("x", DType::U8, self.input.to_vec()));
        let shapes = self.shapes();
        let mut cur = "x".to_string();
        let mut flat = false;
        for (i, step) in self.steps.iter().enumerate() {
            let [h, w, c] = shapes[i]?;
            let name = format!("l{i}");
            cur = match step {
                Step::Conv { cout, window, dilation, grouping, pool } => {
                    let group = match grouping {
                        Grouping::Dense => 1,
                        Grouping::Depthwise => c,
                        Grouping::Groups(n) => *n,
                    };
                    let attrs = ConvAttrs {
                        kernel: [window.k; 2],
                        stride: [window.stride; 2],
                        pads: window.pads,
                        dilation: [*dilation; 2],
                        group,
                    };
                    let out = conv(&mut g, &mut r, &format!("{name}_conv"), &cur, c, *cout, attrs);
                    match pool {
                        Some(p) => push(&mut g, &format!("{name}_pool"), Op::MaxPool(pool_attrs(p)), &[&out]),
                        None => out,
                    }
                }
                Step::MaxPool(p) => push(&mut g, &format!("{name}_pool"), Op::MaxPool(pool_attrs(p)), &[&cur]),
                Step::AvgPool { window, include_pad } => {
                    avg_pool(&mut g, &mut r, &name, &cur, pool_attrs(window), *include_pad)
                }
                Step::GlobalAvgPool => {
                    let whole = PoolAttrs { kernel: [h, w], stride: [1, 1], pads: [0; 4] };
                    avg_pool(&mut g, &mut r, &name, &cur, whole, false)
                }
                Step::Residual { k } => {
                    let attrs =
                        ConvAttrs { kernel: [*k; 2], stride: [1, 1], pads: [k / 2; 4], dilation: [1, 1], group: 1 };
                    let branch = conv(&mut g, &mut r, &format!("{name}_conv"), &cur, c, c, attrs);
                    // Now and then NEMO's add with no clip after it: DORY's saturating add.
                    let op = if r.int(0, 3) == 0 {
                        Op::QAdd { mul_a: 1, mul_b: 1, requant: requant(0), saturate: true }
                    } else {
                        Op::QAdd {
                            mul_a: r.int(1, 9),
                            mul_b: r.int(1, 9),
                            requant: requant(r.int(2, 4)),
                            saturate: false,
                        }
                    };
                    push(&mut g, &format!("{name}_add"), op, &[&cur, &branch])
                }
                Step::Requant => {
                    let op = Op::QRequant { mul: r.int(1, 7), add: r.int(0, 64), requant: requant(r.int(1, 3)) };
                    push(&mut g, &format!("{name}_requant"), op, &[&cur])
                }
                Step::Linear { outs, requant: with_requant } => {
                    let n = h * w * c;
                    let input =
                        if flat { cur.clone() } else { push(&mut g, &format!("{name}_flat"), Op::Flatten, &[&cur]) };
                    flat = true;
                    g.add_tensor(Tensor::constant_int(
                        format!("{name}_fc.w"),
                        DType::I8,
                        vec![*outs, n],
                        r.vec(outs * n, -40, 40),
                    ));
                    g.add_tensor(Tensor::constant_int(
                        format!("{name}_fc.b"),
                        DType::I32,
                        vec![*outs],
                        r.vec(*outs, -2000, 2000),
                    ));
                    let rq = with_requant.then(|| requant(shift_for(n, 40) + 2));
                    let (wn, bn) = (format!("{name}_fc.w"), format!("{name}_fc.b"));
                    push(&mut g, &format!("{name}_fc"), Op::QLinear { requant: rq }, &[&input, &wn, &bn])
                }
            };
        }
        g.outputs.push(cur);
        infer_shapes(&mut g).ok()?;
        frontnet_ir::validate::validate(&g).ok()?;
        Some(g)
    }

    /// A frame for this network's input, from the seed.
    pub fn frame(&self) -> Vec<i64> {
        Lcg(self.seed ^ 0xF4A3).vec(self.input.iter().product(), 0, 255)
    }
}

fn random_step(r: &mut Lcg, [h, w, c]: [usize; 3]) -> Option<Step> {
    let hw = [h, w];
    Some(match r.int(0, 9) {
        0..=3 => {
            let grouping = match r.int(0, 5) {
                0 | 1 => Grouping::Depthwise,
                2 => {
                    let divisors: Vec<usize> = (2..=c).filter(|d| c % d == 0 && *d < c).collect();
                    if divisors.is_empty() {
                        Grouping::Dense
                    } else {
                        Grouping::Groups(divisors[r.int(0, divisors.len() as i64 - 1) as usize])
                    }
                }
                _ => Grouping::Dense,
            };
            let cout = match grouping {
                Grouping::Dense => r.int(1, 24) as usize,
                Grouping::Depthwise => c,
                Grouping::Groups(n) => n * r.int(1, 4) as usize,
            };
            let k = [1, 1, 3, 3, 3, 5][r.int(0, 5) as usize];
            let window = window(r, k, hw)?;
            let dilation = if k > 1 && r.int(0, 3) == 0 { 2 } else { 1 };
            let after = spread(&window, dilation).output(hw)?;
            let pool = if r.int(0, 3) == 0 {
                let k = r.int(2, 3) as usize;
                Some(Window { k, stride: r.int(1, 2).min(k as i64) as usize, pads: [0; 4] })
                    .filter(|p| p.output(after).is_some())
            } else {
                None
            };
            Step::Conv { cout, window, dilation, grouping, pool }
        }
        4 => {
            let k = r.int(2, 3) as usize;
            Step::MaxPool(window(r, k, hw)?)
        }
        5 => {
            let k = r.int(2, 3) as usize;
            Step::AvgPool { window: window(r, k, hw)?, include_pad: r.int(0, 1) == 1 }
        }
        6 => Step::GlobalAvgPool,
        7 => Step::Residual { k: [1, 3][r.int(0, 1) as usize] },
        8 => Step::Requant,
        _ => Step::Linear { outs: r.int(1, 20) as usize, requant: r.int(0, 2) > 0 },
    })
}

fn step_output(step: &Step, [h, w, c]: [usize; 3], flat: bool) -> Option<[usize; 3]> {
    let spatial = |win: &Window| win.output([h, w]);
    match step {
        Step::Conv { cout, window, dilation, grouping, pool } => {
            let groups_fit = match grouping {
                Grouping::Dense => true,
                Grouping::Depthwise => *cout == c,
                Grouping::Groups(n) => *n > 1 && c % n == 0 && cout % n == 0,
            };
            let [ho, wo] = spatial(&spread(window, *dilation)).filter(|_| groups_fit && *cout >= 1)?;
            let [ho, wo] = match pool {
                Some(p) => p.output([ho, wo])?,
                None => [ho, wo],
            };
            Some([ho, wo, *cout])
        }
        Step::MaxPool(win) | Step::AvgPool { window: win, .. } => spatial(win).map(|[a, b]| [a, b, c]),
        Step::GlobalAvgPool => Some([1, 1, c]),
        Step::Residual { k } => (*k % 2 == 1 && !flat).then_some([h, w, c]),
        Step::Requant => Some([h, w, c]),
        Step::Linear { outs, .. } => (*outs >= 1).then_some([1, 1, *outs]),
    }
}

/// The window a dilated conv's taps span.
fn spread(w: &Window, dilation: usize) -> Window {
    Window { k: (w.k - 1) * dilation + 1, ..*w }
}

fn requant(shift: i64) -> Requant {
    Requant { shift: shift.max(0) as u32, min: 0, max: 255 }
}

/// A shift that maps a typical accumulator of `fan_in` products of weights up to `w_max` with
/// pixels up to 255 onto 0..255 (so outputs neither vanish nor all saturate).
fn shift_for(fan_in: usize, w_max: i64) -> i64 {
    let typical = (fan_in as f64).sqrt() * w_max as f64 * 128.0;
    (typical / 128.0).log2().round() as i64
}

fn pool_attrs(w: &Window) -> PoolAttrs {
    PoolAttrs { kernel: [w.k; 2], stride: [w.stride; 2], pads: w.pads }
}

fn push(g: &mut Graph, name: &str, op: Op, inputs: &[&str]) -> String {
    let out = format!("{name}_out");
    g.nodes.push(Node {
        name: name.into(),
        op,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: vec![out.clone()],
    });
    out
}

fn conv(g: &mut Graph, r: &mut Lcg, name: &str, input: &str, cin: usize, cout: usize, a: ConvAttrs) -> String {
    let cin_g = cin / a.group;
    let taps = a.kernel[0] * a.kernel[1] * cin_g;
    let w_max = r.int(4, 60);
    g.add_tensor(Tensor::constant_int(
        format!("{name}.w"),
        DType::I8,
        vec![cout, a.kernel[0], a.kernel[1], cin_g],
        r.vec(cout * taps, -w_max, w_max),
    ));
    g.add_tensor(Tensor::constant_int(format!("{name}.k"), DType::I32, vec![cout], r.vec(cout, 1, 6)));
    let shift = shift_for(taps, w_max) + 2 + r.int(-1, 1);
    let bias = 1i64 << shift.clamp(0, 20);
    g.add_tensor(Tensor::constant_int(format!("{name}.l"), DType::I32, vec![cout], r.vec(cout, -bias, 4 * bias)));
    let (w, k, l) = (format!("{name}.w"), format!("{name}.k"), format!("{name}.l"));
    push(g, name, Op::QConv { conv: a, requant: requant(shift) }, &[input, &w, &k, &l])
}

fn avg_pool(g: &mut Graph, r: &mut Lcg, name: &str, input: &str, pool: PoolAttrs, include_pad: bool) -> String {
    let op = Op::QAvgPool {
        pool,
        count_include_pad: include_pad,
        mul: r.int(1, 9),
        add: r.int(0, 3),
        requant: requant(r.int(0, 3)),
    };
    push(g, &format!("{name}_avgpool"), op, &[input])
}
