"""``movo demo``: the scene motion decomposition of a synthetic camera motion, printed per DoF.

A random tilted plane in front of a KITTI-like camera (the paper's 96 x 320 input, its normalized
intrinsics fx/W = 0.5792, fy/H = 1.9119), a camera motion given on the command line, the rigid flow it
produces, and the seven motion maps: for each map the median and the largest deviation over its valid
pixels next to the true value of its DoF. A motion with one non-zero DoF reads back exactly in that DoF's
map(s), at every valid pixel; the other maps are not zero: the motion leaks into them (forward motion t_z
gives t_x and t_y maps of -d * du / fx and -d * dv / fy, a yaw r_y a t_x map), and in a mixed motion every
DoF leaks into every other map. That leak is what the network learns to undo. ``--plot FILE`` draws the
flow, the depth and the seven maps (:func:`movo.viz.plot_motion_maps`).

torch and the geometry are imported after the command line is parsed, so ``movo demo --help`` is instant.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

#: A forward-driving mix: 0.9 m forward, a little sideways and vertical motion, yaw, pitch and roll.
DEFAULT_MOTION = (0.05, -0.02, 0.9, 0.004, 0.02, -0.003)
#: Which DoF of the 6-vector each map measures.
_MAP_DOF = (0, 1, 2, 2, 3, 4, 5)
_DOF_NAMES = ("t_x", "t_y", "t_z", "r_x", "r_y", "r_z")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo demo",
        description="Motion maps of a synthetic camera motion over a random plane, printed per DoF.",
    )
    parser.add_argument(
        "motion",
        nargs="*",
        type=float,
        metavar="V",
        help="camera motion T_rel as 6 numbers t_x t_y t_z (m) r_x r_y r_z (rad); "
        f"default {' '.join(str(v) for v in DEFAULT_MOTION)}",
    )
    parser.add_argument("--size", nargs=2, type=int, default=(96, 320), metavar=("H", "W"), help="image size")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random plane")
    parser.add_argument(
        "--plot", metavar="FILE", help="also draw the flow, the depth and the seven maps into this PNG"
    )
    return parser


def synthetic_scene(
    height: int, width: int, seed: int = 0, dtype: torch.dtype | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """A random tilted plane 8-30 m ahead of a KITTI-like camera: ``(depth (1, 1, H, W), K (1, 3, 3))``.

    ``dtype`` defaults to float64.
    """
    # torch is imported on first use, so that `movo demo --help` does not import it
    import torch

    from movo.geometry.camera import from_paper_intrinsics, normalized_grid

    dtype = torch.float64 if dtype is None else dtype
    generator = torch.Generator().manual_seed(seed)
    camera_matrix = from_paper_intrinsics(
        torch.tensor([[0.5792, 1.9119, 0.4893, 0.4926]], dtype=dtype), (height, width)
    )
    tilt = (torch.rand(2, generator=generator, dtype=dtype) - 0.5) * 0.6
    distance = 8 + 22 * torch.rand((), generator=generator, dtype=dtype)
    grid = normalized_grid(height, width, camera_matrix, dtype=dtype)  # 1 x H x W x 2
    # Plane n . P = distance with n ~ (tilt_x, tilt_y, 1): depth = distance / (n . (x, y, 1)).
    depth = distance / (1 + grid[..., 0] * tilt[0] + grid[..., 1] * tilt[1])
    return depth[:, None], camera_matrix


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; ``argv`` without the program name (``None`` reads ``sys.argv``)."""
    args = _parser().parse_args(argv)
    if args.motion and len(args.motion) != 6:
        _parser().error(f"motion needs 6 numbers (t_x t_y t_z r_x r_y r_z), got {len(args.motion)}")
    height, width = args.size
    if height < 2 or width < 2:
        _parser().error(f"--size must be at least 2 x 2, got {height} x {width}")
    # torch after the command line is parsed: `movo demo --help` stays instant
    import torch

    from movo.geometry.flow import rigid_flow
    from movo.geometry.motion_maps import MOTION_MAP_CHANNELS, motion_maps
    from movo.geometry.pose import pose_from_vector

    motion = torch.tensor([args.motion or DEFAULT_MOTION], dtype=torch.float64)

    depth, camera_matrix = synthetic_scene(height, width, args.seed)
    flow, valid = rigid_flow(depth, pose_from_vector(motion), camera_matrix)
    maps, mask = motion_maps(flow, depth, camera_matrix, return_mask=True)
    mask = mask & valid

    magnitude = flow.norm(dim=1)[valid[:, 0]]
    print(f"scene: plane at {depth.min():.1f}-{depth.max():.1f} m, {height} x {width} px, K =")
    print("  " + str(camera_matrix[0].numpy().round(2)).replace("\n", "\n  "))
    vector = " ".join(f"{n}={v:+.4g}" for n, v in zip(_DOF_NAMES, motion[0].tolist()))
    print(f"camera motion T_rel: {vector}")
    print(
        f"rigid flow: {int(valid.sum())} valid px, |flow| median {magnitude.median():.2f} px, "
        f"max {magnitude.max():.2f} px"
    )
    print()
    print(
        f"{'map':<7} {'median':>12} {'true DoF':>12} {'difference':>12} {'max |map-DoF|':>14} {'valid px':>9}"
    )
    exact = []
    for c, name in enumerate(MOTION_MAP_CHANNELS):
        values = maps[0, c][mask[0, c]]
        truth = motion[0, _MAP_DOF[c]].item()
        median = values.median().item() if values.numel() else float("nan")
        deviation = (values - truth).abs().max().item() if values.numel() else float("nan")
        if deviation <= _ROUNDING * max(1.0, abs(truth)):
            exact.append(name)
        print(
            f"{name:<7} {median:>12.6f} {truth:>12.6f} {median - truth:>12.2e} {deviation:>14.2e} "
            f"{values.numel():>9d}"
        )
    print()
    print(_conclusion(motion[0].tolist(), exact, MOTION_MAP_CHANNELS))
    if args.plot:
        from movo.viz import plot_motion_maps  # matplotlib, only when a figure is asked for

        path = plot_motion_maps(
            args.plot,
            flow[0],
            depth[0],
            maps[0],
            mask[0],
            motion=motion[0].tolist(),
            title="movo demo: " + vector,
        )
        print(f"figure: {path}")
    return 0


#: the largest deviation (relative to the DoF, at least 1) still called exact: float64 rounding.
_ROUNDING = 1e-9


def _conclusion(motion: list[float], exact: list[str], channels: Sequence[str]) -> str:
    """The closing lines, read off the printed deviations (``exact``: maps within rounding of their DoF)."""
    moving = [name for name, value in zip(_DOF_NAMES, motion) if value != 0]
    inexact = [name for name in channels if name not in exact]
    lines = [
        f"Non-zero DoF(s): {', '.join(moving) or 'none'}.",
        f"Maps equal to their DoF at every valid pixel (max |map-DoF| at rounding level): "
        f"{', '.join(exact) or 'none'}.",
    ]
    if inexact:
        lines.append(f"Maps that the motion leaks into (not equal to their DoF): {', '.join(inexact)}.")
    if inexact:
        lines.append("The network learns to undo the leak.")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
