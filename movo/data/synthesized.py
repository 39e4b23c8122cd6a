"""Supervised pairs made from single real frames with depth: a drawn motion, a forward-warped second view.

A real frame t with measured depth and a camera motion drawn from a motion prior give an exact training
pair: the second view is synthesized by moving every pixel's 3D point into the new camera and splatting it
there (z-buffered, nearest pixel; what no point reaches stays a hole), the table's flow estimator runs on
the synthesized pair, and the drawn pose is the label. The real images, intrinsics and depth statistics of
the target domain come in; only the motion and the disocclusions are made up.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from movo.data.flow_estimators import build_flow_estimator
from movo.geometry import pose_from_vector, rigid_flow
from movo.geometry.camera import project_points, unproject_depth

__all__ = ["SynthesizedPairs", "forward_warp", "motion_statistics"]


def forward_warp(
    image: torch.Tensor, depth: torch.Tensor, T_rel: torch.Tensor, camera_matrix: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Frame t seen from camera t+1: every pixel splatted to its nearest pixel there, nearest point wins.

    Convention:
        - ``T_rel`` is the pose of camera t+1 in camera t (docs/conventions.md); a pixel with measured depth
          moves to ``round(p + rigid_flow(p))`` in the new view, where it is kept if it lands inside and its
          depth in camera t+1 is the smallest among the pixels landing there (z-buffer; ties go to the lower
          pixel index). Pixels of the new view that nothing reaches are holes: image 0, depth 0.
        - no gradient (an integer splat); float64 geometry.

    Args:
        image: ``(C, H, W)`` frame t.
        depth: ``(1, H, W)`` metric z-depth of frame t, 0 = unknown.
        T_rel: ``(4, 4)``.
        camera_matrix: ``(3, 3)``.

    Returns:
        ``image_next`` (C, H, W), ``depth_next`` (1, H, W) (z in camera t+1, 0 in holes) and ``visible``
        (1, H, W) bool: the pixels of frame t that won their target pixel.

    Example:
        >>> K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
        >>> T_rel = torch.eye(4); T_rel[0, 3] = 0.1  # 0.1 m right at 1 m depth: 1 px left
        >>> image = torch.arange(15.0).view(1, 3, 5)
        >>> forward_warp(image, torch.ones(1, 3, 5), T_rel, K)[0][0, 0]
        tensor([1., 2., 3., 4., 0.])
    """
    channels, height, width = image.shape
    if depth.shape != (1, height, width):
        raise ValueError(f"depth must be (1, {height}, {width}) like image, got {tuple(depth.shape)}")
    depth64, K = depth.double()[None], camera_matrix.double()[None]
    points, measured = unproject_depth(depth64, K)  # 1 x 3 x H x W
    rotation, translation = T_rel.double()[:3, :3], T_rel.double()[:3, 3:]
    moved = (rotation.T @ (points.reshape(3, -1) - translation)).reshape(1, 3, height, width)
    pixels, front = project_points(moved, K)
    u, v = pixels[0, 0].round().long(), pixels[0, 1].round().long()
    keep = (measured & front)[0, 0] & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    source = torch.nonzero(keep.reshape(-1)).squeeze(1)
    target = (v * width + u).reshape(-1)[source]
    z = moved[0, 2].reshape(-1)[source]
    nearest = torch.full((height * width,), float("inf"), dtype=torch.float64)
    nearest = nearest.scatter_reduce(0, target, z, reduce="amin")
    winner = z <= nearest[target]
    # ties (two pixels at exactly the same depth on one target): the lowest source pixel index wins
    first = torch.full((height * width,), height * width, dtype=torch.long)
    first = first.scatter_reduce(0, target[winner], source[winner], reduce="amin")
    won = winner & (first[target] == source)
    source_won, target_won = source[won], target[won]
    image_next = torch.zeros(channels, height * width, dtype=image.dtype)
    image_next[:, target_won] = image.reshape(channels, -1)[:, source_won]
    depth_next = torch.zeros(height * width, dtype=depth.dtype)
    depth_next[target_won] = moved[0, 2].reshape(-1)[source_won].to(depth.dtype)
    visible = torch.zeros(height * width, dtype=torch.bool)
    visible[source_won] = True
    return (
        image_next.view(channels, height, width),
        depth_next.view(1, height, width),
        visible.view(1, height, width),
    )


def motion_statistics(dataset: Dataset, limit: int | None = None) -> dict[str, list[float]]:
    """Per-DoF mean and standard deviation of the ground-truth ``pose`` of a dataset's pairs.

    For a motion prior taken from a synthetic table (the motion the networks were trained on), not from
    the real test frames.

    Args:
        dataset: yields samples with ``pose`` (6,).
        limit: use at most this many pairs (evenly spaced).

    Returns:
        ``{"mean": [6 floats], "std": [6 floats]}`` in the 6-DoF order (metres, radians).
    """
    count = len(dataset)
    indices = (
        range(count) if limit is None or limit >= count else np.linspace(0, count - 1, limit).astype(int)
    )
    poses = torch.stack([dataset[int(i)]["pose"].double() for i in indices])
    return {"mean": poses.mean(0).tolist(), "std": poses.std(0).tolist()}


