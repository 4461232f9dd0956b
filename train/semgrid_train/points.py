"""Training from raw scans: the layers and the sparse ground truth made in the loader's workers
by the Python binding (module ``semgrid``, ``bash gridpy/build.sh``), with augmentation on the
points, before the ray casting.

A points root is a SemanticKITTI layout: ``sequences/SS/velodyne/NNNNNN.bin`` and
``sequences/SS/labels/NNNNNN.label``. For dense ground truth (``--gt dense``) the dense grids
come from a dataset made once by ``semgrid dataset ROOT -o DS --dense`` (``--data DS``): dense
ground truth aggregates a whole sequence, which no single scan can give.

Point-space augmentation (:class:`PointAugment`), in this order: ring dropout (keep every
K-th laser ring, from a random first ring; rings estimated by :func:`estimate_rings`), point
dropout, intensity jitter, then the mirror (y -> -y) and the yaw rotation about the sensor's z
axis. The sparse ground truth is encoded from the augmented points, so it moves with them. A
dense ground truth is resampled by the same mirror and rotation about the sensor cell
(:func:`resample_grid`: nearest cell, cells from outside the grid unlabeled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .contract import IGNORE
from .data import DataError, Manifest, SeededDataset, augment, load_grid, random_crop
from .normalise import normalise


def binding():
    """The Python binding, or a DataError that says how to build it."""
    try:
        import semgrid
    except ImportError:
        raise DataError("the Python binding (module semgrid) is not installed: run `bash gridpy/build.sh` "
                        "(for train/python), or `pip install ./gridpy` in your own environment") from None
    return semgrid


# The HDL-64E's nominal beam elevations [deg], ring 0 the highest: the upper block's 32 lasers
# evenly from +2.0 to -8.33, the lower block's 32 evenly from -8.83 to -24.9 (the layout the
# project's simulator uses).
HDL64E_ELEVATIONS_DEG = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.9, 32)])


def estimate_rings(points: np.ndarray, elevations_deg: np.ndarray = HDL64E_ELEVATIONS_DEG) -> np.ndarray:
    """The laser ring of every point, uint8: the beam whose nominal elevation is nearest to the
    point's elevation angle ``atan2(z, hypot(x, y))`` seen from the sensor origin.

    KITTI's ``.bin`` holds no ring field, and its points are in no order this could rely on in
    every source (the simulator writes them column by column). The estimate is exact on
    simulated scans (whose beams have the nominal elevations); on a real HDL-64E each laser's
    calibrated elevation is off the nominal by a fraction of the 0.33-0.52 deg spacing, and its
    origin sits centimetres above or below the sensor's, which at short range shifts a point's
    elevation by more than the spacing: there neighbouring rings get mixed up. For thinning a
    scan to look like a 32- or 16-beam sensor that is enough: the kept rings are still evenly
    spread."""
    e = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    order = np.argsort(elevations_deg)
    table = elevations_deg[order]
    i = np.clip(np.searchsorted(table, e), 1, len(table) - 1)
    nearer_low = (e - table[i - 1]) < (table[i] - e)
    return order[np.where(nearer_low, i - 1, i)].astype(np.uint8)


def turn(points: np.ndarray, degrees: float, mirrored: bool) -> np.ndarray:
    """The points mirrored left to right (y -> -y) if ``mirrored``, then turned by ``degrees``
    (counter-clockwise seen from above) about the sensor's z axis; a new float32 array (the
    2 x 2 matrix in float32: within a few 1e-6 m of the float64 result at 100 m)."""
    a = math.radians(degrees)
    c, s = np.float32(math.cos(a)), np.float32(math.sin(a))
    f = np.float32(-1.0 if mirrored else 1.0)
    out = points.copy()
    x, y = points[:, 0], points[:, 1] * f
    out[:, 0] = c * x - s * y
    out[:, 1] = s * x + c * y
    return out


def rotate(points: np.ndarray, degrees: float) -> np.ndarray:
    """The points turned by ``degrees`` about the sensor's z axis; a new array."""
    return turn(points, degrees, False)


def mirror(points: np.ndarray) -> np.ndarray:
    """The points mirrored left to right (y -> -y); a new array."""
    out = points.copy()
    out[:, 1] = -out[:, 1]
    return out


