"""domain-gap: its distances are distances (zero for a set against itself, W1 of a shift is the
shift), and the command runs on the shared real scans against simulated ones."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, semgrid
from semgrid_train.__main__ import main
from semgrid_train.domain_gap import compare, measure, profile_gap, wasserstein1

KITTI = REPO.parent / "shared" / "data" / "kitti-velodyne-unlabelled-6frames"


def test_wasserstein1_of_a_shift_is_the_shift():
    rng = np.random.default_rng(0)
    a = rng.normal(0, 1, 20000)
    assert wasserstein1(a, a) == 0.0
    assert abs(wasserstein1(a, a + 0.7) - 0.7) < 1e-9
    assert abs(wasserstein1(a, rng.normal(0, 1, 20000))) < 0.05
    assert profile_gap(np.array([1.0, np.nan, 3.0]), np.array([2.0, 5.0, 3.0])) == 0.5


def test_real_scans_against_themselves_and_against_simulated_ones(tmp_path):
    if not KITTI.is_dir():
        msg = f"{KITTI} is absent: a clone without ../shared has no real scans"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    real = measure(KITTI, "real")
    assert real.scans == 6
    assert all(d == 0.0 for _, d, _ in compare(real, real))
    semgrid("simulate", "--out", tmp_path / "sim", "--scans", "2", "--seed", "3")
    out = tmp_path / "gap.json"
    assert main(["domain-gap", "--real", str(KITTI), "--sim", str(tmp_path / "sim"), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["against"][str(tmp_path / "sim")]
    names = [r["statistic"] for r in rows]
    assert "layer observability" in names and "points per ring (share)" in names and "envelope ground" in names
    assert all(r["distance"] >= 0 for r in rows) and any(r["distance"] > 0 for r in rows)
    with pytest.raises(SystemExit, match="no scans"):
        main(["domain-gap", "--real", str(tmp_path), "--sim", str(tmp_path / "sim")])


def test_bad_roots_are_named(tmp_path):
    with pytest.raises(SystemExit, match=str(Path(tmp_path) / "nothing")):
        measure(tmp_path / "nothing", "x")
