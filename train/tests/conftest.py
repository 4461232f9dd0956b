"""Fixtures: tiny simulated datasets made with the `semgrid` binary (SEMGRID_BIN, set by
`cargo test`; else target/release or target/debug of this checkout)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]

# Tests run on one thread: results do not depend on the machine's core count, and `cargo test`
# runs other test binaries beside this one.
torch.set_num_threads(1)


def semgrid_bin() -> str:
    env = os.environ.get("SEMGRID_BIN")
    if env:
        return env
    for p in (REPO / "target" / "release" / "semgrid", REPO / "target" / "debug" / "semgrid"):
        if p.is_file():
            return str(p)
    msg = "the semgrid binary is needed: run `cargo build --release` (or the tests through `cargo test`)"
    if os.environ.get("CI") == "true":
        pytest.fail(msg)
    pytest.skip(msg)


def semgrid(*args) -> str:
    r = subprocess.run([semgrid_bin(), *map(str, args)], capture_output=True, text=True)
    if r.returncode != 0:
        raise AssertionError(f"semgrid {' '.join(map(str, args))} failed:\n{r.stderr}")
    return r.stdout


def make_dataset(root: Path, seqs: dict[str, int], scans: int, compress: bool = False, dense: bool = False) -> Path:
    """Simulates one sequence per entry of ``seqs`` (name -> seed) and writes its dataset."""
    sim = root / "sim"
    for name, seed in seqs.items():
        semgrid("simulate", "--out", sim, "--scans", scans, "--seed", seed, "--sequence", int(name))
    out = root / "ds"
    args = ["dataset", sim, "-o", out, "--jobs", "2"]
    if compress:
        args.append("--compress")
    if dense:
        args.append("--dense")
    semgrid(*args)
    return out


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """Training sequence 00 (seed 5, 3 scans) and validation sequence 08 (seed 6, 1 scan), .npy."""
    return make_dataset(tmp_path_factory.mktemp("tiny"), {"00": 5, "08": 6}, 3, dense=True)


@pytest.fixture(scope="session")
def tiny_compressed(tmp_path_factory) -> Path:
    """The same sequences as `tiny_dataset`, written with --compress (.npz)."""
    return make_dataset(tmp_path_factory.mktemp("tinyz"), {"00": 5, "08": 6}, 3, compress=True, dense=True)