@dataclass(frozen=True)
class PointAugment:
    """Random point-space augmentation of one scan (see the module's description).

    ``rotate``: yaw uniform in +-``rotate`` degrees (180: any heading; 0: none); ``mirror``:
    y -> -y with probability 1/2; ``keep_rings``: keep every K-th ring (1: all); ``point_dropout``:
    drop each point with this probability; ``intensity_jitter``: add N(0, s) to the remission,
    clipped to [0, 1]."""

    rotate: float = 0.0
    mirror: bool = False
    keep_rings: int = 1
    point_dropout: float = 0.0
    intensity_jitter: float = 0.0

    def __post_init__(self):
        if not (0.0 <= self.rotate <= 180.0):
            raise ValueError(f"rotate {self.rotate}: expected 0 to 180 degrees")
        if self.keep_rings < 1:
            raise ValueError(f"keep_rings {self.keep_rings}: expected at least 1")
        if not (0.0 <= self.point_dropout < 1.0):
            raise ValueError(f"point_dropout {self.point_dropout}: expected 0 <= p < 1")
        if not (self.intensity_jitter >= 0.0):
            raise ValueError(f"intensity_jitter {self.intensity_jitter}: expected >= 0")

    @classmethod
    def of(cls, settings) -> "PointAugment":
        """The augmentation that ``settings`` names by the same attributes (the command line's
        arguments, or a run's configuration)."""
        return cls(rotate=settings.rotate, mirror=settings.mirror, keep_rings=settings.keep_rings,
                   point_dropout=settings.point_dropout, intensity_jitter=settings.intensity_jitter)

    @property
    def active(self) -> bool:
        return bool(self.rotate or self.mirror or self.keep_rings > 1 or self.point_dropout or self.intensity_jitter)

    def apply(self, points: np.ndarray, labels: np.ndarray, rng: np.random.Generator):
        """``(points, labels, angle_deg, mirrored)``: the augmented scan and the mirror and
        rotation it went through (for resampling a dense ground truth alike)."""
        keep = np.ones(len(points), bool)
        if self.keep_rings > 1:
            first = int(rng.integers(0, self.keep_rings))
            keep &= (estimate_rings(points).astype(np.int64) % self.keep_rings) == first
        if self.point_dropout:
            keep &= rng.random(len(points)) >= self.point_dropout
        if not keep.all():
            points, labels = points[keep], labels[keep]
        if self.intensity_jitter:
            points = points.copy()
            noise = rng.normal(0.0, self.intensity_jitter, len(points)).astype(np.float32)
            points[:, 3] = np.clip(points[:, 3] + noise, 0.0, 1.0)
        mirrored = bool(self.mirror and rng.random() < 0.5)
        angle = float(rng.uniform(-self.rotate, self.rotate)) if self.rotate else 0.0
        if angle:
            points = turn(points, angle, mirrored)
        elif mirrored:
            points = mirror(points)
        return points, labels, angle, mirrored


def cell_centres() -> tuple[np.ndarray, np.ndarray]:
    """The x and y [m] of every cell's centre, two ``(501, 1001)`` arrays (the grid conventions:
    x forward from column 0, y left from row 0)."""
    sem = binding()
    x = sem.X_MIN + (np.arange(sem.COLS) + 0.5) * sem.CELL_SIZE
    y = sem.Y_MAX - (np.arange(sem.ROWS) + 0.5) * sem.CELL_SIZE
    return np.meshgrid(x, y)


