"""``python -m semgrid_train``: train, export, upgrade, predict, domain-gap, bench-loader."""

from __future__ import annotations

import argparse
import sys

from .model import BACKBONES, DECODERS
from .train import DEFAULT_TRAIN, DEFAULT_VAL


def crop_arg(s: str):
    try:
        h, w = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected HxW, e.g. 256x512") from None
    if not (0 < h <= 501 and 0 < w <= 1001):
        raise argparse.ArgumentTypeError(f"{s!r}: crop must fit the 501 x 1001 grid")
    return (h, w)


def seqs_arg(s: str):
    out = [v.strip() for v in s.split(",") if v.strip()]
    return [v.zfill(2) if v.isdigit() else v for v in out]


def point_options(p) -> None:
    """The options of a loader that reads raw scans (``--points``)."""
    p.add_argument("--mode", choices=("polar", "exact"), default="polar",
                   help="with --points: how the layers are computed (default polar, about 5 ms a scan)")
    p.add_argument("--height-offset", type=float, default=0.0,
                   help="with --points: metres added to every height (as `semgrid dataset --height-offset`)")
    p.add_argument("--label-config", help="with --points: a SemanticKITTI-style YAML (learning_map) for the "
                                          "ground truth (default: SemanticKITTI's)")
    p.add_argument("--rotate", type=float, default=0.0, metavar="DEG",
                   help="with --points: turn each scan about the sensor's z axis by a yaw uniform in +-DEG "
                        "(180: any heading; default 0)")
    p.add_argument("--mirror", action="store_true", help="with --points: mirror half the scans (y -> -y)")
    p.add_argument("--keep-rings", type=int, default=1, metavar="K",
                   help="with --points: keep every K-th laser ring (from a random first one), as a sensor with "
                        "1/K of the beams; rings are estimated from the elevation angle (docs/training.md)")
    p.add_argument("--point-dropout", type=float, default=0.0, metavar="P",
                   help="with --points: drop each point with probability P")
    p.add_argument("--intensity-jitter", type=float, default=0.0, metavar="S",
                   help="with --points: add N(0, S) to every remission, clipped to [0, 1]")
    p.add_argument("--grid-augment", action=argparse.BooleanOptionalAction, default=True,
                   help="with --points: the paper's grid-level flips and scale 0.8-1.2 after the point "
                        "augmentation (default on; a --data run always has them)")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m semgrid_train", description=(
        "Train semgrid's DeepLabV3 models on datasets written by `semgrid dataset` or on raw scans, export "
        "them as ONNX files of the model contract (version 2, or 1), upgrade v1 files to v2, predict semantic "
        "grids with them, and measure how far simulated scans are from real ones."))
    sub = p.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train a model on a semgrid dataset or on raw scans", description=(
        "Train DeepLabV3 on a dataset written by `semgrid dataset` (--data; its manifest.json lists the scans), "
        "or on raw SemanticKITTI scans whose layers and ground truth the loader makes itself, with augmentation "
        "on the points (--points; docs/training.md, Training from raw scans). "
        "Writes RUN/config.json, RUN/metrics.csv (validation IoU per class every --val-every iterations; "
        "TensorBoard logs in RUN/tensorboard when tensorboard is installed), RUN/checkpoint.pt (latest, "
        "with the full config) and RUN/best.pt (best validation mIoU). Several GPUs or nodes: start it "
        "with torchrun, e.g. `train/python -m torch.distributed.run --nproc_per_node 4 -m semgrid_train "
        "train ...` (DistributedDataParallel; --batch-size is per process)."))
    t.add_argument("--data", help="dataset root (holding manifest.json); with --points and --gt dense, the "
                                   "dataset whose dense ground truth is used")
    t.add_argument("--points", metavar="ROOT",
                   help="train from raw scans instead: a SemanticKITTI root (sequences/SS/velodyne/*.bin and "
                        "labels/*.label); the loader's workers compute the layers and the sparse ground truth "
                        "with the Python binding (bash gridpy/build.sh), with the point augmentation below")
    point_options(t)
    t.add_argument("--backbone", choices=BACKBONES,
                   help="m3l: MobileNetV3-Large (torchvision); x41 / x65: Xception-41 / -65 (timm). Needed for a "
                        "new run; with --resume the run's own is kept")
    t.add_argument("--inputs", choices=("i", "id", "ido"),
                   help="i: intensity; id: + min/max detected height; ido: + observability, min observed height. "
                        "Needed for a new run; with --resume the run's own is kept")
    t.add_argument("--out", required=True, help="run directory")
    t.add_argument("--gt", choices=("sparse", "dense"), default="sparse",
                   help="ground truth to train on (default sparse, as the paper; dense needs a --dense dataset)")
    t.add_argument("--train-sequences", type=seqs_arg, default=DEFAULT_TRAIN,
                   help="comma-separated (default 00-07,09,10)")
    t.add_argument("--val-sequences", type=seqs_arg, default=DEFAULT_VAL,
                   help="comma-separated (default 08; empty for none)")
    t.add_argument("--iterations", type=int, help="training iterations (default 20000; with --resume: the new total)")
    t.add_argument("--batch-size", type=int, help="per process (default 4 for m3l, 2 for Xception)")
    t.add_argument("--optimizer", choices=("sgd", "adamw"), default="sgd")
    t.add_argument("--lr", type=float, help="base learning rate (default 0.01 for sgd, 0.001 for adamw)")
    t.add_argument("--momentum", type=float, default=0.9)
    t.add_argument("--weight-decay", type=float, default=4e-5)
    t.add_argument("--schedule", choices=("poly", "cosine", "constant"), default="poly",
                   help="after --warmup iterations of linear warm-up (default poly, power 0.9)")
    t.add_argument("--warmup", type=int, default=100)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--crop", type=crop_arg, help="train on random HxW crops (default: full 501x1001 grids)")
    t.add_argument("--class-weights", choices=("none", "inv-sqrt", "inv"), default="none",
                   help="loss weights from the training split's label distribution in the manifest "
                        "(inv-sqrt: 1/sqrt(frequency)), for rare classes such as person and rider")
    t.add_argument("--width", type=float, default=1.0, help="m3l width multiplier (default 1.0)")
    t.add_argument("--aspp-channels", type=int, default=256, help="ASPP channels (default 256)")
    t.add_argument("--decoder", choices=DECODERS, default="none",
                   help="none: DeepLabV3 as the paper (logits at stride 16, upsampled); v3plus: DeepLabV3+'s "
                        "decoder, which joins the stride-4 features of the backbone before the classifier "
                        "(sharper small objects; same contract)")
    t.add_argument("--pretrained", help="local file of ImageNet weights for the backbone (width 1); "
                                        "nothing is downloaded; without it the backbone is random")
    t.add_argument("--workers", type=int, help="loader worker processes (default: cores - 1, at most 8)")
    t.add_argument("--device", default="auto", help="auto (CUDA if available), cuda or cpu")
    t.add_argument("--threads", type=int, default=0,
                   help="CPU threads per process (0: torch's default). Training is reproducible for a "
                        "seed only with the same thread count")
    t.add_argument("--portable-numerics", action="store_true",
                   help="CPU: the same arithmetic on any x86-64 CPU with AVX2, so that a run is remade "
                        "within rounding on another machine (PyTorch picks kernels by instruction set, "
                        "and an AVX-512 machine sums in another order): no oneDNN kernels, and MKL and "
                        "ATen held at AVX2 through MKL_CBWR=AVX2,STRICT and ATEN_CPU_CAPABILITY=avx2, which "
                        "must be in the environment before Python starts (refused otherwise). Slower")
    t.add_argument("--amp", action=argparse.BooleanOptionalAction, default=True,
                   help="mixed precision on CUDA (default on; ignored on CPU)")
    t.add_argument("--val-every", type=int, default=500, help="validate (and log) every K iterations")
    t.add_argument("--checkpoint-every", type=int, default=500)
    t.add_argument("--stats-scans", type=int, default=500,
                   help="scans (evenly spread over the training split) for the normalisation statistics")
    t.add_argument("--resume", action="store_true",
                   help="continue RUN/checkpoint.pt with the configuration stored in it; of the options above "
                        "only --iterations (the new total) is read, so `train --out RUN --resume --iterations N` "
                        "is enough")

    e = sub.add_parser("export", help="export a checkpoint as a contract ONNX file", description=(
        "Export a checkpoint as an ONNX file of the model contract, version 2 (the graph takes the five raw "
        "layers, normalises them itself and returns uint8 `classes` beside `logits`), or with --contract 1 "
        "version 1 (normalised channels in, logits out; see docs/training.md). Then check it with onnxruntime against PyTorch on random input and on a real scan (the "
        "checkpoint's dataset, or --check-data): prints the max abs logit error and the share of cells whose "
        "class equals PyTorch's argmax, and fails above --tolerance or below 100 %. The file is written only "
        "when every check passes."))
    e.add_argument("checkpoint")
    e.add_argument("-o", "--out", required=True, help="the .onnx file")
    e.add_argument("--check-data", help="dataset root whose first scan of the validation sequences is "
                                        "the real check input (default: the checkpoint's dataset, if present)")
    e.add_argument("--tolerance", type=float, default=1e-3)
    e.add_argument("--opset", type=int, default=18)
    e.add_argument("--contract", type=int, default=2, choices=(1, 2), help="model contract version (default 2)")
    e.add_argument("--name", help="semgrid.backbone value (default: the checkpoint's backbone)")
    e.add_argument("--half", action="store_true",
                   help="float16 inside (for GPUs), float32 input and logits, uint8 classes; checked by the share "
                        "of cells whose class equals PyTorch's float32 argmax (>= 99.5 %%) where onnxruntime's "
                        "CPU provider can run it, which it says otherwise")

    u = sub.add_parser("upgrade", help="wrap a contract-v1 ONNX file as contract v2, without retraining",
                       description=(
        "Wrap a contract-v1 model in the nodes that contract v2 puts inside the graph: the input `layers` "
        "[N, 5, 501, 1001] (the five raw layers), the channel selection, the normalisation and NaN -> 0 on the "
        "input side, and the output `classes` [N, 501, 1001] uint8 (the argmax, ties to the lower id) beside "
        "`logits`. Weights and metadata are kept; semgrid.contract becomes 2. The result is checked against "
        "the v1 file on random layers and on every --check-layers file: its classes must equal the v1 argmax "
        "in 100 % of cells and its logits agree within --tolerance. The file is written only then."))
    u.add_argument("model", help="the contract-v1 .onnx file")
    u.add_argument("-o", "--out", required=True, help="the contract-v2 .onnx file to write")
    u.add_argument("--check-layers", action="append", metavar="FILE",
                   help="a (5, 501, 1001) layers file (.npy / .npz) to check on too; repeatable")
    u.add_argument("--tolerance", type=float, default=1e-5)

    r = sub.add_parser("predict", help="predict semantic grids with an ONNX model", description=(
        "Predict the semantic grid of every layers file (.npy or .npz) under LAYERS_DIR with a contract ONNX "
        "model (version 1 or 2); write uint8 (501, 1001) .npy files with the same relative names under PRED_DIR, "
        "which `semgrid eval --pred PRED_DIR --gt ...` scores. The normalisation comes from the model "
        "file only. Existing predictions are kept (a rerun resumes); each file is written atomically."))
    r.add_argument("model")
    r.add_argument("layers_dir")
    r.add_argument("-o", "--out", required=True)
    r.add_argument("--batch-size", type=int, default=1)
    r.add_argument("--provider", default="cpu", choices=("cpu", "cuda"))
    r.add_argument("--threads", type=int, default=0, help="intra-op threads (0: onnxruntime's default)")

    g = sub.add_parser("domain-gap", help="how far simulated scans are from real ones, without labels",
                       description=(
        "Compare the scans of two SemanticKITTI roots without reading any label: per-layer value distributions, "
        "observed cells and points per cell against range, points per laser ring, intensity against range and "
        "incidence, the height profile across the street, and the scan envelope (points, in-grid share, median "
        "and p90 range, ground share, mean remission). Prints one distance per statistic (Wasserstein-1 for "
        "distributions, mean absolute difference for profiles, distance from the real range for the envelope)."))
    g.add_argument("--real", required=True, help="the real scans' root (only its velodyne/*.bin are read)")
    g.add_argument("--sim", required=True, help="the simulated scans' root")
    g.add_argument("--other", action="append", help="another root to compare with the real one; repeatable")
    g.add_argument("--json", help="also write the table as JSON")

    b = sub.add_parser("bench-loader", help="training loader throughput, samples per second", description=(
        "Samples per second of the training loader (augmentation and crop included, as in training): of a "
        "dataset (--data, .npy or .npz as written), of raw scans (--points, layers and ground truth made in the "
        "workers), or both, for every --workers count; one line per loader and worker count, timed in turn."))
    b.add_argument("--data", help="a dataset root (semgrid dataset)")
    b.add_argument("--points", metavar="ROOT", help="a SemanticKITTI root of raw scans")
    point_options(b)
    b.add_argument("--inputs", choices=("i", "id", "ido"), default="ido")
    b.add_argument("--sequences", type=seqs_arg, default=DEFAULT_TRAIN)
    b.add_argument("--workers", type=int, nargs="+", help="worker process counts (default: cores - 1, at most 8)")
    b.add_argument("--batch-size", type=int, default=4)
    b.add_argument("--batches", type=int, default=20)
    b.add_argument("--crop", type=crop_arg)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    from .data import DataError
    from .contract import ContractError

    try:
        if args.cmd == "train":
            from .train import run

            print(run(args))
        elif args.cmd == "export":
            from .export import export

            export(args)
        elif args.cmd == "upgrade":
            from .upgrade import upgrade

            upgrade(args)
        elif args.cmd == "predict":
            from .predict import predict_dir

            predict_dir(args)
        elif args.cmd == "domain-gap":
            from .domain_gap import domain_gap

            domain_gap(args)
        elif args.cmd == "bench-loader":
            from .bench import bench_loader

            bench_loader(args)
    except (DataError, ContractError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
