"""The model contract, version 1: what an exported ONNX file must hold.

One input ``grid`` ``[N, C, 501, 1001]`` float32 (N dynamic), one output ``logits``
``[N, 12, 501, 1001]`` float32 in the class order below, opset >= 17, and these string
metadata keys: ``semgrid.contract`` ("1"), ``semgrid.backbone``, ``semgrid.inputs`` (layer
names in channel order, comma-separated), ``semgrid.normalisation`` (JSON list, one
``{"transform", "mean", "std"}`` per channel), ``semgrid.classes`` (the 12 class names in id
order, comma-separated) and ``semgrid.training`` (JSON). A consumer refuses a file that breaks
any of this, naming what is wrong: :func:`check` does that here.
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
    """What a contract-v1 file says about itself."""

    backbone: str
    inputs: tuple[str, ...]
    normalisation: tuple[dict, ...]
    training: dict

    @property
    def channels(self) -> int:
        return len(self.inputs)

    @property
    def layer_indices(self) -> list[int]:
        """Indices of the model's input channels in a (5, 501, 1001) layers array."""
        return [LAYER_NAMES.index(n) for n in self.inputs]


def metadata(backbone: str, inputs, normalisation, training: dict) -> dict[str, str]:
    """The metadata_props of a contract-v1 file, all strings."""
    return {
        KEY_CONTRACT: VERSION,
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


def check(meta: dict[str, str], inputs: list[tuple[str, list]], outputs: list[tuple[str, list]],
          opset: int | None = None) -> Contract:
    """Validates a model's metadata, input and output names and shapes against contract v1.

    ``inputs`` and ``outputs`` are ``(name, dims)`` pairs, dims being ints or, for a dynamic
    dimension, a string or None. Returns the parsed contract or raises :class:`ContractError`
    naming the first problem found.
    """
    for key in KEYS:
        if key not in meta:
            raise ContractError(f"metadata key {key} is missing")
    if meta[KEY_CONTRACT] != VERSION:
        raise ContractError(f"{KEY_CONTRACT} is {meta[KEY_CONTRACT]!r}, this reader takes {VERSION!r}")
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
    if [n for n, _ in inputs] != [INPUT_NAME]:
        raise ContractError(f"inputs are {[n for n, _ in inputs]}, expected exactly one named {INPUT_NAME!r}")
    if not _dims_ok(inputs[0][1], len(names)):
        raise ContractError(f"input {INPUT_NAME!r} has shape {inputs[0][1]}, expected [N, {len(names)}, {ROWS}, {COLS}] "
                            f"({len(names)} channels as {KEY_INPUTS} names)")
    if [n for n, _ in outputs] != [OUTPUT_NAME]:
        raise ContractError(f"outputs are {[n for n, _ in outputs]}, expected exactly one named {OUTPUT_NAME!r}")
    if not _dims_ok(outputs[0][1], NUM_CLASSES):
        raise ContractError(f"output {OUTPUT_NAME!r} has shape {outputs[0][1]}, expected [N, {NUM_CLASSES}, {ROWS}, {COLS}]")
    return Contract(backbone=backbone, inputs=names, normalisation=tuple(norm), training=training)


def check_session(session) -> Contract:
    """Validates an ``onnxruntime.InferenceSession`` against the contract (see :func:`check`)."""
    meta = session.get_modelmeta().custom_metadata_map
    ins = [(i.name, list(i.shape)) for i in session.get_inputs()]
    outs = [(o.name, list(o.shape)) for o in session.get_outputs()]
    for (name, _), i in zip(ins, session.get_inputs()):
        if i.type != "tensor(float)":
            raise ContractError(f"input {name!r} is {i.type}, expected tensor(float)")
    for (name, _), o in zip(outs, session.get_outputs()):
        if o.type != "tensor(float)":
            raise ContractError(f"output {name!r} is {o.type}, expected tensor(float)")
    return check(meta, ins, outs)


def check_file(path) -> Contract:
    """Validates an ONNX file with the ``onnx`` package: metadata, names, shapes, opset."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    meta = {p.key: p.value for p in model.metadata_props}

    def dims(value_info):
        t = value_info.type.tensor_type
        if t.elem_type != onnx.TensorProto.FLOAT:
            raise ContractError(f"{value_info.name!r} is not float32")
        return [d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in t.shape.dim]

    opset = max((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), default=None)
    initialisers = {i.name for i in model.graph.initializer}
    ins = [(i.name, dims(i)) for i in model.graph.input if i.name not in initialisers]
    outs = [(o.name, dims(o)) for o in model.graph.output]
    return check(meta, ins, outs, opset)