def cells_of(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The row and column of the cell holding each position ``(x, y)`` [m], and whether it lies
    inside the grid (row and column are meaningless where it does not)."""
    sem = binding()
    col = np.floor((x - sem.X_MIN) / sem.CELL_SIZE).astype(np.int64)
    row = np.floor((sem.Y_MAX - y) / sem.CELL_SIZE).astype(np.int64)
    return row, col, (row >= 0) & (row < sem.ROWS) & (col >= 0) & (col < sem.COLS)


def resample_grid(grid: np.ndarray, angle_deg: float, mirrored: bool) -> np.ndarray:
    """A label grid (uint8 ``(501, 1001)``) as seen after the points were mirrored (if
    ``mirrored``) and then turned by ``angle_deg`` about the sensor: each output cell takes the
    label of the input cell under its centre, moved back; cells whose source lies outside the
    grid are unlabeled (255)."""
    xx, yy = cell_centres()
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    # Undo the rotation, then the mirror.
    sx = c * xx + s * yy
    sy = -s * xx + c * yy
    if mirrored:
        sy = -sy
    row, col, inside = cells_of(sx, sy)
    out = np.full(grid.shape, IGNORE, np.uint8)
    out[inside] = grid[row[inside], col[inside]]
    return out


@dataclass(frozen=True)
class ScanSample:
    """One raw scan: its points, its labels and, for dense training, its dense ground truth."""

    sequence: str
    scan: int
    velodyne: Path
    labels: Path | None
    dense_gt: Path | None = None


def scan_samples(root, sequences, dense_from=None, labelled=True) -> list[ScanSample]:
    """The labelled scans of ``sequences`` under the points root ``root``, sorted; with
    ``dense_from`` (a dataset root), each with its dense ground truth from that dataset's
    manifest (scans it lacks are left out). ``labelled=False`` keeps scans without a label file
    too (their ground truth all unlabeled: for timing the loader on unlabelled scans)."""
    root = Path(root)
    dense = {}
    if dense_from is not None:
        m = Manifest.read(dense_from)
        present = [s for s in sequences if s in m.sequences()]
        dense = {(s.sequence, s.scan): s.gt for s in m.samples(present, "dense")}
    out = []
    for seq in sequences:
        vel = root / "sequences" / seq / "velodyne"
        if not vel.is_dir():
            raise DataError(f"{vel}: missing; is {root} a SemanticKITTI root (sequences/SS/velodyne)?")
        for f in sorted(vel.glob("*.bin")):
            try:
                index = int(f.stem)
            except ValueError:
                continue
            lab = root / "sequences" / seq / "labels" / f"{f.stem}.label"
            if not lab.is_file():
                if labelled:
                    continue
                lab = None
            if dense_from is not None:
                if (seq, index) not in dense:
                    continue
                out.append(ScanSample(seq, index, f, lab, dense[(seq, index)]))
            else:
                out.append(ScanSample(seq, index, f, lab))
    return out


class PointDataset(SeededDataset):
    """A map-style dataset of (normalised channels, labels) pairs made from raw scans.

    The same interface and random streams as :class:`~semgrid_train.data.GridDataset`: with
    ``augment``, the point augmentation ``points``, then (with ``grid_augment``) the paper's
    grid-level flips and scale, then the crop. Each worker process keeps one mapper (the polar
    table is built once, before the workers fork: :meth:`prepare`)."""

    def __init__(self, samples, channels, spec, augment=False, crop=None, seed=0, rank=0, mode="polar",
                 height_offset=0.0, points: PointAugment | None = None, grid_augment=True, label_map=None,
                 gt="sparse"):
        super().__init__(samples, channels, spec, augment, crop, seed, rank)
        self.mode = mode
        self.height_offset = height_offset
        self.points = points or PointAugment()
        self.grid_augment = grid_augment
        self.label_map = label_map
        self.gt = gt
        self._mapper = None

    def prepare(self) -> None:
        """Builds the polar table in this process (call before the workers fork)."""
        if self.mode == "polar":
            binding().build_polar_table()

    def mapper(self):
        if self._mapper is None:
            self._mapper = binding().Mapper(self.mode, self.height_offset)
        return self._mapper

    def scan(self, i: int):
        """The points and labels of sample ``i``, checked (the files named in errors)."""
        sem = binding()
        s = self.samples[i]
        try:
            points = sem.read_scan(s.velodyne)
            labels = sem.read_labels(s.labels) if s.labels else np.zeros(len(points), np.uint32)
        except (OSError, ValueError) as e:
            raise DataError(str(e)) from None
        if len(labels) != len(points):
            raise DataError(f"{s.labels}: {len(labels)} labels, but {s.velodyne} has {len(points)} points")
        return points, labels

    def make(self, i: int, rng: np.random.Generator | None):
        """The raw selected channels and the labels of sample ``i``, point-augmented with
        ``rng`` (none without)."""
        sem = binding()
        s = self.samples[i]
        points, labels = self.scan(i)
        angle, mirrored = 0.0, False
        if rng is not None and self.points.active:
            points, labels, angle, mirrored = self.points.apply(points, labels, rng)
        try:
            layers = self.mapper().compute(points, skip_nonfinite=True)[self.indices]
            if self.gt == "dense":
                gt = load_grid(s.dense_gt)
                if angle or mirrored:
                    gt = resample_grid(gt, angle, mirrored)
            else:
                gt = sem.encode(points, labels, self.label_map, skip_nonfinite=True)
        except (OSError, ValueError) as e:
            raise DataError(f"{s.velodyne}: {e}") from None
        return layers, gt

    def raw(self, i: int):
        """The scan's selected channels (raw values) and its labels, without augmentation."""
        return self.make(i, None)

    def __getitem__(self, i: int):
        import torch

        rng = self.rng() if self.augment else None
        layers, gt = self.make(i, rng)
        if self.augment:
            if self.grid_augment:
                layers, gt = augment(layers, gt, self.channels, rng, crop=self.crop)
            elif self.crop:
                layers, gt = random_crop(layers, gt, self.crop, rng)
        x = normalise(layers, self.spec)
        return torch.from_numpy(x), torch.from_numpy(gt.astype(np.int64))

