"""DeepLabV3 on grid maps: MobileNetV3-Large (torchvision) or Xception-41 / -65 (timm),
output stride 16, an ASPP head, and a first convolution for C input channels; optionally
(``decoder="v3plus"``) DeepLabV3+'s decoder, which joins the ASPP's output with the backbone's
stride-4 features before the classifier.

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
DECODERS = ("none", "v3plus")
"""``none``: DeepLabV3 (logits at stride 16, upsampled 16x); ``v3plus``: DeepLabV3+'s decoder
(logits at stride 4, upsampled 4x)."""
LOW_LEVEL_CHANNELS = 24
"""Channels the decoder projects the stride-4 features to (DeepLabV3+ uses 48 with 256 in the
head; the demo's head has 48)."""
ASPP_RATES = (6, 12, 18)
"""Atrous rates at output stride 16 (DeepLabV3's)."""
PAD_MULTIPLE = 32


def _m3l(in_channels: int, width: float) -> tuple[nn.Module, int]:
    """MobileNetV3-Large's feature blocks (the last dilated: output stride 16) and their output
    channels; blocks 0-3 end at stride 4 (see :func:`_m3l_stride4_blocks`)."""
    import torchvision

    net = torchvision.models.mobilenet_v3_large(weights=None, width_mult=width, dilated=True)
    features = net.features
    first = features[0][0]
    features[0][0] = nn.Conv2d(in_channels, first.out_channels, first.kernel_size, first.stride,
                               first.padding, bias=False)
    nn.init.kaiming_normal_(features[0][0].weight, mode="fan_out")
    return features, features[-1].out_channels


def _m3l_stride4_blocks(features: nn.Sequential, in_channels: int) -> tuple[int, int]:
    """How many of the first blocks give the stride-4 features (the most blocks whose output is
    a quarter of the input's size, found by running a 64 x 64 grid through them), and their
    channels."""
    x = torch.zeros(1, in_channels, 64, 64)
    split, channels = None, 0
    was_training = features.training
    features.eval()
    with torch.no_grad():
        for i, block in enumerate(features):
            x = block(x)
            if x.shape[-1] == 16:
                split, channels = i + 1, x.shape[1]
    features.train(was_training)
    if split is None:
        raise ValueError("MobileNetV3 without stride-4 features")
    return split, channels


class _M3lFeatures(nn.Module):
    """MobileNetV3's blocks, returning (stride-4 features, last features)."""

    def __init__(self, features: nn.Sequential, in_channels: int):
        super().__init__()
        self.features = features
        self.split, self.low_channels = _m3l_stride4_blocks(features, in_channels)

    def forward(self, x):
        low = x
        for i, block in enumerate(self.features):
            x = block(x)
            if i + 1 == self.split:
                low = x
        return low, x


class _TimmFeatures(nn.Module):
    """A timm features-only backbone with all its levels: returns its last features, or with
    ``low`` set to a level's index, (that level's features, the last features)."""

    def __init__(self, net, low: int | None):
        super().__init__()
        self.net = net
        self.low = low

    def forward(self, x):
        out = self.net(x)
        return out[-1] if self.low is None else (out[self.low], out[-1])


def _xception(name: str, in_channels: int, low: bool) -> tuple[nn.Module, int, int]:
    """The backbone, its last features' channels and (with ``low``) its stride-4 features'
    (without, the last features' again)."""
    import timm

    net = timm.create_model(name, pretrained=False, features_only=True, output_stride=16,
                            in_chans=in_channels)
    reductions = net.feature_info.reduction()
    channels = net.feature_info.channels()
    level = reductions.index(4) if low else None
    return _TimmFeatures(net, level), channels[-1], channels[-1 if level is None else level]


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


def _separable(cin: int, cout: int) -> list[nn.Module]:
    """A depthwise-separable 3x3 convolution with batch norm and ReLU (DeepLabV3+'s decoder)."""
    return [nn.Conv2d(cin, cin, 3, padding=1, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(),
            nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU()]


class DeepLabV3PlusHead(nn.Module):
    """DeepLabV3+'s head: ASPP on the last features, upsampled to the stride-4 features (projected
    to :data:`LOW_LEVEL_CHANNELS`), joined with them, two separable 3x3 convolutions, the
    classifier; logits at stride 4."""

    def __init__(self, in_channels: int, low_channels: int, channels: int, classes: int = NUM_CLASSES):
        from torchvision.models.segmentation.deeplabv3 import ASPP

        super().__init__()
        self.aspp = ASPP(in_channels, list(ASPP_RATES), channels)
        self.low = nn.Sequential(nn.Conv2d(low_channels, LOW_LEVEL_CHANNELS, 1, bias=False),
                                 nn.BatchNorm2d(LOW_LEVEL_CHANNELS), nn.ReLU())
        self.fuse = nn.Sequential(*_separable(channels + LOW_LEVEL_CHANNELS, channels),
                                  *_separable(channels, channels))
        self.classifier = nn.Conv2d(channels, classes, 1)

    def forward(self, features):
        low, x = features
        x = self.aspp(x)
        x = F.interpolate(x, size=low.shape[-2:], mode="bilinear", align_corners=False)
        return self.classifier(self.fuse(torch.cat([x, self.low(low)], dim=1)))


class GridSegmenter(nn.Module):
    """Backbone + head on ``[N, C, 501, 1001]`` grids; returns ``[N, 12, 501, 1001]`` logits."""

    def __init__(self, backbone: str, in_channels: int, width: float = 1.0, aspp_channels: int = 256,
                 decoder: str = "none"):
        super().__init__()
        if decoder not in DECODERS:
            raise ValueError(f"unknown decoder {decoder!r} (one of {', '.join(DECODERS)})")
        plus = decoder == "v3plus"
        if backbone == "m3l":
            features, out = _m3l(in_channels, width)
            self.backbone = _M3lFeatures(features, in_channels) if plus else features
            low_channels = self.backbone.low_channels if plus else 0
        elif backbone in ("x41", "x65"):
            if width != 1.0:
                raise ValueError("--width applies to m3l only; Xception comes at full width")
            self.backbone, out, low_channels = _xception({"x41": "xception41", "x65": "xception65"}[backbone],
                                                         in_channels, plus)
        else:
            raise ValueError(f"unknown backbone {backbone!r} (one of {', '.join(BACKBONES)})")
        self.head = DeepLabV3PlusHead(out, low_channels, aspp_channels) if plus else DeepLabHead(out, aspp_channels)

    def forward(self, x):
        h, w = x.shape[-2], x.shape[-1]
        ph = (-h) % PAD_MULTIPLE
        pw = (-w) % PAD_MULTIPLE
        x = F.pad(x, (0, pw, 0, ph))
        y = self.head(self.backbone(x))
        y = F.interpolate(y, size=(h + ph, w + pw), mode="bilinear", align_corners=False)
        return y[:, :, :h, :w]


def build_model(backbone: str, in_channels: int, width: float = 1.0, aspp_channels: int = 256,
                pretrained: str | None = None, decoder: str = "none") -> GridSegmenter:
    """The model, randomly initialised; with ``pretrained``, a local file of ImageNet weights
    (a torchvision or timm state dict for the same backbone at width 1) is loaded into the
    backbone, except its first convolution (which takes the grid's channels, not RGB)."""
    model = GridSegmenter(backbone, in_channels, width, aspp_channels, decoder)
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
