"""Prediction with a contract-v1 or v2 ONNX file (onnxruntime): layers files in, uint8 class
grids out, named like their inputs so that ``semgrid eval`` pairs them with the ground truth."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .atomic import replacing
from .contract import CLASSES_NAME, INPUT_NAME, OUTPUT_NAME, V2_INPUT_NAME, Contract, check_session
from .data import DataError, load_layers
from .normalise import normalise


def open_model(path, provider: str = "cpu", threads: int = 0):
    """An onnxruntime session and the file's contract; refuses a file that breaks it."""
    import onnxruntime as ort

    if not Path(path).is_file():
        raise DataError(f"{path}: missing")
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if provider == "cuda" else ["CPUExecutionProvider"]
    try:
        session = ort.InferenceSession(str(path), sess_options=opts, providers=providers)
    except Exception as e:  # onnxruntime raises its own exception types
        raise DataError(f"{path}: not a loadable ONNX model ({e})") from None
    try:
        contract = check_session(session)
    except Exception as e:
        raise type(e)(f"{path}: {e}") from None
    return session, contract


def logits(session, contract: Contract, layers: np.ndarray) -> np.ndarray:
    """Logits ``[N, 12, 501, 1001]`` for layers ``[N, 5, 501, 1001]`` (all five layers, as
    written by ``semgrid dataset``): the contract's channels, normalised by its statistics (by
    this package for a version 1 file, by the graph for version 2)."""
    if contract.version == "2":
        return session.run([OUTPUT_NAME], {V2_INPUT_NAME: np.asarray(layers, dtype=np.float32)})[0]
    x = normalise(layers[:, contract.layer_indices], contract.normalisation)
    return session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]


def predict(session, contract: Contract, layers: np.ndarray) -> np.ndarray:
    """Class ids, uint8 ``[N, 501, 1001]``: the argmax of the logits (ties to the lower id); a
    version 2 file's own ``classes`` output."""
    if contract.version == "2":
        return session.run([CLASSES_NAME], {V2_INPUT_NAME: np.asarray(layers, dtype=np.float32)})[0]
    return logits(session, contract, layers).argmax(axis=1).astype(np.uint8)


def layer_files(root: Path) -> list[Path]:
    """Layers files (.npy / .npz) under ``root``, relative to it, sorted."""
    out = [p.relative_to(root) for p in root.rglob("*") if p.suffix in (".npy", ".npz") and p.is_file()]
    return sorted(out)


def save_atomic(path: Path, grid: np.ndarray) -> None:
    with replacing(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, grid)


def predict_dir(args) -> None:
    from tqdm import tqdm

    root, out = Path(args.layers_dir), Path(args.out)
    if not root.is_dir():
        raise DataError(f"{root}: not a directory")
    session, contract = open_model(args.model, args.provider, args.threads)
    files = layer_files(root)
    if not files:
        raise DataError(f"{root}: no layers files (.npy or .npz)")
    todo = [f for f in files if not (out / f.with_suffix(".npy")).exists()]
    # Check every input first (an .npy by its header), so that a bad file stops the run before
    # anything is written.
    for f in todo:
        load_layers(root / f, mmap=True)
    bs = max(1, args.batch_size)
    for i in tqdm(range(0, len(todo), bs), desc="predicting", unit="batch", file=sys.stderr):
        chunk = todo[i:i + bs]
        layers = np.stack([load_layers(root / f) for f in chunk])
        for f, grid in zip(chunk, predict(session, contract, layers)):
            save_atomic(out / f.with_suffix(".npy"), grid)
    print(f"{len(todo)} predicted, {len(files) - len(todo)} already there: {out}")
