#!/usr/bin/env python3
"""Builds the synthetic ONNX fixtures of tests/fixtures/synthetic and their expected outputs.

DORY's op set beyond what Frontnet uses (depthwise and pointwise conv, Pad, average pooling,
global average pooling, residual Add, Gemm without transB, MatMul, old-PyTorch flatten
subgraphs, trailing Softmax/LogSoftmax/Sigmoid) in float graphs and in NEMO-style integer
graphs. The expected outputs come from onnxruntime, an oracle independent of this project.

Run once by a developer (needs `pip install onnx onnxruntime numpy`); the outputs are committed,
so the tests need no Python:  python3 scripts/make_synthetic_fixtures.py
"""
import json
import os

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "synthetic")
rng = np.random.default_rng(20261212)


class G:
    def __init__(self):
        self.nodes, self.inits, self.n = [], [], 0

    def name(self, base):
        self.n += 1
        return f"{base}_{self.n}"

    def const(self, arr, base="c"):
        n = self.name(base)
        self.inits.append(numpy_helper.from_array(np.asarray(arr), n))
        return n

    def op(self, op_type, inputs, **attrs):
        out = self.name(op_type.lower())
        self.nodes.append(helper.make_node(op_type, inputs, [out], name=f"/{out}", **attrs))
        return out

    def save(self, fname, x_shape, out, out_shape, opset, x, heads=None):
        """heads: [(name, shape)] when the graph has several outputs (out, out_shape unused)."""
        outs = heads or [(out, out_shape)]
        graph = helper.make_graph(
            self.nodes, fname, [helper.make_tensor_value_info("x", TensorProto.FLOAT, x_shape)],
            [helper.make_tensor_value_info(o, TensorProto.FLOAT, sh) for o, sh in outs], self.inits)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="fixtures")
        model.ir_version = 7 if opset >= 13 else 4
        onnx.checker.check_model(model)
        path = os.path.join(OUT, fname + ".onnx")
        onnx.save(model, path)
        ys = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(None, {"x": x})
        np.save(os.path.join(OUT, fname + ".input.npy"), x)
        expected = {"source": "onnxruntime " + ort.__version__,
                    "output": [float(v) for y in ys for v in y.flatten()]}
        if heads:
            expected["outputs"] = {o: [float(v) for v in y.flatten()] for (o, _), y in zip(outs, ys)}
        with open(os.path.join(OUT, fname + ".expected.json"), "w") as f:
            json.dump(expected, f, indent=1)
        print(fname, expected["output"][:6])


