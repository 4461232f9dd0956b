"""Export a checkpoint as a contract ONNX file (version 2 unless asked for 1) and check it
against PyTorch.

With ``--half`` the network runs in float16 (for GPUs): its weights and activations are
converted by onnxconverter-common with the graph's inputs and outputs kept float32, and, for
version 2, the input side (normalisation in float64) and the uint8 ``classes`` stay as they
are. Its check is then the share of cells whose class equals PyTorch's float32 argmax (at least
:data:`HALF_AGREEMENT`); the logit error is printed, not held to ``--tolerance``.
"""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from .contract import (CLASSES_NAME, COLS, INPUT_NAME, INPUT_SETS, LAYER_NAMES, NUM_CLASSES, OUTPUT_NAME, ROWS,
                       V2_INPUT_NAME, check_file, check_session, metadata)
from .atomic import replacing
from .data import DataError, GridDataset, Manifest
from .model import build_model
from .train import load_checkpoint

log = logging.getLogger("semgrid_train")

# The share of cells in which a float16 export's classes must equal PyTorch's float32 argmax.
HALF_AGREEMENT = 0.995


def to_half(model):
    """A contract-v1 ``onnx.ModelProto`` with float16 inside and float32 ``grid`` and ``logits``."""
    from onnxconverter_common import float16

    with warnings.catch_warnings():
        # One warning per weight below float16's range, which becomes its smallest value: expected.
        warnings.filterwarnings("ignore", message="the float32 number", category=UserWarning)
        return float16.convert_float_to_float16(model, keep_io_types=True)


def model_from_checkpoint(state: dict):
    cfg = state["config"]
    model = build_model(cfg["backbone"], len(INPUT_SETS[cfg["inputs"]]), cfg["width"], cfg["aspp_channels"],
                        decoder=cfg.get("decoder", "none"))
    model.load_state_dict(state["model"])
    return model.eval()


def training_record(state: dict) -> dict:
    """What ``semgrid.training`` records: the dataset, iterations, seed, settings, versions."""
    cfg = state["config"]
    keys = ("gt", "batch_size", "optimizer", "lr", "momentum", "weight_decay", "schedule", "warmup", "crop",
            "class_weights", "class_weight_values", "width", "aspp_channels", "decoder", "pretrained", "amp", "threads")
    return {"dataset": cfg["dataset"], "iterations": state["iteration"], "planned_iterations": cfg["iterations"],
            "seed": cfg["seed"], "settings": {k: cfg.get(k) for k in keys},
            "tool_versions": cfg["tool_versions"]}


def write_onnx(model, channels: int, path: Path, meta: dict, opset: int) -> None:
    """Exports ``model`` (N dynamic) to ``path`` and stores ``meta`` as metadata_props."""
    import onnx

    x = torch.zeros(1, channels, ROWS, COLS)
    # The TorchScript-based exporter: it needs no onnxscript and gives plain ONNX ops for these
    # models; torch announces that it will go, which is not news to a user of this command.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        torch.onnx.export(model, (x,), str(path), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}}, opset_version=opset,
                          dynamo=False)
    m = onnx.load(str(path))
    # The tracer leaves the cropped output's sizes symbolic; they are the contract's, fixed by the
    # model's crop (and checked on onnxruntime's real output in `compare`).
    out_dims = m.graph.output[0].type.tensor_type.shape.dim
    for d, v in zip(out_dims[1:], (NUM_CLASSES, ROWS, COLS)):
        d.Clear()
        d.dim_value = v
    out_dims[0].Clear()
    out_dims[0].dim_param = "N"
    del m.metadata_props[:]
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, str(path))


def compare(model, session, contract, x: np.ndarray, layers: np.ndarray | None = None,
            excuse_ties: bool = False) -> tuple[float, float]:
    """Max abs difference of the logits of PyTorch and onnxruntime on the normalised input ``x``,
    and the share of cells whose class (a version 2 file's ``classes`` output on the raw
    ``layers``; the argmax of the logits for version 1) equals PyTorch's argmax. With
    ``excuse_ties``, a cell also counts where PyTorch's two best logits are no further apart
    than twice that max difference, provided the class is the argmax of the file's own logits
    there. A class can only differ from PyTorch's where the margin is that small (each of the
    two logits moved by at most the max difference), so this share is 1 exactly when the
    file's classes are the argmax of its own logits: what is left to check beside the logits'
    tolerance, for a version 2 file whose argmax is in the graph."""
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    if contract.version == "2":
        classes, got = session.run([CLASSES_NAME, OUTPUT_NAME], {V2_INPUT_NAME: layers})
    else:
        got = session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
        classes = got.argmax(axis=1)
    if got.shape != (x.shape[0], NUM_CLASSES, ROWS, COLS):
        raise SystemExit(f"error: onnxruntime returned logits of shape {got.shape} for input {x.shape}")
    err = float(np.abs(ref - got).max())
    same = classes == ref.argmax(axis=1)
    if excuse_ties:
        best2 = np.sort(ref, axis=1)[:, -2:]
        tie = best2[:, 1] - best2[:, 0] <= 2 * err
        same |= tie & (classes == got.argmax(axis=1))
    return err, float(same.mean())


