"""predict: ONNX predictions equal the argmax of the PyTorch logits; files semgrid eval reads;
bad input gives an error naming the file and writes nothing."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import REPO, semgrid
from semgrid_train.__main__ import main, parser
from semgrid_train.data import DataError, load_layers
from semgrid_train.export import load_checkpoint, model_from_checkpoint
from semgrid_train.normalise import normalise
from semgrid_train.train import run


@pytest.fixture(scope="module")
def exported(tiny_dataset, tmp_path_factory):
    d = tmp_path_factory.mktemp("model")
    run(parser().parse_args([
        "train", "--data", str(tiny_dataset), "--backbone", "m3l", "--inputs", "id", "--out", str(d / "run"),
        "--width", "0.25", "--aspp-channels", "16", "--crop", "128x256", "--batch-size", "2",
        "--train-sequences", "00", "--workers", "0", "--iterations", "5", "--device", "cpu"]))
    assert main(["export", str(d / "run" / "checkpoint.pt"), "-o", str(d / "m.onnx")]) == 0
    return d / "run" / "checkpoint.pt", d / "m.onnx"


def test_predict_equals_argmax_of_pytorch_logits(exported, tiny_dataset, tmp_path):
    ckpt, onnx_path = exported
    layers_dir = tiny_dataset / "sequences" / "00" / "layers"
    out = tmp_path / "pred"
    assert main(["predict", str(onnx_path), str(layers_dir), "-o", str(out), "--batch-size", "2"]) == 0
    state = load_checkpoint(ckpt)
    model = model_from_checkpoint(state)
    files = sorted(layers_dir.glob("*.npy"))
    assert sorted(p.name for p in out.glob("*.npy")) == [f.name for f in files]
    for f in files:
        x = normalise(load_layers(f)[[0, 1, 2]], state["config"]["normalisation"])
        with torch.no_grad():
            want = model(torch.from_numpy(x)[None])[0].argmax(0).numpy().astype(np.uint8)
        got = np.load(out / f.name)
        assert got.dtype == np.uint8 and got.shape == (501, 1001)
        assert (got == want).mean() >= 0.999
    report = semgrid("eval", "--pred", out, "--gt", tiny_dataset / "sequences" / "00" / "sparse_gt")
    assert "mIoU" in report


def test_export_writes_version_2_which_predicts_what_version_1_does(exported, tiny_dataset, tmp_path, capsys):
    """``export`` writes a v2 file by default, checked against PyTorch (its classes in every
    cell); ``--contract 1`` writes v1, whose predictions are the v2 file's."""
    from semgrid_train.contract import check_file

    ckpt, v2 = exported
    assert check_file(v2).version == "2"
    v1 = tmp_path / "m1.onnx"
    assert main(["export", str(ckpt), "-o", str(v1), "--contract", "1"]) == 0
    assert "contract version 1" in capsys.readouterr().out
    assert check_file(v1).version == "1"
    layers_dir = tiny_dataset / "sequences" / "00" / "layers"
    for path, out in ((v1, tmp_path / "p1"), (v2, tmp_path / "p2")):
        assert main(["predict", str(path), str(layers_dir), "-o", str(out)]) == 0
    for f in sorted((tmp_path / "p1").glob("*.npy")):
        assert (np.load(f) == np.load(tmp_path / "p2" / f.name)).all(), f.name


