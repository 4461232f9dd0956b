"""How the committed models in ``models/`` were made, as code that remakes them from scratch:

    train/python -m semgrid_train.recipes fixture --work DIR [--models models]
    train/python -m semgrid_train.recipes demo --work DIR [--models models]

Each simulates its data with the ``semgrid`` binary (``--semgrid``, default
``target/release/semgrid``), writes the dataset, trains, exports into ``--models`` and, for the
demo, predicts and evaluates a sequence of a seed not used in training, next to the
majority-class baseline. Every command is printed before it runs.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .train import PORTABLE_ENV

REPO = Path(__file__).resolve().parents[2]

# The demo's training sequences: 00-40 but 08 (validation).
DEMO_SEQUENCES = [f"{i:02d}" for i in range(41) if i != 8]

RECIPES = {
    # The demo model: half-width MobileNetV3-Large, 48 ASPP channels, DeepLabV3+'s decoder, five
    # layers; 40 cities of the city simulator (seeds 1000 + sequence) for training, trained from
    # the raw scans with point-space augmentation; seed 2008 for validation, seed 3008 (unseen)
    # for the eval.
    "demo": {
        "file": "demo-m3l-ido.onnx",
        # Contract version 2 (the default); demo-m3l-ido-v1.onnx is the same export as version 1.
        "contract": 2,
        "scans": 12,
        "train_seeds": {seq: 1000 + int(seq) for seq in DEMO_SEQUENCES},
        "val_seed": 2008,
        "test_seed": 3008,
        "points": True,
        "train": ["--backbone", "m3l", "--inputs", "ido", "--width", "0.5", "--aspp-channels", "48",
                  "--decoder", "v3plus", "--crop", "256x512", "--iterations", "4800", "--optimizer", "adamw",
                  "--lr", "2e-3", "--weight-decay", "1e-4", "--schedule", "cosine", "--val-every", "600",
                  "--checkpoint-every", "300", "--class-weights", "inv-sqrt", "--workers", "1", "--seed", "1",
                  "--train-sequences", ",".join(DEMO_SEQUENCES),
                  "--rotate", "20", "--mirror", "--point-dropout", "0.1", "--intensity-jitter", "0.02"],
    },
    # The test fixture: the smallest m3l (width 0.1, 8 ASPP channels), 30 iterations on 3 scans,
    # one thread (so that it is remade bit for bit on any core count) and portable numerics (so
    # that it is remade on a CPU with another instruction set than the one that made it).
    "fixture": {
        "file": "fixture-m3l-ido.onnx",
        # Version 1: fixture-m3l-ido-v2.onnx is its upgrade, and the tests need both.
        "contract": 1,
        "scans": 3,
        "train_seeds": {"00": 11},
        "val_seed": 12,
        "test_seed": None,
        "train": ["--backbone", "m3l", "--inputs", "ido", "--width", "0.1", "--aspp-channels", "8",
                  "--crop", "128x256", "--batch-size", "2", "--iterations", "30", "--optimizer", "adamw",
                  "--lr", "3e-3", "--warmup", "1", "--schedule", "constant", "--val-every", "30",
                  "--checkpoint-every", "30", "--class-weights", "inv-sqrt", "--workers", "0", "--seed", "0",
                  "--device", "cpu", "--threads", "1", "--train-sequences", "00", "--portable-numerics"],
    },
}


def run(cmd, log=None, env=None) -> str:
    """Runs `cmd` (with `env` added to the environment), printing it first."""
    cmd = [str(c) for c in cmd]
    shown = " ".join(f"{k}={v}" for k, v in (env or {}).items())
    print("$ " + (shown + " " if shown else "") + shlex.join(cmd), file=sys.stderr, flush=True)
    r = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
    if log is not None:
        log.write("$ " + shlex.join(cmd) + "\n" + r.stdout)
    if r.returncode != 0:
        raise SystemExit(f"failed ({r.returncode}): {shlex.join(cmd)}")
    return r.stdout


def make(name: str, work: Path, models: Path, semgrid: str) -> Path:
    r = RECIPES[name]
    work.mkdir(parents=True, exist_ok=True)
    sim, ds = work / "sim", work / "ds"
    for seq, seed in r["train_seeds"].items():
        run([semgrid, "simulate", "--out", sim, "--scans", r["scans"], "--seed", seed, "--sequence", int(seq)])
    run([semgrid, "simulate", "--out", sim, "--scans", 1 if name == "fixture" else r["scans"],
         "--seed", r["val_seed"], "--sequence", 8])
    points = r.get("points", False)
    # Training from the raw scans needs the dataset only for the majority-class baseline (its
    # sparse class counts), so without the dense ground truth.
    run([semgrid, "dataset", sim, "-o", ds] + ([] if points else ["--dense"]))
    py = [sys.executable, "-m", "semgrid_train"]
    t = time.time()
    portable = PORTABLE_ENV if "--portable-numerics" in r["train"] else None
    source = ["--points", sim] if points else ["--data", ds]
    run(py + ["train"] + source + ["--out", work / "run"] + r["train"], env=portable)
    wall = time.time() - t
    models.mkdir(parents=True, exist_ok=True)
    model = models / r["file"]
    # A --points run has no dataset of its own for the export's check on a real scan: the one
    # made above.
    check = ["--check-data", ds] if points else []
    run(py + ["export", work / "run" / "checkpoint.pt", "-o", model, "--contract", r["contract"]] + check)
    print(f"{name}: trained in {wall / 60:.1f} min, wrote {model}", file=sys.stderr)
    if r["test_seed"] is not None:
        evaluate(r, work, model, semgrid)
    return model


def evaluate(r: dict, work: Path, model: Path, semgrid: str) -> None:
    """Sparse and Dense Eval on the unseen seed, and the majority-class baseline."""
    from .data import Manifest

    test_sim, test_ds = work / "test-sim", work / "test-ds"
    run([semgrid, "simulate", "--out", test_sim, "--scans", r["scans"], "--seed", r["test_seed"], "--sequence", 8])
    run([semgrid, "dataset", test_sim, "-o", test_ds, "--dense"])
    seq = test_ds / "sequences" / "08"
    pred = work / "pred"
    run([sys.executable, "-m", "semgrid_train", "predict", model, seq / "layers", "-o", pred])
    # Majority class of the training split's sparse ground truth, everywhere.
    cells = Manifest.read(work / "ds").class_cells(list(r["train_seeds"]), "sparse")
    majority = int(np.argmax(cells))
    base = work / "majority"
    for f in sorted((seq / "layers").glob("*.npy")):
        base.mkdir(exist_ok=True)
        np.save(base / f.name, np.full((501, 1001), majority, np.uint8))
    with open(work / "eval.txt", "w") as log:
        for what, p in (("model", pred), (f"majority class {majority}", base)):
            log.write(f"## {what}\n")
            print(run([semgrid, "eval", "--pred", p, "--gt", seq / "sparse_gt", "--json", work / f"{p.name}-sparse.json"], log))
            print(run([semgrid, "eval", "--pred", p, "--gt", seq / "dense_gt", "--observed-from", seq / "layers",
                       "--json", work / f"{p.name}-dense.json"], log))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m semgrid_train.recipes", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recipe", choices=sorted(RECIPES))
    p.add_argument("--work", required=True, type=Path, help="scratch directory (data, run, predictions)")
    p.add_argument("--models", type=Path, default=REPO / "models", help="where the .onnx goes (default models/)")
    p.add_argument("--semgrid", default=str(REPO / "target" / "release" / "semgrid"))
    a = p.parse_args(argv)
    make(a.recipe, a.work, a.models, a.semgrid)


if __name__ == "__main__":
    main()
