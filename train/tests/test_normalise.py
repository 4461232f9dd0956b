"""The normaliser's NaN and log1p handling against values computed by hand."""

import math

import numpy as np
import pytest

from semgrid_train.normalise import compute_stats, default_transform, normalise


def test_identity_and_log1p_by_hand():
    # intensity 0.5 with mean 0.25, std 0.5 -> 0.5; NaN -> 0.
    # observability e - 1 -> log1p = 1, with mean 0, std 2 -> 0.5; 0 -> -0.5 / ... (log1p(0) = 0 -> -0 / 2)
    spec = [{"transform": "identity", "mean": 0.25, "std": 0.5},
            {"transform": "log1p", "mean": 0.5, "std": 2.0}]
    layers = np.array([[[0.5, np.nan, -0.75]],
                       [[math.e - 1, 0.0, np.nan]]], dtype=np.float32)
    got = normalise(layers, spec)
    want = np.array([[[0.5, 0.0, -2.0]],
                     [[0.25, -0.25, 0.0]]], dtype=np.float32)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert got.dtype == np.float32
    assert not np.isnan(got).any()


def test_batched_equals_single():
    spec = [{"transform": "identity", "mean": 1.0, "std": 3.0}]
    a = np.array([[[1.0, 4.0, np.nan]]], dtype=np.float32)
    b = np.array([[[7.0, np.nan, -2.0]]], dtype=np.float32)
    both = normalise(np.stack([a, b]), spec)
    np.testing.assert_array_equal(both[0], normalise(a, spec))
    np.testing.assert_array_equal(both[1], normalise(b, spec))
    np.testing.assert_allclose(both[1], [[[2.0, 0.0, -1.0]]])


def test_wrong_channel_count_is_refused():
    with pytest.raises(ValueError, match="channels"):
        normalise(np.zeros((2, 3, 3), np.float32), [{"transform": "identity", "mean": 0, "std": 1}])


def test_stats_skip_nan_and_use_log1p_for_observability():
    assert default_transform("observability") == "log1p"
    assert default_transform("intensity") == "identity"
    # Two scans; intensity finite values 1, 3, 5 (NaN skipped): mean 3, population std sqrt(8/3).
    # Observability 0, e^2 - 1, 0, e^2 - 1 -> log1p 0, 2, 0, 2: mean 1, std 1.
    s1 = np.array([[[1.0, np.nan]], [[0.0, math.e**2 - 1]]], dtype=np.float32)
    s2 = np.array([[[3.0, 5.0]], [[0.0, math.e**2 - 1]]], dtype=np.float32)
    spec = compute_stats([s1, s2], ("intensity", "observability"))
    assert spec[0]["transform"] == "identity" and spec[1]["transform"] == "log1p"
    assert spec[0]["mean"] == pytest.approx(3.0)
    assert spec[0]["std"] == pytest.approx(math.sqrt(8 / 3))
    assert spec[1]["mean"] == pytest.approx(1.0, abs=1e-6)
    assert spec[1]["std"] == pytest.approx(1.0, abs=1e-6)


def test_empty_or_constant_channel_gets_unit_std():
    spec = compute_stats([np.full((2, 2, 2), np.nan, np.float32)], ("intensity", "min_detected_height"))
    assert spec == [{"transform": "identity", "mean": 0.0, "std": 1.0}] * 2
