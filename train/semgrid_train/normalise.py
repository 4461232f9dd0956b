"""Input normalisation: the one place that turns layer values into network inputs.

Per channel, the value fed is ``(transform(v) - mean) / std`` and a cell that is NaN (no data)
becomes 0 after that, which is the channel's mean. ``transform`` is ``log1p`` for observability
(ray counts span 0 to thousands) and ``identity`` for the others. The statistics are computed
once from the training split (:func:`compute_stats`) and travel in the model file's
``semgrid.normalisation``; training, export checks, prediction and the tests all call
:func:`normalise`.
"""

from __future__ import annotations

import numpy as np

from .contract import LAYER_NAMES


def default_transform(layer: str) -> str:
    """``log1p`` for observability, ``identity`` for the other layers."""
    return "log1p" if layer == "observability" else "identity"


def _transform(values: np.ndarray, transform: str) -> np.ndarray:
    if transform == "log1p":
        return np.log1p(values)
    if transform == "identity":
        return values
    raise ValueError(f"unknown transform {transform!r}")


def normalise(layers: np.ndarray, spec) -> np.ndarray:
    """Normalises ``layers`` (``(C, H, W)`` or ``(N, C, H, W)``, channels in the order of
    ``spec``) into a new float32 array; NaN cells become 0.

    ``spec`` is the contract's list of ``{"transform", "mean", "std"}``, one per channel.
    """
    x = np.asarray(layers, dtype=np.float32)
    axis = x.ndim - 3
    if x.ndim not in (3, 4) or x.shape[axis] != len(spec):
        raise ValueError(f"layers of shape {x.shape} do not have the {len(spec)} channels of the normalisation")
    out = np.empty(x.shape, dtype=np.float32)
    for c, ch in enumerate(spec):
        src = x[:, c] if axis else x[c]
        dst = out[:, c] if axis else out[c]
        v = _transform(src.astype(np.float64), ch["transform"])
        v = (v - ch["mean"]) / ch["std"]
        dst[...] = np.where(np.isnan(v), 0.0, v)
    return out


class StatsAccumulator:
    """Running per-channel sums of the transformed finite values of many layer arrays."""

    def __init__(self, layers: tuple[str, ...]):
        self.layers = tuple(layers)
        self.transforms = [default_transform(n) for n in self.layers]
        self.count = np.zeros(len(layers), dtype=np.float64)
        self.sum = np.zeros(len(layers), dtype=np.float64)
        self.sum_sq = np.zeros(len(layers), dtype=np.float64)

    def add(self, channels: np.ndarray) -> None:
        """Adds one scan's channels, ``(C, H, W)`` in the accumulator's layer order."""
        for c, t in enumerate(self.transforms):
            v = _transform(channels[c].astype(np.float64), t)
            v = v[np.isfinite(v)]
            self.count[c] += v.size
            self.sum[c] += v.sum()
            self.sum_sq[c] += np.square(v).sum()

    def spec(self) -> list[dict]:
        """The normalisation: per channel its transform, the mean and the (population) standard
        deviation of the transformed finite values; a channel without any value, or a constant
        one, gets std 1 so that it stays finite."""
        out = []
        for c, t in enumerate(self.transforms):
            n = self.count[c]
            mean = self.sum[c] / n if n else 0.0
            var = self.sum_sq[c] / n - mean * mean if n else 0.0
            std = float(np.sqrt(var)) if var > 1e-12 else 1.0
            out.append({"transform": t, "mean": float(mean), "std": std})
        return out


def compute_stats(arrays, layers: tuple[str, ...]) -> list[dict]:
    """The normalisation of ``layers`` over an iterable of ``(C, H, W)`` channel arrays."""
    acc = StatsAccumulator(layers)
    for a in arrays:
        acc.add(a)
    return acc.spec()


__all__ = ["LAYER_NAMES", "StatsAccumulator", "compute_stats", "default_transform", "normalise"]