def real_input(state: dict, check_data: str | None, channels, spec) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The first scan of the check data: its normalised channels, its raw layers, its file."""
    root = check_data or state["config"]["data"]
    if root is None:
        log.warning("no real check input (a --points run has no dataset; give --check-data DS); "
                    "checking on random input only")
        return None
    try:
        m = Manifest.read(root)
        seqs = state["config"]["val_sequences"] or state["config"]["train_sequences"]
        seqs = [s for s in seqs if s in m.sequences()] or m.sequences()
        samples = m.samples(seqs, None)
    except DataError as e:
        if check_data:
            raise
        log.warning("no real check input (%s); checking on random input only", e)
        return None
    if not samples:
        return None
    ds = GridDataset(samples[:1], channels, spec)
    x, _ = ds[0]
    from .data import load_layers

    return x.numpy()[None], load_layers(samples[0].layers)[None], str(samples[0].layers)


def export(args) -> None:
    import onnxruntime as ort

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    state = load_checkpoint(args.checkpoint)
    cfg = state["config"]
    channels = INPUT_SETS[cfg["inputs"]]
    model = model_from_checkpoint(state)
    meta = metadata(args.name or cfg["backbone"], channels, cfg["normalisation"], training_record(state))
    if args.contract not in (1, 2):
        raise SystemExit(f"--contract {args.contract}: versions 1 and 2 exist")
    out = Path(args.out)
    half = ", float16" if args.half else ""
    with replacing(out) as tmp:
        write_onnx(model, len(channels), tmp, meta, args.opset)
        if args.half or args.contract == 2:
            import onnx

            from .upgrade import upgrade_model

            m = onnx.load(str(tmp))
            if args.half:
                m = to_half(m)
            if args.contract == 2:
                m = upgrade_model(m)
            onnx.save(m, str(tmp))
        check_file(tmp)
        try:
            session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own types, varying by version
            if not args.half:
                raise
            # The float16 graph is for GPUs; a CPU build without float16 kernels cannot check it.
            print(f"warning: onnxruntime's CPU provider cannot run the float16 model ({e}); its classes were "
                  f"not checked against float32: check them on a GPU (semgrid predict --provider cuda)",
                  file=sys.stderr)
            session = None
        if session is not None:
            check_export(args, state, model, session, channels, out)
    size = out.stat().st_size
    checked = "" if session is not None else " (unchecked)"
    print(f"wrote {out} ({size / 1e6:.2f} MB): contract version {args.contract}{half}{checked}, backbone "
          f"{meta['semgrid.backbone']}, inputs {meta['semgrid.inputs']}, {state['iteration']} iterations")


def check_export(args, state, model, session, channels, out: Path) -> None:
    """Compares the exported file's session with PyTorch on random and real input; exits (so the
    file is not written) when it fails: logits beyond ``--tolerance`` or a class other than
    PyTorch's argmax (version 2 carries its own argmax, so every cell but near ties, see
    :func:`compare`), or for ``--half`` fewer
    than :data:`HALF_AGREEMENT` of the cells."""
    from .normalise import normalise
    from .upgrade import random_layers

    contract = check_session(session)
    raw = random_layers(0, 2)
    checks = {"random": (normalise(raw[:, contract.layer_indices], contract.normalisation), raw)}
    real = real_input(state, args.check_data, channels, contract.normalisation)
    if real is not None:
        checks[f"real ({real[2]})"] = (real[0], real[1])
    worst, ok = 0.0, True
    for what, (x, layers) in checks.items():
        err, same = compare(model, session, contract, x, layers, excuse_ties=not args.half)
        ties = "" if args.half else " (near ties within twice that error excused)"
        print(f"{what} input: max abs logit error {err:.3e}, classes equal PyTorch's argmax in "
              f"{same * 100:.4f} % of cells{ties}")
        worst = max(worst, err)
        if args.half:
            ok &= same >= HALF_AGREEMENT
        else:
            ok &= same == 1.0 or contract.version == "1"
    if args.half and not ok:
        print(f"error: the float16 model's classes equal PyTorch's float32 argmax in fewer than "
              f"{HALF_AGREEMENT * 100:g} % of cells; {out} not written", file=sys.stderr)
        raise SystemExit(1)
    if not args.half and (not worst <= args.tolerance or not ok):
        print(f"error: max abs logit error {worst:.3e} (--tolerance {args.tolerance:g}) or classes other than "
              f"PyTorch's argmax; {out} not written", file=sys.stderr)
        raise SystemExit(1)
