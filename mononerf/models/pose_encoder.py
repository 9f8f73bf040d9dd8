"""Pose encoder: ResNet over a 6-channel stack of source and target → T_s2t (axis-angle + translation)."""

import torch
import torch.nn as nn
import torchvision
from kornia.geometry.linalg import inverse_transformation

from mononerf.geometry.poses import pose_from_axis_angle
from mononerf.precision import full_precision

RESNETS = {18: "resnet18", 34: "resnet34", 50: "resnet50"}


class PoseEncoder(nn.Module):
    """Relative pose network.

    ``forward(source, target, target_first)`` with images (B,3,H,W) in [0,1] returns ``T_s2t``
    (B,4,4), the transform taking source-camera points to target-camera points, from the
    network's 6-vector ``[axis-angle, translation]``. The vector is scaled by ``output_scale``
    (0.01), so training starts near zero motion. It runs in float32 under
    autocast (in bf16 its gradients deviated by 38 % from float32's; ``MnasNetBackbone``).

    With ``time_order`` the network always sees the earlier frame first, as monodepth2's does:
    where the target precedes the source (``target_first``, (B,) bool), it predicts the pose of
    ``[I_t, I_s]`` and ``T_s2t`` is its inverse. Fed the source first whatever the order, the
    network has to tell from the images which frame came first, and on the synthetic rooms it
    did not learn the direction of motion (README, "Choices not fixed by the paper"). The configs
    set ``true``; the default ``False`` keeps checkpoints that do not store the setting loading as
    they were trained.
    """

    def __init__(self, depth: int = 18, pretrained: bool = False, output_scale: float = 0.01, time_order: bool = False):
        super().__init__()
        self.time_order = time_order
        if depth not in RESNETS:
            raise ValueError(f"model.pose_encoder.depth must be one of {sorted(RESNETS)}, got {depth}")
        resnet = getattr(torchvision.models, RESNETS[depth])(weights="DEFAULT" if pretrained else None)
        conv1 = nn.Conv2d(6, 64, kernel_size=7, stride=2, padding=3, bias=False)
        with torch.no_grad():  # pretrained RGB filters shared by both frames, halved
            conv1.weight.copy_(torch.cat([resnet.conv1.weight] * 2, dim=1) / 2)
        resnet.conv1 = conv1
        self.encoder = nn.Sequential(*list(resnet.children())[:-2])
        channels = resnet.fc.in_features
        self.decoder = nn.Sequential(
            nn.Conv2d(channels, 256, 1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 256, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 256, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 6, 1),
        )
        self.output_scale = output_scale

    @full_precision
    def forward(
        self, source: torch.Tensor, target: torch.Tensor, target_first: torch.Tensor | bool = False
    ) -> torch.Tensor:
        if not self.time_order:
            return self.pose(source, target)
        swap = torch.as_tensor(target_first, device=source.device).expand(source.shape[0])[:, None, None, None]
        T = self.pose(torch.where(swap, target, source), torch.where(swap, source, target))
        return torch.where(swap[..., 0], inverse_transformation(T), T)

    def pose(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """T_first2second (B,4,4) of the stack ``[first, second]``."""
        x = (torch.cat([first, second], dim=1) - 0.45) / 0.225
        vec = self.decoder(self.encoder(x)).mean(dim=(2, 3)) * self.output_scale
        return pose_from_axis_angle(vec[:, :3], vec[:, 3:])
