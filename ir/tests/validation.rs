//! Validation and shape inference on hand-built graphs: each broken graph is rejected with an
//! error that names the place.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_ir::counts::node_counts;
use frontnet_ir::shape::infer_shapes;
use frontnet_ir::validate::validate;
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};

fn conv(group: usize, kernel: usize, stride: usize, pad: usize) -> ConvAttrs {
    ConvAttrs { kernel: [kernel; 2], stride: [stride; 2], pads: [pad; 4], dilation: [1, 1], group }
}

/// x [8, 10, 4] (u8) → depthwise 3x3/2 → pointwise 1x1 → 2x2 max-pool → QAdd with itself → linear.
fn integer_graph() -> Graph {
    let mut g = Graph { name: "t".into(), inputs: vec!["x".into()], outputs: vec!["y".into()], ..Default::default() };
    g.add_tensor(Tensor::activation("x", DType::U8, vec![8, 10, 4]));
    let req = Requant { shift: 4, min: 0, max: 255 };
    g.add_tensor(Tensor::constant_int("dw.w", DType::I8, vec![4, 3, 3, 1], vec![1; 36]));
    g.add_tensor(Tensor::constant_int("pw.w", DType::I8, vec![6, 1, 1, 4], vec![-1; 24]));
    for (n, c) in [("dw", 4), ("pw", 6)] {
        g.add_tensor(Tensor::constant_int(format!("{n}.k"), DType::I32, vec![c], vec![3; c]));
        g.add_tensor(Tensor::constant_int(format!("{n}.l"), DType::I32, vec![c], vec![100; c]));
    }
    g.add_tensor(Tensor::constant_int("fc.w", DType::I8, vec![2, 24], vec![1; 48]));
    let node = |name: &str, op: Op, inputs: &[&str], out: &str| Node {
        name: name.into(),
        op,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: vec![out.into()],
    };
    g.nodes = vec![
        node("dw", Op::QConv { conv: conv(4, 3, 2, 1), requant: req.clone() }, &["x", "dw.w", "dw.k", "dw.l"], "a"),
        node("pw", Op::QConv { conv: conv(1, 1, 1, 0), requant: req.clone() }, &["a", "pw.w", "pw.k", "pw.l"], "b"),
        node("pool", Op::MaxPool(PoolAttrs { kernel: [2, 2], stride: [2, 2], pads: [0; 4] }), &["b"], "c"),
        node(
            "add",
            Op::QAdd { mul_a: 1, mul_b: 1, requant: Requant { shift: 1, min: 0, max: 255 }, saturate: false },
            &["c", "c"],
            "d",
        ),
        node("flat", Op::Flatten, &["d"], "e"),
        node("fc", Op::QLinear { requant: None }, &["e", "fc.w"], "y"),
    ];
    infer_shapes(&mut g).unwrap();
    g
}

fn err(g: &Graph) -> String {
    validate(g).expect_err("the graph should be rejected").to_string()
}

#[test]
fn shapes_are_inferred_for_depthwise_pointwise_pool_add_linear() {
    let g = integer_graph();
    validate(&g).unwrap();
    let shape = |n: &str| g.tensors[n].shape.clone();
    assert_eq!(shape("a"), [4, 5, 4]);
    assert_eq!(shape("b"), [4, 5, 6]);
    assert_eq!(shape("c"), [2, 2, 6]);
    assert_eq!(shape("y"), [2]);
    assert_eq!(g.tensors["y"].dtype, DType::I32);
    assert_eq!(g.tensors["b"].dtype, DType::U8);
    let dw = node_counts(&g, &g.nodes[0]).unwrap();
    assert_eq!((dw.macs, dw.params, dw.requant_bytes), (4 * 5 * 4 * 9, 36, 32));
    let pw = node_counts(&g, &g.nodes[1]).unwrap();
    assert_eq!((pw.macs, pw.params), (4 * 5 * 6 * 4, 24));
}

