//! Input readers and the golden kernels on small cases worked out by hand.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_ir::shape::infer_shapes;
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};
use frontnet_runtime_host::input::load_input;
use frontnet_runtime_host::{Activation, Values, run};

/// `bytes` as file `name` in this process's folder of the test run (scripts/test.sh's
/// `FRONTNET_TEST_SCRATCH`, else cargo's `target/tmp`), never the system's temporary folder.
fn tmp(name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let root = std::env::var_os("FRONTNET_TEST_SCRATCH")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")));
    let dir = root.join(format!("runtime-host-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn pgm_with_comments_and_its_errors() {
    let t = Tensor::activation("x", DType::U8, vec![2, 3, 1]);
    let p = tmp("a.pgm", b"P5\n# a comment\n3 2\n# another\n255\n\x01\x02\x03\x04\x05\x06");
    assert_eq!(load_input(&p, &t).unwrap().values, Values::Int(vec![1, 2, 3, 4, 5, 6]));
    let e = load_input(&tmp("b.pgm", b"P5\n2 2\n255\n\x01\x02\x03\x04"), &t).unwrap_err().to_string();
    assert!(e.contains("b.pgm") && e.contains("[2, 2, 1]") && e.contains("[2, 3, 1]"), "{e}");
    let e = load_input(&tmp("c.pgm", b"P5\n3 2\n255\n\x01\x02"), &t).unwrap_err().to_string();
    assert!(e.contains("needs 6 pixel bytes, file has 2"), "{e}");
    let e = load_input(&tmp("d.pgm", b"P5\n3 2\n65535\n"), &t).unwrap_err().to_string();
    assert!(e.contains("8-bit"), "{e}");
}

#[test]
fn dory_txt_and_raw_bin() {
    let t = Tensor::activation("x", DType::U8, vec![1, 2, 2]);
    let p = tmp("in.txt", b"# input (shape [1, 2, 2]),\n1.000,\n2.000,\n3.000,\n255.000,\n");
    assert_eq!(load_input(&p, &t).unwrap().values, Values::Int(vec![1, 2, 3, 255]));
    let e = load_input(&tmp("bad.txt", b"1,\n300,\n0,\n0,\n"), &t).unwrap_err().to_string();
    assert!(e.contains("value #1 = 300 is not a u8"), "{e}");
    let f = Tensor::activation("x", DType::F32, vec![1, 2, 2]);
    assert_eq!(load_input(&tmp("in.bin", &[9, 8, 7, 6]), &f).unwrap().values, Values::Float(vec![9.0, 8.0, 7.0, 6.0]));
}

#[test]
fn npy_channel_first_is_transposed_to_hwc() {
    let t = Tensor::activation("x", DType::F32, vec![1, 2, 2]); // H=1, W=2, C=2
    let data: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    // [1, C=2, H=1, W=2] in CHW: c0 = (1, 2), c1 = (3, 4) → HWC: (1, 3, 2, 4)
    let p = tmp("x.npy", &npy("<f4", "(1, 2, 1, 2)", &data));
    assert_eq!(load_input(&p, &t).unwrap().values, Values::Float(vec![1.0, 3.0, 2.0, 4.0]));
    let p = tmp("hwc.npy", &npy("|u1", "(1, 2, 2)", &[1, 2, 3, 4]));
    assert_eq!(load_input(&p, &t).unwrap().values, Values::Float(vec![1.0, 2.0, 3.0, 4.0]));
    let e = load_input(&tmp("bad.npy", b"not numpy"), &t).unwrap_err().to_string();
    assert!(e.contains("bad magic"), "{e}");
}

/// One integer conv on a 3x3 input, worked out by hand.
#[test]
fn qconv_requantizes_with_floor_and_clip() {
    let mut g = Graph { name: "t".into(), inputs: vec!["x".into()], outputs: vec!["y".into()], ..Default::default() };
    g.add_tensor(Tensor::activation("x", DType::U8, vec![3, 3, 1]));
    // 2x2 kernel of ones, stride 1, pad 0 → 2x2 window sums; two output channels.
    g.add_tensor(Tensor::constant_int("w", DType::I8, vec![2, 2, 2, 1], vec![1, 1, 1, 1, -1, -1, -1, -1]));
    g.add_tensor(Tensor::constant_int("k", DType::I32, vec![2], vec![3, 1]));
    g.add_tensor(Tensor::constant_int("l", DType::I32, vec![2], vec![-2, 40]));
    let conv = ConvAttrs { kernel: [2, 2], stride: [1, 1], pads: [0; 4], dilation: [1, 1], group: 1 };
    g.nodes.push(Node {
        name: "c".into(),
        op: Op::QConv { conv, requant: Requant { shift: 2, min: 0, max: 15 } },
        inputs: ["x", "w", "k", "l"].map(String::from).to_vec(),
        outputs: vec!["y".into()],
    });
    infer_shapes(&mut g).unwrap();
    let x = Activation { dtype: DType::U8, shape: vec![3, 3, 1], values: Values::Int((1..=9).collect()) };
    let t = run(&g, &[x]).unwrap();
    // sums: 12, 16, 24, 28. ch0: (3s - 2) >> 2 = 8, 11, 17→15, 20→15. ch1: (40 - s) >> 2 = 7, 6, 4, 3.
    assert_eq!(t.outputs[0].values, Values::Int(vec![8, 7, 11, 6, 15, 4, 15, 3]));
}

#[test]
fn pools_and_pad_on_integers() {
    let mut g = Graph { name: "t".into(), inputs: vec!["x".into()], outputs: vec!["m".into()], ..Default::default() };
    g.add_tensor(Tensor::activation("x", DType::U8, vec![2, 3, 1]));
    let p = PoolAttrs { kernel: [2, 2], stride: [2, 2], pads: [0, 0, 0, 1] };
    let avg = Op::QAvgPool {
        pool: p.clone(),
        count_include_pad: false,
        mul: 3,
        add: 1,
        requant: Requant { shift: 1, min: 0, max: 255 },
    };
    let node = |n: &str, op: Op, i: &str| Node { name: n.into(), op, inputs: vec![i.into()], outputs: vec![n.into()] };
    g.nodes = vec![
        node("pad", Op::Pad { pads: [1, 0, 0, 0], value: 0.0 }, "x"),
        node("a", avg, "x"),
        node("m", Op::MaxPool(p), "x"),
    ];
    infer_shapes(&mut g).unwrap();
    let x = Activation { dtype: DType::U8, shape: vec![2, 3, 1], values: Values::Int(vec![1, 2, 3, 4, 5, 6]) };
    let t = run(&g, &[x]).unwrap();
    let by = |n: &str| t.layers.iter().find(|l| l.node == n).unwrap().value.values.clone();
    assert_eq!(by("pad"), Values::Int(vec![0, 0, 0, 1, 2, 3, 4, 5, 6]));
    // windows: {1,2,4,5} sum 12 → (36/4 + 1) >> 1 = 5; {3,6} (padded column not counted) sum 9 → (27/2 + 1) >> 1 = 7
    assert_eq!(by("a"), Values::Int(vec![5, 7]));
    assert_eq!(by("m"), Values::Int(vec![5, 6]));
}

/// A small deterministic generator: the same "random" layers on every run.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 33) as usize) % n
    }
}

