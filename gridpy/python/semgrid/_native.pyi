"""Type stubs of the native module (gridpy/src/lib.rs); the documented API is semgrid's."""

from os import PathLike
from typing import Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

LAYER_NAMES: list[str]
CLASS_NAMES: list[str]
ROWS: int
COLS: int
CELLS: int
CLASSES: int
LAYERS_LEN: int
CELL_SIZE: float
X_MIN: float
Y_MAX: float
SENSOR_CELL: Tuple[int, int]
UNLABELED: int
__version__: str

class Mapper:
    def __init__(self, mode: str = "polar", height_offset: float = 0.0, threads: int = 1) -> None: ...
    @property
    def mode(self) -> str: ...
    @property
    def threads(self) -> int: ...
    def compute(
        self, points: npt.NDArray[np.float32], out: Optional[npt.NDArray[np.float32]] = None,
        skip_nonfinite: bool = False,
    ) -> Tuple[npt.NDArray[np.float32], Tuple[int, int, int, int]]: ...

def encode(
    points: npt.NDArray[np.float32], labels: npt.NDArray[np.uint32], label_map: Optional[str] = None,
    skip_nonfinite: bool = False,
) -> npt.NDArray[np.uint8]: ...
def read_scan(path: Union[str, PathLike[str]]) -> npt.NDArray[np.float32]:
    """A KITTI ``.bin`` scan as float32 ``(N, 4)`` (x, y, z, remission), read by the CLI's
    reader: ``OSError`` naming the file when it cannot be read, ``ValueError`` when its size is
    not a multiple of 16 bytes."""
def read_labels(path: Union[str, PathLike[str]]) -> npt.NDArray[np.uint32]:
    """A SemanticKITTI ``.label`` file as uint32 ``(N,)``: ``OSError`` naming the file when it
    cannot be read, ``ValueError`` when its size is not a multiple of 4 bytes."""
def build_polar_table() -> int:
    """Builds the polar lookup table now (else the first polar mapper does); returns its entries."""
def simulate_scan(
    seed: int = 1, index: int = 0, scans: int = 10,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32], npt.NDArray[np.uint8]]:
    """Scan ``index`` of the simulated sequence that ``semgrid simulate --seed SEED --scans
    SCANS`` writes, in memory: points float32 ``(N, 4)``, label words uint32 ``(N,)``, and the
    laser ring of every point uint8 ``(N,)`` (0 the highest of the 64 beams), which a ``.bin``
    does not hold."""
