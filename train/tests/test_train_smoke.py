"""A few training steps on a tiny simulated dataset: the loss goes down, metrics and
checkpoints are written, and --resume continues where the run stopped."""

import csv

import numpy as np
import pytest
import torch

from semgrid_train.__main__ import parser
from semgrid_train.contract import INPUT_SETS
from semgrid_train.data import GridDataset, Manifest
from semgrid_train.export import model_from_checkpoint
from semgrid_train.train import load_checkpoint, masked_cross_entropy, run


def args(data, out, *extra):
    return parser().parse_args([
        "train", "--data", str(data), "--backbone", "m3l", "--inputs", "ido", "--out", str(out),
        "--width", "0.25", "--aspp-channels", "16", "--crop", "128x256", "--batch-size", "2",
        "--train-sequences", "00", "--val-sequences", "08", "--workers", "0", "--optimizer", "adamw",
        "--lr", "1e-2", "--warmup", "1", "--schedule", "constant", "--val-every", "10",
        "--checkpoint-every", "10", "--device", "cpu", "--seed", "3", *extra])


def training_loss(ckpt, data) -> float:
    """Mean loss of a checkpoint on the full training grids, without augmentation."""
    state = load_checkpoint(ckpt)
    model = model_from_checkpoint(state)
    samples = Manifest.read(data).samples(["00"], "sparse")
    ds = GridDataset(samples, INPUT_SETS["ido"], state["config"]["normalisation"])
    with torch.no_grad():
        return float(np.mean([float(masked_cross_entropy(model(x[None]), y[None])) for x, y in ds]))


def test_loss_decreases_and_resume_continues(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    run(args(tiny_dataset, out, "--iterations", "10"))
    first = tmp_path / "after10.pt"
    (out / "checkpoint.pt").rename(first)
    (out / "checkpoint.pt").write_bytes(first.read_bytes())
    run(args(tiny_dataset, out, "--iterations", "80", "--resume", "--val-every", "10"))
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["iteration"] == 80
    assert state["config"]["iterations"] == 80
    assert training_loss(out / "checkpoint.pt", tiny_dataset) < 0.9 * training_loss(first, tiny_dataset)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == list(range(10, 81, 10))
    assert all(0.0 <= float(r["miou"]) <= 1.0 for r in rows)
    assert (out / "best.pt").exists() and (out / "config.json").exists()
    cfg = state["config"]
    assert cfg["seed"] == 3 and cfg["optimizer"] == "adamw" and cfg["dataset"]["train_scans"] == 3
    assert len(cfg["normalisation"]) == 5 and cfg["normalisation"][3]["transform"] == "log1p"


def test_resume_needs_only_the_run_and_a_new_total(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    run(args(tiny_dataset, out, "--iterations", "2", "--val-every", "100"))
    run(parser().parse_args(["train", "--out", str(out), "--resume", "--iterations", "4"]))
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["iteration"] == 4 and state["config"]["backbone"] == "m3l" and state["config"]["width"] == 0.25
    with pytest.raises(SystemExit, match="--backbone and --inputs"):
        run(parser().parse_args(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "new")]))


def test_refuses_a_batch_of_one(tiny_dataset, tmp_path):
    with pytest.raises(SystemExit, match="at least 2"):
        run(args(tiny_dataset, tmp_path / "run", "--iterations", "1", "--batch-size", "1"))


def test_refuses_to_overwrite_a_run_and_a_missing_sequence(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    run(args(tiny_dataset, out, "--iterations", "1"))
    with pytest.raises(SystemExit, match="--resume"):
        run(args(tiny_dataset, out, "--iterations", "1"))
    from semgrid_train.data import DataError

    with pytest.raises(DataError, match="no scans of sequence"):
        run(args(tiny_dataset, tmp_path / "other", "--iterations", "1", "--train-sequences", "00,03"))


def test_same_seed_same_weights(tiny_dataset, tmp_path):
    for name in ("a", "b"):
        run(args(tiny_dataset, tmp_path / name, "--iterations", "3", "--val-every", "100"))
    a = load_checkpoint(tmp_path / "a" / "checkpoint.pt")["model"]
    b = load_checkpoint(tmp_path / "b" / "checkpoint.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_dense_ground_truth_and_class_weights(tiny_dataset, tmp_path):
    out = tmp_path / "dense"
    run(args(tiny_dataset, out, "--iterations", "2", "--gt", "dense", "--class-weights", "inv-sqrt"))
    cfg = load_checkpoint(out / "checkpoint.pt")["config"]
    assert cfg["gt"] == "dense"
    w = np.array(cfg["class_weight_values"])
    cells = Manifest.read(tiny_dataset).class_cells(["00"], "dense")
    present = cells > 0
    # 1/sqrt(frequency), mean 1 over the present classes: rarer classes weigh more.
    ref = 1 / np.sqrt(cells[present] / cells.sum())
    np.testing.assert_allclose(w[present], ref / ref.mean(), rtol=1e-6)


def test_two_processes_through_torchrun(tiny_dataset, tmp_path):
    """DistributedDataParallel on CPU (gloo): what a cluster run does, on 2 processes."""
    import subprocess
    import sys

    from conftest import REPO

    a = args(tiny_dataset, tmp_path / "ddp", "--iterations", "3", "--val-every", "3", "--train-sequences", "00,08")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
           "-m", "semgrid_train", "train"]
    skip = {"cmd"}
    for k, v in vars(a).items():
        if k in skip or v is None or v is False:
            continue
        flag = "--" + k.replace("_", "-")
        if v is True:
            cmd.append(flag)
        elif isinstance(v, (list, tuple)):
            cmd += [flag, ",".join(map(str, v)) if k.endswith("sequences") else "x".join(map(str, v))]
        else:
            cmd += [flag, str(v)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO / "train", timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    state = load_checkpoint(tmp_path / "ddp" / "checkpoint.pt")
    assert state["iteration"] == 3
    rows = list(csv.DictReader(open(tmp_path / "ddp" / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [3]


def test_portable_numerics_refuses_an_environment_without_its_settings(monkeypatch):
    from semgrid_train.train import PORTABLE_ENV, portable_numerics

    monkeypatch.delenv("MKL_CBWR", raising=False)
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx2")
    with pytest.raises(SystemExit, match="MKL_CBWR"):
        portable_numerics()
    # Set after start-up, the variables pass the check but PyTorch already chose its kernels:
    # on a CPU with more than AVX2 the capability check refuses; on this one it switches oneDNN
    # off.
    for k, v in PORTABLE_ENV.items():
        monkeypatch.setenv(k, v)
    before = torch.backends.mkldnn.enabled
    try:
        if torch.backends.cpu.get_cpu_capability() in ("DEFAULT", "AVX2"):
            portable_numerics()
            assert not torch.backends.mkldnn.enabled
        else:
            with pytest.raises(SystemExit, match="ATEN_CPU_CAPABILITY"):
                portable_numerics()
    finally:
        torch.backends.mkldnn.enabled = before
