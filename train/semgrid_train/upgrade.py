"""Contract v1 to v2 without retraining: the v1 graph wrapped in the input-side and output-side
nodes that version 2 puts inside the model.

The input side takes ``layers`` ``[N, 5, 501, 1001]`` (all five layers, raw, NaN for empty),
gathers the channels of ``semgrid.inputs``, applies ``semgrid.normalisation`` (``log1p`` as
``Log(1 + v)`` where a channel asks for it, then ``(v - mean) / std``) in float64 and rounds to
float32 once, as the version 1 consumers do, and turns NaN into 0; the result is what the v1
graph took as ``grid``. The output side adds ``classes`` ``[N, 501,
1001]`` uint8, the argmax over the 12 logits (ONNX ``ArgMax`` keeps the first maximum: ties go
to the lower id), beside ``logits``. Weights and metadata are kept; ``semgrid.contract``
becomes ``2``.

One change inside the v1 graph, which leaves every value as it was: where ``logits`` is cut out
of a larger tensor by two chained ``Slice`` nodes on different axes (this project's exports crop
the 512 x 1024 output of the padded network to 501 x 1001, rows first, then columns), the two
become one ``Slice`` over both axes, which saves a pass over the 24 MB of logits (on the CPU
that pays for part of the argmax the graph now runs; see docs/performance.md).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np

from .contract import (CLASSES_NAME, COLS, INPUT_NAME, KEY_CONTRACT, LAYER_NAMES, NUM_CLASSES, OUTPUT_NAME, ROWS,
                       V2_INPUT_NAME, ContractError, check_model)
from .atomic import replacing
from .normalise import normalise

log = logging.getLogger("semgrid_train")

# The v1 graph's input, renamed inside the v2 graph so that `layers` can take its place.
INNER = "semgrid_v1_grid"


def input_side(indices, norm):
    """The nodes (and their constants) from ``layers`` to the v1 graph's input: the channels
    ``indices`` of the five layers, each normalised by its entry of ``norm`` in float64 and
    rounded to float32 once, NaN turned into 0.

    The channels go in runs of neighbours with the same transform, each run normalised on its
    own and the runs concatenated in channel order, so that the logarithm runs on the ``log1p``
    channels only. (ONNX Runtime runs each node as one pass over its tensor: on the CPU these
    passes are the input side's whole cost.)"""
    from onnx import TensorProto, helper, numpy_helper

    consts, nodes, runs = {}, [], []
    for k, n in enumerate(norm):
        if runs and runs[-1][0] == n["transform"]:
            runs[-1][1].append(k)
        else:
            runs.append((n["transform"], [k]))
    outs = []
    for r, (transform, members) in enumerate(runs):
        tag = f"semgrid_v2_run{r}"
        per = lambda v: np.array(v, np.float64).reshape(1, len(members), 1, 1)
        consts[f"{tag}_channels"] = np.array([indices[k] for k in members], np.int64)
        consts[f"{tag}_mean"] = per([norm[k]["mean"] for k in members])
        consts[f"{tag}_std"] = per([norm[k]["std"] for k in members])
        nodes += [helper.make_node("Gather", [V2_INPUT_NAME, f"{tag}_channels"], [f"{tag}_raw32"], axis=1),
                  helper.make_node("Cast", [f"{tag}_raw32"], [f"{tag}_raw"], to=TensorProto.DOUBLE)]
        x = f"{tag}_raw"
        if transform == "log1p":
            consts["semgrid_v2_one"] = np.array(1.0, np.float64)
            nodes += [helper.make_node("Add", [x, "semgrid_v2_one"], [f"{tag}_plus1"]),
                      helper.make_node("Log", [f"{tag}_plus1"], [f"{tag}_logs"])]
            x = f"{tag}_logs"
        nodes += [helper.make_node("Sub", [x, f"{tag}_mean"], [f"{tag}_centred"]),
                  helper.make_node("Div", [f"{tag}_centred", f"{tag}_std"], [f"{tag}_scaled"]),
                  helper.make_node("Cast", [f"{tag}_scaled"], [f"{tag}_out"], to=TensorProto.FLOAT)]
        outs.append(f"{tag}_out")
    grid = outs[0]
    if len(outs) > 1:
        nodes.append(helper.make_node("Concat", outs, ["semgrid_v2_normalised"], axis=1))
        grid = "semgrid_v2_normalised"
    consts["semgrid_v2_zero"] = np.array(0.0, np.float32)
    nodes += [helper.make_node("IsNaN", [grid], ["semgrid_v2_nan"]),
              helper.make_node("Where", ["semgrid_v2_nan", "semgrid_v2_zero", grid], [INNER])]
    return nodes, [numpy_helper.from_array(v, k) for k, v in consts.items()]


def _constant(graph, name):
    """The value of ``name`` where an initializer or a ``Constant`` node gives it, else None."""
    from onnx import numpy_helper

    for init in graph.initializer:
        if init.name == name:
            return numpy_helper.to_array(init)
    for node in graph.node:
        if node.op_type == "Constant" and node.output[0] == name:
            for a in node.attribute:
                if a.name == "value":
                    return numpy_helper.to_array(a.t)
    return None


def merge_output_slices(graph, output: str, rank: int) -> bool:
    """Where ``output`` is ``Slice(Slice(x))`` with constant, disjoint axes and unit steps, and the
    inner slice feeds nothing else: one ``Slice`` over both axes instead (its starts, ends and
    axes concatenated in the graph, since the tracer leaves the ends computed from the input's
    shape). Unused ``Constant`` nodes are dropped after it. Returns whether it merged."""
    from onnx import helper

    nodes = list(graph.node)
    producer = {o: n for n in nodes for o in n.output}
    outer = producer.get(output)
    inner = producer.get(outer.input[0]) if outer is not None and outer.op_type == "Slice" else None
    if inner is None or inner.op_type != "Slice" or any(len(n.input) < 4 for n in (inner, outer)):
        return False
    if sum(inner.output[0] in n.input for n in nodes) != 1 or any(o.name == inner.output[0] for o in graph.output):
        return False
    axes = [_constant(graph, n.input[3]) for n in (inner, outer)]
    steps = [_constant(graph, n.input[4]) if len(n.input) > 4 and n.input[4] else 1 for n in (inner, outer)]
    if any(a is None for a in axes) or any(s is None or not np.all(np.asarray(s) == 1) for s in steps):
        return False
    flat = [int(a) % rank for a in np.concatenate([np.ravel(a) for a in axes])]
    if len(set(flat)) != len(flat):
        return False
    tag = "semgrid_v2_crop"
    merged = [helper.make_node("Concat", [inner.input[k], outer.input[k]], [f"{tag}_{what}"], axis=0)
              for k, what in ((1, "starts"), (2, "ends"), (3, "axes"))]
    merged.append(helper.make_node("Slice", [inner.input[0], f"{tag}_starts", f"{tag}_ends", f"{tag}_axes"],
                                   [output]))
    kept = []
    for n in nodes:
        if n is outer:
            kept += merged
        elif n is not inner:
            kept.append(n)
    while True:
        used = {i for n in kept for i in n.input} | {o.name for o in graph.output}
        dead = [n for n in kept if n.op_type == "Constant" and n.output[0] not in used]
        if not dead:
            break
        kept = [n for n in kept if n not in dead]
    del graph.node[:]
    graph.node.extend(kept)
    return True


def upgrade_model(model):
    """A contract-v2 ``onnx.ModelProto`` from a contract-v1 one (which it checks first)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    contract = check_model(model)
    if contract.version != "1":
        raise ContractError(f"{KEY_CONTRACT} is {contract.version!r}: only a version 1 file can be upgraded")
    m = onnx.ModelProto()
    m.CopyFrom(model)
    g = m.graph
    for node in g.node:
        for k, name in enumerate(node.input):
            if name == INPUT_NAME:
                node.input[k] = INNER
    inputs = [i for i in g.input if i.name != INPUT_NAME]
    del g.input[:]
    g.input.extend([helper.make_tensor_value_info(V2_INPUT_NAME, TensorProto.FLOAT,
                                                  ["N", len(LAYER_NAMES), ROWS, COLS])] + inputs)

    nodes, inits = input_side(contract.layer_indices, contract.normalisation)
    g.initializer.extend(inits)
    tail = [
        helper.make_node("ArgMax", [OUTPUT_NAME], ["semgrid_v2_argmax"], axis=1, keepdims=0, select_last_index=0),
        helper.make_node("Cast", ["semgrid_v2_argmax"], [CLASSES_NAME], to=TensorProto.UINT8),
    ]
    merge_output_slices(g, OUTPUT_NAME, 4)
    body = list(g.node)
    del g.node[:]
    g.node.extend(nodes + body + tail)
    logits = [o for o in g.output if o.name == OUTPUT_NAME]
    del g.output[:]
    g.output.extend([helper.make_tensor_value_info(CLASSES_NAME, TensorProto.UINT8, ["N", ROWS, COLS])] + logits)
    for p in m.metadata_props:
        if p.key == KEY_CONTRACT:
            p.value = "2"
    onnx.checker.check_model(m)
    check_model(m)
    return m


def compare(v1_session, v1_contract, v2_session, layers: np.ndarray) -> tuple[float, float]:
    """On ``layers`` ``[N, 5, 501, 1001]``: the share of cells whose v2 ``classes`` equal the
    argmax of the v1 logits, and the max abs difference of the two files' logits."""
    x = normalise(layers[:, v1_contract.layer_indices], v1_contract.normalisation)
    ref = v1_session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
    classes, got = v2_session.run([CLASSES_NAME, OUTPUT_NAME], {V2_INPUT_NAME: layers})
    if classes.shape != (layers.shape[0], ROWS, COLS) or classes.dtype != np.uint8:
        raise ContractError(f"the upgraded model returned classes {classes.dtype} {classes.shape}")
    if got.shape != (layers.shape[0], NUM_CLASSES, ROWS, COLS):
        raise ContractError(f"the upgraded model returned logits {got.shape}")
    same = float((classes == ref.argmax(axis=1)).mean())
    return same, float(np.abs(ref - got).max())


def random_layers(seed: int, n: int = 1) -> np.ndarray:
    """Layers with the value ranges of real ones: intensities in [0, 1], heights in metres,
    whole ray counts, and NaN (no data) in about a third of the cells."""
    rng = np.random.default_rng(seed)
    shape = (n, ROWS, COLS)
    x = np.empty((n, len(LAYER_NAMES), ROWS, COLS), np.float32)
    x[:, 0] = rng.random(shape)
    x[:, 1] = rng.normal(-1.0, 0.8, shape)
    x[:, 2] = x[:, 1] + rng.random(shape)
    x[:, 3] = rng.integers(0, 200, shape)
    x[:, 4] = rng.normal(-1.5, 0.5, shape)
    empty = rng.random(shape) < 0.35
    for k in (0, 1, 2, 4):
        x[:, k][empty] = np.nan
    x[:, 3][empty & (rng.random(shape) < 0.5)] = 0.0
    return x


def upgrade(args) -> None:
    """``semgrid_train upgrade V1.onnx -o V2.onnx``: wraps, checks on random and (with
    ``--check-layers``) real layers, and writes the file only when the check passes."""
    import onnx
    import onnxruntime as ort

    from .data import load_layers
    from .predict import open_model

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    src, out = Path(args.model), Path(args.out)
    v1_session, v1_contract = open_model(src)
    try:
        v2 = upgrade_model(onnx.load(str(src)))
    except ContractError as e:
        raise ContractError(f"{src}: {e}") from None
    with replacing(out) as tmp:
        onnx.save(v2, str(tmp))
        v2_session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        checks = {"random layers": random_layers(0, 2)}
        for f in args.check_layers or []:
            checks[str(f)] = load_layers(Path(f))[None]
        for what, layers in checks.items():
            same, err = compare(v1_session, v1_contract, v2_session, layers)
            print(f"{what}: classes equal the v1 argmax in {same * 100:.4f} % of cells, max abs logit difference "
                  f"{err:.2e}")
            if same < 1.0 or not err <= args.tolerance:
                print(f"error: the upgraded model differs from {src} (needs 100 % of cells and logits within "
                      f"--tolerance {args.tolerance:g}); {out} not written", file=sys.stderr)
                raise SystemExit(1)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): contract version 2 of {src}")
