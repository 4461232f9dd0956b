"""Datasets written by ``semgrid dataset``: the manifest, array files, augmentation and the
PyTorch dataset that feeds training.

A dataset root holds ``manifest.json`` (settings and one record per scan) and per scan
``sequences/SS/layers/NNNNNN.npy`` (float32 ``(5, 501, 1001)``), ``sparse_gt/`` and
``dense_gt/`` (uint8 ``(501, 1001)``, 255 unlabeled), or ``.npz`` of the same with
``semgrid dataset --compress``. Scans are taken from the manifest, never by listing folders.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .contract import COLS, IGNORE, LAYER_NAMES, NUM_CLASSES, ROWS
from .normalise import normalise

SENSOR_ROW, SENSOR_COL = 250, 500
"""The sensor's cell: scaling and flipping keep it in place."""

EMPTY = {name: (0.0 if name == "observability" else np.nan) for name in LAYER_NAMES}
"""Each layer's value for a cell without data."""


class DataError(ValueError):
    """A dataset file is missing or not what the manifest says; the message names the file."""


def load_array(path: Path, shape: tuple[int, ...], dtype, mmap: bool = False) -> np.ndarray:
    """Reads an ``.npy``, or the one array of an ``.npz``, and checks its shape and dtype.
    With ``mmap``, an ``.npy`` is mapped rather than read (checking it reads its header only)."""
    path = Path(path)
    try:
        if path.suffix == ".npz":
            with np.load(path) as z:
                if len(z.files) != 1:
                    raise DataError(f"{path}: an .npz with one array expected, found {z.files}")
                a = z[z.files[0]]
        else:
            a = np.load(path, mmap_mode="r" if mmap else None)
    except FileNotFoundError:
        raise DataError(f"{path}: missing") from None
    except (OSError, ValueError) as e:
        if isinstance(e, DataError):
            raise
        raise DataError(f"{path}: not a readable array file ({e})") from None
    if a.shape != shape:
        raise DataError(f"{path}: shape {a.shape}, expected {shape}")
    if a.dtype != np.dtype(dtype):
        raise DataError(f"{path}: dtype {a.dtype}, expected {np.dtype(dtype)}")
    return a


def load_layers(path: Path, mmap: bool = False) -> np.ndarray:
    """A layers file: float32 ``(5, 501, 1001)``."""
    return load_array(path, (len(LAYER_NAMES), ROWS, COLS), np.float32, mmap)


def load_grid(path: Path) -> np.ndarray:
    """A semantic grid: uint8 ``(501, 1001)``."""
    return load_array(path, (ROWS, COLS), np.uint8)


@dataclass(frozen=True)
class Sample:
    """One scan of a dataset: its layers file and its ground-truth file."""

    sequence: str
    scan: int
    layers: Path
    gt: Path | None


@dataclass(frozen=True)
class Manifest:
    """A dataset's ``manifest.json``."""

    root: Path
    settings: dict
    scans: list[dict]

    @classmethod
    def read(cls, root) -> "Manifest":
        root = Path(root)
        path = root / "manifest.json"
        try:
            m = json.loads(path.read_text())
        except FileNotFoundError:
            raise DataError(f"{path}: missing; is {root} a dataset written by `semgrid dataset`?") from None
        except json.JSONDecodeError as e:
            raise DataError(f"{path}: not JSON ({e})") from None
        if not isinstance(m, dict) or "settings" not in m or "scans" not in m:
            raise DataError(f"{path}: not a semgrid manifest (no settings / scans)")
        return cls(root=root, settings=m["settings"], scans=m["scans"])

    @property
    def ext(self) -> str:
        return "npz" if self.settings.get("compress", False) else "npy"

    def sequences(self) -> list[str]:
        return sorted({r["sequence"] for r in self.scans})

    def samples(self, sequences, gt: str | None) -> list[Sample]:
        """The scans of ``sequences`` (all must be in the manifest) with ground truth ``gt``
        (``sparse``, ``dense``, or None for layers only), sorted by sequence and index; scans
        without labels are left out when ``gt`` is given."""
        if gt not in (None, "sparse", "dense"):
            raise ValueError(f"gt must be sparse or dense, not {gt!r}")
        if gt == "dense" and not self.settings.get("dense", False):
            raise DataError(f"{self.root}: generated without --dense, so it has no dense ground truth")
        have = set(self.sequences())
        missing = [s for s in sequences if s not in have]
        if missing:
            raise DataError(f"{self.root / 'manifest.json'}: no scans of sequence(s) {', '.join(missing)} "
                            f"(it has {', '.join(sorted(have)) or 'none'})")
        wanted = set(sequences)
        out = []
        for r in sorted(self.scans, key=lambda r: (r["sequence"], r["scan"])):
            if r["sequence"] not in wanted:
                continue
            if gt is not None and r.get(f"{gt}_cells") is None:
                continue
            seq_dir = self.root / "sequences" / r["sequence"]
            name = f"{r['scan']:06d}.{self.ext}"
            out.append(Sample(r["sequence"], r["scan"], seq_dir / "layers" / name,
                              seq_dir / f"{gt}_gt" / name if gt else None))
        return out

    def class_cells(self, sequences, gt: str) -> np.ndarray:
        """Cells per class (12 classes) of ``gt`` over ``sequences``, from the manifest."""
        total = np.zeros(NUM_CLASSES, dtype=np.float64)
        wanted = set(sequences)
        for r in self.scans:
            h = r.get(f"{gt}_cells")
            if r["sequence"] in wanted and h is not None:
                total += np.asarray(h[:NUM_CLASSES], dtype=np.float64)
        return total


