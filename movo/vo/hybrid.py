r"""The hybrid method: a trained network's pose as the start and the prior of the robust solver.

A learnt regressor is robust (it always returns a plausible motion, also where flow is poor) but coarse; the
robust solver is accurate where flow and depth are good but can fall into a wrong minimum or drift on
few or poor pixels. The hybrid minimises the solver's robust reprojection cost plus a Gaussian prior on the
network's estimate :math:`T_{net}`, starting from :math:`T_{net}`:

.. math::

    \hat T = \arg\min_T \; \frac1N \sum_p \rho_\delta(e_p(T)) + \tfrac12\, r(T)^\top \Lambda\, r(T),
    \qquad r(T) = \begin{pmatrix} t - t_{net} \\ \log(R_{net}^\top R) \end{pmatrix},
    \qquad \Lambda = \alpha\, f_x f_y\, \Sigma^{-1},

(:func:`movo.geometry.pose_solver.solve_pose` with ``prior_T_rel`` / ``prior_information``; the prior term
enters the Gauss-Newton normal equations as :math:`J_0^\top \Lambda J_0` and :math:`J_0^\top \Lambda r`).
:math:`\Sigma = \mathrm{diag}(\sigma_1^2 .. \sigma_6^2)` is the network's error covariance per DoF and
:math:`\alpha` the weight of the prior against the mean pixel cost; :math:`f_x f_y` keeps :math:`\alpha`
independent of the image resolution (pixel residuals grow with the focal length). In the quadratic model
around the solver's minimum :math:`x^*` (information :math:`H`) the result is
:math:`\hat x = x^* + (H + \Lambda)^{-1}\Lambda\,(x_{net} - x^*)`: :math:`\alpha = 0` gives least squares
(started at the network's pose), :math:`\alpha \to \infty` the network's pose, and in between the
estimate is never further from :math:`x^*` than the network's pose in the prior's metric.

:math:`\sigma` and :math:`\alpha` are chosen on synthetic validation data by :func:`calibrate_prior` (never
on the frames a result is reported on); :class:`PriorCalibration` holds the result and is saved as JSON
for ``movo odometry --method hybrid --prior FILE``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from movo._atomic import write_text_atomic
from movo._digest import sha256_file
from movo.geometry import pose_from_vector, pose_to_vector
from movo.sample import valid_pixels
from movo.vo.frames import collate_pairs
from movo.vo.methods import LeastSquaresMethod

__all__ = [
    "DEFAULT_WEIGHTS",
    "HybridMethod",
    "PriorCalibration",
    "calibrate_prior",
    "check_prior_checkpoint",
    "prior_information",
]

#: prior weights alpha tried by :func:`calibrate_prior`.
DEFAULT_WEIGHTS: tuple[float, ...] = (0.0, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)


def prior_information(sigma: Sequence[float], weight: float, camera_matrix: torch.Tensor) -> torch.Tensor:
    r"""The prior information :math:`\Lambda = \alpha f_x f_y\, \mathrm{diag}(\sigma)^{-2}`, (B, 6, 6).

    Args:
        sigma: the network's error standard deviation per DoF (t_x, t_y, t_z in m; r_x, r_y, r_z in rad).
        weight: :math:`\alpha` (>= 0).
        camera_matrix: (B, 3, 3) K of the pairs the solver sees.

    Example:
        >>> K = torch.tensor([[[100.0, 0, 16], [0, 100, 12], [0, 0, 1]]])
        >>> prior_information([0.1] * 3 + [0.01] * 3, 1e-2, K)[0].diagonal().round().tolist()
        [10000.0, 10000.0, 10000.0, 1000000.0, 1000000.0, 1000000.0]
    """
    sigma = torch.as_tensor(sigma, dtype=torch.float64)
    if sigma.shape != (6,) or not bool((sigma > 0).all()):
        raise ValueError(f"sigma must hold 6 positive numbers, got {sigma.tolist()}")
    if not weight >= 0:
        raise ValueError(f"the prior weight must be >= 0, got {weight!r}")
    K = camera_matrix.double()
    focal = (K[:, 0, 0] * K[:, 1, 1])[:, None, None]  # B x 1 x 1
    return weight * focal * torch.diag_embed(1.0 / sigma**2)[None]


@dataclass
class PriorCalibration:
    """The prior of the hybrid and how it was chosen.

    Attributes:
        sigma: the network's RMS error per DoF on the validation pairs (m, rad).
        weight: the chosen :math:`\\alpha`.
        scores: :math:`\\alpha` -> mean over pairs and DoFs of ``|error| / sigma`` (the criterion).
        num_pairs: validation pairs used.
        source: how the validation data was made (dataset, seed, size, flow).
    """

    sigma: list[float]
    weight: float
    scores: dict[str, float] = field(default_factory=dict)
    num_pairs: int = 0
    source: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the calibration as JSON (atomically)."""
        return write_text_atomic(path, json.dumps(asdict(self), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> PriorCalibration:
        """Read a calibration written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"prior file not found: {path}")
        try:
            document = json.loads(path.read_text())
            calibration = cls(
                sigma=[float(s) for s in document["sigma"]],
                weight=float(document["weight"]),
                scores={str(k): float(v) for k, v in document.get("scores", {}).items()},
                num_pairs=int(document.get("num_pairs", 0)),
                source=dict(document.get("source", {})),
            )
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{path}: not a prior calibration ({error!r})") from error
        sigma, weight = calibration.sigma, calibration.weight
        if len(sigma) != 6 or not all(0 < s < math.inf for s in sigma):
            raise ValueError(f"{path}: sigma must hold 6 positive finite numbers, got {sigma}")
        if not 0 <= weight < math.inf:
            raise ValueError(f"{path}: weight must be a finite number >= 0, got {weight}")
        return calibration


def check_prior_checkpoint(prior: PriorCalibration, checkpoint: str | os.PathLike) -> None:
    """Refuse a prior calibrated for another network: the SHA-256 of the checkpoint recorded by
    ``python -m movo.vo.calibrate`` (``source["checkpoint_sha256"]``) must be that of ``checkpoint``.
    A prior without the record (made by hand, or by an older calibration) is accepted.

    Raises:
        ValueError: naming both checkpoints.
    """
    recorded = prior.source.get("checkpoint_sha256")
    if recorded is None:
        return
    actual = sha256_file(checkpoint)
    if actual != recorded:
        raise ValueError(
            f"the prior was calibrated for checkpoint {prior.source.get('checkpoint')} (SHA-256 "
            f"{recorded[:12]}...), not for {Path(checkpoint).resolve()} (SHA-256 {actual[:12]}...): "
            "calibrate a prior for this checkpoint (python -m movo.vo.calibrate)"
        )


class HybridMethod:
    """Network pose as start and Gaussian prior of the robust solver (see the module docstring).

    **Convention:** the solver works at the pairs' size (the network's input representation resizes
    the pairs to the network's own input size); ``network`` is anything with ``pose(batch) -> (B, 6)``
    (e.g. :class:`~movo.vo.methods.NetworkMethod`); the prior weight 0 gives the least-squares
    minimum reached from the network's pose, a huge weight the network's pose.

    Args:
        network: the pose network.
        sigma: its error standard deviation per DoF (m, rad), e.g. from :func:`calibrate_prior`.
        weight: :math:`\\alpha`.
        solver: the least-squares settings (by default :class:`~movo.vo.methods.LeastSquaresMethod`).
        calibrated_size: ``(H, W)`` the prior was calibrated at (``source["image_size"]`` of a
            :class:`PriorCalibration`): pairs of another size get a warning naming both, once.
    """

    name = "hybrid"
    needs_depth = True
    image_size: tuple[int, int] | None = None

    def __init__(
        self,
        network: Any,
        sigma: Sequence[float],
        weight: float,
        solver: LeastSquaresMethod | None = None,
        calibrated_size: Sequence[int] | None = None,
    ) -> None:
        prior_information(sigma, weight, torch.eye(3)[None])  # validates
        self.network = network
        self.sigma = [float(s) for s in sigma]
        self.weight = float(weight)
        self.solver = solver if solver is not None else LeastSquaresMethod()
        self.calibrated_size = None if calibrated_size is None else tuple(int(s) for s in calibrated_size)
        self._size_checked = False

    def __call__(self, batch: Mapping[str, Any]) -> torch.Tensor:
        size = tuple(batch["flow"].shape[-2:]) if "flow" in batch else None
        if not self._size_checked and self.calibrated_size is not None and size is not None:
            self._size_checked = True
            if size != self.calibrated_size:
                warnings.warn(
                    f"the hybrid's prior was calibrated at {self.calibrated_size[0]}x"
                    f"{self.calibrated_size[1]} but the pairs are {size[0]}x{size[1]}: the prior weight "
                    "may not suit this size (calibrate at the size you run at)",
                    stacklevel=2,
                )
        prior = pose_from_vector(self.network.pose(batch).double())
        information = prior_information(self.sigma, self.weight, batch["camera_matrix"])
        return self.solver.solve(batch, initial=prior, prior=prior, information=information)

    def config(self) -> dict[str, Any]:
        network = self.network.config() if hasattr(self.network, "config") else {}
        return {**network, "prior_sigma": self.sigma, "prior_weight": self.weight, **self.solver.config()}


def calibrate_prior(
    network: Any,
    dataset: Any,
    flow_estimator: Any,
    solver: LeastSquaresMethod | None = None,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    batch_size: int = 8,
    source: dict[str, Any] | None = None,
) -> PriorCalibration:
    """Choose the hybrid's prior on validation pairs with ground truth (synthetic data).

    ``sigma`` is the network's RMS error per DoF over the pairs; ``weight`` the :math:`\\alpha` of
    ``weights`` whose hybrid minimises the mean over pairs and DoFs of ``|error| / sigma``. The flow is
    estimated by ``flow_estimator`` from the rendered images (with exact flow the solver alone is exact
    and any prior only hurts).

    Args:
        network: anything with ``pose(batch) -> (B, 6)``.
        dataset: validation pairs with ``T_rel`` (e.g. a :class:`~movo.data.SyntheticDataset` with seeds
            that are not the test seeds).
        flow_estimator: ``estimator(image, image_next) -> flow``.
        solver: the least-squares settings the hybrid will run with.
        weights: candidate :math:`\\alpha`.
        batch_size: pairs per network / solver call.
        source: a description of ``dataset`` recorded in the result.

    Returns:
        A :class:`PriorCalibration`.
    """
    solver = solver if solver is not None else LeastSquaresMethod()
    batches, truths = [], []
    for first in range(0, len(dataset), batch_size):
        pairs = [dataset[i] for i in range(first, min(first + batch_size, len(dataset)))]
        truths.append(torch.stack([pair.pop("pose") for pair in pairs]).double())
        for pair in pairs:
            pair.pop("T_rel", None)
            flow = flow_estimator(pair["image"], pair["image_next"]).float()
            pair["flow"], pair["valid"] = valid_pixels(flow, pair["depth"])
        batches.append(collate_pairs(pairs))
    if not batches:
        raise ValueError("calibrate_prior: the dataset has no pairs")
    truth = torch.cat(truths)
    predicted = torch.cat([network.pose(batch).double() for batch in batches])
    sigma = (predicted - truth).pow(2).mean(dim=0).sqrt().clamp_min(1e-9)
    scores: dict[str, float] = {}
    for weight in weights:
        hybrid = HybridMethod(network, sigma.tolist(), weight, solver)
        estimate = torch.cat([pose_to_vector(hybrid(batch)) for batch in batches])
        scores[f"{weight:g}"] = float(((estimate - truth).abs() / sigma).mean())
    best = min(scores, key=scores.get)
    return PriorCalibration(
        sigma=sigma.tolist(),
        weight=float(best),
        scores=scores,
        num_pairs=int(len(truth)),
        source=dict(source or {}),
    )
