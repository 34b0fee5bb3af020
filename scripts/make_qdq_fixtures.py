#!/usr/bin/env python3
"""Builds the QDQ ONNX fixtures of tests/fixtures/qdq with onnxruntime's own quantizer.

Small float networks of the kinds DORY deploys (conv + ReLU, max-pool, depthwise conv, residual
add, global average pooling, Gemm/MatMul heads) are quantized by
`onnxruntime.quantization.quantize_static` in QDQ format — per-tensor and per-channel weight
scales, uint8 and int8 activations — and run by onnxruntime. Each fixture has:
- NAME.onnx: the QDQ model;
- NAME.input.npy: the network's uint8 input, QuantizeLinear(x) as onnxruntime computes it (int8
  values + 128), as float32 [1, C, H, W];
- NAME.expected.json: onnxruntime's float output on x, its input scale and zero point, and every
  QuantizeLinear output (as uint8, int8 + 128) by tensor name: the per-layer reference.

Run once by a developer (`pip install onnx onnxruntime numpy`); the outputs are committed, so
the tests need no Python:  python3 scripts/make_qdq_fixtures.py
"""
import json
import os

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "qdq")
rng = np.random.default_rng(20261215)


def const(name, arr):
    return numpy_helper.from_array(np.asarray(arr, np.float32), name)


def residual_net():
    """conv 3x3 + ReLU → max-pool → depthwise 3x3 + ReLU → add (residual) → GAP → Gemm."""
    n, i = [], []
    i += [const("w0", rng.normal(0, 0.3, (8, 3, 3, 3))), const("b0", rng.normal(0, 0.1, 8))]
    n.append(helper.make_node("Conv", ["x", "w0", "b0"], ["c0"], pads=[1, 1, 1, 1], name="conv0"))
    n.append(helper.make_node("Relu", ["c0"], ["r0"], name="relu0"))
    n.append(helper.make_node("MaxPool", ["r0"], ["p0"], kernel_shape=[2, 2], strides=[2, 2], name="pool0"))
    i += [const("w1", rng.normal(0, 0.3, (8, 1, 3, 3))), const("b1", rng.normal(0, 0.1, 8))]
    n.append(helper.make_node("Conv", ["p0", "w1", "b1"], ["c1"], pads=[1, 1, 1, 1], group=8, name="dw1"))
    n.append(helper.make_node("Relu", ["c1"], ["r1"], name="relu1"))
    i += [const("w2", rng.normal(0, 0.3, (8, 8, 1, 1)))]
    n.append(helper.make_node("Conv", ["r1", "w2"], ["c2"], name="pw2"))
    n.append(helper.make_node("Relu", ["c2"], ["r2"], name="relu2"))
    n.append(helper.make_node("Add", ["r2", "p0"], ["a2"], name="add2"))
    n.append(helper.make_node("GlobalAveragePool", ["a2"], ["g"], name="gap"))
    n.append(helper.make_node("Flatten", ["g"], ["f"], axis=1, name="flat"))
    i += [const("wf", rng.normal(0, 0.3, (4, 8))), const("bf", rng.normal(0, 0.1, 4))]
    n.append(helper.make_node("Gemm", ["f", "wf", "bf"], ["y"], transB=1, name="fc"))
    return n, i, [1, 3, 8, 8], [1, 4]


def mlp_net():
    """strided conv + ReLU → flatten → Gemm + ReLU → MatMul (a linear head)."""
    n, i = [], []
    i += [const("w0", rng.normal(0, 0.3, (6, 2, 3, 3))), const("b0", rng.normal(0, 0.1, 6))]
    n.append(helper.make_node("Conv", ["x", "w0", "b0"], ["c0"], strides=[2, 2], name="conv0"))
    n.append(helper.make_node("Relu", ["c0"], ["r0"], name="relu0"))
    n.append(helper.make_node("Flatten", ["r0"], ["f"], axis=1, name="flat"))
    i += [const("w1", rng.normal(0, 0.2, (12, 6 * 3 * 3))), const("b1", rng.normal(0, 0.1, 12))]
    n.append(helper.make_node("Gemm", ["f", "w1", "b1"], ["h"], transB=1, name="fc1"))
    n.append(helper.make_node("Relu", ["h"], ["hr"], name="relu1"))
    i += [const("w2", rng.normal(0, 0.3, (12, 3)))]
    n.append(helper.make_node("MatMul", ["hr", "w2"], ["y"], name="fc2"))
    return n, i, [1, 2, 7, 7], [1, 3]


def make(fname, net, per_channel, activation_type):
    nodes, inits, x_shape, y_shape = net()
    graph = helper.make_graph(nodes, fname, [helper.make_tensor_value_info("x", TensorProto.FLOAT, x_shape)],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, y_shape)], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="fixtures")
    model.ir_version = 8
    float_path = os.path.join(OUT, fname + ".float.onnx")
    onnx.save(model, float_path)
    calib = [rng.uniform(0, 1, x_shape).astype(np.float32) for _ in range(32)]

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter([{"x": c} for c in calib])

        def get_next(self):
            return next(self.it, None)

    path = os.path.join(OUT, fname + ".onnx")
    quantize_static(float_path, path, Reader(), quant_format=QuantFormat.QDQ, per_channel=per_channel,
                    activation_type=activation_type, weight_type=QuantType.QInt8)
    os.remove(float_path)
    x = rng.uniform(0, 1, x_shape).astype(np.float32)
    q = onnx.load(path)
    y = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]
    # Every QuantizeLinear output as an extra graph output: the per-layer reference.
    qouts = [n.output[0] for n in q.graph.node if n.op_type == "QuantizeLinear"]
    signed = activation_type == QuantType.QInt8
    probe = onnx.load(path)
    for name in qouts:
        probe.graph.output.append(helper.make_tensor_value_info(
            name, TensorProto.INT8 if signed else TensorProto.UINT8, None))
    sess = ort.InferenceSession(probe.SerializeToString(), providers=["CPUExecutionProvider"])
    values = sess.run(qouts, {"x": x})
    shift = 128 if signed else 0
    layers = {name: [int(v) + shift for v in np.asarray(val).flatten()] for name, val in zip(qouts, values)}
    inits = {t.name: numpy_helper.to_array(t) for t in q.graph.initializer}
    x_q = next(n for n in q.graph.node if n.op_type == "QuantizeLinear" and n.input[0] == "x")
    np.save(os.path.join(OUT, fname + ".input.npy"),
            (np.asarray(layers[x_q.output[0]], np.float32).reshape(x_shape)))
    y_q = next(n for n in q.graph.node if n.op_type == "QuantizeLinear" and n.output[0] in
               [d.input[0] for d in q.graph.node if d.op_type == "DequantizeLinear" and d.output[0] == "y"])
    with open(os.path.join(OUT, fname + ".expected.json"), "w") as f:
        json.dump({
            "source": "onnxruntime " + ort.__version__ + " quantize_static (QDQ)",
            "output": [float(v) for v in y.flatten()],
            "output_scale": float(inits[y_q.input[1]]),
            "layers": layers,
        }, f, indent=1)
    print(fname, y.flatten(), len(layers), "quantized tensors")


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    make("residual_per_channel_u8", residual_net, True, QuantType.QUInt8)
    make("residual_per_tensor_s8", residual_net, False, QuantType.QInt8)
    make("mlp_per_channel_s8", mlp_net, True, QuantType.QInt8)
    make("mlp_per_tensor_u8", mlp_net, False, QuantType.QUInt8)