def class_weights(cells: np.ndarray, kind: str) -> np.ndarray | None:
    """Per-class loss weights from cell counts: ``none``; ``inv-sqrt`` (1 / sqrt(frequency));
    ``inv`` (1 / frequency). Normalised to mean 1 over the classes present; an absent class
    gets the largest weight of the present ones."""
    if kind == "none":
        return None
    freq = cells / max(cells.sum(), 1.0)
    present = freq > 0
    if not present.any():
        raise DataError("no labelled cells in the training split: cannot weight classes")
    w = np.zeros_like(freq)
    if kind == "inv-sqrt":
        w[present] = 1.0 / np.sqrt(freq[present])
    elif kind == "inv":
        w[present] = 1.0 / freq[present]
    else:
        raise ValueError(f"unknown class weighting {kind!r}")
    w[present] /= w[present].mean()
    w[~present] = w[present].max()
    return w.astype(np.float32)


def scale_indices(n: int, centre: int, scale: float) -> np.ndarray:
    """Source index of each of ``n`` output cells when scaling by ``scale`` about ``centre``
    (nearest neighbour); -1 where it falls outside."""
    src = np.rint(centre + (np.arange(n) - centre) / scale).astype(np.int64)
    src[(src < 0) | (src >= n)] = -1
    return src


def augment(layers: np.ndarray, gt: np.ndarray, names, rng: np.random.Generator,
            scale_range=(0.8, 1.2), crop=None):
    """Random flips (x and y, each with probability 1/2) and a random scale in
    ``scale_range`` about the sensor cell, applied alike to ``layers`` (``(C, H, W)``, channels
    named by ``names``) and ``gt`` (``(H, W)``). Scaling picks the nearest source cell, so a
    value is never blended with a neighbour or with NaN; cells scaled in from outside the grid
    are empty (NaN, observability 0) and unlabeled.

    With ``crop = (h, w)``, then a random window of that size (:func:`random_crop`'s draws),
    taken from the source cells directly: the same values as cropping the augmented grids,
    without making the whole of them first."""
    s = rng.uniform(*scale_range)
    rows = scale_indices(ROWS, SENSOR_ROW, s)
    cols = scale_indices(COLS, SENSOR_COL, s)
    if rng.random() < 0.5:
        rows = rows[::-1]
    if rng.random() < 0.5:
        cols = cols[::-1]
    if crop:
        r, c = crop_origin(crop, rng)
        rows, cols = rows[r:r + crop[0]], cols[c:c + crop[1]]
    out_l = layers[:, np.clip(rows, 0, None)][:, :, np.clip(cols, 0, None)]
    out_g = gt[np.clip(rows, 0, None)][:, np.clip(cols, 0, None)]
    outside = (rows < 0)[:, None] | (cols < 0)[None, :]
    for c, name in enumerate(names):
        out_l[c][outside] = EMPTY[name]
    out_g[outside] = IGNORE
    return out_l, out_g


def crop_origin(size, rng: np.random.Generator) -> tuple[int, int]:
    """The top-left cell of a random ``size = (h, w)`` window of the grid."""
    h, w = size
    return int(rng.integers(0, ROWS - h + 1)), int(rng.integers(0, COLS - w + 1))


def random_crop(layers: np.ndarray, gt: np.ndarray, size, rng: np.random.Generator):
    """A random ``size = (h, w)`` window of both."""
    h, w = size
    r, c = crop_origin(size, rng)
    return layers[:, r:r + h, c:c + w], gt[r:r + h, c:c + w]


def worker_seed(seed: int, rank: int, epoch: int, worker: int) -> int:
    return (seed * 1_000_003 + rank * 10_007 + epoch * 101 + worker) % (2**32)


class SeededDataset:
    """What the training datasets share: their samples, the channels they feed (``channels``,
    layer names, normalised by ``spec``), whether they augment and crop, and a random stream per
    epoch and worker process (set by :meth:`set_epoch` and the worker's id), so that a run is
    reproducible for a seed."""

    def __init__(self, samples, channels, spec, augment=False, crop=None, seed=0, rank=0):
        self.samples = list(samples)
        self.channels = tuple(channels)
        self.indices = [LAYER_NAMES.index(c) for c in self.channels]
        self.spec = spec
        self.augment = augment
        self.crop = crop
        self.seed = seed
        self.rank = rank
        self.epoch = 0
        self._rng = None
        self._rng_key = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def rng(self) -> np.random.Generator:
        import torch.utils.data

        info = torch.utils.data.get_worker_info()
        key = (self.epoch, info.id if info else 0)
        if self._rng_key != key:
            self._rng = np.random.default_rng(worker_seed(self.seed, self.rank, *key))
            self._rng_key = key
        return self._rng


class GridDataset(SeededDataset):
    """A map-style dataset of (normalised channels, labels) pairs.

    ``augment`` applies :func:`augment` and, with ``crop``, its crop; the random stream is
    :class:`SeededDataset`'s.
    """

    def raw(self, i: int):
        """The scan's selected channels (raw values) and its labels."""
        s = self.samples[i]
        layers = load_layers(s.layers)[self.indices]
        gt = load_grid(s.gt) if s.gt is not None else np.full((ROWS, COLS), IGNORE, np.uint8)
        return layers, gt

    def __getitem__(self, i: int):
        import torch

        layers, gt = self.raw(i)
        if self.augment:
            layers, gt = augment(layers, gt, self.channels, self.rng(), crop=self.crop)
        x = normalise(layers, self.spec)
        return torch.from_numpy(x), torch.from_numpy(gt.astype(np.int64))


def default_workers() -> int:
    """Loader worker processes: one per core beyond the first, at most 8."""
    return max(1, min(8, (os.cpu_count() or 2) - 1))
