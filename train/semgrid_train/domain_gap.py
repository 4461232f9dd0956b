"""The domain gap between real and simulated scans, measured without labels.

``train/python -m semgrid_train domain-gap --real ROOT --sim ROOT [--other ROOT ...]`` reads
every scan of both SemanticKITTI roots (``sequences/*/velodyne/*.bin``; labels are never read),
computes per scan the layers (exact mode, heights in the sensor frame) and the statistics
below, pools them per side and prints one distance per statistic, so that a change to the
simulator can be judged by how far it moves each number. ``--json FILE`` also writes every
statistic's pooled values.

Statistics (``d`` is the distance printed):

- per layer, the distribution of its values over the cells that have one (intensity, min and
  max detected height, observability as ``log1p`` of the ray count over cells with rays, min
  observed height): ``d`` is the Wasserstein-1 distance between the two distributions;
- observed-cell fraction against range, and points per occupied cell against range (range
  bins of 5 m up to 50 m from the sensor cell): ``d`` is the mean absolute difference of the
  two profiles over the bins;
- points per laser ring (each ring's share of the scan, rings estimated from the elevation as
  for ``--keep-rings``): the mean absolute difference of the 64 shares;
- intensity against range (5 m bins) and against incidence on the ground (points within 0.3 m
  of the lowest 5 % of the scan's heights; incidence from the vertical, 5 degree bins): the
  mean absolute difference of the mean-intensity profiles;
- the height profile across the street: mean max detected height of occupied cells against the
  lateral offset ``|y|`` (1 m bins up to 25 m): the mean absolute difference of the profiles;
- the scan envelope: points per scan, the share inside the grid, the median and 90th
  percentile range, the ground share (as above) and the mean remission: the real side's range
  (min-max over its scans) and the simulated side's, and ``d`` the distance of the simulated
  mean from the real range (0 inside it).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from .points import binding, cell_centres, cells_of, estimate_rings

RANGE_BINS = np.arange(0.0, 50.0 + 1e-9, 5.0)
LATERAL_BINS = np.arange(0.0, 25.0 + 1e-9, 1.0)
INCIDENCE_BINS = np.arange(0.0, 90.0 + 1e-9, 5.0)
LAYER_STATS = ("intensity", "min_detected_height", "max_detected_height", "observability", "min_observed_height")
ENVELOPE = ("points", "in_grid", "median_range", "p90_range", "ground", "mean_remission")


def scans_of(root) -> list[Path]:
    """Every ``sequences/*/velodyne/*.bin`` under ``root``, sorted."""
    files = sorted(Path(root).glob("sequences/*/velodyne/*.bin"))
    if not files:
        raise SystemExit(f"{root}: no scans (sequences/*/velodyne/*.bin)")
    return files


def cell_ranges() -> tuple[np.ndarray, np.ndarray]:
    """Each cell's distance from the sensor and its lateral offset |y| [m], (501, 1001)."""
    xx, yy = cell_centres()
    return np.hypot(xx, yy), np.abs(yy)


def binned_mean(values: np.ndarray, keys: np.ndarray, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sums and counts of ``values`` per bin of ``keys`` (for pooling over scans)."""
    idx = np.digitize(keys, bins) - 1
    ok = (idx >= 0) & (idx < len(bins) - 1)
    n = len(bins) - 1
    return (np.bincount(idx[ok], weights=values[ok], minlength=n)[:n], np.bincount(idx[ok], minlength=n)[:n])


class Side:
    """The pooled statistics of one set of scans."""

    def __init__(self, name: str):
        self.name = name
        self.values = {k: [] for k in LAYER_STATS}
        self.sums = {}
        self.envelope = {k: [] for k in ENVELOPE}
        self.rings = np.zeros(64)
        self.scans = 0

    def add_profile(self, key: str, sums: np.ndarray, counts: np.ndarray) -> None:
        s, c = self.sums.get(key, (0.0, 0.0))
        self.sums[key] = (s + sums, c + counts)

    def profile(self, key: str) -> np.ndarray:
        s, c = self.sums[key]
        return np.where(c > 0, s / np.maximum(c, 1), np.nan)

    def add(self, points: np.ndarray, mapper, ranges: np.ndarray, lateral: np.ndarray, rng) -> None:
        layers = mapper.compute(points, skip_nonfinite=True)
        occupied = np.isfinite(layers[0])
        rays = layers[3] > 0
        keep = lambda a: a if len(a) <= 20000 else rng.choice(a, 20000, replace=False)
        for k, name in enumerate(LAYER_STATS):
            v = layers[k]
            if name == "observability":
                v = np.log1p(v[rays])
            else:
                v = v[np.isfinite(v)]
            self.values[name].append(keep(v.astype(np.float64)))
        self.add_profile("observed_vs_range", *binned_mean(rays.ravel().astype(float), ranges.ravel(), RANGE_BINS))
        r = np.hypot(points[:, 0], points[:, 1])
        sem = binding()
        row, col, inside = cells_of(points[:, 0], points[:, 1])
        per_cell = np.bincount(row[inside] * sem.COLS + col[inside], minlength=sem.CELLS).reshape(sem.ROWS, sem.COLS)
        self.add_profile("points_per_cell_vs_range",
                         *binned_mean(per_cell[occupied].astype(float), ranges[occupied], RANGE_BINS))
        self.add_profile("intensity_vs_range", *binned_mean(points[:, 3].astype(float), r, RANGE_BINS))
        z = points[:, 2]
        floor = np.quantile(z, 0.05)
        ground = np.abs(z - floor) < 0.3
        incidence = np.degrees(np.arctan2(r, np.abs(z)))
        self.add_profile("intensity_vs_incidence",
                         *binned_mean(points[ground, 3].astype(float), incidence[ground], INCIDENCE_BINS))
        self.add_profile("height_across_street",
                         *binned_mean(layers[2][occupied].astype(float), lateral[occupied], LATERAL_BINS))
        self.rings += np.bincount(estimate_rings(points), minlength=64)[:64]
        self.envelope["points"].append(len(points))
        self.envelope["in_grid"].append(float(inside.mean()))
        self.envelope["median_range"].append(float(np.median(r)))
        self.envelope["p90_range"].append(float(np.quantile(r, 0.9)))
        self.envelope["ground"].append(float(ground.mean()))
        self.envelope["mean_remission"].append(float(points[:, 3].mean()))
        self.scans += 1


def wasserstein1(a: np.ndarray, b: np.ndarray) -> float:
    """W1 between two empirical 1-D distributions: the mean |F_a^-1(q) - F_b^-1(q)| over 1,000
    evenly spaced quantiles."""
    q = (np.arange(1000) + 0.5) / 1000
    return float(np.mean(np.abs(np.quantile(a, q) - np.quantile(b, q))))


def profile_gap(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.mean(np.abs(a[ok] - b[ok]))) if ok.any() else math.nan


def compare(real: Side, other: Side) -> list[tuple[str, float, str]]:
    """``(statistic, distance, what the distance is)`` rows."""
    rows = []
    for name in LAYER_STATS:
        rows.append((f"layer {name}", wasserstein1(np.concatenate(real.values[name]),
                                                   np.concatenate(other.values[name])), "W1"))
    for key in ("observed_vs_range", "points_per_cell_vs_range", "intensity_vs_range", "intensity_vs_incidence",
                "height_across_street"):
        rows.append((key.replace("_", " "), profile_gap(real.profile(key), other.profile(key)), "mean |diff|"))
    rows.append(("points per ring (share)", float(np.mean(np.abs(real.rings / real.rings.sum()
                                                                 - other.rings / other.rings.sum()))), "mean |diff|"))
    for key in ENVELOPE:
        lo, hi = min(real.envelope[key]), max(real.envelope[key])
        m = float(np.mean(other.envelope[key]))
        rows.append((f"envelope {key.replace('_', ' ')}", max(lo - m, m - hi, 0.0),
                     f"real {lo:.4g}..{hi:.4g}, this {m:.4g}"))
    return rows


def measure(root, name: str) -> Side:
    sem = binding()
    mapper = sem.Mapper("exact")
    ranges, lateral = cell_ranges()
    side = Side(name)
    rng = np.random.default_rng(0)
    for f in scans_of(root):
        side.add(sem.read_scan(f), mapper, ranges, lateral, rng)
    return side


def domain_gap(args) -> None:
    real = measure(args.real, "real")
    others = [measure(p, str(p)) for p in [args.sim] + list(args.other or [])]
    print(f"real: {args.real} ({real.scans} scans)")
    table = {}
    for o in others:
        print(f"against {o.name} ({o.scans} scans)")
        rows = compare(real, o)
        table[o.name] = [{"statistic": s, "distance": d, "what": w} for s, d, w in rows]
        width = max(len(s) for s, _, _ in rows)
        for s, d, w in rows:
            print(f"  {s:<{width}}  {d:10.4f}  {w}")
    if args.json:
        Path(args.json).write_text(json.dumps({"real": str(args.real), "against": table}, indent=1) + "\n")
    sys.stdout.flush()
