"""Training: DeepLabV3 on a ``semgrid dataset``, with validation IoU, checkpoints and resume;
one process, or several through ``torchrun`` (DistributedDataParallel), mixed precision on CUDA.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import platform
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import __version__
from .contract import CLASS_NAMES, IGNORE, INPUT_SETS
from .data import GridDataset, Manifest, class_weights, default_workers
from .metrics import IoU
from .model import build_model
from .normalise import StatsAccumulator


def load_checkpoint(path) -> dict:
    """A checkpoint written by :func:`run` (tensors and plain data only: loaded with
    ``weights_only``; ``TorchVersion`` strings of older runs are allowed)."""
    from torch.torch_version import TorchVersion

    try:
        with torch.serialization.safe_globals([TorchVersion]):
            return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        from .data import DataError

        raise DataError(f"{path}: missing") from None

log = logging.getLogger("semgrid_train")

DEFAULT_TRAIN = ["00", "01", "02", "03", "04", "05", "06", "07", "09", "10"]
DEFAULT_VAL = ["08"]
DEFAULT_BATCH = {"m3l": 4, "x41": 2, "x65": 2}


@dataclass
class TrainConfig:
    """Everything a run is made of. Written as a dict (``to_dict``) into ``RUN/config.json``
    and every checkpoint, where ``export`` reads it; a resumed run reads it back
    (``from_dict``)."""

    data: str | None
    backbone: str
    inputs: str
    gt: str
    train_sequences: list
    val_sequences: list
    iterations: int
    batch_size: int
    optimizer: str
    lr: float
    momentum: float
    weight_decay: float
    schedule: str
    warmup: int
    seed: int
    crop: list | None
    class_weights: str | None
    width: float
    aspp_channels: int
    pretrained: str | None
    workers: int
    threads: int | None
    portable_numerics: bool
    amp: bool
    val_every: int
    checkpoint_every: int
    stats_scans: int | None
    # Set by the run from the training data, before the first iteration.
    normalisation: list | None = None
    class_weight_values: list | None = None
    dataset: dict | None = None
    tool_versions: dict | None = None
    # Training from raw scans (--points ROOT): the layers and ground truth made in the loader,
    # with point-space augmentation (see points.py).
    points: str | None = None
    mode: str = "polar"
    height_offset: float = 0.0
    label_config: str | None = None
    rotate: float = 0.0
    mirror: bool = False
    keep_rings: int = 1
    point_dropout: float = 0.0
    intensity_jitter: float = 0.0
    grid_augment: bool = True
    # DeepLabV3 ("none") or DeepLabV3+'s decoder ("v3plus"); runs of before it have none.
    decoder: str = "none"

    def point_augment(self):
        from .points import PointAugment

        return PointAugment.of(self)

    @classmethod
    def from_args(cls, args) -> "TrainConfig":
        """The configuration of a new run from ``train``'s command line."""
        if args.backbone is None or args.inputs is None:
            raise SystemExit("a new run needs --backbone and --inputs (a run continued with --resume keeps "
                             "its own)")
        batch = args.batch_size or DEFAULT_BATCH[args.backbone]
        if batch < 2:
            raise SystemExit("--batch-size must be at least 2 per process: the ASPP's image-pooling branch "
                             "normalises over the batch (one 1 x 1 value per channel and grid)")
        points = getattr(args, "points", None)
        if args.data is None and points is None:
            raise SystemExit("give --data DS (a `semgrid dataset`) or --points ROOT (raw SemanticKITTI scans)")
        if points is not None and args.gt == "dense" and args.data is None:
            raise SystemExit("--points with --gt dense needs --data DS: a dataset of the same scans made once with "
                             "`semgrid dataset ROOT -o DS --dense`, whose dense ground truth is used")
        if points is None and any(getattr(args, k, None) for k in ("rotate", "mirror", "point_dropout",
                                                                     "intensity_jitter")):
            raise SystemExit("--rotate, --mirror, --point-dropout and --intensity-jitter act on the points: "
                             "they need --points ROOT")
        if points is None and (getattr(args, "keep_rings", 1) or 1) > 1:
            raise SystemExit("--keep-rings acts on the points: it needs --points ROOT")
        return cls(
            points=str(Path(points).resolve()) if points else None,
            mode=getattr(args, "mode", "polar"),
            height_offset=getattr(args, "height_offset", 0.0),
            label_config=str(Path(args.label_config).resolve()) if getattr(args, "label_config", None) else None,
            rotate=getattr(args, "rotate", 0.0),
            mirror=getattr(args, "mirror", False),
            keep_rings=getattr(args, "keep_rings", 1),
            point_dropout=getattr(args, "point_dropout", 0.0),
            intensity_jitter=getattr(args, "intensity_jitter", 0.0),
            grid_augment=getattr(args, "grid_augment", True),
            data=str(Path(args.data).resolve()) if args.data else None,
            backbone=args.backbone,
            inputs=args.inputs,
            gt=args.gt,
            train_sequences=args.train_sequences,
            val_sequences=args.val_sequences,
            iterations=args.iterations or 20000,
            batch_size=batch,
            optimizer=args.optimizer,
            lr=args.lr if args.lr is not None else (0.01 if args.optimizer == "sgd" else 1e-3),
            momentum=args.momentum,
            weight_decay=args.weight_decay,
            schedule=args.schedule,
            warmup=args.warmup,
            seed=args.seed,
            crop=list(args.crop) if args.crop else None,
            class_weights=args.class_weights,
            width=args.width,
            aspp_channels=args.aspp_channels,
            decoder=getattr(args, "decoder", "none"),
            pretrained=args.pretrained,
            workers=args.workers if args.workers is not None else default_workers(),
            threads=args.threads,
            portable_numerics=bool(getattr(args, "portable_numerics", False)),
            amp=args.amp,
            val_every=args.val_every,
            checkpoint_every=args.checkpoint_every,
            stats_scans=args.stats_scans,
        )

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "TrainConfig":
        """A stored configuration (``where`` names its file in errors)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise SystemExit(f"{where}: unknown configuration keys {unknown} (written by another version?)")
        try:
            return cls(**d)
        except TypeError as e:
            raise SystemExit(f"{where}: incomplete configuration ({e})") from None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def masked_cross_entropy(logits: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None):
    """Cross-entropy over the labelled cells (target != 255), summed (each cell's term times its
    class's weight, if given) and divided by the number of labelled cells; 0 (with a gradient)
    where a batch has none."""
    labelled = target != IGNORE
    n = labelled.sum()
    safe = torch.where(labelled, target, torch.zeros_like(target))
    nll = F.cross_entropy(logits.float(), safe, reduction="none")
    if weights is not None:
        nll = nll * weights[safe]
    total = (nll * labelled).sum()
    return total / n.clamp(min=1)


def tool_versions() -> dict:
    import torchvision

    v = {"semgrid_train": __version__, "torch": str(torch.__version__), "torchvision": str(torchvision.__version__),
         "numpy": np.__version__, "python": platform.python_version()}
    try:
        import timm

        v["timm"] = timm.__version__
    except ImportError:
        pass
    return v


def lr_at(cfg: TrainConfig, it: int) -> float:
    """Learning rate at iteration ``it``: a linear warm-up, then ``poly`` (power 0.9, DeepLab's),
    ``cosine`` or ``constant``."""
    base, total, warm = cfg.lr, cfg.iterations, cfg.warmup
    if it < warm:
        return base * (it + 1) / warm
    t = (it - warm) / max(1, total - warm)
    if cfg.schedule == "poly":
        return base * (1 - t) ** 0.9
    if cfg.schedule == "cosine":
        return base * 0.5 * (1 + math.cos(math.pi * t))
    return base


def make_optimizer(cfg: TrainConfig, params):
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    raise ValueError(f"unknown optimizer {cfg.optimizer!r}")


def atomic_save(obj, path: Path) -> None:
    """Saves through a temporary file renamed into place: a kill leaves the old file or none."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def dataset_summary(manifest: Manifest, cfg: TrainConfig, train, val) -> dict:
    return {"root": str(manifest.root), "train_sequences": cfg.train_sequences,
            "val_sequences": cfg.val_sequences, "train_scans": len(train), "val_scans": len(val),
            "ground_truth": cfg.gt, "mode": manifest.settings.get("mode"),
            "tool": manifest.settings.get("tool")}


class Distributed:
    """Rank and world size from torchrun's environment (one process when absent)."""

    def __init__(self, device_arg: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device_arg == "auto":
            device_arg = "cuda" if torch.cuda.is_available() else "cpu"
        if device_arg == "cuda":
            if not torch.cuda.is_available():
                raise SystemExit("--device cuda: no CUDA device is available")
            self.device = torch.device("cuda", self.local_rank)
            torch.cuda.set_device(self.device)
        else:
            self.device = torch.device(device_arg)
        if self.world > 1:
            torch.distributed.init_process_group("nccl" if self.device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def close(self):
        if self.world > 1:
            torch.distributed.destroy_process_group()


def even_spread(n: int, limit: int | None) -> list[int]:
    """Indices of ``n`` scans: all of them, or ``limit`` spread evenly over them."""
    if limit and n > limit:
        return np.linspace(0, n - 1, limit).round().astype(int).tolist()
    return list(range(n))


def seed_everything(seed: int) -> None:
    """Seeds Python's, NumPy's and torch's generators (a new run, before anything random)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def compute_normalisation(train_samples, channels, limit: int | None, show) -> list[dict]:
    """Per-channel statistics over the training split (every scan, or an even spread of
    ``limit`` of them)."""
    picks = [train_samples[i] for i in even_spread(len(train_samples), limit)]
    ds = GridDataset(picks, channels, spec=None)
    acc = StatsAccumulator(tuple(channels))
    for i in show(range(len(picks)), "normalisation statistics"):
        acc.add(ds.raw(i)[0])
    return acc.spec()


def validate(model, loader_ds, device, amp: bool) -> IoU:
    iou = IoU()
    model.eval()
    with torch.no_grad():
        for i in range(len(loader_ds)):
            x, y = loader_ds[i]
            with torch.autocast(device.type, dtype=torch.float16, enabled=amp):
                logits = model(x[None].to(device))
            iou.add(y.numpy(), logits.argmax(1)[0].cpu().numpy())
    model.train()
    return iou


# What `--portable-numerics` needs in the environment (read by MKL and PyTorch at start-up).
PORTABLE_ENV = {"MKL_CBWR": "AVX2,STRICT", "ATEN_CPU_CAPABILITY": "avx2"}


def portable_numerics() -> None:
    """The same CPU arithmetic on any x86-64 machine with AVX2 (see `--portable-numerics`)."""
    wrong = {k: os.environ.get(k) for k, v in PORTABLE_ENV.items() if os.environ.get(k) != v}
    if wrong:
        want = " ".join(f"{k}={v}" for k, v in PORTABLE_ENV.items())
        raise SystemExit(f"--portable-numerics needs {want} in the environment before Python starts "
                         f"(found {wrong})")
    if torch.backends.cpu.get_cpu_capability() not in ("DEFAULT", "AVX2"):
        raise SystemExit("--portable-numerics: PyTorch did not take ATEN_CPU_CAPABILITY=avx2 "
                         f"(it runs {torch.backends.cpu.get_cpu_capability()} kernels)")
    torch.backends.mkldnn.enabled = False


def run(args) -> Path:
    """Trains as ``train``'s command line says; returns the last checkpoint's path."""
    setup_process(args)
    dist = Distributed(args.device)
    out = Path(args.out)
    cfg, state = start_or_resume(args, out)
    channels = INPUT_SETS[cfg.inputs]
    show = progress_factory(dist.main)
    if cfg.points:
        train_ds, val_ds = point_datasets(cfg, state, channels, dist, show)
        train, val = train_ds.samples, val_ds.samples
    else:
        manifest = Manifest.read(cfg.data)
        train = manifest.samples(cfg.train_sequences, cfg.gt)
        val = manifest.samples(cfg.val_sequences, cfg.gt) if cfg.val_sequences else []
        if not train:
            raise SystemExit(f"{cfg.data}: no labelled scans in training sequences {cfg.train_sequences}")
        if state is None:
            describe_training_data(cfg, manifest, train, val, channels, show)
        train_ds = GridDataset(train, channels, cfg.normalisation, augment=True,
                               crop=tuple(cfg.crop) if cfg.crop else None, seed=cfg.seed, rank=dist.rank)
        val_ds = GridDataset(val, channels, cfg.normalisation)
    if state is None and dist.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    session = Session.build(cfg, state, len(channels), dist)
    sampler, loader = make_loader(cfg, train_ds, len(train), dist)
    train_loop(cfg, session, sampler, loader, val_ds if val else None, out, dist)
    dist.close()
    return out / "checkpoint.pt"


def point_datasets(cfg: TrainConfig, state, channels, dist, show):
    """The training and validation datasets of a ``--points`` run; for a new run, first its
    data-derived settings (normalisation statistics and class weights from an even spread of
    ``--stats-scans`` unaugmented training scans)."""
    from .points import PointDataset, scan_samples

    dense_from = cfg.data if cfg.gt == "dense" else None
    train = scan_samples(cfg.points, cfg.train_sequences, dense_from)
    val = scan_samples(cfg.points, cfg.val_sequences, dense_from) if cfg.val_sequences else []
    if not train:
        raise SystemExit(f"{cfg.points}: no labelled scans in training sequences {cfg.train_sequences}")
    common = dict(mode=cfg.mode, height_offset=cfg.height_offset, label_map=cfg.label_config, gt=cfg.gt)
    train_ds = PointDataset(train, channels, cfg.normalisation, augment=True,
                            crop=tuple(cfg.crop) if cfg.crop else None, seed=cfg.seed, rank=dist.rank,
                            points=cfg.point_augment(), grid_augment=cfg.grid_augment, **common)
    train_ds.prepare()
    if state is None:
        seed_everything(cfg.seed)
        picks = even_spread(len(train), cfg.stats_scans)
        acc = StatsAccumulator(tuple(channels))
        cells = np.zeros(len(CLASS_NAMES), np.float64)
        for i in show(picks, "normalisation statistics and class counts"):
            layers, gt = train_ds.raw(i)
            acc.add(layers)
            cells += np.bincount(gt[gt != IGNORE], minlength=len(CLASS_NAMES))[:len(CLASS_NAMES)]
        cfg.normalisation = acc.spec()
        train_ds.spec = cfg.normalisation
        w = class_weights(cells, cfg.class_weights)
        cfg.class_weight_values = None if w is None else [float(v) for v in w]
        cfg.dataset = {"root": cfg.points, "source": "points", "train_sequences": cfg.train_sequences,
                       "val_sequences": cfg.val_sequences, "train_scans": len(train), "val_scans": len(val),
                       "ground_truth": cfg.gt, "dense_from": dense_from, "mode": cfg.mode,
                       "augmentation": dataclasses.asdict(cfg.point_augment()) | {"grid": cfg.grid_augment},
                       "stats_scans": len(picks)}
        cfg.tool_versions = tool_versions()
    val_ds = PointDataset(val, channels, cfg.normalisation, **common)
    return train_ds, val_ds


def setup_process(args) -> None:
    """Logging, CPU threads and, with ``--portable-numerics``, the portable CPU kernels."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    if getattr(args, "portable_numerics", False):
        portable_numerics()


def start_or_resume(args, out: Path) -> tuple[TrainConfig, dict | None]:
    """A new run's configuration from the command line, or a resumed run's from its checkpoint
    (with ``--iterations`` extending it); the checkpoint's state when resuming."""
    ckpt_path = out / "checkpoint.pt"
    if not args.resume:
        if ckpt_path.exists():
            raise SystemExit(f"{ckpt_path} exists: continue it with --resume, or choose another --out")
        return TrainConfig.from_args(args), None
    if not ckpt_path.exists():
        raise SystemExit(f"--resume: {ckpt_path} does not exist")
    state = load_checkpoint(ckpt_path)
    cfg = TrainConfig.from_dict(state["config"], str(ckpt_path))
    if args.iterations is not None:
        cfg.iterations = args.iterations
    log.info("resuming %s at iteration %d of %d", ckpt_path, state["iteration"], cfg.iterations)
    return cfg, state


def describe_training_data(cfg: TrainConfig, manifest: Manifest, train, val, channels, show) -> None:
    """A new run's data-derived settings: the seeds set, the normalisation statistics, the class
    weights, the dataset summary and the tool versions."""
    seed_everything(cfg.seed)
    cfg.normalisation = compute_normalisation(train, channels, cfg.stats_scans, show)
    w = class_weights(manifest.class_cells(cfg.train_sequences, cfg.gt), cfg.class_weights)
    cfg.class_weight_values = None if w is None else [float(v) for v in w]
    cfg.dataset = dataset_summary(manifest, cfg, train, val)
    cfg.tool_versions = tool_versions()


@dataclass
class Session:
    """The model (and its DDP wrapper), the optimiser, the gradient scaler and where training
    stands."""

    model: torch.nn.Module
    ddp_model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scaler: torch.amp.GradScaler
    amp: bool
    weights: torch.Tensor | None
    start_it: int
    best: float

    @classmethod
    def build(cls, cfg: TrainConfig, state: dict | None, channels: int, dist: Distributed) -> "Session":
        model = build_model(cfg.backbone, channels, cfg.width, cfg.aspp_channels,
                            None if state else cfg.pretrained, cfg.decoder).to(dist.device)
        if state is not None:
            model.load_state_dict(state["model"])
        elif cfg.pretrained is None:
            log.info("backbone %s randomly initialised (no --pretrained file given)", cfg.backbone)
        ddp_model = model
        if dist.world > 1:
            if dist.device.type == "cuda":
                # Batches of 2-4 per GPU are too small for per-GPU batch statistics. (Same parameter
                # names, so checkpoints load into the plain model.)
                model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
            ddp_model = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[dist.local_rank] if dist.device.type == "cuda" else None)
        optimizer = make_optimizer(cfg, model.parameters())
        amp = cfg.amp and dist.device.type == "cuda"
        scaler = torch.amp.GradScaler("cuda", enabled=amp)
        start_it, best = 0, -1.0
        if state is not None:
            optimizer.load_state_dict(state["optimizer"])
            scaler.load_state_dict(state["scaler"])
            start_it = state["iteration"]
            best = state.get("best_miou", -1.0)
            torch.set_rng_state(state["torch_rng"])
        weights = None
        if cfg.class_weight_values is not None:
            weights = torch.tensor(cfg.class_weight_values, device=dist.device)
        return cls(model, ddp_model, optimizer, scaler, amp, weights, start_it, best)


def make_loader(cfg: TrainConfig, train_ds: GridDataset, scans: int, dist: Distributed):
    """The training split's sampler (sharded across processes) and loader."""
    sampler = torch.utils.data.distributed.DistributedSampler(
        train_ds, num_replicas=dist.world, rank=dist.rank, shuffle=True, seed=cfg.seed, drop_last=True)
    workers = cfg.workers
    loader = torch.utils.data.DataLoader(
        train_ds, batch_size=cfg.batch_size, sampler=sampler, num_workers=workers,
        pin_memory=dist.device.type == "cuda", drop_last=True, persistent_workers=False,
        prefetch_factor=2 if workers else None)
    if len(loader) == 0:
        raise SystemExit(f"{scans} training scans on {dist.world} process(es) are fewer than one batch "
                         f"of {cfg.batch_size}: lower --batch-size")
    return sampler, loader


def train_loop(cfg: TrainConfig, s: Session, sampler, loader, val_ds, out: Path, dist: Distributed) -> None:
    """Iterations from where the session stands to ``cfg.iterations``: validation, metrics and
    the best model every ``val_every``, a checkpoint every ``checkpoint_every`` and at the end."""
    from tqdm import tqdm

    ckpt_path = out / "checkpoint.pt"
    metrics_path = out / "metrics.csv"
    writer = tensorboard_writer(out) if dist.main else None
    per_epoch = len(loader)
    epoch = s.start_it // per_epoch
    it = s.start_it
    bar = tqdm(total=cfg.iterations, initial=s.start_it, desc="training", dynamic_ncols=True, file=sys.stderr,
               disable=not dist.main)
    running = None
    t0 = time.time()
    done = it >= cfg.iterations
    while not done:
        sampler.set_epoch(epoch)
        loader.dataset.set_epoch(epoch)
        skip = it - epoch * per_epoch
        for b, (x, y) in enumerate(loader):
            if b < skip:
                continue
            lv = train_step(cfg, s, it, x, y, dist.device)
            it += 1
            running = lv if running is None else 0.95 * running + 0.05 * lv
            bar.update(1)
            bar.set_postfix(loss=f"{running:.4f}", lr=f"{lr_at(cfg, it - 1):.2e}")
            last = it >= cfg.iterations
            if dist.main and (it % cfg.val_every == 0 or last):
                row = {"iteration": it, "loss": running, "lr": lr_at(cfg, it - 1),
                       "seconds": round(time.time() - t0, 1)}
                if val_ds is not None:
                    validate_and_keep_best(cfg, s, val_ds, row, it, out, dist)
                append_csv(metrics_path, row)
                log_row(row, writer, bar)
            if dist.main and (it % cfg.checkpoint_every == 0 or last):
                save_checkpoint(ckpt_path, s.model, s.optimizer, s.scaler, cfg, it, s.best)
            if last:
                done = True
                break
        epoch += 1
    bar.close()
    if writer is not None:
        writer.close()


def train_step(cfg: TrainConfig, s: Session, it: int, x, y, device) -> float:
    """One optimiser step on a batch at iteration ``it``'s learning rate; returns the loss."""
    for g in s.optimizer.param_groups:
        g["lr"] = lr_at(cfg, it)
    x = x.to(device, non_blocking=True)
    y = y.to(device, non_blocking=True)
    with torch.autocast(device.type, dtype=torch.float16, enabled=s.amp):
        logits = s.ddp_model(x)
    loss = masked_cross_entropy(logits, y, s.weights)
    s.optimizer.zero_grad(set_to_none=True)
    s.scaler.scale(loss).backward()
    s.scaler.step(s.optimizer)
    s.scaler.update()
    return float(loss.detach())


def validate_and_keep_best(cfg: TrainConfig, s: Session, val_ds, row: dict, it: int, out: Path,
                           dist: Distributed) -> None:
    """Validation IoU into ``row``; a new best mIoU is saved as ``best.pt``."""
    iou = validate(s.model, val_ds, dist.device, s.amp)
    per = iou.per_class()
    row["miou"] = iou.mean()
    row.update({f"iou_{n}": per[k] for k, n in enumerate(CLASS_NAMES)})
    if row["miou"] > s.best:
        s.best = row["miou"]
        atomic_save({"model": s.model.state_dict(), "config": cfg.to_dict(), "iteration": it,
                     "best_miou": s.best}, out / "best.pt")


def log_row(row: dict, writer, bar) -> None:
    """A metrics row to TensorBoard (where installed) and as one line on the terminal."""
    it = row["iteration"]
    if writer is not None:
        for k, v in row.items():
            if k != "iteration" and v == v:
                writer.add_scalar(k.replace("iou_", "val_iou/"), v, it)
        writer.flush()
    msg = f"iteration {it}: loss {row['loss']:.4f}"
    if "miou" in row:
        msg += f", val mIoU {row['miou']:.4f} (" + ", ".join(
            f"{n} {row['iou_' + n]:.3f}" for n in CLASS_NAMES) + ")"
    bar.write(msg, file=sys.stderr)


def save_checkpoint(path: Path, model, optimizer, scaler, cfg, it, best):
    """The run's state, with its full config, written atomically (a kill never leaves half a
    checkpoint)."""
    state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "scaler": scaler.state_dict(),
             "config": cfg.to_dict(), "iteration": it, "best_miou": best, "torch_rng": torch.get_rng_state()}
    atomic_save(state, path)


def append_csv(path: Path, row: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def tensorboard_writer(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(out / "tensorboard"))


def progress_factory(enabled: bool):
    """A tqdm bar over an iterable on the main process, plain iteration elsewhere."""
    def show(iterable, desc):
        if not enabled:
            return iterable
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, dynamic_ncols=True, file=sys.stderr)
    return show
