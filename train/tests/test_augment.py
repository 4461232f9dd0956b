"""Flips and scaling keep layers and labels aligned, and never blend a value with NaN."""

import numpy as np
import pytest

from semgrid_train.contract import COLS, LAYER_NAMES, ROWS
from semgrid_train.data import augment, random_crop


def scene(seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.integers(0, 12, (ROWS, COLS)).astype(np.uint8)
    gt[rng.random((ROWS, COLS)) < 0.6] = 255
    layers = np.empty((5, ROWS, COLS), np.float32)
    layers[0] = np.where(gt == 255, np.nan, gt)  # intensity: the label itself
    layers[1] = np.arange(ROWS)[:, None]  # min detected height: the row
    layers[2] = np.arange(COLS)[None, :]  # max detected height: the column
    layers[3] = rng.integers(1, 50, (ROWS, COLS))  # observability: never 0 inside
    layers[4] = np.where(rng.random((ROWS, COLS)) < 0.5, np.nan, -1.5)
    return layers, gt


def reference(layers, gt, s, flip_r, flip_c):
    """Cell (r, c) of the result, from the definition: nearest source cell of the scaling about
    the sensor cell (250, 500), then the flips; empty (NaN / observability 0 / 255) outside."""
    out_l = np.empty_like(layers)
    out_g = np.empty_like(gt)
    for r in range(ROWS):
        rr = ROWS - 1 - r if flip_r else r
        sr = int(round(250 + (rr - 250) / s))
        for c in range(0, COLS, 37):  # a comb of columns keeps the loop fast
            cc = COLS - 1 - c if flip_c else c
            sc = int(round(500 + (cc - 500) / s))
            if 0 <= sr < ROWS and 0 <= sc < COLS:
                out_l[:, r, c] = layers[:, sr, sc]
                out_g[r, c] = gt[sr, sc]
            else:
                out_l[:, r, c] = [np.nan, np.nan, np.nan, 0.0, np.nan]
                out_g[r, c] = 255
    return out_l[:, :, ::37], out_g[:, ::37]


@pytest.mark.parametrize("seed,s", [(0, 0.8), (1, 0.93), (2, 1.0), (3, 1.17), (4, 1.2), (5, 1.05)])
def test_matches_the_definition_for_one_of_the_flips(seed, s):
    layers, gt = scene(seed)
    got_l, got_g = augment(layers, gt, LAYER_NAMES, np.random.default_rng(100 + seed), scale_range=(s, s))
    matches = []
    for fr in (False, True):
        for fc in (False, True):
            ref_l, ref_g = reference(layers, gt, s, fr, fc)
            if np.array_equal(ref_g, got_g[:, ::37]) and np.array_equal(ref_l, got_l[:, :, ::37], equal_nan=True):
                matches.append((fr, fc))
    assert len(matches) == 1, matches


def test_labels_and_layers_stay_aligned_and_nan_is_not_blended():
    layers, gt = scene(7)
    values = set(np.unique(layers[0][~np.isnan(layers[0])]).tolist())
    for k in range(20):
        got_l, got_g = augment(layers, gt, LAYER_NAMES, np.random.default_rng(k))
        lab = got_g != 255
        # The intensity channel carries the label: equal where labelled, NaN where not.
        np.testing.assert_array_equal(got_l[0][lab], got_g[lab])
        assert np.isnan(got_l[0][~lab]).all()
        # No new values: nearest neighbour only.
        assert set(np.unique(got_l[0][lab]).tolist()) <= values
        assert set(np.unique(got_l[4][~np.isnan(got_l[4])]).tolist()) <= {-1.5}
        # Rows stay rows and columns stay columns; the sensor cell stays in place.
        assert got_l[1, 250, 500] == 250 and got_l[2, 250, 500] == 500
        inside = got_l[3] > 0
        for r in (0, 100, 250, 400, 500):
            row = got_l[1, r][inside[r]]
            assert (row == row[0]).all() if row.size else True


def test_shrinking_brings_in_empty_cells():
    layers, gt = scene(3)
    got_l, got_g = augment(layers, gt, LAYER_NAMES, np.random.default_rng(0), scale_range=(0.8, 0.8))
    # The outermost columns come from outside the grid: empty, observability 0, unlabeled.
    assert (got_g[:, 0] == 255).all() and (got_g[:, -1] == 255).all()
    assert (got_l[3][:, 0] == 0).all()
    assert np.isnan(got_l[[0, 1, 2, 4]][:, :, 0]).all()


def test_crop_takes_the_same_window_of_both():
    layers, gt = scene(4)
    cl, cg = random_crop(layers, gt, (64, 128), np.random.default_rng(1))
    assert cl.shape == (5, 64, 128) and cg.shape == (64, 128)
    r0, c0 = int(cl[1, 0, 0]), int(cl[2, 0, 0])
    np.testing.assert_array_equal(cg, gt[r0:r0 + 64, c0:c0 + 128])


def test_augment_with_a_crop_is_the_crop_of_the_augmented_grids():
    """The fused crop takes the same random draws and gives the same values as augmenting the
    whole grids and cropping after."""
    rng = np.random.default_rng(5)
    layers = rng.normal(size=(5, 501, 1001)).astype(np.float32)
    layers[:, rng.random((501, 1001)) < 0.3] = np.nan
    gt = rng.integers(0, 12, (501, 1001)).astype(np.uint8)
    for seed in range(6):
        a_l, a_g = augment(layers, gt, LAYER_NAMES, np.random.default_rng(seed), crop=(128, 256))
        r = np.random.default_rng(seed)
        w_l, w_g = augment(layers, gt, LAYER_NAMES, r)
        w_l, w_g = random_crop(w_l, w_g, (128, 256), r)
        assert a_l.shape == (5, 128, 256) and np.array_equal(a_l, w_l, equal_nan=True)
        assert np.array_equal(a_g, w_g)