def _check_prior(motion_prior: Mapping[str, Sequence[float]] | Sequence[float]) -> tuple[torch.Tensor, ...]:
    if isinstance(motion_prior, Mapping):
        unknown = set(motion_prior) - {"mean", "std"}
        if unknown or "std" not in motion_prior:
            raise ValueError(
                f"motion_prior must have 'std' (and optionally 'mean'), got keys {sorted(motion_prior)}"
            )
        std, mean = motion_prior["std"], motion_prior.get("mean", [0.0] * 6)
    else:
        std, mean = motion_prior, [0.0] * 6
    std = torch.as_tensor(std, dtype=torch.float64).flatten()
    mean = torch.as_tensor(mean, dtype=torch.float64).flatten()
    if std.shape != (6,) or mean.shape != (6,):
        raise ValueError(
            f"motion_prior: mean and std must have 6 entries, got {mean.numel()} and {std.numel()}"
        )
    if not (torch.isfinite(std).all() and torch.isfinite(mean).all()) or (std < 0).any():
        raise ValueError(f"motion_prior: std must be finite and >= 0, got {std.tolist()}")
    return mean, std


class SynthesizedPairs(Dataset):
    """Exact supervised pairs from frame t of each pair of ``dataset``: a drawn motion, a forward-warped view.

    **Convention:** for item ``i`` (frame t of ``dataset[i // pairs_per_frame]``), the motion vector
    ``(t_x, t_y, t_z, r_x, r_y, r_z)`` is drawn from the Gaussian motion prior, independently per DoF
    (``mean + std * N(0, 1)``, metres / radians) with a generator seeded by ``(seed, i)``, so an item is
    the same every time it is read; ``T_rel = pose_from_vector(pose)`` is the pose of camera t+1 in camera
    t (docs/conventions.md). ``image_next`` / ``depth_next`` come from ``forward_warp`` (holes are 0).
    ``flow`` is the ``flow_estimator``'s flow on (image, image_next) or, without an estimator, the exact rigid
    flow; ``valid`` marks the pixels of frame t with measured depth that are visible in the synthesized view
    (not occluded, inside), where the exact rigid flow is the true correspondence. The source's ground truth,
    if any, is never used (its ``T_rel`` / ``pose`` are replaced).

    Args:
        dataset: a frame-pair dataset yielding ``image``, ``depth`` and ``camera_matrix`` (sample schema).
        motion_prior: ``{"std": 6 floats, "mean": 6 floats (optional)}`` or just the 6 standard
            deviations; e.g. ``motion_statistics`` of the synthetic training split.
        flow_estimator: a name ("dis", ...; ``movo.data.build_flow_estimator``), a callable
            ``(B, 3, H, W) x 2 -> (B, 2, H, W)``, or ``None`` for the exact flow.
        seed: base seed of the drawn motions.
        pairs_per_frame: motions drawn per source frame.

    Example:
        >>> from movo.data import SyntheticDataset
        >>> source = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 40))
        >>> pairs = SynthesizedPairs(source, motion_prior=[0.01] * 3 + [0.005] * 3)
        >>> sample = pairs[0]
        >>> sample["image_next"].shape, sample["pose"].shape
        (torch.Size([3, 24, 40]), torch.Size([6]))
    """

    def __init__(
        self,
        dataset: Dataset,
        motion_prior: Mapping[str, Sequence[float]] | Sequence[float],
        flow_estimator: str | Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = "dis",
        seed: int = 0,
        pairs_per_frame: int = 1,
    ) -> None:
        super().__init__()
        self.dataset = dataset
        self.mean, self.std = _check_prior(motion_prior)
        if isinstance(flow_estimator, str):
            flow_estimator = build_flow_estimator(flow_estimator)
        if flow_estimator is not None and not callable(flow_estimator):
            raise ValueError(f"flow_estimator must be a name, a callable or None, got {flow_estimator!r}")
        self.flow_estimator = flow_estimator
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if not isinstance(pairs_per_frame, int) or pairs_per_frame < 1:
            raise ValueError(f"pairs_per_frame must be a positive integer, got {pairs_per_frame!r}")
        self.seed = seed
        self.pairs_per_frame = pairs_per_frame

    def __len__(self) -> int:
        return len(self.dataset) * self.pairs_per_frame

    def draw(self, index: int) -> torch.Tensor:
        """The (6,) float64 motion vector of item ``index``."""
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + int(index))
        return self.mean + self.std * torch.randn(6, generator=generator, dtype=torch.float64)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} synthesized pairs")
        source = self.dataset[index // self.pairs_per_frame]
        for key in ("image", "depth", "camera_matrix"):
            if key not in source:
                raise KeyError(f"SynthesizedPairs: the source sample has no {key!r}; it has {sorted(source)}")
        image = source["image"].float()
        image = image.expand(3, -1, -1) if image.shape[0] == 1 else image
        depth, camera_matrix = source["depth"].float(), source["camera_matrix"].float()
        pose = self.draw(index)
        T_rel = pose_from_vector(pose[None])[0]
        image_next, depth_next, visible = forward_warp(image, depth, T_rel, camera_matrix)
        exact, inside = rigid_flow(depth[None].double(), T_rel[None], camera_matrix[None].double())
        if self.flow_estimator is None:
            flow = exact[0].float()
        else:
            with torch.no_grad():
                flow = self.flow_estimator(image[None], image_next[None])[0].float()
        sample = {
            "image": image,
            "image_next": image_next,
            "depth": depth,
            "depth_next": depth_next,
            "flow": flow,
            "valid": visible & inside[0],
            "camera_matrix": camera_matrix,
            "T_rel": T_rel.float(),
            "pose": pose.float(),
        }
        for key in ("sequence", "frame", "timestamp"):
            if key in source:
                sample[key] = source[key]
        return sample
