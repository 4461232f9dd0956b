"""`semgrid dataset --compress` writes .npz that NumPy, the loader and `semgrid eval` read as
they read .npy, with the same arrays."""

import numpy as np

from conftest import semgrid
from semgrid_train.contract import INPUT_SETS
from semgrid_train.data import GridDataset, Manifest, load_grid, load_layers


def test_npz_holds_the_same_arrays(tiny_dataset, tiny_compressed):
    plain = Manifest.read(tiny_dataset)
    packed = Manifest.read(tiny_compressed)
    assert packed.ext == "npz" and plain.ext == "npy"
    a = plain.samples(["00", "08"], "dense")
    b = packed.samples(["00", "08"], "dense")
    assert len(a) == len(b) == 6
    for x, y in zip(a, b):
        assert y.layers.suffix == ".npz"
        np.testing.assert_array_equal(load_layers(x.layers), load_layers(y.layers))
        np.testing.assert_array_equal(load_grid(x.gt), load_grid(y.gt))
        # NumPy reads it as it is: one array, arr_0.
        with np.load(y.layers) as z:
            assert z.files == ["arr_0"] and z["arr_0"].shape == (5, 501, 1001)
        assert y.layers.stat().st_size * 3 < x.layers.stat().st_size


def test_loader_and_eval_read_npz(tiny_dataset, tiny_compressed):
    samples = Manifest.read(tiny_compressed).samples(["00"], "sparse")
    x, y = GridDataset(samples, INPUT_SETS["ido"], [{"transform": "identity", "mean": 0, "std": 1}] * 5)[0]
    assert tuple(x.shape) == (5, 501, 1001) and tuple(y.shape) == (501, 1001)
    seq = "sequences/00"
    # .npy predictions against .npz ground truth, and Dense Eval with .npz layers: mIoU 1.
    report = semgrid("eval", "--pred", tiny_dataset / seq / "sparse_gt", "--gt", tiny_compressed / seq / "sparse_gt",
                     "--observed-from", tiny_compressed / seq / "layers")
    assert "mIoU 1.000 over" in report, report
