"""The Python binding: the same layers and ground truth as the command line, bit for bit; no
allocation per scan with ``out``; the GIL released; bad input gives an exception naming what is
wrong, never a crash.

Run by ``cargo test`` (tests/python_binding.rs) after ``bash gridpy/build.sh``; by hand:
``train/python -m pytest gridpy/tests``.
"""

from __future__ import annotations

import os
import subprocess
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import semgrid

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data"
KITTI = SHARED / "kitti-velodyne-unlabelled-6frames" / "sequences" / "unknown" / "velodyne"
RELLIS = SHARED / "rellis3d-00000-000104"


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


def cli(*args) -> str:
    r = subprocess.run([semgrid_bin(), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, f"semgrid {' '.join(map(str, args))}: {r.stderr}"
    return r.stdout


def shared_scans() -> list[Path]:
    """The real scans of ../shared/data: six KITTI HDL-64E scans and one RELLIS-3D Ouster scan."""
    scans = sorted(KITTI.glob("*.bin")) + sorted(RELLIS.rglob("*.bin"))
    if not scans:
        msg = f"{SHARED} is absent: the real-scan checks are skipped (a clone without ../shared has none)"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return scans


@pytest.fixture(scope="session")
def sim(tmp_path_factory) -> Path:
    """A simulated sequence (3 scans, labels) and its dataset (layers and sparse ground truth)."""
    root = tmp_path_factory.mktemp("sim")
    cli("simulate", "--out", root / "sim", "--scans", "3", "--seed", "21")
    cli("dataset", root / "sim", "-o", root / "ds")
    return root


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float32).view(np.uint32)


@pytest.mark.parametrize("mode", semgrid.MODES)
def test_layers_equal_the_cli_on_simulated_scans(sim, tmp_path, mode):
    mapper = semgrid.Mapper(mode)
    for scan in sorted((sim / "sim" / "sequences" / "00" / "velodyne").glob("*.bin")):
        cli("layers", scan, "-o", tmp_path / "l.npy", "--mode", mode)
        want = np.load(tmp_path / "l.npy")
        got = mapper.compute(semgrid.read_scan(scan))
        assert got.shape == (5, 501, 1001) and got.dtype == np.float32
        assert np.array_equal(bits(got), bits(want)), scan.name
        assert np.array_equal(bits(semgrid.layers(semgrid.read_scan(scan), mode)), bits(want))


@pytest.mark.parametrize("mode", semgrid.MODES)
def test_layers_equal_the_cli_on_the_real_scans(tmp_path, mode):
    for scan in shared_scans():
        for offset in (0.0, 1.73):
            cli("layers", scan, "-o", tmp_path / "l.npy", "--mode", mode, "--height-offset", offset)
            got = semgrid.layers(semgrid.read_scan(scan), mode, offset)
            assert np.array_equal(bits(got), bits(np.load(tmp_path / "l.npy"))), (scan, offset)


def test_threads_give_the_same_layers():
    scan = semgrid.read_scan(shared_scans()[0])
    for mode in semgrid.MODES:
        one = semgrid.Mapper(mode).compute(scan)
        two = semgrid.Mapper(mode, threads=2).compute(scan)
        assert np.array_equal(bits(one), bits(two)), mode


def test_encode_equals_the_datasets_sparse_ground_truth(sim):
    seq = sim / "sim" / "sequences" / "00"
    for scan in sorted((seq / "velodyne").glob("*.bin")):
        labels = semgrid.read_labels(seq / "labels" / (scan.stem + ".label"))
        got = semgrid.encode(semgrid.read_scan(scan), labels)
        want = np.load(sim / "ds" / "sequences" / "00" / "sparse_gt" / (scan.stem + ".npy"))
        assert got.dtype == np.uint8 and got.shape == (501, 1001)
        assert np.array_equal(got, want), scan.name
        assert (got != semgrid.UNLABELED).sum() > 1000


def test_a_label_map_yaml_is_used(sim, tmp_path):
    """Every raw label mapped to training class 9 (road, which the project's table maps to
    road): the labelled cells all become road."""
    seq = sim / "sim" / "sequences" / "00"
    scan = sorted((seq / "velodyne").glob("*.bin"))[0]
    labels = semgrid.read_labels(seq / "labels" / (scan.stem + ".label"))
    raw = sorted(set((labels & 0xFFFF).tolist()))
    yaml = tmp_path / "map.yaml"
    yaml.write_text("learning_map:\n" + "".join(f"  {r}: 9\n" for r in raw))
    got = semgrid.encode(semgrid.read_scan(scan), labels, label_map=yaml)
    road = semgrid.CLASS_NAMES.index("road")
    assert set(np.unique(got).tolist()) == {road, semgrid.UNLABELED}


def test_compute_into_out_allocates_nothing_per_scan():
    scan = semgrid.read_scan(shared_scans()[0])
    mapper = semgrid.Mapper("polar")
    out = np.empty((5, 501, 1001), np.float32)
    assert mapper.compute(scan, out=out) is out
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for _ in range(3):
            mapper.compute(scan, out=out)
        grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(before, "filename"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # No array of the layers' (10 MB) or the points' (2 MB) size: a few hundred bytes of
    # Python objects at most.
    assert peak < 100_000 and grown < 100_000, (peak, grown)
    # Without out, each call returns a new array (tracemalloc sees NumPy's allocations).
    tracemalloc.start()
    try:
        mapper.compute(scan)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak >= 5 * 501 * 1001 * 4


def test_the_gil_is_released_while_computing():
    """The main thread counts in Python while another thread computes exact-mode layers scan
    after scan (tens of ms each). With the GIL released it counts at about its own pace; were
    the GIL held during a compute, it could count only in the few ms between computes (about a
    tenth of its pace)."""
    scan = semgrid.read_scan(shared_scans()[0])
    mapper = semgrid.Mapper("exact")
    mapper.compute(scan)

    def count_for(seconds: float) -> int:
        n, end = 0, time.perf_counter() + seconds
        while time.perf_counter() < end:
            n += 1
        return n

    alone = count_for(0.5)
    stop = threading.Event()

    def work():
        while not stop.is_set():
            mapper.compute(scan)

    t = threading.Thread(target=work)
    t.start()
    try:
        time.sleep(0.05)
        beside = count_for(0.5)
    finally:
        stop.set()
        t.join()
    print(f"counted {beside} beside the computes, {alone} alone")
    assert beside > 0.4 * alone, (alone, beside)


def test_polar_table_is_shared_and_built_once():
    start = time.perf_counter()
    entries = semgrid.build_polar_table()
    assert entries == 1_575_299
    for _ in range(3):
        semgrid.Mapper("polar")
    # The table takes about half a second to build: three more mappers in well under that.
    assert time.perf_counter() - start < 5.0


def test_float64_and_strided_points_are_converted():
    scan = semgrid.read_scan(shared_scans()[0])
    want = semgrid.layers(scan)
    assert np.array_equal(bits(semgrid.layers(scan.astype(np.float64))), bits(want))
    wide = np.zeros((scan.shape[0], 6), np.float32)
    wide[:, 1:5] = scan
    assert np.array_equal(bits(semgrid.layers(wide[:, 1:5])), bits(want))
    assert np.array_equal(bits(semgrid.layers(scan.tolist()[:10])), bits(semgrid.layers(scan[:10])))


def test_empty_scan_has_empty_layers():
    got = semgrid.layers(np.zeros((0, 4), np.float32), "exact")
    assert np.isnan(got[[0, 1, 2, 4]]).all() and (got[3] == 0).all()


def test_non_finite_rows_are_refused_or_skipped():
    scan = semgrid.read_scan(shared_scans()[0])[:5000].copy()
    bad = scan.copy()
    bad[17, 2] = np.nan
    bad[40, 0] = np.inf
    with pytest.raises(ValueError, match=r"row 17 is not finite.*2 such rows"):
        semgrid.layers(bad)
    mapper = semgrid.Mapper("polar")
    got = mapper.compute(bad, skip_nonfinite=True)
    assert mapper.stats[2] == 2
    keep = np.isfinite(bad).all(axis=1)
    assert np.array_equal(bits(got), bits(semgrid.layers(bad[keep])))


@pytest.mark.parametrize("points,error,match", [
    (np.zeros((10, 3), np.float32), ValueError, r"shape \(10, 3\): expected \(N, 4\)"),
    (np.zeros((10,), np.float32), ValueError, r"shape \(10,\)"),
    (np.zeros((10, 4), np.int32), TypeError, "dtype int32"),
    (np.zeros((10, 4), bool), TypeError, "dtype bool"),
    (np.zeros(10, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")]), TypeError,
     "structured array.*np.stack"),
    ("not points", TypeError, "dtype <U10"),
])
def test_bad_points_raise_naming_the_problem(points, error, match):
    with pytest.raises(error, match=match):
        semgrid.layers(points)
    with pytest.raises(error, match=match):
        semgrid.encode(points, np.zeros(10, np.uint32))


def test_bad_arguments_raise_naming_the_problem():
    p = np.zeros((4, 4), np.float32)
    with pytest.raises(ValueError, match='mode "cartesian"'):
        semgrid.Mapper("cartesian")
    with pytest.raises(ValueError, match="height_offset NaN"):
        semgrid.Mapper("exact", float("nan"))
    with pytest.raises(ValueError, match="threads 0"):
        semgrid.Mapper("exact", threads=0)
    with pytest.raises(ValueError, match=r"out: expected .*\(5, 501, 1001\)"):
        semgrid.Mapper("exact").compute(p, out=np.zeros((5, 501, 1000), np.float32))
    with pytest.raises(TypeError):
        semgrid.Mapper("exact").compute(p, out=np.zeros((5, 501, 1001), np.float64))
    with pytest.raises(ValueError, match=r"labels of shape \(3,\): expected \(4,\)"):
        semgrid.encode(p, np.zeros(3, np.uint32))
    with pytest.raises(TypeError, match="labels: dtype float32"):
        semgrid.encode(p, np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="do not fit a uint32"):
        semgrid.encode(p, -np.ones(4, np.int64))
    with pytest.raises(OSError, match="no-such.yaml"):
        semgrid.encode(p, np.zeros(4, np.uint32), label_map="no-such.yaml")


def test_bad_files_raise_naming_the_file(tmp_path):
    truncated = tmp_path / "cut.bin"
    truncated.write_bytes(b"\0" * 30)
    with pytest.raises(ValueError, match=r"cut\.bin: size 30 bytes is not a multiple of 16"):
        semgrid.read_scan(truncated)
    with pytest.raises(OSError, match=r"missing\.bin: cannot read"):
        semgrid.read_scan(tmp_path / "missing.bin")
    labels = tmp_path / "cut.label"
    labels.write_bytes(b"\0" * 7)
    with pytest.raises(ValueError, match=r"cut\.label: size 7 bytes is not a multiple of 4"):
        semgrid.read_labels(labels)
    with pytest.raises(OSError, match=r"missing\.label: cannot read"):
        semgrid.read_labels(tmp_path / "missing.label")


def test_random_input_never_crashes():
    """A short hypothesis run: arrays of any small shape and dtype give layers or a TypeError /
    ValueError, never a crash."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra import numpy as hnp

    mapper = semgrid.Mapper("polar")
    dtypes = st.sampled_from([np.float32, np.float64, np.float16, np.int16, np.uint8, np.complex64])
    shapes = hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=6)

    @settings(max_examples=150, deadline=None, database=None)
    @given(hnp.arrays(dtypes, shapes, elements=None), st.booleans())
    def check(a, skip):
        try:
            out = mapper.compute(a, skip_nonfinite=skip)
        except (TypeError, ValueError):
            return
        assert out.shape == (5, 501, 1001)

    assert hypothesis.__version__
    check()
