"""semgrid: multi-layer bird's-eye grid maps of LiDAR scans, from NumPy.

The layers and the sparse ground truth of this project's command line (``semgrid layers``,
``semgrid dataset``), bit for bit, computed by its Rust core (gridcore) in this process:

>>> import numpy as np, semgrid
>>> points = semgrid.read_scan("000000.bin")            # float32 (N, 4): x, y, z, remission
>>> grid = semgrid.layers(points)                         # float32 (5, 501, 1001), polar mode
>>> mapper = semgrid.Mapper("polar")                      # storage made once, for a loop
>>> out = np.empty((5, 501, 1001), np.float32)
>>> mapper.compute(points, out=out)                       # no allocation per scan
>>> gt = semgrid.encode(points, semgrid.read_labels("000000.label"))   # uint8 (501, 1001)

The grid: 501 rows x 1001 columns of 0.1 m cells, x forward from -50.05 m (column 0) to
50.05 m, y left from 25.05 m (row 0) to -25.05 m, the sensor in cell (250, 500). The layers,
in order (``LAYER_NAMES``): intensity (mean remission of the cell's points), min and max
detected height (z of the cell's points), observability (rays that crossed or ended in the
cell), min observed height (the lowest height at which a ray crossed the cell); NaN where a
cell has nothing to say (0 for observability). Class ids: ``CLASS_NAMES``, 255 unlabeled.

Points: any array-like of shape ``(N, 4)`` with a floating dtype. float32 C-contiguous arrays
are read in place; float64, float16 and non-contiguous arrays are converted to a float32 copy
first (the values a KITTI ``.bin`` would hold). Integer, boolean and structured arrays raise
``TypeError`` (for a structured point cloud, stack its fields: see the message). A row with a
NaN or an infinity raises ``ValueError`` unless ``skip_nonfinite=True``, which skips such rows
as ``semgrid layers`` does. An empty ``(0, 4)`` array is a scan without points (every cell
empty).

Every computation releases the GIL: threads of a DataLoader run side by side.
"""

from __future__ import annotations

import os
from typing import Optional, Tuple, Union

import numpy as np

from . import _native
from ._native import (CELL_SIZE, CELLS, CLASS_NAMES, CLASSES, COLS, LAYER_NAMES, ROWS, SENSOR_CELL, UNLABELED,
                      X_MIN, Y_MAX, build_polar_table, read_labels, read_scan, simulate_scan)

__all__ = ["layers", "Mapper", "encode", "read_scan", "read_labels", "build_polar_table", "simulate_scan",
           "LAYER_NAMES",
           "CLASS_NAMES", "ROWS", "COLS", "CELLS", "CLASSES", "CELL_SIZE", "X_MIN", "Y_MAX", "SENSOR_CELL",
           "UNLABELED", "MODES"]
__version__ = _native.__version__

#: The two ways to compute the layers: ``polar`` (the paper's polar accumulation, remapped
#: through a lookup table; fast, dense layers approximate) and ``exact`` (per-ray cartesian
#: traversal, the reference).
MODES = ("polar", "exact")

PathLike = Union[str, "os.PathLike[str]"]


def _points(points, name: str = "points") -> np.ndarray:
    """``points`` as a C-contiguous float32 ``(N, 4)`` array (the input itself where it is one)."""
    a = np.asarray(points)
    if a.dtype.names is not None:
        raise TypeError(f"{name}: a structured array (fields {', '.join(a.dtype.names)}); pass a plain (N, 4) "
                        f"float32 array, e.g. np.stack([p['x'], p['y'], p['z'], p['intensity']], axis=1)"
                        f".astype(np.float32)")
    if not np.issubdtype(a.dtype, np.floating):
        raise TypeError(f"{name}: dtype {a.dtype}; expected a floating dtype (float32, or float64 / float16, "
                        f"which are converted): x, y, z in metres and remission")
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name} of shape {a.shape}: expected (N, 4) columns x, y, z, remission")
    return np.ascontiguousarray(a, dtype=np.float32)


def _labels(labels, n: int) -> np.ndarray:
    """``labels`` as a contiguous uint32 ``(n,)`` array of SemanticKITTI label words."""
    a = np.asarray(labels)
    if not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"labels: dtype {a.dtype}; expected uint32 SemanticKITTI label words "
                        f"(semantic id in the low 16 bits, instance id in the high 16)")
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"labels of shape {a.shape}: expected ({n},), one label word per point")
    if a.dtype != np.uint32:
        if a.size and (a.min() < 0 or a.max() > 0xFFFF_FFFF):
            raise ValueError(f"labels: values {a.min()}..{a.max()} do not fit a uint32 label word")
        a = a.astype(np.uint32)
    return np.ascontiguousarray(a)


class Mapper:
    """A grid mapper that keeps its storage from scan to scan.

    ``mode``: ``"polar"`` (default) or ``"exact"``; ``height_offset``: metres added to every
    height (1.73 gives heights above the ground on the KITTI car); ``threads``: one scan split
    over this many threads (the same layers, bit for bit). The polar lookup table is built once
    per process (about half a second, on the first polar mapper or :func:`build_polar_table`)
    and shared by every mapper. After construction, :meth:`compute` with ``out`` allocates
    nothing.
    """

    def __init__(self, mode: str = "polar", height_offset: float = 0.0, threads: int = 1):
        self._inner = _native.Mapper(mode, float(height_offset), int(threads))
        self.height_offset = float(height_offset)
        #: ``(points, used, skipped_non_finite, outside_grid)`` of the last scan.
        self.stats: Optional[Tuple[int, int, int, int]] = None

    @property
    def mode(self) -> str:
        """``"polar"`` or ``"exact"``."""
        return self._inner.mode

    @property
    def threads(self) -> int:
        """Threads one scan is split over."""
        return self._inner.threads

    def compute(self, points, out: Optional[np.ndarray] = None, *, skip_nonfinite: bool = False) -> np.ndarray:
        """The layers of one scan, float32 ``(5, 501, 1001)``: written into ``out`` (a
        C-contiguous float32 array of that shape, returned) or into a new array."""
        layers, self.stats = self._inner.compute(_points(points), out, skip_nonfinite)
        return layers

    def __repr__(self) -> str:
        return f"Mapper(mode={self.mode!r}, height_offset={self.height_offset}, threads={self.threads})"


def layers(points, mode: str = "polar", height_offset: float = 0.0, *, skip_nonfinite: bool = False) -> np.ndarray:
    """The five layers of one scan, float32 ``(5, 501, 1001)`` (what ``semgrid layers`` writes).

    A convenience over :class:`Mapper`, which makes its storage (about 14 MB) on every call;
    for many scans keep a :class:`Mapper`."""
    return Mapper(mode, height_offset).compute(points, skip_nonfinite=skip_nonfinite)


def encode(points, labels, label_map: Optional[PathLike] = None, *, skip_nonfinite: bool = False) -> np.ndarray:
    """The sparse ground truth of one labelled scan, uint8 ``(501, 1001)`` (what ``semgrid
    dataset`` writes): per cell, the class of its points by the weighted majority of the
    project's definition (255 where no labelled point fell).

    ``labels``: one SemanticKITTI label word per point (``read_labels``). ``label_map``: a
    SemanticKITTI-style YAML whose ``learning_map`` maps raw labels to the 19 training classes
    (the file the CLI's ``--label-config`` takes); default: SemanticKITTI's own map."""
    p = _points(points)
    return _native.encode(p, _labels(labels, p.shape[0]), None if label_map is None else os.fspath(label_map),
                          skip_nonfinite)