def test_export_half_keeps_float32_io_and_the_classes(exported, tiny_dataset, tmp_path, capsys):
    """``export --half``: float16 initializers inside, float32 ``layers`` / ``logits`` and uint8
    ``classes`` outside; onnxruntime's CPU provider runs it here, so the export checked its
    classes (>= 99.5 % of cells equal PyTorch's float32 argmax), and so does this test."""
    import onnx
    from onnx import TensorProto

    from semgrid_train.contract import check_file

    ckpt, v2 = exported
    half = tmp_path / "half.onnx"
    assert main(["export", str(ckpt), "-o", str(half), "--half"]) == 0
    out = capsys.readouterr().out
    assert "float16" in out and "unchecked" not in out, out
    assert check_file(half).version == "2"
    m = onnx.load(str(half))
    kinds = {i.data_type for i in m.graph.initializer if i.name.startswith("semgrid_v2") is False and len(i.dims) == 4}
    assert kinds == {TensorProto.FLOAT16}, kinds
    types = {v.name: v.type.tensor_type.elem_type for v in list(m.graph.input) + list(m.graph.output)}
    assert types == {"layers": TensorProto.FLOAT, "classes": TensorProto.UINT8, "logits": TensorProto.FLOAT}
    layers_dir = tiny_dataset / "sequences" / "00" / "layers"
    for path, o in ((v2, tmp_path / "p2"), (half, tmp_path / "ph")):
        assert main(["predict", str(path), str(layers_dir), "-o", str(o)]) == 0
    for f in sorted((tmp_path / "p2").glob("*.npy")):
        assert (np.load(f) == np.load(tmp_path / "ph" / f.name)).mean() >= 0.995, f.name


def test_bad_layers_file_names_it_and_writes_nothing(exported, tmp_path):
    _, onnx_path = exported
    src = tmp_path / "layers"
    src.mkdir()
    np.save(src / "000000.npy", np.zeros((5, 501, 1001), np.float32))
    np.save(src / "000001.npy", np.zeros((5, 500, 1001), np.float32))
    out = tmp_path / "pred"
    r = subprocess.run([sys.executable, "-m", "semgrid_train", "predict", str(onnx_path), str(src), "-o", str(out)],
                       capture_output=True, text=True, cwd=REPO / "train")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error:") and "000001.npy" in lines[-1] and "(5, 500, 1001)" in lines[-1]
    assert not out.exists() or not any(out.iterdir())
    np.save(src / "000001.npy", np.zeros((5, 501, 1001), np.float64))
    with pytest.raises(DataError, match="dtype float64"):
        load_layers(src / "000001.npy")


def test_a_file_breaking_the_contract_is_refused(exported, tmp_path):
    import onnx

    _, onnx_path = exported
    m = onnx.load(str(onnx_path))
    keep = [p for p in m.metadata_props if p.key != "semgrid.normalisation"]
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    bad = tmp_path / "bad.onnx"
    onnx.save(m, str(bad))
    r = subprocess.run([sys.executable, "-m", "semgrid_train", "predict", str(bad), str(tmp_path), "-o",
                        str(tmp_path / "p")], capture_output=True, text=True, cwd=REPO / "train")
    assert r.returncode == 1 and "semgrid.normalisation is missing" in r.stderr


def test_the_export_check_excuses_near_ties_only_where_the_classes_follow_the_logits():
    from types import SimpleNamespace

    from semgrid_train.contract import COLS, NUM_CLASSES, ROWS
    from semgrid_train.export import compare

    ref = np.zeros((1, NUM_CLASSES, ROWS, COLS), np.float32)
    ref[0, 3] = 1.0
    ref[0, 5, 0, 0] = 1.0 - 1e-5  # a near tie in cell (0, 0)

    class Model(torch.nn.Module):
        def forward(self, x):
            return torch.from_numpy(ref.copy())

    def session(got, classes):
        return SimpleNamespace(run=lambda names, feeds: [classes, got])

    got = ref.copy()
    got[0, 5, 0, 0] = 1.0 + 1e-5  # rounding flips the tie: class 5 there
    own = got.argmax(axis=1).astype(np.uint8)
    v2 = SimpleNamespace(version="2")
    x = np.zeros((1, 5, ROWS, COLS), np.float32)
    err, strict = compare(Model(), session(got, own), v2, x, x)
    assert err == pytest.approx(2e-5, rel=1e-2) and strict < 1.0
    assert compare(Model(), session(got, own), v2, x, x, excuse_ties=True)[1] == 1.0
    # A class that is neither PyTorch's nor the argmax of the file's own logits is not excused.
    wrong = own.copy()
    wrong[0, 0, 0] = 3  # the tie cell: PyTorch's class (so it counts), not the file's argmax
    wrong[0, 7, 7] = 9  # a clear cell
    share = compare(Model(), session(got, wrong), v2, x, x, excuse_ties=True)[1]
    assert share == pytest.approx(1.0 - 1.0 / (ROWS * COLS))