#[test]
fn gemm_convolutions_agree_with_the_loops_on_random_layers() {
    use frontnet_runtime_host::{FloatKernels, RunOptions, run_with};
    let mut rng = Lcg(7);
    for case in 0..300 {
        let group = [1, 1, 2, 4][rng.next(4)];
        let (cin, cout) = (group * (1 + rng.next(3)), group * (1 + rng.next(3)));
        let (kh, kw) = (1 + rng.next(3), 1 + rng.next(3));
        let dilation = [1 + rng.next(2), 1 + rng.next(2)];
        let (h, w) = ((kh - 1) * dilation[0] + 1 + rng.next(6), (kw - 1) * dilation[1] + 1 + rng.next(6));
        let conv = ConvAttrs {
            kernel: [kh, kw],
            stride: [1 + rng.next(2), 1 + rng.next(2)],
            pads: [rng.next(kh), rng.next(kw), rng.next(kh), rng.next(kw)],
            dilation,
            group,
        };
        let mut g =
            Graph { name: "c".into(), inputs: vec!["x".into()], outputs: vec!["y".into()], ..Default::default() };
        g.add_tensor(Tensor::activation("x", DType::F32, vec![h, w, cin]));
        let wn = cout * kh * kw * (cin / group);
        g.add_tensor(Tensor::constant_f32(
            "w",
            vec![cout, kh, kw, cin / group],
            (0..wn).map(|_| rng.next(200) as f32 / 100.0 - 1.0).collect(),
        ));
        g.add_tensor(Tensor::constant_f32("b", vec![cout], (0..cout).map(|_| rng.next(100) as f32 / 50.0).collect()));
        g.nodes.push(Node {
            name: "conv".into(),
            op: Op::Conv(conv.clone()),
            inputs: ["x", "w", "b"].map(String::from).to_vec(),
            outputs: vec!["y".into()],
        });
        infer_shapes(&mut g).unwrap();
        let x = Activation {
            dtype: DType::F32,
            shape: vec![h, w, cin],
            values: Values::Float((0..h * w * cin).map(|_| rng.next(256) as f32).collect()),
        };
        let fast = run_with(&g, std::slice::from_ref(&x), RunOptions { float_kernels: FloatKernels::Gemm }).unwrap();
        let slow = run_with(&g, &[x], RunOptions { float_kernels: FloatKernels::Naive }).unwrap();
        let (a, b) = (fast.outputs[0].to_f64(), slow.outputs[0].to_f64());
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() <= 1e-3 * q.abs().max(1.0), "case {case} {conv:?}: {p} vs {q}");
        }
    }
}

/// A 1-D signal as PyTorch writes it, `[1, C, L]`, for an input of one row `[1, L, C]`.
#[test]
fn npy_signal_channel_first_is_transposed_to_one_row() {
    let t = Tensor::activation("x", DType::U8, vec![1, 3, 2]); // one row, L=3, C=2
    // [1, C=2, L=3]: c0 = (1, 2, 3), c1 = (4, 5, 6) → HWC (1, 4, 2, 5, 3, 6)
    let p = tmp("sig.npy", &npy("|u1", "(1, 2, 3)", &[1, 2, 3, 4, 5, 6]));
    assert_eq!(load_input(&p, &t).unwrap().values, Values::Int(vec![1, 4, 2, 5, 3, 6]));
}
