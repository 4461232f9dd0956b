"""DeepLabV3+'s decoder (`--decoder v3plus`): it joins the backbone's stride-4 features, its
logits come at stride 4, it exports under the same contract, a run records it and its export
rebuilds it; without it the model is the DeepLabV3 of before, tensor for tensor."""

import numpy as np
import onnx
import pytest
import torch

from semgrid_train.__main__ import parser
from semgrid_train.contract import INPUT_SETS, check_file, metadata
from semgrid_train.export import model_from_checkpoint, write_onnx
from semgrid_train.model import LOW_LEVEL_CHANNELS, build_model
from semgrid_train.train import TrainConfig, load_checkpoint, run


@pytest.mark.parametrize("width", [0.25, 0.5, 1.0])
def test_the_low_level_features_are_at_stride_4(width):
    model = build_model("m3l", 5, width, 16, decoder="v3plus").eval()
    with torch.no_grad():
        low, last = model.backbone(torch.zeros(1, 5, 128, 256))
    assert low.shape[-2:] == (32, 64)
    assert last.shape[-2:] == (8, 16)
    with torch.no_grad():
        logits = model.head((low, last))
    assert logits.shape == (1, 12, 32, 64)
    assert model.head.low[0].in_channels == low.shape[1]
    assert model.head.low[0].out_channels == LOW_LEVEL_CHANNELS


def test_xception_has_stride_4_features_too():
    model = build_model("x41", 5, aspp_channels=16, decoder="v3plus").eval()
    with torch.no_grad():
        low, last = model.backbone(torch.zeros(1, 5, 64, 128))
        out = model(torch.zeros(1, 5, 50, 100))
    assert low.shape[-2:] == (16, 32) and last.shape[-2:] == (4, 8)
    assert out.shape == (1, 12, 50, 100)


def test_without_the_decoder_the_tensors_are_deeplabv3s():
    """Checkpoints of before (no decoder key) keep their tensor names and load."""
    plain = build_model("m3l", 5, 0.5, 48)
    assert plain.state_dict().keys() == build_model("m3l", 5, 0.5, 48, decoder="none").state_dict().keys()
    assert "backbone.0.0.weight" in plain.state_dict() and "head.4.weight" in plain.state_dict()
    plus = build_model("m3l", 5, 0.5, 48, decoder="v3plus")
    assert "backbone.features.0.0.weight" in plus.state_dict() and "head.classifier.weight" in plus.state_dict()
    old = {f: v for f, v in TrainConfig(**{**minimal_config(), "decoder": "none"}).to_dict().items()
           if f != "decoder"}
    assert TrainConfig.from_dict(old, "old.json").decoder == "none"
    with pytest.raises(ValueError, match="unknown decoder"):
        build_model("m3l", 5, 0.5, 48, decoder="v4")


def minimal_config() -> dict:
    args = parser().parse_args(["train", "--data", "D", "--out", "O", "--backbone", "m3l", "--inputs", "ido"])
    return TrainConfig.from_args(args).to_dict()


def test_a_decoder_run_records_it_and_exports(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    run(parser().parse_args([
        "train", "--data", str(tiny_dataset), "--backbone", "m3l", "--inputs", "ido", "--out", str(out),
        "--width", "0.25", "--aspp-channels", "16", "--decoder", "v3plus", "--crop", "128x256",
        "--batch-size", "2", "--train-sequences", "00", "--val-sequences", "08", "--workers", "0",
        "--iterations", "2", "--val-every", "2", "--checkpoint-every", "2", "--device", "cpu"]))
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["config"]["decoder"] == "v3plus"
    model = model_from_checkpoint(state)
    assert type(model.head).__name__ == "DeepLabV3PlusHead"
    names = INPUT_SETS["ido"]
    path = tmp_path / "m.onnx"
    norm = [{"transform": "identity", "mean": 0.0, "std": 1.0}] * len(names)
    write_onnx(model, len(names), path, metadata("m3l", names, norm, {"seed": 0}), opset=18)
    assert check_file(path).backbone == "m3l"
    import onnxruntime as ort

    x = np.random.default_rng(0).normal(size=(1, 5, 501, 1001)).astype(np.float32)
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"grid": x})[0]
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
    assert np.abs(got - want).max() < 1e-3
    assert onnx.load(str(path)).graph.output[0].name == "logits"
