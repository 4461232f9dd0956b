"""Small ONNX files that break the model contract in one way each, for the consumers' tests
(``models/contract/``). ``python -m semgrid_train.fixtures OUT_DIR`` writes them.

Each is a 1x1 convolution from ``grid`` ``[N, C, 501, 1001]`` to ``logits``
``[N, 12, 501, 1001]`` (a few hundred bytes, opset 18), with contract-v1 metadata, and then one
change: a wrong input or output name, channel count or output shape, a missing or malformed
metadata key, a version-1 graph that says it is version 2, an unknown layer name, wrong class
names. The ``v2-*`` files are contract-version-2 graphs (``layers`` ``[N, 5, 501, 1001]`` in,
``classes`` and ``logits`` out) with one change each: ``classes`` not uint8, ``classes``
missing, an input of other than five channels. A consumer must refuse each with a message
naming what is wrong.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper

from .contract import CLASS_NAMES, KEY_CLASSES, KEY_CONTRACT, KEY_INPUTS, KEY_NORMALISATION, LAYER_NAMES, ROWS, COLS, metadata

NORM = [{"transform": "identity", "mean": 0.0, "std": 1.0}] * len(LAYER_NAMES)


def finish(graph, meta: dict[str, str]) -> onnx.ModelProto:
    """``graph`` as a checked opset-18 model with ``meta`` as its metadata_props."""
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], producer_name="semgrid_train.fixtures")
    m.ir_version = 10
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(m)
    return m


def model(meta: dict[str, str], input_name="grid", output_name="logits", channels=5, out_classes=12,
          declared_channels=None) -> onnx.ModelProto:
    """A 1x1 convolution with the given names and sizes; ``declared_channels`` is the input
    channel count the graph declares (defaults to ``channels``)."""
    c_in = declared_channels or channels
    rng = np.random.default_rng(0)
    w = helper.make_tensor("w", TensorProto.FLOAT, [out_classes, c_in, 1, 1],
                           rng.standard_normal(out_classes * c_in).astype(np.float32).tolist())
    conv = helper.make_node("Conv", [input_name, "w"], [output_name])
    graph = helper.make_graph(
        [conv], "contract_fixture",
        [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, ["N", c_in, ROWS, COLS])],
        [helper.make_tensor_value_info(output_name, TensorProto.FLOAT, ["N", out_classes, ROWS, COLS])],
        initializer=[w])
    return finish(graph, meta)


def model_v2(meta: dict[str, str], channels=5, classes_type=TensorProto.UINT8, with_classes=True) -> onnx.ModelProto:
    """A contract-v2 graph: a 1x1 convolution from ``layers`` to ``logits`` and their argmax as
    ``classes`` (of ``classes_type``), or no ``classes`` at all."""
    rng = np.random.default_rng(0)
    w = helper.make_tensor("w", TensorProto.FLOAT, [12, channels, 1, 1],
                           rng.standard_normal(12 * channels).astype(np.float32).tolist())
    nodes = [helper.make_node("Conv", ["layers", "w"], ["logits"])]
    outputs = [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["N", 12, ROWS, COLS])]
    if with_classes:
        nodes += [helper.make_node("ArgMax", ["logits"], ["argmax"], axis=1, keepdims=0),
                  helper.make_node("Cast", ["argmax"], ["classes"], to=classes_type)]
        outputs.insert(0, helper.make_tensor_value_info("classes", classes_type, ["N", ROWS, COLS]))
    graph = helper.make_graph(
        nodes, "contract_fixture_v2",
        [helper.make_tensor_value_info("layers", TensorProto.FLOAT, ["N", channels, ROWS, COLS])],
        outputs, initializer=[w])
    return finish(graph, meta)


def fixtures() -> dict[str, onnx.ModelProto]:
    good = metadata("fixture", LAYER_NAMES, NORM, {"what": "contract fixture, untrained"})
    drop = lambda key: {k: v for k, v in good.items() if k != key}
    v2 = {**good, KEY_CONTRACT: "2"}
    return {
        "wrong-input-name.onnx": model(good, input_name="layers"),
        "wrong-output-name.onnx": model(good, output_name="scores"),
        # The metadata names five layers, the graph takes four channels.
        "wrong-channel-count.onnx": model(good, declared_channels=4),
        "wrong-output-shape.onnx": model(good, out_classes=11),
        "missing-contract-key.onnx": model(drop(KEY_CONTRACT)),
        "contract-version-2.onnx": model({**good, KEY_CONTRACT: "2"}),
        "malformed-normalisation.onnx": model({**good, KEY_NORMALISATION: "[{\"transform\": \"identity\","}),
        "unknown-layer.onnx": model({**good, KEY_INPUTS: ",".join(LAYER_NAMES[:4] + ("elevation",))}),
        "wrong-classes.onnx": model({**good, KEY_CLASSES: ",".join(CLASS_NAMES[::-1])}),
        "v2-classes-not-uint8.onnx": model_v2(v2, classes_type=TensorProto.FLOAT),
        "v2-missing-classes.onnx": model_v2(v2, with_classes=False),
        "v2-three-channel-input.onnx": model_v2(v2, channels=3),
    }


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m semgrid_train.fixtures OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name, m in fixtures().items():
        onnx.save(m, out / name)
        print(f"{out / name}: {(out / name).stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