def float_ops(opset):
    g = G()
    x = rng.uniform(0, 1, (1, 4, 9, 9)).astype(np.float32)
    if opset >= 11:
        p = g.op("Pad", ["x", g.const(np.array([0, 0, 1, 1, 0, 0, 1, 1], np.int64))], mode="constant")
    else:
        p = g.op("Pad", ["x"], pads=[0, 0, 1, 1, 0, 0, 1, 1], mode="constant", value=0.0)
    dw = g.op("Conv", [p, g.const(rng.normal(0, 0.5, (4, 1, 3, 3)).astype(np.float32)), g.const(rng.normal(0, 0.1, 4).astype(np.float32))],
              kernel_shape=[3, 3], group=4, strides=[1, 1], pads=[0, 0, 0, 0])
    r = g.op("Relu", [dw])
    pw = g.op("Conv", [r, g.const(rng.normal(0, 0.5, (8, 4, 1, 1)).astype(np.float32))], kernel_shape=[1, 1])
    bn = g.op("BatchNormalization", [pw] + [g.const(v.astype(np.float32)) for v in
              (rng.uniform(0.5, 1.5, 8), rng.normal(0, 0.1, 8), rng.normal(0, 0.1, 8), rng.uniform(0.5, 2, 8))], epsilon=1e-5)
    if opset >= 11:
        c = g.op("Clip", [bn, g.const(np.array(0, np.float32)), g.const(np.array(6, np.float32))])
    else:
        c = g.op("Clip", [bn], min=0.0, max=6.0)
    ap = g.op("AveragePool", [c], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1], count_include_pad=0)
    br = g.op("Conv", [ap, g.const(rng.normal(0, 0.3, (8, 8, 3, 3)).astype(np.float32))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    s = g.op("Add", [ap, br])
    mp = g.op("MaxPool", [s], kernel_shape=[2, 2], strides=[1, 1])
    gap = g.op("GlobalAveragePool", [mp])
    d = g.op("Dropout", [gap]) if opset >= 13 else gap
    f = g.op("Flatten", [d], axis=1)
    fc = g.op("Gemm", [f, g.const(rng.normal(0, 0.5, (8, 5)).astype(np.float32)), g.const(rng.normal(0, 0.1, 5).astype(np.float32))], transB=0)
    mm = g.op("MatMul", [fc, g.const(rng.normal(0, 0.5, (5, 3)).astype(np.float32))])
    out = g.op("Softmax", [mm], axis=1)
    g.save(f"float_ops_opset{opset}", [1, 4, 9, 9], out, [1, 3], opset, x)


def requant(g, x, kappa, lamda, m, d, opset=9):
    """NEMO's chain: Mul(κ) → Add(λ) → Cast → Mul(M) → Div(D) → Cast → Clip(0, 255)."""
    a = g.op("Mul", [g.const(kappa), x])
    b = g.op("Add", [a, g.const(lamda)])
    c = g.op("Cast", [b], to=TensorProto.INT64)
    e = g.op("Mul", [c, g.const(np.array([m], np.int64))])
    f = g.op("Div", [e, g.const(np.array([d], np.int64))])
    h = g.op("Cast", [f], to=TensorProto.FLOAT)
    if opset >= 11:
        return g.op("Clip", [h, g.const(np.array(0, np.float32)), g.const(np.array(255, np.float32))])
    return g.op("Clip", [h], min=0.0, max=255.0)


def ints(lo, hi, shape):
    return rng.integers(lo, hi + 1, shape).astype(np.float32)


def integer_ops():
    """Integer-deployable graph as NEMO writes it (opset 9), kept small enough that
    onnxruntime's float32 arithmetic stays exact (|values| < 2^24)."""
    g = G()
    x = ints(0, 255, (1, 3, 8, 8))
    p = g.op("Pad", ["x"], pads=[0, 0, 1, 1, 0, 0, 1, 1], mode="constant", value=0.0)
    c0 = g.op("Conv", [p, g.const(ints(-8, 8, (8, 3, 3, 3)))], kernel_shape=[3, 3], strides=[1, 1], pads=[0, 0, 0, 0])
    y0 = requant(g, c0, ints(1, 6, (1, 8, 1, 1)), ints(-500, 500, (1, 8, 1, 1)), 3, 256)
    # depthwise 3x3 stride 2, then pointwise; λ added before κ's Mul here (dataflow, not order)
    c1 = g.op("Conv", [y0, g.const(ints(-8, 8, (8, 1, 3, 3)))], kernel_shape=[3, 3], group=8, strides=[2, 2], pads=[1, 1, 1, 1])
    y1 = requant(g, c1, ints(1, 4, (1, 8, 1, 1)), ints(-300, 300, (1, 8, 1, 1)), 5, 512)
    c2 = g.op("Conv", [y1, g.const(ints(-8, 8, (8, 8, 1, 1)))], kernel_shape=[1, 1])
    y2 = requant(g, c2, ints(1, 4, (1, 8, 1, 1)), ints(-300, 300, (1, 8, 1, 1)), 7, 1024)
    # residual: y = clip(floor((y1·M1 + y2·M2) / D))
    m1 = g.op("Mul", [y1, g.const(np.array([3], np.float32))])
    m2 = g.op("Mul", [y2, g.const(np.array([5], np.float32))])
    s = g.op("Add", [m1, m2])
    dv = g.op("Div", [s, g.const(np.array([8], np.float32))])
    fl = g.op("Floor", [dv])
    y3 = g.op("Clip", [fl], min=0.0, max=255.0)
    # average pooling, floored, then requantized
    ap = g.op("AveragePool", [y3], kernel_shape=[2, 2], strides=[2, 2])
    apf = g.op("Floor", [ap])
    am = g.op("Mul", [apf, g.const(np.array([7], np.float32))])
    ad = g.op("Div", [am, g.const(np.array([4], np.float32))])
    af = g.op("Floor", [ad])
    y4 = g.op("Clip", [af], min=0.0, max=255.0)
    mp = g.op("MaxPool", [y4], kernel_shape=[2, 2], strides=[1, 1], pads=[0, 0, 0, 0])
    # old PyTorch flatten: Shape → Gather → Unsqueeze → Concat → Reshape
    sh = g.op("Shape", [mp])
    g0 = g.op("Gather", [sh, g.const(np.array(0, np.int64))], axis=0)
    u0 = g.op("Unsqueeze", [g0], axes=[0])
    cat = g.op("Concat", [u0, g.const(np.array([-1], np.int64))], axis=0)
    fl2 = g.op("Reshape", [mp, cat])
    fc = g.op("Gemm", [fl2, g.const(ints(-20, 20, (6, 8))), g.const(ints(-50, 50, (6,)))], transB=1)
    out = g.op("LogSoftmax", [fc], axis=1)
    g.save("integer_ops", [1, 3, 8, 8], out, [1, 6], 9, x)


def integer_gap():
    """Integer GlobalAveragePool (floored), an integer MatMul and a trailing Sigmoid."""
    g = G()
    x = ints(0, 255, (1, 2, 5, 7))
    c0 = g.op("Conv", ["x", g.const(ints(-8, 8, (4, 2, 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    y0 = requant(g, c0, ints(1, 5, (1, 4, 1, 1)), ints(-900, 900, (1, 4, 1, 1)), 9, 2048)
    gp = g.op("GlobalAveragePool", [y0])
    gf = g.op("Floor", [gp])
    fl = g.op("Flatten", [gf], axis=1)
    fc = g.op("MatMul", [fl, g.const(ints(-3, 3, (4, 2)))])
    out = g.op("Sigmoid", [fc])
    g.save("integer_gap", [1, 2, 5, 7], out, [1, 2], 9, x)


def integer_pool_requant():
    """Average pooling requantized as NEMO/DORY do it (no Floor in between):
    AveragePool → Mul(M) → Div(D) → Floor → Clip, a 3x3 window with padding (n = 9 or fewer
    taps), then a global average pool with its own requantization."""
    g = G()
    x = ints(0, 255, (1, 4, 7, 9))
    c0 = g.op("Conv", ["x", g.const(ints(-8, 8, (6, 4, 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    y0 = requant(g, c0, ints(1, 5, (1, 6, 1, 1)), ints(-900, 900, (1, 6, 1, 1)), 11, 4096)
    ap = g.op("AveragePool", [y0], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1], count_include_pad=0)
    am = g.op("Mul", [ap, g.const(np.array([37], np.float32))])
    ad = g.op("Div", [am, g.const(np.array([16], np.float32))])
    y1 = g.op("Clip", [g.op("Floor", [ad])], min=0.0, max=255.0)
    gp = g.op("GlobalAveragePool", [y1])
    gm = g.op("Mul", [gp, g.const(np.array([45], np.float32))])
    gd = g.op("Div", [gm, g.const(np.array([32], np.float32))])
    y2 = g.op("Clip", [g.op("Floor", [gd])], min=0.0, max=255.0)
    fl = g.op("Flatten", [y2], axis=1)
    out = g.op("Gemm", [fl, g.const(ints(-9, 9, (3, 6))), g.const(ints(-9, 9, (3,)))], transB=1)
    g.save("integer_pool_requant", [1, 4, 7, 9], out, [1, 3], 9, x)


def integer_mlp():
    """Integer fully-connected layers as NEMO writes an MLP: Gemm → per-channel batch-norm
    (Mul κ, Add λ) → Cast → Mul(M) → Div(D) → Cast → Clip, then a final Gemm."""
    g = G()
    x = ints(0, 255, (1, 2, 3, 4))
    fl = g.op("Flatten", ["x"], axis=1)
    h = g.op("Gemm", [fl, g.const(ints(-6, 6, (10, 24))), g.const(ints(-90, 90, (10,)))], transB=1)
    y = requant(g, h, ints(1, 7, (1, 10)), ints(-3000, 3000, (1, 10)), 13, 4096)
    out = g.op("Gemm", [y, g.const(ints(-9, 9, (3, 10))), g.const(ints(-20, 20, (3,)))], transB=1)
    g.save("integer_mlp", [1, 2, 3, 4], out, [1, 3], 9, x)


def float_clip_bounds():
    """Clip with only a lower bound (ReLU-like, opset 13): the missing max is no bound."""
    g = G()
    x = rng.uniform(-1, 1, (1, 2, 4, 4)).astype(np.float32)
    c = g.op("Conv", ["x", g.const(rng.normal(0, 1, (3, 2, 1, 1)).astype(np.float32))], kernel_shape=[1, 1])
    clip = g.op("Clip", [c, g.const(np.array(-0.25, np.float32))])
    out = g.op("Flatten", [g.op("GlobalAveragePool", [clip])], axis=1)
    g.save("float_clip_min_only", [1, 2, 4, 4], out, [1, 3], 13, x)


def integer_residual_no_clip(name, branch_max):
    """NEMO's residual add feeding a conv directly: Add(a, b) with no clip after it. With
    branch_max 127 the sum stays in uint8 (onnxruntime and DORY's saturating add agree); with 255
    it overflows for some values, where DORY's add kernel saturates and onnxruntime does not."""
    g = G()
    x = ints(0, 255, (1, 2, 6, 6))

    def chain(c, cout, m, d):
        a = g.op("Mul", [g.const(ints(1, 4, (1, cout, 1, 1))), c])
        b = g.op("Add", [a, g.const(ints(-200, 600, (1, cout, 1, 1)))])
        e = g.op("Cast", [b], to=TensorProto.INT64)
        f = g.op("Div", [g.op("Mul", [e, g.const(np.array([m], np.int64))]), g.const(np.array([d], np.int64))])
        return g.op("Clip", [g.op("Cast", [f], to=TensorProto.FLOAT)], min=0.0, max=float(branch_max))

    a = chain(g.op("Conv", ["x", g.const(ints(-6, 6, (4, 2, 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1]), 4, 3, 64)
    b = chain(g.op("Conv", [a, g.const(ints(-6, 6, (4, 4, 1, 1)))], kernel_shape=[1, 1]), 4, 5, 64)
    s = g.op("Add", [a, b])
    c = chain(g.op("Conv", [s, g.const(ints(-6, 6, (3, 4, 1, 1)))], kernel_shape=[1, 1]), 3, 1, 16)
    f = g.op("Flatten", [c], axis=1)
    out = g.op("Gemm", [f, g.const(ints(-9, 9, (5, 3 * 6 * 6))), g.const(ints(-20, 20, (5,)))], transB=1)
    g.save(name, [1, 2, 6, 6], out, [1, 5], 9, x)


def integer_temporal():
    """A 1-D integer network as NEMO exports temporal convolutions: input [1, C, L], Conv with
    kernel_shape [K], a dilated causal conv (left pad only), a strided conv, a 1-D max-pool."""
    g = G()
    x = ints(0, 255, (1, 3, 32))

    def chain(c, cout, m, d):
        a = g.op("Mul", [g.const(ints(1, 4, (1, cout, 1))), c])
        b = g.op("Add", [a, g.const(ints(-200, 600, (1, cout, 1)))])
        e = g.op("Cast", [b], to=TensorProto.INT64)
        f = g.op("Div", [g.op("Mul", [e, g.const(np.array([m], np.int64))]), g.const(np.array([d], np.int64))])
        return g.op("Clip", [g.op("Cast", [f], to=TensorProto.FLOAT)], min=0.0, max=255.0)

    c0 = g.op("Conv", ["x", g.const(ints(-6, 6, (8, 3, 3)))], kernel_shape=[3], pads=[1, 1])
    y0 = chain(c0, 8, 3, 128)
    c1 = g.op("Conv", [y0, g.const(ints(-6, 6, (8, 8, 3)))], kernel_shape=[3], dilations=[2], pads=[4, 0])
    y1 = chain(c1, 8, 1, 128)
    c2 = g.op("Conv", [y1, g.const(ints(-6, 6, (6, 8, 5)))], kernel_shape=[5], strides=[2], pads=[2, 2])
    y2 = chain(c2, 6, 1, 128)
    mp = g.op("MaxPool", [y2], kernel_shape=[2], strides=[2])
    f = g.op("Flatten", [mp], axis=1)
    out = g.op("Gemm", [f, g.const(ints(-9, 9, (4, 6 * 8))), g.const(ints(-20, 20, (4,)))], transB=1)
    g.save("integer_temporal", [1, 3, 32], out, [1, 4], 9, x)


def integer_requant_anywhere():
    """Requantizations that follow another integer op rather than closing a layer: a per-channel
    batch-norm after a max-pool and after a conv's own clip, NEMO's two-stage residual add
    (Add → Div(2^k) → Floor → Cast → Mul(M) → Div(2^d) → Cast → Clip, its first stage wider than
    uint8), and a batch-norm after a hidden linear layer."""
    g = G()
    x = ints(0, 255, (1, 3, 8, 8))

    def bn(t, cout, d):
        a = g.op("Mul", [t, g.const(ints(-3, 6, (1, cout, 1, 1)))])
        b = g.op("Add", [a, g.const(ints(-300, 600, (1, cout, 1, 1)))])
        return g.op("Clip", [g.op("Floor", [g.op("Div", [b, g.const(np.array([d], np.float32))])])], min=0.0, max=255.0)

    c0 = g.op("Conv", ["x", g.const(ints(-6, 6, (8, 3, 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    y0 = requant(g, c0, ints(1, 4, (1, 8, 1, 1)), ints(-300, 300, (1, 8, 1, 1)), 3, 256)
    mp = g.op("MaxPool", [y0], kernel_shape=[2, 2], strides=[2, 2])
    y1 = bn(mp, 8, 4)
    c1 = g.op("Conv", [y1, g.const(ints(-6, 6, (8, 8, 1, 1)))], kernel_shape=[1, 1])
    y2 = requant(g, c1, ints(1, 4, (1, 8, 1, 1)), ints(-300, 300, (1, 8, 1, 1)), 5, 512)
    s = g.op("Add", [g.op("Mul", [y1, g.const(np.array([3], np.float32))]),
                     g.op("Mul", [y2, g.const(np.array([5], np.float32))])])
    st = g.op("Cast", [g.op("Floor", [g.op("Div", [s, g.const(np.array([2], np.float32))])])], to=TensorProto.INT64)
    sm = g.op("Div", [g.op("Mul", [st, g.const(np.array([3], np.int64))]), g.const(np.array([16], np.int64))])
    y3 = g.op("Clip", [g.op("Cast", [sm], to=TensorProto.FLOAT)], min=0.0, max=255.0)
    c2 = g.op("Conv", [y3, g.const(ints(-6, 6, (6, 8, 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    y4 = requant(g, c2, ints(1, 4, (1, 6, 1, 1)), ints(-300, 300, (1, 6, 1, 1)), 3, 1024)
    y5 = bn(y4, 6, 8)
    f = g.op("Flatten", [y5], axis=1)
    h = g.op("Gemm", [f, g.const(ints(-6, 6, (10, 96))), g.const(ints(-90, 90, (10,)))], transB=1)
    y6 = requant(g, h, ints(-5, 7, (1, 10)), ints(-3000, 3000, (1, 10)), 13, 8192)
    out = g.op("Gemm", [y6, g.const(ints(-9, 9, (3, 10))), g.const(ints(-20, 20, (3,)))], transB=1)
    g.save("integer_requant_anywhere", [1, 3, 8, 8], out, [1, 3], 9, x)


def heads_trunk(g, x_shape, opset):
    """A small NEMO-style drone-navigation trunk: conv, max-pool, a strided conv, a residual
    add, and a final linear layer with 5 integer outputs, kept small for the output heads."""
    x = ints(0, 255, x_shape)
    c0 = g.op("Conv", ["x", g.const(ints(-6, 6, (6, x_shape[1], 3, 3)))], kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    y0 = requant(g, c0, ints(1, 4, (1, 6, 1, 1)), ints(-300, 300, (1, 6, 1, 1)), 3, 256, opset)
    mp = g.op("MaxPool", [y0], kernel_shape=[2, 2], strides=[2, 2])
    c1 = g.op("Conv", [mp, g.const(ints(-6, 6, (6, 6, 3, 3)))], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
    y1 = requant(g, c1, ints(1, 4, (1, 6, 1, 1)), ints(-300, 300, (1, 6, 1, 1)), 1, 512, opset)
    f = g.op("Flatten", [y1], axis=1)
    fc = g.op("Gemm", [f, g.const(ints(-2, 2, (5, 6 * 2 * 2))), g.const(ints(-20, 20, (5,)))], transB=1)
    return x, fc


def integer_two_heads():
    """PULP-DroNet's two heads on one linear layer, as PyTorch exports `x[:, 0]` and
    `sigmoid(x[:, 1])` (opset 9): Gather with a scalar index, one output per head."""
    g = G()
    x, fc = heads_trunk(g, [1, 1, 8, 8], 9)
    steer = g.op("Gather", [fc, g.const(np.array(0, np.int64))], axis=1)
    coll = g.op("Sigmoid", [g.op("Gather", [fc, g.const(np.array(3, np.int64))], axis=1)])
    g.save("integer_two_heads", [1, 1, 8, 8], None, None, 9, x, heads=[(steer, [1]), (coll, [1])])


def integer_heads_slice_split():
    """Output heads cut by Slice (opset 13: starts/ends/axes as inputs) and by Split (its sizes
    as an input): a Softmax over two classes, a Sigmoid over three, and the split's raw parts."""
    g = G()
    x, fc = heads_trunk(g, [1, 2, 8, 8], 13)
    cls = g.op("Softmax", [g.op("Slice", [fc] + [g.const(np.array([v], np.int64)) for v in (0, 2, 1)])], axis=1)
    tail = g.op("Sigmoid", [g.op("Slice", [fc] + [g.const(np.array([v], np.int64)) for v in (2, 2**62, -1)])])
    a, b = g.name("split_a"), g.name("split_b")
    g.nodes.append(helper.make_node("Split", [fc, g.const(np.array([4, 1], np.int64))], [a, b], name="/split", axis=1))
    g.save("integer_heads_slice_split", [1, 2, 8, 8], None, None, 13, x,
           heads=[(cls, [1, 2]), (tail, [1, 3]), (a, [1, 4]), (b, [1, 1])])


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    float_ops(13)
    float_ops(9)
    integer_ops()
    integer_gap()
    integer_pool_requant()
    integer_mlp()
    float_clip_bounds()
    integer_residual_no_clip("integer_residual_in_range", 127)
    integer_residual_no_clip("integer_residual_saturating", 255)
    integer_temporal()
    integer_requant_anywhere()
    integer_two_heads()
    integer_heads_slice_split()
