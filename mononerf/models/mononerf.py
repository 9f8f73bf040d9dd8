"""The MonoNeRF autoencoder: depth encoder + pose encoder + multiplane NeRF decoder + renderer.

One data path for training, evaluation and prediction:

    batch dict ──► MonoNeRF.forward ──► outputs dict ──► losses / metrics

``forward`` takes a clip (``images`` (B,N,3,H,W), ``K`` (B,N,3,3), ``source_index``; optionally
``network_images`` (B,N,3,H,W), what the encoders see instead, colour-jittered in training) and
renders every non-source frame from the source MPI with the predicted poses. The helpers
``predict_depth``, ``predict_pose``, ``build_mpi``, ``render`` and ``render_source`` expose
the same computations to evaluation and prediction.
"""

import torch
import torch.nn as nn

from mononerf.geometry.intrinsics import scale_intrinsics
from mononerf.geometry.planes import plane_disparities
from mononerf.images import resize_like
from mononerf.models.depth_encoder import DepthEncoder
from mononerf.models.mpi_decoder import MPIDecoder
from mononerf.models.pose_encoder import PoseEncoder
from mononerf.rendering.mpi import MPI, blend_source, render_source, render_target


class MonoNeRF(nn.Module):
    """Generalizable multiplane NeRF learnt from monocular video.

    Args:
        num_planes: D, planes uniform in disparity over [1/max_depth, 1/min_depth].
        min_depth, max_depth: plane (and monocular depth) range in model units.
        num_scales: decoder scales rendered in training (evaluation uses scale 0).
        source_blending: plane colour = ``A_i·I_s + (1 − A_i)·c_i`` with ``A_i`` the source-view
            transmittance in front of plane i: visible content keeps the input image's colour and the
            decoder paints only what the source does not see.
        render_pose_grad: whether the rendering losses also train the pose encoder. Off by default:
            the pose is learnt from ``L_reproj`` and the MPI is rendered with it as a constant
            (README, "Choices not fixed by the paper"); ``MonoNeRFModule`` turns it on when the
            calibration is off, since then the rendering is the only signal the pose gets.
        depth_encoder, pose_encoder, mpi_decoder: keyword arguments of the sub-networks.
    """

    def __init__(
        self,
        num_planes: int = 64,
        min_depth: float = 0.2,
        max_depth: float = 20.0,
        num_scales: int = 4,
        depth_encoder: dict | None = None,
        pose_encoder: dict | None = None,
        mpi_decoder: dict | None = None,
        min_valid_planes: int = 2,
        source_blending: bool = True,
        render_pose_grad: bool = False,
    ):
        super().__init__()
        self.num_planes, self.min_depth, self.max_depth = num_planes, min_depth, max_depth
        self.num_scales, self.min_valid_planes = num_scales, min_valid_planes
        self.source_blending = source_blending
        self.render_pose_grad = render_pose_grad
        self.depth_encoder = DepthEncoder(
            num_scales=num_scales, min_depth=min_depth, max_depth=max_depth, **(depth_encoder or {})
        )
        self.pose_encoder = PoseEncoder(**(pose_encoder or {}))
        self.mpi_decoder = MPIDecoder(self.depth_encoder.channels, num_scales=num_scales, **(mpi_decoder or {}))

    # -- building blocks ---------------------------------------------------------------------
    def plane_disparities(self, batch: int, device) -> torch.Tensor:
        """(B, D) disparities: stratified per bin in training, bin centres in evaluation."""
        return plane_disparities(batch, self.num_planes, self.min_depth, self.max_depth, self.training, device)

    def encode(self, image: torch.Tensor, seen: torch.Tensor | None = None) -> tuple[dict, list[MPI]]:
        """Depth-encoder outputs and the MPI at every scale for source images (B,3,H,W); the
        encoder sees ``seen`` instead where given (colour-jittered ``image``), the source blending
        takes ``image``'s colours."""
        enc = self.depth_encoder(image if seen is None else seen)
        mpis = self.mpi_decoder(enc["features"], self.plane_disparities(image.shape[0], image.device))
        if self.source_blending:
            mpis = [blend_source(mpi, resize_like(image, mpi.size)) for mpi in mpis]
        return enc, mpis

    # -- public helpers ----------------------------------------------------------------------
    def predict_depth(self, image: torch.Tensor) -> torch.Tensor:
        """Monocular depth D_s, (B,1,H,W), model units."""
        return self.depth_encoder(image)["depth"][0]

    def predict_pose(
        self, source: torch.Tensor, target: torch.Tensor, target_first: torch.Tensor | bool = False
    ) -> torch.Tensor:
        """T_s2t (B,4,4) mapping source-camera points to target-camera points; ``target_first``
        (bool or (B,) bool): the target frame precedes the source in the video."""
        return self.pose_encoder(source, target, target_first)

    def build_mpi(self, image: torch.Tensor) -> MPI:
        """Full-resolution MPI of source images (B,3,H,W)."""
        return self.encode(image)[1][0]

    def render(self, mpi: MPI, K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor) -> dict:
        """Render ``mpi`` into target cameras, pixel K (B,3,3) and ``T_s2t`` (B,4,4): ``rgb``
        (B,3,H,W), ``depth``, ``opacity``, ``mask`` (B,1,H,W); the PyTorch path (GPU, or
        ``MONONERF_FUSED_RENDER=0``) also returns the plane ``weights`` (B,D,1,H,W)."""
        return render_target(mpi, K_src, K_tgt, T_s2t, self.min_valid_planes)

    def render_source(self, mpi: MPI, K: torch.Tensor) -> dict:
        """Render ``mpi`` from its own camera: ``depth`` D̂_s (B,1,H,W), ``rgb``, ``opacity`` and the
        compositing ``weights`` (B,D,1,H,W) of the planes, near → far."""
        return render_source(mpi, K)

    # -- training path -----------------------------------------------------------------------
    def forward(self, batch: dict) -> dict:
        """Run the autoencoder on a clip.

        Returns a dict with, per scale s (lists of length ``num_scales``):
            ``mono_disp`` (B,1,h,w), ``mono_depth`` (B,1,h,w): monocular prediction D_s;
            ``source`` (render dict at the source, incl. ``depth`` = D̂_s);
            ``target`` (render dict for the M targets, batch B·M, item-major: row b·M + m is item b's target m);
        and ``T_s2t`` (B,M,4,4), ``source_index``, ``target_index`` (M,). Every item of the batch has
        the same ``source_index`` (clips of one length, as the data module makes them).
        """
        images, K = batch["images"], batch["K"]
        seen = batch.get("network_images", images)  # what the encoders see (colour-jittered in training)
        B, N = images.shape[:2]
        s = int(batch["source_index"][0]) if torch.is_tensor(batch["source_index"]) else int(batch["source_index"])
        targets = [j for j in range(N) if j != s]
        M = len(targets)
        source, K_s = images[:, s], K[:, s]

        enc, mpis = self.encode(source, seen[:, s])
        target_first = torch.tensor([j < s for j in targets], device=images.device).repeat(B)
        T = self.pose_encoder(seen[:, s].repeat_interleave(M, 0), seen[:, targets].flatten(0, 1), target_first)

        out = {"mono_disp": enc["disp"], "mono_depth": enc["depth"], "source": [], "target": []}
        K_t = K[:, targets].flatten(0, 1)
        T_render = T if self.render_pose_grad else T.detach()
        for scale, mpi in enumerate(mpis):
            f = 1.0 / 2**scale
            Ks_scaled, Kt_scaled = scale_intrinsics(K_s, f), scale_intrinsics(K_t, f)
            out["source"].append(render_source(mpi, Ks_scaled))
            repeated = mpi.repeat_interleave(M)
            out["target"].append(
                render_target(repeated, Ks_scaled.repeat_interleave(M, 0), Kt_scaled, T_render, self.min_valid_planes)
            )
        out.update(
            T_s2t=T.view(B, M, 4, 4),
            source_index=s,
            target_index=torch.tensor(targets, device=images.device),
        )
        return out

