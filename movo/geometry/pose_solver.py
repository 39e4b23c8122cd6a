"""Classical relative pose from flow and depth: robust Gauss-Newton (IRLS, Huber) on reprojection residuals.

A training-free reference for the learnt networks: with exact flow and depth it recovers the motion to
numerical precision, and it bounds what any regressor of the same inputs can reach. An optional Gaussian
prior on the pose (``pose_prior_residual``) adds a learnt network's estimate to the same normal
equations (the ``hybrid`` method of :mod:`movo.vo`).
"""

from __future__ import annotations

import math

import torch
from kornia.geometry.conversions import rotation_matrix_to_axis_angle

from movo.geometry._checks import check_inputs
from movo.geometry.camera import normalized_grid, pixel_grid
from movo.geometry.pose import inverse_pose

__all__ = ["pose_prior_residual", "reprojection_residuals", "solve_pose"]


def _check_inputs(
    flow: torch.Tensor, depth: torch.Tensor, camera_matrix: torch.Tensor, valid: torch.Tensor | None
) -> None:
    check_inputs(
        flow=(flow, ["B", 2, "H", "W"]),
        depth=(depth, ["B", 1, "H", "W"]),
        camera_matrix=(camera_matrix, ["B", 3, 3]),
    )
    batch, _, height, width = flow.shape
    if valid is not None:
        if not isinstance(valid, torch.Tensor) or valid.shape != (batch, 1, height, width):
            shape = tuple(valid.shape) if isinstance(valid, torch.Tensor) else type(valid).__name__
            raise ValueError(f"valid must be a (B, 1, H, W) = {(batch, 1, height, width)} mask, got {shape}")


