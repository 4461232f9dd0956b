"""Training from raw scans (``train --points``): the point-space augmentation, the ring
estimate, the dense ground truth kept aligned under rotation, and a run end to end."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from semgrid_train.__main__ import main
from semgrid_train.data import DataError
from semgrid_train.points import (PointAugment, PointDataset, estimate_rings, mirror, resample_grid, rotate,
                                  scan_samples)

try:
    import semgrid
except ImportError:
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("the Python binding is not built: run `bash gridpy/build.sh`", allow_module_level=True)


def test_the_yaw_rotation_is_a_rotation():
    rng = np.random.default_rng(0)
    p = rng.normal(0, 20, (1000, 4)).astype(np.float32)
    for deg in (-180.0, -37.5, 0.0, 90.0, 123.0):
        q = rotate(p, deg)
        assert q.dtype == np.float32 and q.shape == p.shape
        # z and remission untouched; distances from the z axis kept; the angle turned by deg.
        assert np.array_equal(q[:, 2:], p[:, 2:])
        assert np.allclose(np.hypot(q[:, 0], q[:, 1]), np.hypot(p[:, 0], p[:, 1]), atol=1e-4)
        turned = np.arctan2(q[:, 1], q[:, 0]) - np.arctan2(p[:, 1], p[:, 0])
        off = (turned - math.radians(deg) + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(off).max() < 1e-4
        assert np.allclose(rotate(q, -deg)[:, :2], p[:, :2], atol=1e-3)
    assert np.allclose(rotate(np.array([[1, 0, 0, 0]], np.float32), 90.0)[0, :2], [0, 1], atol=1e-7)


def test_a_mirrored_scan_gives_the_mirrored_layers():
    """y -> -y turns row r into row 500 - r. Exact mode's layers mirror cell for cell, with no
    exception at all (the bound is 0 cells); polar mode's table is not mirror-symmetric, so its
    observability differs in at most 0.6 % of the cells."""
    p, _, _ = semgrid.simulate_scan(1, 0, 2)
    a = semgrid.layers(p, "exact")
    b = semgrid.layers(mirror(p), "exact")[:, ::-1]
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    assert same.all(), np.argwhere(~same)[:5]
    a = semgrid.layers(p, "polar")
    b = semgrid.layers(mirror(p), "polar")[:, ::-1]
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    assert same[:3].all()
    assert (~same.all(axis=0)).sum() <= 0.006 * semgrid.CELLS


def test_rings_estimated_from_the_elevation_match_the_simulators():
    for seed in (1, 7):
        p, _, rings = semgrid.simulate_scan(seed, 1, 3)
        assert (estimate_rings(p) == rings).mean() >= 0.99


def test_keep_rings_2_halves_the_points():
    p, labels, _ = semgrid.simulate_scan(3, 0, 2)
    for seed in range(3):
        q, lq, angle, mirrored = PointAugment(keep_rings=2).apply(p, labels, np.random.default_rng(seed))
        assert abs(len(q) / len(p) - 0.5) <= 0.05 and len(lq) == len(q)
        assert angle == 0.0 and not mirrored
    q, _, _, _ = PointAugment(keep_rings=4).apply(p, labels, np.random.default_rng(0))
    assert abs(len(q) / len(p) - 0.25) <= 0.05


def test_dropout_and_jitter():
    p, labels, _ = semgrid.simulate_scan(3, 0, 2)
    q, lq, _, _ = PointAugment(point_dropout=0.3, intensity_jitter=0.05).apply(p, labels, np.random.default_rng(1))
    assert abs(len(q) / len(p) - 0.7) < 0.01 and len(lq) == len(q)
    assert q[:, 3].min() >= 0.0 and q[:, 3].max() <= 1.0
    with pytest.raises(ValueError, match="rotate 200"):
        PointAugment(rotate=200)
    with pytest.raises(ValueError, match="keep_rings 0"):
        PointAugment(keep_rings=0)


def test_a_dense_ground_truth_stays_aligned_with_the_rotated_points():
    """The label grid resampled about the sensor cell agrees with the grid encoded from the
    rotated points in the cells both label: every cell at 90 degrees and under a mirror, at
    least 98 % at other angles (nearest-cell resampling of a square grid)."""
    p, labels, _ = semgrid.simulate_scan(2, 0, 2)
    g = semgrid.encode(p, labels)
    for angle, mirrored in ((90.0, False), (0.0, True), (30.0, False), (-137.0, True)):
        q = mirror(p) if mirrored else p
        want = semgrid.encode(rotate(q, angle), labels)
        got = resample_grid(g, angle, mirrored)
        both = (want != 255) & (got != 255)
        assert both.sum() > 10_000
        share = (want[both] == got[both]).mean()
        assert share >= (1.0 if angle in (0.0, 90.0) else 0.98), (angle, mirrored, share)
    assert np.array_equal(resample_grid(g, 0.0, False), g)


def test_a_point_dataset_gives_what_the_cli_gives(tiny_dataset):
    sim = tiny_dataset.parent / "sim"
    samples = scan_samples(sim, ["00"])
    assert [s.scan for s in samples] == [0, 1, 2]
    ds = PointDataset(samples, ("intensity", "observability"), None)
    layers, gt = ds.raw(1)
    want = np.load(tiny_dataset / "sequences" / "00" / "layers" / "000001.npy")
    # The dataset was made in exact mode (semgrid dataset's default); polar here.
    ds_exact = PointDataset(samples, ("intensity", "observability"), None, mode="exact")
    layers, gt = ds_exact.raw(1)
    assert np.array_equal(layers.view(np.uint32), want[[0, 3]].view(np.uint32))
    assert np.array_equal(gt, np.load(tiny_dataset / "sequences" / "00" / "sparse_gt" / "000001.npy"))


def test_a_broken_scan_is_named(tmp_path):
    vel = tmp_path / "sequences" / "00" / "velodyne"
    vel.mkdir(parents=True)
    (tmp_path / "sequences" / "00" / "labels").mkdir()
    (vel / "000000.bin").write_bytes(b"\0" * 40)
    (tmp_path / "sequences" / "00" / "labels" / "000000.label").write_bytes(b"\0" * 8)
    ds = PointDataset(scan_samples(tmp_path, ["00"]), ("intensity",), None)
    with pytest.raises(DataError, match=r"000000\.bin: size 40 bytes"):
        ds.raw(0)
    (vel / "000000.bin").write_bytes(b"\0" * 48)
    with pytest.raises(DataError, match=r"000000\.label: 2 labels, but .*000000\.bin has 3 points"):
        ds.raw(0)
    with pytest.raises(DataError, match="sequences/01/velodyne: missing"):
        scan_samples(tmp_path, ["01"])


@pytest.mark.parametrize("gt", ["sparse", "dense"])
def test_training_from_points_runs_end_to_end(tiny_dataset, tmp_path, gt):
    sim = tiny_dataset.parent / "sim"
    run = tmp_path / "run"
    args = ["train", "--points", str(sim), "--backbone", "m3l", "--inputs", "ido", "--out", str(run),
            "--width", "0.25", "--aspp-channels", "16", "--crop", "128x256", "--batch-size", "2",
            "--train-sequences", "00", "--val-sequences", "08", "--workers", "1", "--iterations", "3",
            "--val-every", "3", "--device", "cpu", "--rotate", "180", "--mirror", "--keep-rings", "2",
            "--point-dropout", "0.1", "--intensity-jitter", "0.02", "--gt", gt]
    if gt == "dense":
        args += ["--data", str(tiny_dataset)]
    assert main(args) == 0
    import json

    cfg = json.loads((run / "config.json").read_text())
    assert cfg["points"] == str(sim.resolve()) and cfg["rotate"] == 180.0 and cfg["keep_rings"] == 2
    assert cfg["dataset"]["source"] == "points" and cfg["dataset"]["train_scans"] == 3
    assert len(cfg["normalisation"]) == 5
    assert (run / "checkpoint.pt").is_file() and (run / "metrics.csv").is_file()
    assert main(["export", str(run / "checkpoint.pt"), "-o", str(tmp_path / "m.onnx")]) == 0


def test_point_options_need_points(tiny_dataset, tmp_path):
    with pytest.raises(SystemExit, match="need --points"):
        main(["train", "--data", str(tiny_dataset), "--backbone", "m3l", "--inputs", "i", "--out",
              str(tmp_path / "r"), "--rotate", "90"])
    with pytest.raises(SystemExit, match="needs --data DS"):
        main(["train", "--points", str(tmp_path), "--backbone", "m3l", "--inputs", "i", "--out",
              str(tmp_path / "r"), "--gt", "dense"])
