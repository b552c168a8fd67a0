#!/usr/bin/env python3
"""Writes the tiny ONNX models of the learned-cue tests (tests/learned_onnx/) to tests/fixtures/onnx/.

Needs the `onnx` package from PyPI (`pip install onnx==1.20.1`); the generated files are committed,
so the tests need no Python. Run from the repository root: `python3 scripts/make_test_onnx.py`.

Every model takes a float image [1, 3, 32, 32] and average-pools it to an 8x8 grid; its "cues" are
that grid times 0 plus a fixed function of position, so the tests can predict them:

- features_x.onnx: [1, 2, 8, 8], channel 0 the cell's column (0..7), channel 1 zero.
- depth_y.onnx:    [1, 1, 8, 8], the cell's row (0..7).
- bad_input.onnx:  input [1, 10] (not an image) -> output [1, 10].
- bad_output.onnx: [1, 3, 32, 32] -> [1, 3] (no spatial grid).
"""
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "onnx")
OPSET = [helper.make_opsetid("", 13)]


def save(graph, name):
    model = helper.make_model(graph, opset_imports=OPSET, producer_name="linesplat-tests")
    model.ir_version = 8  # readable by every ONNX Runtime >= 1.10
    onnx.checker.check_model(model)
    path = os.path.join(OUT, name)
    onnx.save(model, path)
    print(f"wrote {os.path.relpath(path)} ({os.path.getsize(path)} bytes)")


def grid_model(name, ramp):
    """input [1,3,32,32] -> AveragePool 4x4 -> mean over channels * 0 + ramp [1,C,8,8]."""
    c = ramp.shape[1]
    nodes = [
        helper.make_node("AveragePool", ["image"], ["pooled"], kernel_shape=[4, 4], strides=[4, 4]),
        helper.make_node("ReduceMean", ["pooled"], ["grey"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["grey", "zero"], ["nothing"]),
        helper.make_node("Add", ["nothing", "ramp"], ["cues"]),
    ]
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 32, 32])],
        [helper.make_tensor_value_info("cues", TensorProto.FLOAT, [1, c, 8, 8])],
        initializer=[
            numpy_helper.from_array(np.zeros((1,), np.float32), "zero"),
            numpy_helper.from_array(ramp.astype(np.float32), "ramp"),
        ],
    )
    save(graph, name)


def main():
    os.makedirs(OUT, exist_ok=True)
    cols = np.tile(np.arange(8, dtype=np.float32), (8, 1))  # [row, col] = col
    feat = np.zeros((1, 2, 8, 8), np.float32)
    feat[0, 0] = cols
    grid_model("features_x.onnx", feat)
    depth = np.zeros((1, 1, 8, 8), np.float32)
    depth[0, 0] = cols.T  # [row, col] = row
    grid_model("depth_y.onnx", depth)

    graph = helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])],
        "bad_input",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 10])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 10])],
    )
    save(graph, "bad_input.onnx")

    graph = helper.make_graph(
        [helper.make_node("ReduceMean", ["image"], ["flat"], axes=[2, 3], keepdims=0)],
        "bad_output",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 32, 32])],
        [helper.make_tensor_value_info("flat", TensorProto.FLOAT, [1, 3])],
    )
    save(graph, "bad_output.onnx")


if __name__ == "__main__":
    main()