def _points_and_targets(
    flow: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    valid: torch.Tensor | None,
    sample_stride: int = 1,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Points of frame t (B, N, 3), their observed pixels in frame t+1 (B, N, 2) and a mask (B, N).

    With ``sample_stride`` s > 1 only the pixels (s//2 + i·s, s//2 + j·s) are used (in full-image pixel
    coordinates, so residuals and the Huber threshold keep their meaning).
    """
    batch, _, height, width = flow.shape
    sampled = slice(sample_stride // 2, None, sample_stride)  # rows and columns used
    dtype = torch.promote_types(flow.dtype, camera_matrix.dtype)
    pixels = pixel_grid(height, width, flow.device, flow.dtype)[:, sampled, sampled]  # 1 x h x w x 2
    normalized = normalized_grid(height, width, camera_matrix.to(dtype))[:, sampled, sampled]  # B x h x w x 2
    pixels, normalized = pixels.reshape(1, -1, 2), normalized.reshape(batch, -1, 2)  # 1 | B x N x 2
    flow, depth = flow[..., sampled, sampled], depth[..., sampled, sampled]
    d = depth.reshape(batch, -1)  # B x N
    f = flow.reshape(batch, 2, -1).transpose(1, 2)  # B x N x 2
    mask = torch.isfinite(d) & (d > 0) & torch.isfinite(f).all(dim=-1)
    if valid is not None:
        valid = valid[..., sampled, sampled]
        mask = mask & valid.reshape(batch, -1).bool()
    d = torch.where(mask, d, torch.ones_like(d))
    f = torch.where(mask[..., None], f, torch.zeros_like(f))
    points = torch.cat([normalized * d[..., None], d[..., None]], dim=-1)  # B x N x 3
    return points, pixels + f, mask


def _project_with_jacobian(
    points: torch.Tensor, camera_matrix: torch.Tensor, min_depth: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pixels (B, N, 2), d pixels / d xi (B, N, 2, 6) for a left se(3) increment, in-front mask (B, N)."""
    X, Y, Z = points.unbind(-1)  # B x N each
    front = Z > min_depth
    iz = 1.0 / torch.where(front, Z, torch.ones_like(Z))
    fx, fy = camera_matrix[:, 0, 0, None], camera_matrix[:, 1, 1, None]
    cx, cy = camera_matrix[:, 0, 2, None], camera_matrix[:, 1, 2, None]
    xn, yn = X * iz, Y * iz
    pixels = torch.stack([fx * xn + cx, fy * yn + cy], dim=-1)  # B x N x 2
    zero = torch.zeros_like(xn)
    # d(exp(xi) P)/d xi = [I | -[P]_x] with xi = (upsilon, omega), chained with the pinhole derivative.
    j_u = torch.stack([iz, zero, -xn * iz, -xn * yn, 1 + xn * xn, -yn], dim=-1) * fx[..., None]
    j_v = torch.stack([zero, iz, -yn * iz, -(1 + yn * yn), xn * yn, xn], dim=-1) * fy[..., None]
    return pixels, torch.stack([j_u, j_v], dim=-2), front  # B x N x 2 x 6


def reprojection_residuals(
    flow: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    T_rel: torch.Tensor,
    valid: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Reprojection residuals of a relative pose: project(R^T (P - t)) - (p + flow(p)).

    Args:
        flow: forward flow t -> t+1 in pixels, (B, 2, H, W).
        depth: metric z-depth of frame t, (B, 1, H, W).
        camera_matrix: K, (B, 3, 3).
        T_rel: pose of camera t+1 in camera t, (B, 4, 4).
        valid: optional (B, 1, H, W) mask of trustworthy pixels.

    Returns:
        residuals (B, 2, H, W) in pixels (0 where not valid) and the validity (B, 1, H, W) bool (depth and
        flow known, inside ``valid``, point in front of camera t+1).
    """
    _check_inputs(flow, depth, camera_matrix, valid)
    if T_rel.shape != (flow.shape[0], 4, 4):
        raise ValueError(f"T_rel must have shape {(flow.shape[0], 4, 4)}, got {tuple(T_rel.shape)}")
    batch, _, height, width = flow.shape
    points, targets, mask = _points_and_targets(flow, depth, camera_matrix, valid)
    G = inverse_pose(T_rel.to(flow.dtype))
    moved = points @ G[:, :3, :3].transpose(-1, -2) + G[:, None, :3, 3]  # B x N x 3
    pixels, _, front = _project_with_jacobian(moved, camera_matrix, 1e-6)
    mask = mask & front
    residual = torch.where(mask[..., None], pixels - targets, torch.zeros_like(pixels))
    return residual.transpose(1, 2).reshape(batch, 2, height, width), mask.reshape(batch, 1, height, width)


def _se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """(B, 6) twists (upsilon, omega) -> (B, 4, 4) [exp(omega) | V(omega) upsilon], the matrix of Kornia's
    ``Se3.exp`` in closed form (a dozen tensor ops instead of Kornia's checked, object-based path: it runs
    once per Gauss-Newton step)."""
    if xi.shape[0] == 1 and xi.device.type == "cpu" and not (torch.is_grad_enabled() and xi.requires_grad):
        return _se3_exp_one(xi)
    upsilon, omega = xi[:, :3], xi[:, 3:]
    theta2 = (omega * omega).sum(dim=-1)[:, None, None]  # B x 1 x 1
    small = theta2 < 1e-10
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    # sin(t)/t, (1 - cos t)/t^2, (t - sin t)/t^3, by Taylor series near 0
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    c = torch.where(small, 1.0 / 6.0 - theta2 / 120.0, (theta - torch.sin(theta)) / (theta2_safe * theta))
    skew = _skew(omega)
    skew2 = skew @ skew
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand_as(skew)
    out = torch.zeros(xi.shape[0], 4, 4, dtype=xi.dtype, device=xi.device)
    out[:, :3, :3] = eye + a * skew + b * skew2
    out[:, :3, 3] = ((eye + b * skew + c * skew2) @ upsilon[..., None])[..., 0]
    out[:, 3, 3] = 1.0
    return out


def _se3_exp_one(xi: torch.Tensor) -> torch.Tensor:
    """:func:`_se3_exp` of one twist without a graph, in Python floats: the same formulas, without the
    overhead of some thirty tensor operations on 3 x 3 matrices (a solver's step on one pair)."""
    ux, uy, uz, wx, wy, wz = xi[0].detach().tolist()
    theta2 = wx * wx + wy * wy + wz * wz
    if theta2 < 1e-10:
        a, b, c = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
        c = (theta - math.sin(theta)) / (theta2 * theta)
    # skew = [w]_x; skew @ skew = w w^T - |w|^2 I
    k = ((0.0, -wz, wy), (wz, 0.0, -wx), (-wy, wx, 0.0))
    w = (wx, wy, wz)
    k2 = tuple(tuple(w[i] * w[j] - (theta2 if i == j else 0.0) for j in range(3)) for i in range(3))
    u = (ux, uy, uz)
    rows = []
    for i in range(3):
        rotation = [(1.0 if i == j else 0.0) + a * k[i][j] + b * k2[i][j] for j in range(3)]
        v = [(1.0 if i == j else 0.0) + b * k[i][j] + c * k2[i][j] for j in range(3)]
        rows.append([*rotation, v[0] * u[0] + v[1] * u[1] + v[2] * u[2]])
    rows.append([0.0, 0.0, 0.0, 1.0])
    return torch.tensor([rows], dtype=xi.dtype)


def _se3_log_one(T: torch.Tensor) -> torch.Tensor:
    """(1, 4, 4) -> (6,) the twist (upsilon, omega) with ``_se3_exp(xi) = T``, the inverse of
    :func:`_se3_exp_one` in Python floats, for rotations below 3 rad (Kornia's ``Se3.log`` beyond, where
    the axis must be read from the symmetric part)."""
    M = T[0].detach().tolist()
    vee = (M[2][1] - M[1][2], M[0][2] - M[2][0], M[1][0] - M[0][1])  # 2 sin(theta) * axis
    sine = 0.5 * math.sqrt(vee[0] * vee[0] + vee[1] * vee[1] + vee[2] * vee[2])
    theta = math.atan2(sine, (M[0][0] + M[1][1] + M[2][2] - 1.0) / 2.0)  # precise at small angles
    if theta > 3.0:
        from kornia.geometry.liegroup import Se3

        return Se3.from_matrix(T.detach()).log()[0]
    theta2 = theta * theta
    half = 0.5 + theta2 / 12.0 if theta2 < 1e-10 else theta / (2.0 * math.sin(theta))  # theta / (2 sin theta)
    if theta < 0.1:  # (1 - theta / (2 tan(theta / 2))) / theta^2 cancels: its series to theta^6
        d = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0 + theta2**3 / 1209600.0
    else:
        d = (1.0 - theta * math.sin(theta) / (2.0 * (1.0 - math.cos(theta)))) / theta2
    w = tuple(half * v for v in vee)
    # V^-1 = I - [w]_x / 2 + d [w]_x^2, with [w]_x^2 = w w^T - |w|^2 I
    k = ((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0))
    norm2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    t = (M[0][3], M[1][3], M[2][3])
    u = []
    for i in range(3):
        row = [
            (1.0 if i == j else 0.0) - 0.5 * k[i][j] + d * (w[i] * w[j] - (norm2 if i == j else 0.0))
            for j in range(3)
        ]
        u.append(row[0] * t[0] + row[1] * t[1] + row[2] * t[2])
    return torch.tensor([*u, *w], dtype=T.dtype)


def _skew(v: torch.Tensor) -> torch.Tensor:
    """(B, 3) -> (B, 3, 3) cross-product matrices [v]_x."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)


def pose_prior_residual(T_rel: torch.Tensor, prior_T_rel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Residual of a pose against a prior pose, and its Jacobian for the solver's update.

    With :math:`T = [R \,|\, t]` (``T_rel``) and the prior :math:`T_0 = [R_0 \,|\, t_0]`,

    .. math::

        r = \begin{pmatrix} t - t_0 \\ \log(R_0^\top R) \end{pmatrix} \in \mathbb{R}^6,
        \qquad
        \frac{\partial r}{\partial \xi} = \begin{pmatrix} -R & 0 \\ 0 & -J_r^{-1}(\phi) \end{pmatrix},

    where :math:`\phi = \log(R_0^\top R)` (axis-angle), :math:`\xi = (\upsilon, \omega)` is the left se(3)
    increment of :func:`solve_pose`'s unknown :math:`G = T^{-1}` (:math:`G \leftarrow \exp(\hat\xi) G`,
    i.e. :math:`T \leftarrow T \exp(-\hat\xi)`), and
    :math:`J_r^{-1}(\phi) = I + \tfrac12 [\phi]_\times + \big(\tfrac{1}{\theta^2} -
    \tfrac{1 + \cos\theta}{2\theta\sin\theta}\big)[\phi]_\times^2` with :math:`\theta = \lVert\phi\rVert`
    (the coefficient tends to 1/12 as :math:`\theta \to 0`).

    **Convention:** the residual is in the units of the 6-DoF vector (metres, radians), translation
    first, in the frame of camera t (the translation part) and of the prior's camera t+1 (the rotation
    part), so that a prior information matrix can be the inverse covariance of a network's (t, r) errors.

    Args:
        T_rel: (B, 4, 4) current pose of camera t+1 in camera t.
        prior_T_rel: (B, 4, 4) prior pose.

    Returns:
        residual (B, 6) and Jacobian (B, 6, 6) with respect to :math:`\xi`.

    Example:
        >>> T = torch.eye(4, dtype=torch.float64)[None]
        >>> r, J = pose_prior_residual(T, T)
        >>> r.abs().max().item(), J[0].diagonal().tolist()
        (0.0, [-1.0, -1.0, -1.0, -1.0, -1.0, -1.0])
    """
    if T_rel.shape != prior_T_rel.shape or T_rel.shape[-2:] != (4, 4) or T_rel.ndim != 3:
        raise ValueError(
            f"T_rel and prior_T_rel must both have shape (B, 4, 4), got {tuple(T_rel.shape)} and "
            f"{tuple(prior_T_rel.shape)}"
        )
    prior_T_rel = prior_T_rel.to(T_rel.dtype)
    R, t = T_rel[:, :3, :3], T_rel[:, :3, 3]
    R0, t0 = prior_T_rel[:, :3, :3], prior_T_rel[:, :3, 3]
    phi = rotation_matrix_to_axis_angle(R0.transpose(-1, -2) @ R)  # B x 3
    theta = phi.norm(dim=-1, keepdim=True)[..., None]  # B x 1 x 1
    small = theta < 1e-4
    safe = torch.where(small, torch.ones_like(theta), theta)
    coefficient = torch.where(
        small,
        torch.full_like(theta, 1.0 / 12.0),
        1.0 / safe**2 - (1.0 + torch.cos(safe)) / (2.0 * safe * torch.sin(safe)),
    )
    skew = _skew(phi)
    eye = torch.eye(3, dtype=T_rel.dtype, device=T_rel.device).expand_as(skew)
    inverse_right_jacobian = eye + 0.5 * skew + coefficient * (skew @ skew)
    jacobian = torch.zeros(T_rel.shape[0], 6, 6, dtype=T_rel.dtype, device=T_rel.device)
    jacobian[:, :3, :3] = -R
    jacobian[:, 3:, 3:] = -inverse_right_jacobian
    return torch.cat([t - t0, phi], dim=-1), jacobian


def _check_prior(
    prior_T_rel: torch.Tensor | None, prior_information: torch.Tensor | None, batch: int
) -> torch.Tensor | None:
    if prior_T_rel is None:
        if prior_information is not None:
            raise ValueError("prior_information is given without prior_T_rel")
        return None
    if prior_information is None:
        raise ValueError("prior_T_rel needs prior_information, a (6, 6) or (B, 6, 6) information matrix")
    if prior_T_rel.shape != (batch, 4, 4):
        raise ValueError(f"prior_T_rel must have shape {(batch, 4, 4)}, got {tuple(prior_T_rel.shape)}")
    information = torch.as_tensor(prior_information)
    if information.shape == (6, 6):
        information = information.expand(batch, 6, 6)
    if information.shape != (batch, 6, 6):
        raise ValueError(
            f"prior_information must have shape (6, 6) or {(batch, 6, 6)}, got {tuple(information.shape)}"
        )
    if not torch.isfinite(information).all():
        raise ValueError("prior_information must be finite")
    return information


def solve_pose(
    flow: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    valid: torch.Tensor | None = None,
    iterations: int = 20,
    huber_delta: float | None = 1.0,
    initial_T_rel: torch.Tensor | None = None,
    tolerance: float = 1e-10,
    damping: float = 1e-6,
    min_depth: float = 1e-6,
    prior_T_rel: torch.Tensor | None = None,
    prior_information: torch.Tensor | None = None,
    sample_stride: int = 1,
) -> torch.Tensor:
    r"""Relative pose from flow and depth by robust least squares (batched Gauss-Newton / IRLS).

    Minimises, over the pose :math:`T_{rel} = [R \,|\, t]` of camera t+1 in camera t,

    .. math::

        \frac{1}{N} \sum_p \rho_\delta\big(\lVert \pi(K, R^\top (P_p - t)) - (p + f(p)) \rVert\big)
        \;+\; \tfrac12\, r_0^\top \Lambda\, r_0,
        \qquad P_p = d(p)\, K^{-1} (u, v, 1)^\top,

    with the Huber function :math:`\rho_\delta` (:math:`\tfrac12 e^2` below :math:`\delta`) through
    iteratively reweighted least squares: each Gauss-Newton step weights a pixel's residual norm :math:`e`
    by 1 if :math:`e \le \delta`, else :math:`\delta / e`; :math:`N` is the number of usable pixels. The
    second term is an optional Gaussian prior: :math:`r_0` is ``pose_prior_residual`` of the pose
    against ``prior_T_rel`` and :math:`\Lambda` is ``prior_information`` (0 without a prior). The unknown
    is :math:`G = T_{rel}^{-1}` (maps points of camera t into camera t+1), updated on the left in se(3):
    :math:`G \leftarrow \exp(\hat\xi) G` with :math:`\xi = (\upsilon, \omega)` (the exponential of
    Kornia's ``Se3.exp``) and
    the Levenberg-damped normal equations

    .. math::

        \Big(H + \lambda\,\mathrm{diag}(H)\Big)\xi = -g, \qquad
        H = \tfrac1N \textstyle\sum_p w_p J_p^\top J_p + J_0^\top \Lambda J_0, \quad
        g = \tfrac1N \textstyle\sum_p w_p J_p^\top e_p + J_0^\top \Lambda r_0 .

    **Convention:** the frames and pixels of docs/conventions.md (x right, y down, z forward; pixel centres at
    integers; P_{t+1} = R^T (P_t - t)); flow in pixels, depth metric z-depth. Pixels are used where depth is
    finite and positive, flow finite, ``valid`` true and the point stays ``min_depth`` in front of camera t+1;
    with ``sample_stride`` s only every s-th row and column (starting at s // 2) is used. The :math:`1/N`
    makes :math:`\Lambda` independent of the image size and of ``sample_stride`` (it does not change the
    minimiser without a prior). Float32 (and 16-bit) inputs are solved in float64 and returned in the input
    dtype. A sample with fewer than 6 usable pixels and no prior, or whose normal equations stay singular
    (e.g. zero depth everywhere), returns the initial pose (identity by default). The result is differentiable
    with respect to flow and depth through the unrolled iterations (the Huber weights are held constant in the
    backward pass); the iteration stops early when every update is below ``tolerance``. Depth sets the metric
    scale: with exact flow and depth the motion is recovered to numerical precision.

    Args:
        flow: forward flow t -> t+1 in pixels, (B, 2, H, W).
        depth: metric z-depth of frame t, (B, 1, H, W).
        camera_matrix: K, (B, 3, 3).
        valid: optional (B, 1, H, W) bool mask of trustworthy pixels.
        iterations: maximum number of Gauss-Newton steps.
        huber_delta: Huber threshold in pixels; ``None`` or ``inf`` for plain least squares.
        initial_T_rel: starting pose (B, 4, 4); identity by default.
        tolerance: stop when the largest update component of every sample is below it.
        damping: Levenberg factor :math:`\lambda` on the diagonal.
        min_depth: smallest depth in front of camera t+1 for a point to count.
        prior_T_rel: optional prior pose (B, 4, 4), e.g. a network's estimate.
        prior_information: :math:`\Lambda`, (6, 6) or (B, 6, 6) symmetric positive semi-definite, in
            the units of ``pose_prior_residual`` (1/m², 1/rad²) relative to a mean squared pixel
            residual; required with ``prior_T_rel``.
        sample_stride: use every ``sample_stride``-th row and column of pixels (1: all).

    Returns:
        T_rel, (B, 4, 4): the pose of camera t+1 in camera t.

    Example:
        >>> K = torch.tensor([[[50.0, 0, 16], [0, 50, 12], [0, 0, 1]]])
        >>> T = solve_pose(torch.zeros(1, 2, 24, 32), torch.full((1, 1, 24, 32), 3.0), K)
        >>> torch.allclose(T, torch.eye(4)[None], atol=1e-6)
        True
    """
    _check_inputs(flow, depth, camera_matrix, valid)
    if not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    if huber_delta is not None and not (huber_delta > 0):
        raise ValueError(f"huber_delta must be positive, None or inf, got {huber_delta!r}")
    if not isinstance(sample_stride, int) or sample_stride < 1:
        raise ValueError(f"sample_stride must be a positive integer, got {sample_stride!r}")
    batch = flow.shape[0]
    information = _check_prior(prior_T_rel, prior_information, batch)
    out_dtype = flow.dtype
    work = torch.float64 if flow.dtype != torch.float64 else flow.dtype
    flow, depth, camera_matrix = flow.to(work), depth.to(work), camera_matrix.to(work)
    if initial_T_rel is None:
        G = torch.eye(4, dtype=work, device=flow.device).expand(batch, 4, 4).clone()
    else:
        if initial_T_rel.shape != (batch, 4, 4):
            raise ValueError(
                f"initial_T_rel must have shape {(batch, 4, 4)}, got {tuple(initial_T_rel.shape)}"
            )
        G = inverse_pose(initial_T_rel.to(work))
    prior = None
    if information is not None:
        prior = (prior_T_rel.to(work), information.to(device=flow.device, dtype=work))
    # Without inputs that need gradients the iterations run without autograd (no graph is kept).
    needs_grad = torch.is_grad_enabled() and any(
        t is not None and t.requires_grad
        for t in (flow, depth, camera_matrix, initial_T_rel, prior_T_rel, information)
    )
    with torch.set_grad_enabled(needs_grad):
        points, targets, mask = _points_and_targets(flow, depth, camera_matrix, valid, sample_stride)
        return _solve(
            points,
            targets,
            mask,
            camera_matrix,
            G,
            prior,
            iterations,
            huber_delta,
            tolerance,
            damping,
            min_depth,
        ).to(out_dtype)


def _solve(
    points: torch.Tensor,
    targets: torch.Tensor,
    mask: torch.Tensor,
    camera_matrix: torch.Tensor,
    G: torch.Tensor,
    prior: tuple[torch.Tensor, torch.Tensor] | None,
    iterations: int,
    huber_delta: float | None,
    tolerance: float,
    damping: float,
    min_depth: float,
) -> torch.Tensor:
    work = points.dtype
    batch = points.shape[0]
    solvable = mask.sum(dim=1) >= 6  # B
    if prior is not None:
        solvable = torch.ones_like(solvable)
    robust = huber_delta is not None and math.isfinite(huber_delta)
    eye = torch.eye(6, dtype=work, device=points.device)
    for _ in range(iterations):
        moved = points @ G[:, :3, :3].transpose(-1, -2) + G[:, None, :3, 3]  # B x N x 3
        pixels, jacobian, front = _project_with_jacobian(moved, camera_matrix, min_depth)
        residual = pixels - targets  # B x N x 2
        used = mask & front
        weight = used.to(work) / used.sum(dim=1, keepdim=True).clamp_min(1).to(work)  # B x N, the 1/N
        if robust:
            norm = residual.detach().norm(dim=-1)
            weight = weight * torch.where(norm > huber_delta, huber_delta / norm.clamp_min(1e-30), 1.0)
        # Normal equations as batched matrix products over the 2N residual rows (a GEMM, not an einsum).
        rows = jacobian.reshape(batch, -1, 6)  # B x 2N x 6
        weighted = (jacobian * weight[..., None, None]).reshape(batch, -1, 6).transpose(1, 2)  # B x 6 x 2N
        hessian = weighted @ rows  # B x 6 x 6
        gradient = (weighted @ residual.reshape(batch, -1, 1))[..., 0]  # B x 6
        if prior is not None:
            prior_T_rel, information = prior
            prior_residual, prior_jacobian = pose_prior_residual(inverse_pose(G), prior_T_rel)
            weighted_prior = prior_jacobian.transpose(-1, -2) @ information  # B x 6 x 6
            hessian = hessian + weighted_prior @ prior_jacobian
            gradient = gradient + (weighted_prior @ prior_residual[..., None])[..., 0]
        diagonal = torch.diagonal(hessian, dim1=-2, dim2=-1)
        scale = diagonal.detach().mean(dim=-1).clamp_min(1e-12)[:, None, None]
        system = hessian + damping * torch.diag_embed(diagonal) + 1e-12 * scale * eye
        step, info = torch.linalg.solve_ex(system, -gradient[..., None])
        step = step[..., 0]
        ok = solvable & (info == 0) & torch.isfinite(step).all(dim=-1)
        step = torch.where(ok[:, None], step, torch.zeros_like(step))
        G = _se3_exp(step) @ G
        if step.detach().abs().max() < tolerance:
            break
    return inverse_pose(G)
