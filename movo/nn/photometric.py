"""Photometric reconstruction loss: how well frame t+1, warped through depth and a pose, reproduces frame t.

The self-supervised signal of Monodepth2 (Godard et al., 2019) for training a pose network on unlabeled
footage with depth: a pose is good when the rigid flow it induces over the measured depth of frame t brings
frame t+1 back onto frame t. Kornia provides the SSIM and the sampling; this module owns the masks (measured
depth, pixels that land in the image, Monodepth2's automatic mask) and the reduction.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from kornia.metrics import ssim
from torch import nn

from movo.geometry._checks import check_batch, check_shape, check_tensor
from movo.geometry.camera import pixel_grid, unproject_depth
from movo.geometry.flow import rigid_flow, warp_by_flow
from movo.sample import resize_sample

__all__ = ["PhotometricLoss", "photometric_error", "photometric_loss"]


def photometric_error(
    image: torch.Tensor, reconstruction: torch.Tensor, alpha: float = 0.85, window_size: int = 3
) -> torch.Tensor:
    r"""Per-pixel SSIM + L1 error of two images (Monodepth2's mix), averaged over channels.

    .. math::
        e = \alpha \, \frac{1 - \mathrm{SSIM}(I, \hat I)}{2} + (1 - \alpha) \, |I - \hat I|

    Args:
        image: ``(B, C, H, W)`` in [0, 1].
        reconstruction: ``(B, C, H, W)`` in [0, 1].
        alpha: weight of the SSIM term (0.85 in Monodepth2).
        window_size: side of Kornia's Gaussian SSIM window (odd).

    Returns:
        ``(B, 1, H, W)``, 0 where the images agree.

    Example:
        >>> x = torch.rand(1, 3, 8, 8)
        >>> photometric_error(x, x).abs().max() < 1e-6
        tensor(True)
    """
    structure = ((1.0 - ssim(image, reconstruction, window_size, max_val=1.0)) / 2.0).clamp(0.0, 1.0)
    l1 = (image - reconstruction).abs()
    return (alpha * structure + (1.0 - alpha) * l1).mean(dim=1, keepdim=True)


def photometric_loss(
    image: torch.Tensor,
    image_next: torch.Tensor,
    depth: torch.Tensor,
    T_rel: torch.Tensor,
    camera_matrix: torch.Tensor,
    valid: torch.Tensor | None = None,
    depth_next: torch.Tensor | None = None,
    alpha: float = 0.85,
    window_size: int = 3,
    auto_mask: bool = True,
    depth_weight: float = 0.0,
    min_depth: float = 1e-6,
    return_maps: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, dict[str, torch.Tensor]]:
    r"""Photometric reconstruction error of frame t from frame t+1 warped through ``depth`` and ``T_rel``.

    .. math::
        \hat I_t(p) = I_{t+1}\big(p + \mathrm{flow}(p)\big), \quad
        \mathrm{flow} = \mathrm{rigid\_flow}(D_t, T_{rel}, K), \quad
        L = \frac{\sum_p m(p) \, e(I_t, \hat I_t)(p)}{\sum_p m(p)} + \lambda_D L_D

    Convention:
        - Frames: ``T_rel`` is the pose of camera t+1 in camera t (docs/conventions.md); ``depth`` is
          frame t's metric z-depth; frame t+1 (``image_next``) is warped (bilinear) onto the pixels of
          frame t, which is the target. Both frames share ``camera_matrix``.
        - Masks: a pixel counts where its depth is measured (finite, > 0), both images are finite
          there, and ``valid`` (if given) is true; it is explained by the warp where, in addition, the
          moved point is in front of camera t+1 and lands inside frame t+1 (``0 <= u' <= W - 1``,
          ``0 <= v' <= H - 1``, so the bilinear sample reads no padding) on finite pixels only
          (non-finite pixels of either image are unknown, as unmeasured depth is, and receive no
          gradient). Pixels outside this geometric mask are set to 0 in both images before the SSIM, so
          neither they nor their depth receive any gradient; a measured pixel that the pose sends out of
          view contributes the error of the unwarped frame t+1 there (a constant), so that throwing
          pixels out of the image is never cheaper than explaining them. With ``auto_mask``
          (Monodepth2), a pixel whose warped error is not strictly below the unwarped error (static
          camera, objects moving with the camera, textureless areas) contributes that unwarped error
          instead (Monodepth2's per-pixel minimum), again a constant without gradient. The unwarped
          error is computed on both frames with the unmeasured pixels set to 0.
        - Depth consistency (``depth_weight > 0`` and ``depth_next`` given): the mean over geometric-mask
          pixels whose four bilinear neighbours in ``depth_next`` are measured of
          :math:`|Z' - D_{t+1}(p')| / (Z' + D_{t+1}(p'))`, with :math:`Z'` the depth of the moved point in
          camera t+1.
        - Reduction: the mean over the measured pixels of the whole batch (each pixel of each sample weighs
          the same). Degenerate inputs: no measured pixel gives a loss of exactly 0 with a zero gradient,
          never NaN; a pose that sends every pixel out of view gives the mean unwarped error with a zero
          gradient; a pair the unwarped frame explains exactly (static camera) gives 0 under
          ``auto_mask`` whatever the pose. A non-finite ``T_rel`` (any element of the batch) gives NaN.
        - Differentiable in ``T_rel``, ``depth``, ``camera_matrix`` and both images.

    Args:
        image: ``(B, C, H, W)`` frame t in [0, 1].
        image_next: ``(B, C, H, W)`` frame t+1 in [0, 1].
        depth: ``(B, 1, H, W)`` metric z-depth of frame t, 0 / NaN / inf = unknown.
        T_rel: ``(B, 4, 4)`` pose of camera t+1 in camera t.
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.
        valid: ``(B, 1, H, W)`` bool, optional extra mask of trustworthy pixels.
        depth_next: ``(B, 1, H, W)`` depth of frame t+1, for the depth-consistency term.
        alpha: SSIM weight of the photometric error.
        window_size: SSIM window side (odd).
        auto_mask: apply Monodepth2's automatic mask.
        depth_weight: weight :math:`\lambda_D` of the depth-consistency term (0 = off).
        min_depth: smallest z (metres) in camera t+1 counted as in front of it.
        return_maps: also return the per-pixel ``error`` (B, 1, H, W) (after the auto mask's minimum), the
            ``mask`` of pixels the warp explains, the ``geometric`` mask (both (B, 1, H, W) bool) and the
            ``warped`` frame.

    Returns:
        The 0-dim loss (dtype of the images' promotion with ``depth``), and the maps with ``return_maps``.

    Example:
        >>> K = torch.tensor([[[20.0, 0.0, 7.5], [0.0, 20.0, 7.5], [0.0, 0.0, 1.0]]])
        >>> image = torch.rand(1, 3, 16, 16)
        >>> depth, T_rel = torch.ones(1, 1, 16, 16), torch.eye(4)[None]
        >>> loss = photometric_loss(image, image, depth, T_rel, K, auto_mask=False)
        >>> loss.item() < 1e-6  # SSIM of an image with itself: 1 up to rounding
        True
    """
    for name, value in (("image", image), ("image_next", image_next)):
        check_tensor(value, name)
        check_shape(value, name, ["B", "C", "H", "W"])
    if image_next.shape != image.shape:
        raise ValueError(f"image_next is {tuple(image_next.shape)} but image is {tuple(image.shape)}")
    check_tensor(depth, "depth")
    check_shape(depth, "depth", ["B", 1, "H", "W"])
    if depth.shape[-2:] != image.shape[-2:] or depth.shape[0] != image.shape[0]:
        raise ValueError(f"depth is {tuple(depth.shape)} but image is {tuple(image.shape)}")
    check_tensor(T_rel, "T_rel")
    check_shape(T_rel, "T_rel", ["B", 4, 4])
    check_batch("T_rel", T_rel, image.shape[0], "image")
    if valid is not None and valid.shape != depth.shape:
        raise ValueError(f"valid must be {tuple(depth.shape)} like depth, got {tuple(valid.shape)}")
    _check_options(alpha, window_size, depth_weight)
    height, width = image.shape[-2:]
    dtype = torch.promote_types(torch.promote_types(image.dtype, image_next.dtype), depth.dtype)
    zero = torch.zeros((), dtype=dtype, device=image.device)
    # Non-finite pixels are unknown, as unmeasured depth is: zeroed (no gradient reaches them) and masked.
    finite = torch.isfinite(image).all(dim=1, keepdim=True)
    finite_next = torch.isfinite(image_next).all(dim=1, keepdim=True)
    image = torch.where(finite, image.to(dtype), zero)
    image_next = torch.where(finite_next, image_next.to(dtype), zero)

    flow, front = rigid_flow(depth, T_rel.to(dtype), camera_matrix.to(dtype), min_depth=min_depth)
    flow = flow.to(dtype)
    with torch.no_grad():
        measured = torch.isfinite(depth) & (depth > 0) & finite & finite_next
        if valid is not None:
            measured = measured & valid.to(torch.bool)
        grid = pixel_grid(height, width, image.device, dtype).permute(0, 3, 1, 2)  # 1 x 2 x H x W
        u, v = (grid + flow).split(1, dim=1)  # B x 1 x H x W each
        inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
        geometric = measured & front & inside
        # a bilinear sample that mixes in an unknown pixel of frame t+1 is unknown
        geometric = geometric & (warp_by_flow(finite_next.to(dtype), flow) > 1.0 - 1e-6)
    warped = warp_by_flow(image_next, flow)
    # Masked pixels are the same constant in both images: the SSIM windows of their neighbours see no
    # content (and pass no gradient) from them.
    target = torch.where(geometric, image, zero)
    error = photometric_error(target, torch.where(geometric, warped, zero), alpha, window_size)
    with torch.no_grad():
        identity = photometric_error(
            torch.where(measured, image, zero), torch.where(measured, image_next, zero), alpha, window_size
        )
    mask = geometric
    if auto_mask:
        mask = geometric & (error.detach() < identity)
        # Monodepth2's per-pixel minimum: a pixel the unwarped frame explains better contributes that
        # (pose-independent) error.
        error = torch.where(mask, error, identity)
    # A measured pixel the pose sends out of the image (or behind the camera) costs its unwarped error, a
    # constant without gradient: leaving the image is never cheaper than not moving, so a pose that
    # throws every pixel out of view is no minimum.
    error = torch.where(geometric, error, identity)
    weights = measured.to(dtype)
    # Sum over an empty mask is an exact 0 with a zero gradient; the count is clamped to avoid 0 / 0.
    loss = (error * weights).sum() / weights.sum().clamp(min=1.0)
    # A non-finite pose sends its pixels nowhere, which the masks would score as "out of view", a finite
    # constant: the loss is NaN instead, so that no optimiser or check mistakes it for a value.
    loss = torch.where(torch.isfinite(T_rel).all(), loss, torch.full_like(loss, float("nan")))
    if depth_weight > 0 and depth_next is not None:
        loss = loss + depth_weight * _depth_consistency(
            depth, depth_next, T_rel.to(dtype), camera_matrix, flow, geometric
        )
    if return_maps:
        return loss, {"error": error, "mask": mask, "geometric": geometric, "warped": warped}
    return loss


def _check_options(alpha: float, window_size: int, depth_weight: float) -> None:
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    if int(window_size) < 1 or int(window_size) % 2 == 0:
        raise ValueError(f"window_size must be a positive odd integer, got {window_size}")
    if depth_weight < 0:
        raise ValueError(f"depth_weight must be >= 0, got {depth_weight}")


def _depth_consistency(
    depth: torch.Tensor,
    depth_next: torch.Tensor,
    T_rel: torch.Tensor,
    camera_matrix: torch.Tensor,
    flow: torch.Tensor,
    geometric: torch.Tensor,
) -> torch.Tensor:
    check_shape(depth_next, "depth_next", ["B", 1, "H", "W"])
    if depth_next.shape != depth.shape:
        raise ValueError(f"depth_next is {tuple(depth_next.shape)} but depth is {tuple(depth.shape)}")
    dtype = flow.dtype
    points, _ = unproject_depth(depth.to(dtype), camera_matrix.to(dtype))  # B x 3 x H x W
    batch = depth.shape[0]
    rotation, translation = T_rel[:, :3, :3], T_rel[:, :3, 3:]
    moved = rotation.transpose(1, 2) @ (points.reshape(batch, 3, -1) - translation)  # B x 3 x HW
    z_next = moved[:, 2:3].reshape(depth.shape)
    measured = torch.isfinite(depth_next) & (depth_next > 0)
    safe_next = torch.where(measured, depth_next.to(dtype), torch.zeros((), dtype=dtype, device=depth.device))
    sampled = warp_by_flow(safe_next, flow)
    with torch.no_grad():
        # All four bilinear neighbours measured: the sample mixes no hole into the depth.
        support = warp_by_flow(measured.to(dtype), flow) > 1.0 - 1e-6
        keep = geometric & support
    weights = keep.to(dtype)
    denominator = torch.where(keep, z_next + sampled, torch.ones((), dtype=dtype, device=depth.device))
    difference = torch.where(keep, (z_next - sampled).abs() / denominator, torch.zeros_like(z_next))
    return (difference * weights).sum() / weights.sum().clamp(min=1.0)


class PhotometricLoss(nn.Module):
    """:func:`photometric_loss` over a batch in the sample schema: ``loss(batch, T_rel) -> scalar``.

    **Convention:** reads ``image``, ``image_next``, ``depth``, ``camera_matrix`` and, when present,
    ``valid`` and ``depth_next`` (the latter only with ``depth_weight > 0``); ``T_rel`` (B, 4, 4) is the pose
    of camera t+1 in camera t, typically a network's prediction through ``movo.geometry.pose_from_vector``.
    Frame t+1 is warped onto frame t; masks and reduction as :func:`photometric_loss` (mean over kept
    pixels, exactly 0 when none is kept). A batch without ``depth`` raises a ``KeyError`` naming the key.

    Args:
        alpha: SSIM weight (0.85, Monodepth2).
        window_size: SSIM window side.
        auto_mask: Monodepth2's automatic mask against static / co-moving pixels.
        depth_weight: weight of the depth-consistency term with ``depth_next`` (0 = off).
        scales: number of pyramid levels (1 = full resolution only); level ``s`` evaluates the loss on the
            batch resized by 1 / 2**s (``movo.sample.resize_sample``: antialiased images, nearest
            depth and ``valid``, intrinsics by the pixel-centre rule) and the loss is the mean over levels.
            Coarse levels widen the basin of a pose that is several pixels off.
        use_valid: honour the batch's ``valid`` mask (pixels whose flow and depth are trustworthy; on by
            default). Off, only the measured depth and the geometry decide.
        min_depth: smallest z counted in front of camera t+1.

    Example:
        >>> K = torch.tensor([[20.0, 0.0, 7.5], [0.0, 20.0, 7.5], [0.0, 0.0, 1.0]])
        >>> image = torch.rand(2, 3, 16, 16)
        >>> batch = {"image": image, "image_next": image, "depth": torch.ones(2, 1, 16, 16),
        ...          "camera_matrix": K.expand(2, 3, 3)}
        >>> PhotometricLoss(auto_mask=False)(batch, torch.eye(4).expand(2, 4, 4)).item() < 1e-6
        True
    """

    def __init__(
        self,
        alpha: float = 0.85,
        window_size: int = 3,
        auto_mask: bool = True,
        depth_weight: float = 0.0,
        use_valid: bool = True,
        min_depth: float = 1e-6,
        scales: int = 1,
    ) -> None:
        super().__init__()
        if not isinstance(scales, int) or scales < 1:
            raise ValueError(f"scales must be a positive integer, got {scales!r}")
        _check_options(alpha, window_size, depth_weight)
        self.scales = scales
        self.alpha = float(alpha)
        self.window_size = int(window_size)
        self.auto_mask = bool(auto_mask)
        self.depth_weight = float(depth_weight)
        self.use_valid = bool(use_valid)
        self.min_depth = float(min_depth)

    def forward(
        self, batch: Mapping[str, Any], T_rel: torch.Tensor, return_maps: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, dict[str, torch.Tensor]]:
        for key in ("image", "image_next", "depth", "camera_matrix"):
            if key not in batch:
                raise KeyError(f"PhotometricLoss: the batch has no {key!r}; it has {sorted(batch)}")
        depth_next = batch.get("depth_next") if self.depth_weight > 0 else None
        if self.depth_weight > 0 and depth_next is None:
            raise KeyError("PhotometricLoss: depth_weight > 0 needs 'depth_next' in the batch")
        if return_maps and self.scales > 1:
            raise ValueError("return_maps needs scales=1")
        height, width = batch["image"].shape[-2:]
        total = 0.0
        for level in range(self.scales):
            size = (max(1, height >> level), max(1, width >> level))
            scaled = batch if level == 0 else resize_sample(_pyramid_keys(batch), size)
            result = photometric_loss(
                scaled["image"],
                scaled["image_next"],
                scaled["depth"],
                T_rel,
                scaled["camera_matrix"],
                valid=scaled.get("valid") if self.use_valid else None,
                depth_next=scaled.get("depth_next") if self.depth_weight > 0 else None,
                alpha=self.alpha,
                window_size=self.window_size,
                auto_mask=self.auto_mask,
                depth_weight=self.depth_weight,
                min_depth=self.min_depth,
                return_maps=return_maps,
            )
            if return_maps:
                return result
            total = total + result
        return total / self.scales


def _pyramid_keys(batch: Mapping[str, Any]) -> dict[str, Any]:
    keys = ("image", "image_next", "depth", "depth_next", "valid", "camera_matrix")
    return {k: batch[k] for k in keys if k in batch}
