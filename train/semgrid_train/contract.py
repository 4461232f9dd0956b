"""The model contract, versions 1 and 2: what an exported ONNX file must hold.

Both: opset >= 17 and these string metadata keys: ``semgrid.contract`` ("1" or "2"),
``semgrid.backbone``, ``semgrid.inputs`` (layer names in channel order, comma-separated),
``semgrid.normalisation`` (JSON list, one ``{"transform", "mean", "std"}`` per channel),
``semgrid.classes`` (the 12 class names in id order, comma-separated) and ``semgrid.training``
(JSON).

- Version 1: one input ``grid`` ``[N, C, 501, 1001]`` float32 (N dynamic), the channels of
  ``semgrid.inputs`` normalised by the consumer; one output ``logits`` ``[N, 12, 501, 1001]``
  float32 in the class order below.
- Version 2: one input ``layers`` ``[N, 5, 501, 1001]`` float32, all five layers as gridcore
  writes them (raw units, NaN for empty): the graph selects and normalises the channels
  itself; two outputs, ``classes`` ``[N, 501, 1001]`` uint8 (the argmax of the logits, ties to
  the lower id) and ``logits`` ``[N, 12, 501, 1001]`` float32.

A consumer refuses a file that breaks any of this, naming what is wrong: :func:`check` does
that here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

ROWS, COLS = 501, 1001
"""Grid size: rows (y, +y at row 0) x columns (x)."""

LAYER_NAMES = (
    "intensity",
    "min_detected_height",
    "max_detected_height",
    "observability",
    "min_observed_height",
)
"""The five layers of a layers file, in storage order."""

INPUT_SETS = {"i": LAYER_NAMES[:1], "id": LAYER_NAMES[:3], "ido": LAYER_NAMES}
"""The paper's input sets: intensity; + detected heights; + observability and observed height."""

CLASS_NAMES = (
    "vehicle",
    "person",
    "two-wheel",
    "rider",
    "road",
    "sidewalk",
    "other-ground",
    "building",
    "object",
    "vegetation",
    "trunk",
    "terrain",
)
"""The 12 classes in id order; 255 is unlabeled."""

NUM_CLASSES = len(CLASS_NAMES)
IGNORE = 255
INPUT_NAME = "grid"
OUTPUT_NAME = "logits"
VERSION = "1"
VERSIONS = ("1", "2")
V2_INPUT_NAME = "layers"
CLASSES_NAME = "classes"
MIN_OPSET = 17
TRANSFORMS = ("identity", "log1p")

KEY_CONTRACT = "semgrid.contract"
KEY_BACKBONE = "semgrid.backbone"
KEY_INPUTS = "semgrid.inputs"
KEY_NORMALISATION = "semgrid.normalisation"
KEY_CLASSES = "semgrid.classes"
KEY_TRAINING = "semgrid.training"
KEYS = (KEY_CONTRACT, KEY_BACKBONE, KEY_INPUTS, KEY_NORMALISATION, KEY_CLASSES, KEY_TRAINING)


class ContractError(ValueError):
    """A model file breaks the contract; the message names what is wrong."""


@dataclass(frozen=True)
class Contract:
    """What a contract file (version 1 or 2) says about itself."""

    backbone: str
    inputs: tuple[str, ...]
    normalisation: tuple[dict, ...]
    training: dict
    version: str = VERSION

    @property
    def channels(self) -> int:
        return len(self.inputs)

    @property
    def layer_indices(self) -> list[int]:
        """Indices of the model's input channels in a (5, 501, 1001) layers array."""
        return [LAYER_NAMES.index(n) for n in self.inputs]


def metadata(backbone: str, inputs, normalisation, training: dict, version: str = VERSION) -> dict[str, str]:
    """The metadata_props of a contract file (version 1 unless given), all strings."""
    return {
        KEY_CONTRACT: version,
        KEY_BACKBONE: backbone,
        KEY_INPUTS: ",".join(inputs),
        KEY_NORMALISATION: json.dumps(list(normalisation)),
        KEY_CLASSES: ",".join(CLASS_NAMES),
        KEY_TRAINING: json.dumps(training, sort_keys=True),
    }


def _dims_ok(dims, channels) -> bool:
    """Whether ``dims`` (ints, or strings / None for dynamic) read ``[N, channels, 501, 1001]``."""
    if len(dims) != 4:
        return False
    n, c, h, w = dims
    return (not isinstance(n, int) or n > 0) and c == channels and h == ROWS and w == COLS


