"""DeepLabV3 on grid maps: MobileNetV3-Large (torchvision) or Xception-41 / -65 (timm),
output stride 16, an ASPP head, and a first convolution for C input channels.

The grid is 501 x 1001; backbones want multiples of 32, so :class:`GridSegmenter` pads the
input (with 0, a normalised channel's mean) to 512 x 1024 inside the model and crops the logits
back, and the exported file's shapes are exactly the contract's.
"""

from __future__ import annotations

import logging

import torch
import torch.nn.functional as F
from torch import nn

from .contract import NUM_CLASSES

log = logging.getLogger(__name__)

BACKBONES = ("m3l", "x41", "x65")
ASPP_RATES = (6, 12, 18)
"""Atrous rates at output stride 16 (DeepLabV3's)."""
PAD_MULTIPLE = 32


def _m3l(in_channels: int, width: float) -> tuple[nn.Module, int]:
    import torchvision

    net = torchvision.models.mobilenet_v3_large(weights=None, width_mult=width, dilated=True)
    features = net.features
    first = features[0][0]
    features[0][0] = nn.Conv2d(in_channels, first.out_channels, first.kernel_size, first.stride,
                               first.padding, bias=False)
    nn.init.kaiming_normal_(features[0][0].weight, mode="fan_out")
    return features, features[-1].out_channels


class _TimmFeatures(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return self.net(x)[-1]


def _xception(name: str, in_channels: int) -> tuple[nn.Module, int]:
    import timm

    net = timm.create_model(name, pretrained=False, features_only=True, output_stride=16,
                            in_chans=in_channels, out_indices=(-1,))
    return _TimmFeatures(net), net.feature_info.channels()[-1]


class DeepLabHead(nn.Sequential):
    """ASPP (torchvision's) with ``channels`` channels, a 3x3 convolution, and the classifier."""

    def __init__(self, in_channels: int, channels: int, classes: int = NUM_CLASSES):
        from torchvision.models.segmentation.deeplabv3 import ASPP

        super().__init__(
            ASPP(in_channels, list(ASPP_RATES), channels),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(),
            nn.Conv2d(channels, classes, 1),
        )


class GridSegmenter(nn.Module):
    """Backbone + head on ``[N, C, 501, 1001]`` grids; returns ``[N, 12, 501, 1001]`` logits."""

    def __init__(self, backbone: str, in_channels: int, width: float = 1.0, aspp_channels: int = 256):
        super().__init__()
        if backbone == "m3l":
            self.backbone, out = _m3l(in_channels, width)
        elif backbone in ("x41", "x65"):
            if width != 1.0:
                raise ValueError("--width applies to m3l only; Xception comes at full width")
            self.backbone, out = _xception({"x41": "xception41", "x65": "xception65"}[backbone], in_channels)
        else:
            raise ValueError(f"unknown backbone {backbone!r} (one of {', '.join(BACKBONES)})")
        self.head = DeepLabHead(out, aspp_channels)

    def forward(self, x):
        h, w = x.shape[-2], x.shape[-1]
        ph = (-h) % PAD_MULTIPLE
        pw = (-w) % PAD_MULTIPLE
        x = F.pad(x, (0, pw, 0, ph))
        y = self.head(self.backbone(x))
        y = F.interpolate(y, size=(h + ph, w + pw), mode="bilinear", align_corners=False)
        return y[:, :, :h, :w]


def build_model(backbone: str, in_channels: int, width: float = 1.0, aspp_channels: int = 256,
                pretrained: str | None = None) -> GridSegmenter:
    """The model, randomly initialised; with ``pretrained``, a local file of ImageNet weights
    (a torchvision or timm state dict for the same backbone at width 1) is loaded into the
    backbone, except its first convolution (which takes the grid's channels, not RGB)."""
    model = GridSegmenter(backbone, in_channels, width, aspp_channels)
    if pretrained is not None:
        load_pretrained(model, pretrained)
    return model


def _file_key_candidates(key: str) -> list[str]:
    """Names a backbone tensor of a torchvision or timm ImageNet file may have here.

    torchvision's MobileNetV3 names them ``features.N...`` (ours: ``N...``); a timm model's
    ``stem.0...`` / ``blocks.3...`` are ``stem_0...`` / ``blocks_3...`` in its features-only
    form (timm joins the names of the flattened top-level sequences with ``_``)."""
    out = [key, key.removeprefix("features.")]
    head, dot, rest = key.partition(".")
    if dot:
        out.append(f"{head}_{rest}")
    return out


def load_pretrained(model: GridSegmenter, path: str) -> None:
    """Loads ImageNet weights into the backbone, all but its first convolution (which takes the
    grid's channels); fails when no tensor of the file fits."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    by_name = {}
    for k, v in state.items():
        for cand in _file_key_candidates(k):
            by_name.setdefault(cand, v)
    target = model.backbone.state_dict()
    first = next(iter(target))  # the first convolution's weight comes first in both backbones
    new_state, skipped = {}, []
    for k, v in target.items():
        src = by_name.get(k.removeprefix("net."))
        if src is None or k == first or src.shape != v.shape:
            skipped.append(k)
            continue
        new_state[k] = src
    if not new_state:
        raise ValueError(f"{path}: no tensor matches the {type(model.backbone).__name__} backbone "
                         "(ImageNet weights need the same backbone at width 1)")
    model.backbone.load_state_dict(new_state, strict=False)
    log.info("loaded %d of %d backbone tensors from %s (%d kept random, the first convolution among them)",
             len(new_state), len(target), path, len(skipped))
