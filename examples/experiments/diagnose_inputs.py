"""How much pose information survives the benchmark's inputs: the least-squares solver on four input sets.

Renders the first test sequence of the indoor table (seed 13000, 41 frames, pairs (t, t+2)) or, with
``--scene outdoor``, of the outdoor table (seed 33000, 41 frames, consecutive pairs) at two image sizes,
with the table's depth noise and holes, and solves every pair's pose with
:class:`movo.nn.LeastSquaresPose` from exact or DIS flow and exact or noisy depth, printing the mean
translation and rotation errors against the ground truth. Exact inputs must give zero error (a check of
the pipeline); the gap between exact and DIS flow is what the flow estimator costs at that resolution.

Usage::

    python examples/experiments/diagnose_inputs.py
    python examples/experiments/diagnose_inputs.py --scene outdoor
"""

from __future__ import annotations

import argparse

import torch

from movo.data import SyntheticDataset, build_flow_estimator
from movo.experiments.data import realistic_valid
from movo.nn import LeastSquaresPose


def _stack(samples, key):
    return torch.stack([s[key] for s in samples])


#: per scene: the table's first test sequence, its depth noise and holes, and the two sizes compared.
SCENES = {
    "indoor": (
        dict(seed=13000, stride=2, step=2),
        dict(depth_noise=0.0025, depth_holes=0.02),
        [(45, 80), (90, 160)],
    ),
    "outdoor": (
        dict(seed=33000, stride=1, step=1),
        dict(depth_noise=0.005, depth_holes=0.05),
        [(48, 160), (96, 320)],
    ),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=sorted(SCENES), default="indoor")
    scene = parser.parse_args(argv).scene
    torch.set_num_threads(1)
    solver = LeastSquaresPose()
    dis = build_flow_estimator("dis")
    sequence, noise, sizes = SCENES[scene]
    options = dict(num_sequences=1, sequence_length=41, **sequence)
    for size in sizes:
        noisy = SyntheticDataset(scene, image_size=size, **noise, **options)
        exact = SyntheticDataset(scene, image_size=size, **options)
        s = [noisy[i] for i in range(len(noisy))]
        e = [exact[i] for i in range(len(exact))]
        gt = _stack(s, "pose")
        flow_dis = dis(_stack(s, "image"), _stack(s, "image_next")).float()
        exact_flow, exact_valid = _stack(e, "flow"), _stack(e, "valid")
        cases = {
            "exact flow, exact depth": (exact_flow, _stack(e, "depth"), exact_valid),
            "exact flow, noisy depth": (exact_flow, _stack(s, "depth"), _stack(s, "valid")),
            "DIS flow, exact depth": (
                flow_dis,
                _stack(e, "depth"),
                realistic_valid(flow_dis, _stack(e, "depth")),
            ),
            "DIS flow, noisy depth (benchmark)": (
                flow_dis,
                _stack(s, "depth"),
                realistic_valid(flow_dis, _stack(s, "depth")),
            ),
        }
        known = exact_valid[:, 0]
        print(
            f"image {size[0]}x{size[1]}: {len(s)} pairs, mean |t| {gt[:, :3].norm(dim=1).mean():.4f} m, "
            f"mean |r| {gt[:, 3:].norm(dim=1).mean().rad2deg():.3f} deg, median |flow| "
            f"{exact_flow.norm(dim=1)[known].median():.3f} px, DIS EPE median "
            f"{(flow_dis - exact_flow).norm(dim=1)[known].median():.3f} px, mean "
            f"{(flow_dis - exact_flow).norm(dim=1)[known].mean():.3f} px"
        )
        camera_matrix = _stack(s, "camera_matrix")
        for name, (flow, depth, valid) in cases.items():
            pred = solver({"flow": flow, "depth": depth, "valid": valid, "camera_matrix": camera_matrix})
            t_err = (pred[:, :3] - gt[:, :3]).norm(dim=1).mean()
            r_err = (pred[:, 3:] - gt[:, 3:]).norm(dim=1).mean().rad2deg()
            print(f"  {name:36s} mean |t error| {t_err:.4f} m, mean |r error| {r_err:.3f} deg")


if __name__ == "__main__":
    main()
