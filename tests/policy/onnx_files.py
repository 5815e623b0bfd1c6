"""Small hand-built ONNX graphs for the policy-file tests."""

from __future__ import annotations

import numpy as np

from oc_drake.policy.metadata import METADATA_KEY


def linear_model(
    weight: np.ndarray | None = None,
    *,
    metadata: str | None = None,
    input_shape: tuple = ("batch", 1229),
    output_shape: tuple = ("batch", 29),
    input_name: str = "observation",
    output_name: str = "action",
):
    """An ONNX model ``action = observation @ weight`` (weight (1229, 29) by default) with ``metadata`` under the key.

    The declared shapes are what the graph says; ``weight`` sets what it computes.
    """
    from onnx import TensorProto, helper, numpy_helper

    w = weight if weight is not None else np.random.default_rng(0).normal(size=(1229, 29)).astype(np.float32)
    x = helper.make_tensor_value_info(input_name, TensorProto.FLOAT, list(input_shape))
    y = helper.make_tensor_value_info(output_name, TensorProto.FLOAT, list(output_shape))
    node = helper.make_node("MatMul", [input_name, "weight"], [output_name])
    graph = helper.make_graph([node], "linear", [x], [y], initializer=[numpy_helper.from_array(w, "weight")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)], ir_version=10)
    if metadata is not None:
        entry = model.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, metadata
    return model
