"""Confusion matrix and IoU over the 12 classes, as ``semgrid eval`` computes them: ground-truth
cells with 255 are skipped, ``IoU_k = TP / (TP + FP + FN)``, and mIoU is the mean over the
classes with ``TP + FP + FN > 0``."""

from __future__ import annotations

import numpy as np

from .contract import IGNORE, NUM_CLASSES


def confusion(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """12 x 12 counts (rows ground truth, columns prediction) over labelled cells, and per class
    the labelled cells predicted as no class (>= 12), which count as false negatives only."""
    gt = np.asarray(gt).ravel()
    pred = np.asarray(pred).ravel()
    keep = gt != IGNORE
    g = gt[keep].astype(np.int64)
    p = pred[keep].astype(np.int64)
    valid = p < NUM_CLASSES
    m = np.bincount(g[valid] * NUM_CLASSES + p[valid], minlength=NUM_CLASSES**2).reshape(NUM_CLASSES, NUM_CLASSES)
    fn_extra = np.bincount(g[~valid], minlength=NUM_CLASSES)
    return m, fn_extra


class IoU:
    """Accumulates confusion over scans."""

    def __init__(self):
        self.matrix = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
        self.unpredicted = np.zeros(NUM_CLASSES, dtype=np.int64)

    def add(self, gt, pred) -> None:
        m, extra = confusion(gt, pred)
        self.matrix += m
        self.unpredicted += extra

    def per_class(self) -> np.ndarray:
        """IoU per class; NaN for an absent class."""
        tp = np.diag(self.matrix).astype(np.float64)
        fp = self.matrix.sum(axis=0) - tp
        fn = self.matrix.sum(axis=1) - tp + self.unpredicted
        denom = tp + fp + fn
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(denom > 0, tp / denom, np.nan)

    def mean(self) -> float:
        iou = self.per_class()
        present = ~np.isnan(iou)
        return float(iou[present].mean()) if present.any() else float("nan")
