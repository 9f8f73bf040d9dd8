"""Depth encoder: MnasNet backbone with a multi-scale disparity decoder."""

import torch
import torch.nn as nn
import torchvision

from mononerf.models.layers import ConvBlock, upsample
from mononerf.precision import full_precision

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# indices of torchvision MNASNet.layers whose outputs are taken as features (strides 2, 4, 8, 16, 32)
MNASNET_TAPS = (7, 8, 9, 11, 13)
MNASNET_WIDTHS = {0.5: "mnasnet0_5", 0.75: "mnasnet0_75", 1.0: "mnasnet1_0", 1.3: "mnasnet1_3"}
# torchvision builds MnasNet's BatchNorm layers with momentum 0.0003 (TensorFlow's 0.9997 decay):
# after a few thousand steps the running statistics still mostly hold their initial values, so the
# network in eval mode sees the wrong normalisation. PyTorch's default is used instead.
BN_MOMENTUM = 0.1


def disparity_to_depth(sigmoid: torch.Tensor, min_depth: float, max_depth: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Map a sigmoid output to (disparity, depth) with depth in [min_depth, max_depth]."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    disp = min_disp + (max_disp - min_disp) * sigmoid
    return disp, 1.0 / disp


class MnasNetBackbone(nn.Module):
    """torchvision MnasNet returning five feature maps at strides 2, 4, 8, 16, 32 (ImageNet-normalised input).

    It runs in float32 under autocast: in bf16 its weight gradients were uncorrelated with the
    float32 ones (cosine 0.41 on a 128×128 clip from initial weights; float32 backbone: 0.99+,
    ``python -m mononerf.bench --precision bf16`` prints the deviation). It is 3–10 % of a step.
    """

    def __init__(self, width: float = 1.0, pretrained: bool = False):
        super().__init__()
        if width not in MNASNET_WIDTHS:
            raise ValueError(f"model.depth_encoder.width must be one of {sorted(MNASNET_WIDTHS)}, got {width}")
        builder = getattr(torchvision.models, MNASNET_WIDTHS[width])
        weights = "DEFAULT" if pretrained else None
        self.layers = builder(weights=weights).layers[: MNASNET_TAPS[-1] + 1]
        for module in self.layers.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.momentum = BN_MOMENTUM
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.eval()  # the probe must not move the batch-norm statistics (ImageNet's, when pretrained)
        with torch.no_grad():
            self.channels = [f.shape[1] for f in self.forward(torch.zeros(1, 3, 64, 64))]
        self.train()

    @full_precision
    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        x = (image - self.mean) / self.std
        features = []
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i in MNASNET_TAPS:
                features.append(x)
        return features


class DisparityDecoder(nn.Module):
    """U-Net decoder giving sigmoid disparity at ``num_scales`` scales (scale s has stride 2^s)."""

    def __init__(self, encoder_channels: list[int], channels: tuple[int, ...], num_scales: int = 4):
        super().__init__()
        self.num_scales = num_scales
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            c_in = encoder_channels[-1] if i == 4 else channels[i + 1]
            self.up0.append(ConvBlock(c_in, channels[i]))
            c_skip = encoder_channels[i - 1] if i > 0 else 0
            self.up1.append(ConvBlock(channels[i] + c_skip, channels[i]))
        self.heads = nn.ModuleList(
            nn.Conv2d(channels[s], 1, 3, padding=1, padding_mode="reflect") for s in range(num_scales)
        )

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        x = features[-1]
        outputs = [None] * self.num_scales
        for k, i in enumerate(range(4, -1, -1)):
            x = upsample(self.up0[k](x))
            if i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self.up1[k](x)
            if i < self.num_scales:
                outputs[i] = self._disparity(i, x)
        return outputs

    @full_precision  # the disparity is geometry: not rounded to bf16 under autocast
    def _disparity(self, scale: int, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.heads[scale](x))


class DepthEncoder(nn.Module):
    """Monocular depth network.

    ``forward(image (B,3,H,W) in [0,1])`` returns ``features`` (five maps, strides 2…32, consumed by
    the MPI decoder), ``disp`` and ``depth`` (lists over scales, (B,1,H/2^s,W/2^s)).
    """

    def __init__(
        self,
        width: float = 1.0,
        pretrained: bool = False,
        decoder_channels: tuple[int, ...] = (16, 32, 64, 128, 256),
        num_scales: int = 4,
        min_depth: float = 0.2,
        max_depth: float = 20.0,
    ):
        super().__init__()
        self.backbone = MnasNetBackbone(width, pretrained)
        self.decoder = DisparityDecoder(self.backbone.channels, tuple(decoder_channels), num_scales)
        self.min_depth, self.max_depth = min_depth, max_depth

    @property
    def channels(self) -> list[int]:
        return self.backbone.channels

    def forward(self, image: torch.Tensor) -> dict:
        features = self.backbone(image)
        disp, depth = zip(*(disparity_to_depth(s, self.min_depth, self.max_depth) for s in self.decoder(features)))
        return {"features": features, "disp": list(disp), "depth": list(depth)}