#[test]
fn a_wrong_declared_shape_is_named() {
    let mut g = integer_graph();
    g.tensors.get_mut("b").unwrap().shape = vec![4, 5, 7];
    let e = err(&g);
    assert!(e.contains("node 'pw'") && e.contains("[4, 5, 7]") && e.contains("[4, 5, 6]"), "{e}");
}

#[test]
fn a_weight_that_does_not_match_the_input_is_named() {
    let mut g = integer_graph();
    g.tensors.insert("pw.w".into(), Tensor::constant_int("pw.w", DType::I8, vec![6, 1, 1, 5], vec![0; 30]));
    let e = err(&g);
    assert!(e.contains("node 'pw'") && e.contains("pw.w"), "{e}");
}

#[test]
fn a_group_that_does_not_divide_is_named() {
    let mut g = integer_graph();
    g.nodes[0].op = Op::QConv { conv: conv(3, 3, 2, 1), requant: Requant { shift: 4, min: 0, max: 255 } };
    assert!(err(&g).contains("group 3"));
}

#[test]
fn a_cycle_names_its_nodes() {
    let mut g = integer_graph();
    g.nodes[0].inputs[0] = "c".into(); // dw reads pool's output: dw → pw → pool → dw
    let e = err(&g);
    assert!(e.contains("cycle") && e.contains("\"dw\"") && e.contains("\"pool\"") && !e.contains("\"fc\""), "{e}");
}

#[test]
fn a_tensor_defined_twice_is_named() {
    let mut g = integer_graph();
    g.nodes[1].outputs[0] = "a".into();
    assert!(err(&g).contains("'a' is already defined by node 'dw'"));
}

#[test]
fn a_missing_constant_is_named() {
    let mut g = integer_graph();
    g.tensors.remove("dw.k");
    let e = err(&g);
    assert!(e.contains("dw.k"), "{e}");
}

#[test]
fn an_undefined_activation_is_named() {
    let mut g = integer_graph();
    g.add_tensor(Tensor::activation("ghost", DType::U8, vec![2, 2, 6]));
    g.nodes[3].inputs[1] = "ghost".into();
    assert!(err(&g).contains("'ghost' is neither a graph input"));
}

#[test]
fn out_of_range_and_non_finite_constants_are_named() {
    let mut g = integer_graph();
    g.tensors.get_mut("dw.w").unwrap().data = Some(frontnet_ir::TensorData::Int(vec![200; 36].into()));
    assert!(err(&g).contains("tensor 'dw.w': element 0 = 200 is outside i8 range"));
    let mut g = integer_graph();
    g.add_tensor(Tensor::constant_f32("nan", vec![2], vec![1.0, f32::NAN]));
    assert!(err(&g).contains("tensor 'nan': element 1 is NaN"));
    let mut g = integer_graph();
    g.tensors.get_mut("fc.w").unwrap().shape = vec![2, 25];
    assert!(err(&g).contains("needs 50 elements, data has 48"));
}

#[test]
fn a_kernel_larger_than_the_input_is_named() {
    let mut g = integer_graph();
    g.nodes[2].op = Op::MaxPool(PoolAttrs { kernel: [5, 5], stride: [1, 1], pads: [0; 4] });
    assert!(err(&g).contains("does not fit"));
}

/// Integer weights outside int8 (a NEMO weight of 1000, an i32 weight tensor) are rejected with
/// the node, tensor and value: every deployment stores them as bytes.
#[test]
fn integer_weights_outside_int8_are_named() {
    for (tensor, dtype) in [("pw.w", DType::I8), ("fc.w", DType::I32)] {
        let mut g = integer_graph();
        let t = g.tensors.get_mut(tensor).unwrap();
        t.dtype = dtype;
        if let Some(frontnet_ir::TensorData::Int(v)) = &mut t.data {
            let mut values = v.to_vec();
            values[3] = 1000;
            *v = values.into();
        }
        let e = validate(&g).unwrap_err().to_string();
        // An i8 tensor's own range check names it first; an i32 one is caught at its layer.
        let named = e.contains(&format!("'{tensor}'")) && e.contains("1000");
        assert!(named && (e.contains("int8") || e.contains("i8 range")), "{e}");
    }
}