def _port(p) -> tuple[str, list, str]:
    """``(name, dims)`` or ``(name, dims, dtype)``; the element type defaults to float32."""
    return (p[0], p[1], p[2]) if len(p) > 2 else (p[0], p[1], "float32")


def _dims3_ok(dims) -> bool:
    """Whether ``dims`` read ``[N, 501, 1001]``."""
    if len(dims) != 3:
        return False
    n, h, w = dims
    return (not isinstance(n, int) or n > 0) and h == ROWS and w == COLS


def check(meta: dict[str, str], inputs: list[tuple], outputs: list[tuple],
          opset: int | None = None) -> Contract:
    """Validates a model's metadata, input and output names, shapes and element types against
    contract version 1 or 2 (as its ``semgrid.contract`` says).

    ``inputs`` and ``outputs`` are ``(name, dims)`` or ``(name, dims, dtype)`` tuples, dims being
    ints or, for a dynamic dimension, a string or None, dtype a NumPy name ("float32", "uint8";
    float32 when left out). Returns the parsed contract or raises :class:`ContractError` naming
    the first problem found.
    """
    for key in KEYS:
        if key not in meta:
            raise ContractError(f"metadata key {key} is missing")
    version = meta[KEY_CONTRACT]
    if version not in VERSIONS:
        raise ContractError(f"{KEY_CONTRACT} is {version!r}, this reader takes {' or '.join(map(repr, VERSIONS))}")
    if opset is not None and opset < MIN_OPSET:
        raise ContractError(f"opset {opset} is below {MIN_OPSET}")
    backbone = meta[KEY_BACKBONE].strip()
    if not backbone:
        raise ContractError(f"{KEY_BACKBONE} is empty")
    names = tuple(meta[KEY_INPUTS].split(","))
    for n in names:
        if n not in LAYER_NAMES:
            raise ContractError(f"{KEY_INPUTS}: {n!r} is not a layer name (one of {', '.join(LAYER_NAMES)})")
    if len(set(names)) != len(names):
        raise ContractError(f"{KEY_INPUTS}: a layer is named twice in {meta[KEY_INPUTS]!r}")
    try:
        norm = json.loads(meta[KEY_NORMALISATION])
    except json.JSONDecodeError as e:
        raise ContractError(f"{KEY_NORMALISATION} is not JSON: {e}") from None
    if not isinstance(norm, list) or len(norm) != len(names):
        raise ContractError(f"{KEY_NORMALISATION} must be a JSON list of {len(names)} objects, one per input")
    for i, ch in enumerate(norm):
        if not isinstance(ch, dict) or set(ch) != {"transform", "mean", "std"}:
            raise ContractError(f"{KEY_NORMALISATION}[{i}] must be an object with keys transform, mean, std")
        if ch["transform"] not in TRANSFORMS:
            raise ContractError(f"{KEY_NORMALISATION}[{i}].transform {ch['transform']!r} is not one of {TRANSFORMS}")
        for k in ("mean", "std"):
            v = ch[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v in (float("inf"), float("-inf")):
                raise ContractError(f"{KEY_NORMALISATION}[{i}].{k} must be a finite number, got {v!r}")
        if ch["std"] <= 0:
            raise ContractError(f"{KEY_NORMALISATION}[{i}].std must be positive, got {ch['std']!r}")
    if tuple(meta[KEY_CLASSES].split(",")) != CLASS_NAMES:
        raise ContractError(f"{KEY_CLASSES} is {meta[KEY_CLASSES]!r}, expected {','.join(CLASS_NAMES)!r}")
    try:
        training = json.loads(meta[KEY_TRAINING])
    except json.JSONDecodeError as e:
        raise ContractError(f"{KEY_TRAINING} is not JSON: {e}") from None
    if not isinstance(training, dict):
        raise ContractError(f"{KEY_TRAINING} must be a JSON object")
    inputs, outputs = [_port(p) for p in inputs], [_port(p) for p in outputs]
    if version == "1":
        _check_ports_v1(inputs, outputs, len(names))
    else:
        _check_ports_v2(inputs, outputs)
    return Contract(backbone=backbone, inputs=names, normalisation=tuple(norm), training=training, version=version)


def _check_ports_v1(inputs, outputs, channels: int) -> None:
    if [n for n, _, _ in inputs] != [INPUT_NAME]:
        raise ContractError(f"inputs are {[n for n, _, _ in inputs]}, expected exactly one named {INPUT_NAME!r}")
    if not _dims_ok(inputs[0][1], channels):
        raise ContractError(f"input {INPUT_NAME!r} has shape {inputs[0][1]}, expected [N, {channels}, {ROWS}, {COLS}] "
                            f"({channels} channels as {KEY_INPUTS} names)")
    if [n for n, _, _ in outputs] != [OUTPUT_NAME]:
        raise ContractError(f"outputs are {[n for n, _, _ in outputs]}, expected exactly one named {OUTPUT_NAME!r}")
    if not _dims_ok(outputs[0][1], NUM_CLASSES):
        raise ContractError(f"output {OUTPUT_NAME!r} has shape {outputs[0][1]}, expected [N, {NUM_CLASSES}, {ROWS}, {COLS}]")
    for what, (name, _, dtype) in (("input", inputs[0]), ("output", outputs[0])):
        if dtype != "float32":
            raise ContractError(f"{what} {name!r} is {dtype}, expected float32")


def _check_ports_v2(inputs, outputs) -> None:
    if [n for n, _, _ in inputs] != [V2_INPUT_NAME]:
        raise ContractError(f"inputs are {[n for n, _, _ in inputs]}, expected exactly one named {V2_INPUT_NAME!r} "
                            f"(contract version 2)")
    name, dims, dtype = inputs[0]
    if not _dims_ok(dims, len(LAYER_NAMES)):
        raise ContractError(f"input {name!r} has shape {dims}, expected [N, {len(LAYER_NAMES)}, {ROWS}, {COLS}] "
                            f"(all five layers, contract version 2)")
    if dtype != "float32":
        raise ContractError(f"input {name!r} is {dtype}, expected float32")
    by_name = {n: (d, t) for n, d, t in outputs}
    if len(outputs) != 2 or set(by_name) != {CLASSES_NAME, OUTPUT_NAME}:
        raise ContractError(f"outputs are {[n for n, _, _ in outputs]}, expected {CLASSES_NAME!r} and {OUTPUT_NAME!r} "
                            f"(contract version 2)")
    dims, dtype = by_name[CLASSES_NAME]
    if not _dims3_ok(dims):
        raise ContractError(f"output {CLASSES_NAME!r} has shape {dims}, expected [N, {ROWS}, {COLS}]")
    if dtype != "uint8":
        raise ContractError(f"output {CLASSES_NAME!r} is {dtype}, expected uint8")
    dims, dtype = by_name[OUTPUT_NAME]
    if not _dims_ok(dims, NUM_CLASSES):
        raise ContractError(f"output {OUTPUT_NAME!r} has shape {dims}, expected [N, {NUM_CLASSES}, {ROWS}, {COLS}]")
    if dtype != "float32":
        raise ContractError(f"output {OUTPUT_NAME!r} is {dtype}, expected float32")


_ORT_TYPES = {"tensor(float)": "float32", "tensor(uint8)": "uint8", "tensor(float16)": "float16",
              "tensor(int64)": "int64"}


def check_session(session) -> Contract:
    """Validates an ``onnxruntime.InferenceSession`` against the contract (see :func:`check`)."""
    meta = session.get_modelmeta().custom_metadata_map
    port = lambda p: (p.name, list(p.shape), _ORT_TYPES.get(p.type, p.type))
    return check(meta, [port(i) for i in session.get_inputs()], [port(o) for o in session.get_outputs()])


def check_file(path) -> Contract:
    """Validates an ONNX file with the ``onnx`` package: metadata, names, shapes, types, opset."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return check_model(model)


def check_model(model) -> Contract:
    """Validates an ``onnx.ModelProto`` (see :func:`check_file`)."""
    import onnx

    meta = {p.key: p.value for p in model.metadata_props}

    def port(value_info):
        t = value_info.type.tensor_type
        dtype = onnx.helper.tensor_dtype_to_np_dtype(t.elem_type).name if t.elem_type else "undefined"
        dims = [d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in t.shape.dim]
        return value_info.name, dims, dtype

    opset = max((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), default=None)
    initialisers = {i.name for i in model.graph.initializer}
    ins = [port(i) for i in model.graph.input if i.name not in initialisers]
    outs = [port(o) for o in model.graph.output]
    return check(meta, ins, outs, opset)
