"""--pretrained loads a local ImageNet file (torchvision or timm names) into the backbone, all
but the first convolution; nothing is downloaded."""

import pytest
import torch

from semgrid_train.model import build_model


def saved_marked(src, path):
    """Saves ``src``'s state dict with every parameter drawn from [0.1, 0.2], a range random
    initialisation never fills a whole tensor with."""
    for p in src.parameters():
        torch.nn.init.uniform_(p.data, 0.1, 0.2)
    torch.save(src.state_dict(), path)
    return src


def test_torchvision_mobilenet_file(tmp_path):
    import torchvision

    path = tmp_path / "m3l.pth"
    src = saved_marked(torchvision.models.mobilenet_v3_large(weights=None), path)
    model = build_model("m3l", 5, pretrained=str(path))
    got = model.backbone.state_dict()
    ref = src.state_dict()
    assert got["0.0.weight"].shape[1] == 5  # the grid's channels, randomly initialised
    loaded = [k for k in got if k != "0.0.weight" and torch.equal(got[k], ref["features." + k])]
    assert len(loaded) == len(got) - 1


def test_timm_xception_file(tmp_path):
    import timm

    path = tmp_path / "x41.pth"
    saved_marked(timm.create_model("xception41", pretrained=False), path)
    model = build_model("x41", 5, pretrained=str(path))
    got = model.backbone.state_dict()
    n_equal = sum(1 for v in got.values() if v.dtype.is_floating_point and v.numel() > 1 and
                  bool(((v >= 0.1) & (v <= 0.2)).all()))
    weights = [k for k, v in got.items() if k.endswith("weight")]
    assert n_equal >= len(weights) - 1  # every weight loaded but the first convolution's
    assert not bool(((got[next(iter(got))] >= 0.1) & (got[next(iter(got))] <= 0.2)).all())


def test_a_file_of_another_backbone_is_refused(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"foo.weight": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="no tensor matches"):
        build_model("m3l", 5, pretrained=str(path))
